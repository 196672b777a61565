"""io.aside: work run in a forked child beside the caller."""

import os
import time

import pytest

from arraycal.errors import InputError
from arraycal.io.aside import aside
from arraycal.io.atomic import write_text


def test_runs_beside_and_waits(tmp_path):
    target = tmp_path / "figure.txt"
    with aside(lambda: write_text(target, str(os.getpid()))) as wait:
        parent = os.getpid()
        wait()
        assert target.read_text() != str(parent)  # written by another process
    assert target.is_file()


def test_the_childs_error_is_raised_in_the_parent(tmp_path):
    def fail():
        raise InputError("bad figure", tmp_path / "x.csv", line=3)

    with pytest.raises(InputError, match=r"x\.csv, line 3: bad figure"):
        with aside(fail):
            pass


def test_a_failing_caller_stops_the_child_and_leaves_no_file(tmp_path):
    target = tmp_path / "late.txt"

    def slow():
        time.sleep(2)
        write_text(target, "late")

    start = time.perf_counter()
    with pytest.raises(KeyError):
        with aside(slow):
            raise KeyError("the caller failed")
    assert time.perf_counter() - start < 1.5  # stopped, not waited for
    time.sleep(0.2)
    assert not target.exists() and not list(tmp_path.iterdir())


def test_in_place_without_fork(tmp_path, monkeypatch):
    monkeypatch.setenv("ARRAYCAL_FORK", "0")
    seen = []
    with aside(lambda: seen.append(os.getpid())):
        assert seen == [os.getpid()]  # ran first, in this process


def test_with_start_the_child_starts_at_once_and_finishes_with_the_value_sent(tmp_path):
    started, target = tmp_path / "started.txt", tmp_path / "figure.txt"
    with aside(lambda v: write_text(target, v), start=lambda: write_text(started, "s")) as job:
        deadline = time.perf_counter() + 5
        while not started.exists() and time.perf_counter() < deadline:
            time.sleep(0.01)
        assert started.exists() and not target.exists()  # started before the value came
        job.send("the solution")
    assert target.read_text() == "the solution"


def test_with_start_nothing_sent_nothing_done_and_a_failing_caller_stops_it(tmp_path):
    target = tmp_path / "figure.txt"
    with aside(lambda v: write_text(target, v), start=lambda: None):
        pass
    assert not target.exists()
    with pytest.raises(KeyError):
        with aside(lambda v: write_text(target, v), start=lambda: time.sleep(2)) as job:
            job.send("x")
            raise KeyError("the caller failed")
    time.sleep(0.2)
    assert not list(tmp_path.iterdir())


def test_with_start_in_place_both_run_when_the_value_is_sent(monkeypatch):
    monkeypatch.setenv("ARRAYCAL_FORK", "0")
    seen = []
    with aside(seen.append, start=lambda: seen.append("start")) as job:
        assert seen == []
        job.send(1)
        assert seen == ["start", 1]


def test_a_child_that_swallows_its_stop_still_ends_and_does_nothing(tmp_path):
    # the stop (SIGTERM, raised as SystemExit in the child) lost in a library's bare except
    # while the child starts: it then reads an empty message and ends (a CI run hung here)
    target = tmp_path / "figure.txt"

    def start():
        try:
            time.sleep(1)
        except BaseException:  # noqa: BLE001, S110  (what the test is about)
            pass

    begin = time.perf_counter()
    with pytest.raises(KeyError):
        with aside(lambda v: write_text(target, v), start=start):
            time.sleep(0.3)  # the child is in its start
            raise KeyError("the caller failed")
    assert time.perf_counter() - begin < 4
    time.sleep(0.2)
    assert not list(tmp_path.iterdir())
