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
