"""``arraycal watch``: following a growing pass, line by line, and the bridge's page.

The replay tests append a small simulated pass (tests/replay.py) to a folder line by line while
``watch`` runs, and check what it saw against what was written."""

import json
import os
import shutil
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from arraycal.api import solve_dirs
from arraycal.io.planfile import read_plan_config, read_solution_poses
from arraycal.live import Tail, coil_runs
from arraycal.serve import parse_address, serve_directory
from arraycal.settings import SolveSettings
from arraycal.watch import watch_pass

from .conftest import ROOT
from .replay import LINES, Replay, ends_of_lines, small_pass

BROWSERS = ("chromium", "chromium-browser", "google-chrome")
ARTEFACTS = ROOT / "build" / "test-artefacts"


# ---- following one file -------------------------------------------------------------------


def test_tail_counts_complete_rows_and_waits_for_a_row_being_written(tmp_path):
    f = tmp_path / "nav.csv"
    f.write_text("# made by a test\ntime_s,current_A\n0.0,0\n1.0,2")
    t = Tail(f, ("time_s", "current_A"), keep=True)
    assert t.poll() == (1, [])  # the second row has no line end yet
    assert t.partial and t.last() == 0.0
    with open(f, "a") as fh:
        fh.write("5\n2.0,25\n")
    assert t.poll() == (2, [])
    assert list(t.array("time_s")) == [0.0, 1.0, 2.0]
    assert list(t.array("current_A")) == [0.0, 25.0, 25.0]
    assert not t.partial and t.rows == 3


def test_tail_reads_a_truncated_and_rewritten_file_again(tmp_path):
    f = tmp_path / "sensors.csv"
    f.write_text("time_s,sensor_id\n" + "".join(f"{k}.0,A\n" for k in range(10)))
    t = Tail(f)
    assert t.poll()[0] == 10
    f.write_text("time_s,sensor_id\n7.5,A\n")  # the logger restarted: a shorter file
    gained, events = t.poll()
    assert gained == 1 and t.restarts == 1 and t.last() == 7.5 and t.rows == 1
    assert "truncated" in events[0] and "sensors.csv" in events[0]
    # rewritten in place to a longer file: its first bytes differ
    f.write_text("time_s,sensor_id\n" + "".join(f"{k}.5,A\n" for k in range(20)))
    gained, events = t.poll()
    assert gained == 20 and t.restarts == 2 and "rewritten" in events[0]
    # replaced by a new file (a rename): a new inode
    new = tmp_path / "new.csv"
    new.write_text("time_s,sensor_id\n" + "".join(f"{k}.5,A\n" for k in range(20)) + "99.0,A\n")
    os.replace(new, f)
    gained, events = t.poll()
    assert gained == 21 and t.restarts == 3 and "replaced" in events[0]


def test_coil_runs_and_when_they_have_ended():
    t = np.arange(0.0, 100.0, 0.2)
    cur = np.where(((t >= 10) & (t < 30)) | ((t >= 50) & (t < 80)), 25.0, 0.0)
    cur[(t > 60) & (t < 61)] = 0.0  # a dropped reading: not the end of the line
    runs = coil_runs(t, cur, settle_s=5.0)
    assert [(r.start_s, round(r.end_s, 1), r.ended) for r in runs] == [
        (10.0, 29.8, True),
        (50.0, 79.8, True),
    ]
    # the navigation has gone on 3 s past the second line only: it has not ended
    keep = t <= 83.0
    runs = coil_runs(t[keep], cur[keep], settle_s=5.0)
    assert [r.ended for r in runs] == [True, False]
    assert coil_runs(t, np.zeros_like(t)) == []


def test_parse_address():
    assert parse_address("8080") == ("127.0.0.1", 8080)
    assert parse_address("0.0.0.0:81") == ("0.0.0.0", 81)
    with pytest.raises(ValueError):
        parse_address("host:port")


# ---- the replay ---------------------------------------------------------------------------


class _Running:
    """``watch`` in a thread; every live.json it writes, kept."""

    def __init__(self, tmp, live, **kwargs):
        self.docs, self.result, self.error = [], None, None

        def run():
            try:
                self.result = watch_pass(
                    live,
                    tmp / "out",
                    tmp / "layout.csv",
                    config_path=tmp / "plan.toml",
                    poll_s=0.05,
                    on_update=lambda doc: self.docs.append(doc),
                    **kwargs,
                )
            except BaseException as err:  # noqa: BLE001  (re-raised in the test)
                self.error = err

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()

    def wait(self, until, timeout=60):
        t0 = time.monotonic()
        while not any(until(d) for d in self.docs):
            assert self.error is None, self.error
            assert time.monotonic() - t0 < timeout, self.docs[-1]["log"][-3:]
            time.sleep(0.05)

    def join(self):
        self.thread.join(timeout=120)
        if self.error is not None:
            raise self.error
        return self.result


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """The small pass appended line by line while watch runs (each line ends, watch updates,
    then the next line is written), then the pass over: watch's final solve, and a cold solve
    of the same files."""
    tmp = tmp_path_factory.mktemp("watch")
    source = small_pass(tmp)
    live = tmp / "live" / "pass1"
    replay = Replay(source, live)
    running = _Running(tmp, live, idle_exit_s=5.0)
    for k, end in enumerate(ends_of_lines(source)):
        replay.advance(end - 10.0)  # mid-line
        time.sleep(0.2)
        replay.advance(end + 8.0)  # into the coil-off window after it
        running.wait(lambda d, k=k: d["lines_seen"] == k + 1 and d["state"] == "watching")
    replay.advance(replay.end_s())
    result = running.join()
    plan = read_plan_config(tmp / "plan.toml")
    settings = SolveSettings(
        target_position_m=plan.settings.target.position_m,
        target_attitude_deg=plan.settings.target.attitude_deg,
    )
    solve_dirs([live], tmp / "cold", tmp / "layout.csv", settings=settings, figures=False)
    return tmp, source, running.docs, result


def test_replay_counts_every_line_and_proposes_a_next_line_after_each(replayed):
    tmp, source, docs, result = replayed
    updates = [d for d in docs if d["state"] == "watching" and d["update"] > 0]
    # one update per line, in order, each with a next line or done
    assert [d["lines_seen"] for d in updates] == [1, 2, 3]
    assert all(d["next_line"] is not None or d["done"] for d in updates)
    assert docs[0]["update"] == 0 and docs[0]["next_line"] is not None  # before any line
    final = json.loads((tmp / "out" / "live.json").read_text())
    assert final["final"] and final["lines_seen"] == len(LINES)
    # the lines seen are the lines sailed: their ends as the navigation has them
    ends = ends_of_lines(source)
    assert np.allclose([ln["end_time_s"] for ln in final["lines"]], ends)
    for seen, (a, b) in zip(final["lines"], LINES):
        assert np.hypot(*np.subtract(seen["start_m"], a)) < 5.0  # within the boat's sway
        assert np.hypot(*np.subtract(seen["end_m"], b)) < 5.0
    # every sensor of the layout, with pose, sigma and status; the next line with its bearing
    assert {s["sensor_id"] for s in final["sensors"]} == {"A008", "A009", "A014", "A015"}
    assert all(s["sigma_x_m"] > 0 and s["status"] in ("ok", "weak") for s in final["sensors"])
    assert {s["sensor_id"] for s in final["sensors"] if not s["meets_target"]} == set(
        final["short"]
    )
    n = final["next_line"] or {}
    assert final["done"] or (n["from_boat"]["distance_m"] >= 0 and n["serves"])
    assert len(result.updates) == 3 and result.final is not None


def test_replay_final_solution_equals_solve_on_the_same_files(replayed):
    tmp, _, _, _ = replayed
    watched = read_solution_poses(tmp / "out" / "solution.json")
    cold = read_solution_poses(tmp / "cold" / "solution.json")
    assert watched.keys() == cold.keys()
    for sid, (pose, cov, status) in cold.items():
        sigma = np.sqrt(np.diag(cov))
        assert watched[sid][2] == status
        z = (watched[sid][0] - pose) / sigma
        assert np.all(np.abs(z) <= 1e-6), (sid, z)  # the final solve is solve's own


def test_replay_update_after_a_line_sees_that_line_only(replayed):
    """The update after line k is the solve of the pass cut there: its sigmas shrink as lines
    come in, and the live pose after the last line is the final's within its sigma."""
    tmp, _, docs, _ = replayed
    updates = [d for d in docs if d["state"] == "watching" and d["update"] > 0]
    worst = [max(s["sigma_position_m"] or np.inf for s in d["sensors"]) for d in updates]
    assert worst[0] > worst[-1]
    final = json.loads((tmp / "out" / "live.json").read_text())
    for live, end in zip(updates[-1]["sensors"], final["sensors"]):
        assert abs(live["x_m"] - end["x_m"]) < 3 * end["sigma_x_m"]


def test_watch_survives_restarts_stalls_and_gaps(tmp_path):
    """A logger restart (nav.csv truncated and rewritten mid-line), monitor.csv stalled over a
    line's end while the others go on (watch waits for it and says so), a pause in the rows
    (then two lines at once), and rows being written as watch reads."""
    source = small_pass(tmp_path, seed=4)
    live = tmp_path / "live" / "pass1"
    replay = Replay(source, live)
    running = _Running(tmp_path, live, idle_exit_s=6.0)
    ends = ends_of_lines(source)
    replay.advance(ends[0] - 20.0)
    time.sleep(1.5)  # watch has read the first rows before the restart (its start takes time)
    replay.restart("nav.csv")
    replay.advance(ends[0] + 8.0)
    running.wait(lambda d: d["lines_seen"] == 1 and d["state"] == "watching")
    replay.stalled = {"monitor.csv"}
    replay.advance(ends[1] + 8.0)
    running.wait(lambda d: d["state"] == "waiting")
    time.sleep(1.0)  # the others went on: still waiting, no update
    assert max(d["lines_seen"] for d in running.docs) == 1
    replay.stalled = set()
    replay.advance(ends[1] + 8.0)
    running.wait(lambda d: d["lines_seen"] == 2 and d["state"] == "watching")
    time.sleep(2.0)  # a gap: nothing arrives, then the rest at once
    replay.advance(replay.end_s())
    result = running.join()
    doc = json.loads((tmp_path / "out" / "live.json").read_text())
    log = [e["message"] for e in doc["log"]]
    assert any("nav.csv" in m and "read again from its start" in m for m in log)
    assert any("waiting for" in m and "monitor.csv" in m and "sensors.csv" not in m for m in log)
    assert doc["lines_seen"] == 3 and doc["streams"]["nav.csv"]["restarts"] >= 1
    assert doc["final"] and result.final is not None
    assert [len(u.solution.sensors) for u in result.updates] == [4, 4, 4]


def test_watch_command_on_a_finished_pass(tmp_path):
    """The command: a pass already written whole, --idle-exit 1: the solution as solve writes
    it, live.json final, an exit code as solve's."""
    source = small_pass(tmp_path)
    r = subprocess.run(
        [sys.executable, "-m", "arraycal", "watch", str(source), "--array",
         str(tmp_path / "layout.csv"), "--config", str(tmp_path / "plan.toml"), "--out",
         str(tmp_path / "w"), "--idle-exit", "1", "--json", "--serve", "127.0.0.1:0"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["lines_seen"] == 3 and summary["final"]
    doc = json.loads((tmp_path / "w" / "live.json").read_text())
    assert doc["final"] and doc["lines_seen"] == 3
    assert (tmp_path / "w" / "solution.json").is_file()
    assert (tmp_path / "w" / "solution.csv").is_file()


def _watch_for_a_second(tmp_path, pass_dir, layout_text):
    """``arraycal watch PASS_DIR --out tmp_path/w --idle-exit 1`` with a layout of that text."""
    (tmp_path / "layout.csv").write_text(layout_text)
    return subprocess.run(
        [sys.executable, "-m", "arraycal", "watch", str(pass_dir), "--array",
         str(tmp_path / "layout.csv"), "--out", str(tmp_path / "w"), "--idle-exit", "1"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip


def test_watch_refuses_a_bad_layout_and_leaves_no_out(tmp_path):
    r = _watch_for_a_second(tmp_path, tmp_path / "p", "sensor_id,x_m,y_m,z_m\nA,0,0,oops\n")
    assert r.returncode == 3 and "layout.csv" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "w").exists()


def test_watch_says_it_waits_for_a_pass_directory_that_is_not_there(tmp_path):
    # waited for (a logger not started yet), but said: a mistyped PASS_DIR looked like a watch
    r = _watch_for_a_second(tmp_path, tmp_path / "nopass", "sensor_id,x_m,y_m,z_m\nA,0,0,-20\n")
    said = f"waiting: no {tmp_path / 'nopass' / 'pass.toml'} yet: waiting for it to appear"
    assert r.stdout.count(said) == 1, r.stdout  # the log, on stdout as text
    assert r.returncode == 3 and "pass directory not found" in r.stderr
    log = json.loads((tmp_path / "w" / "live.json").read_text())["log"]
    assert any("waiting for it to appear" in e["message"] for e in log)


# ---- the page -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def page(replayed):
    tmp = replayed[0]
    server = serve_directory(tmp / "out")
    yield server, tmp
    server.close()


def test_page_is_read_only_and_local(page):
    server, tmp = page
    assert server.host == "127.0.0.1"
    body = urllib.request.urlopen(server.url, timeout=10).read().decode()
    assert "<svg" in body and "live.json" in body
    # no external asset: the only URL is SVG's namespace name (an identifier, never fetched)
    names = body.replace("http://www.w3.org/2000/svg", "")
    assert "http://" not in names and "https://" not in names and "//" + "cdn" not in names
    live = urllib.request.urlopen(server.url + "live.json", timeout=10).read()
    assert live == (tmp / "out" / "live.json").read_bytes()
    for method in ("POST", "PUT", "DELETE"):
        req = urllib.request.Request(server.url + "live.json", data=b"{}", method=method)
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(req, timeout=10)
        assert err.value.code == 405
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(server.url + "../solution.json", timeout=10)
    assert err.value.code == 404


@pytest.mark.skipif(not any(shutil.which(b) for b in BROWSERS), reason="Chromium not installed")
def test_page_shows_sensors_and_next_line_in_headless_chromium(page):
    server, tmp = page
    browser = next(shutil.which(b) for b in BROWSERS if shutil.which(b))
    doc = json.loads((tmp / "out" / "live.json").read_text())
    common = [browser, "--headless", "--disable-gpu", "--no-sandbox", "--hide-scrollbars"]
    common += ["--virtual-time-budget=4000", "--window-size=1280,900"]
    r = subprocess.run(
        common + ["--dump-dom", server.url], capture_output=True, text=True, timeout=120
    )
    dom = r.stdout
    for s in doc["sensors"]:
        assert f'data-id="{s["sensor_id"]}"' in dom
    if doc["done"]:
        assert "Done: every sensor is inside the target" in dom
    else:
        assert 'id="next-line"' in dom and "Next line: heading" in dom
        assert f"{doc['next_line']['length_m']:.0f} m" in dom
    assert dom.count('class="short-row"') == len(doc["short"])
    assert dom.count('class="sailed"') == doc["lines_seen"]
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTEFACTS / "watch_page.png"
    shot.unlink(missing_ok=True)
    subprocess.run(common + [f"--screenshot={shot}", server.url], capture_output=True, timeout=120)
    assert shot.is_file() and shot.stat().st_size > 10_000


def test_watch_help_has_an_example_and_the_exit_codes():
    r = subprocess.run(
        [sys.executable, "-m", "arraycal", "watch", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and "Exit codes" in r.stdout and "Example" in r.stdout
    assert "--idle-exit" in r.stdout and "--serve" in r.stdout


# ---- the rolling plan ---------------------------------------------------------------------


def test_unsailed_matches_lines_by_their_ends_either_way():
    from arraycal.geometry import PlanLine
    from arraycal.nextline import unsailed

    plan = [PlanLine("a", (0.0, 0.0), (0.0, 200.0)), PlanLine("b", (50.0, 0.0), (50.0, 200.0))]
    # line b sailed the other way, its ends off by 4 m: matched; a line nowhere near: not
    left = unsailed(plan, [((52.0, 203.0), (49.0, -1.0)), ((500.0, 0.0), (500.0, 90.0))])
    assert [ln.track_id for ln in left] == ["a"]
    assert [ln.track_id for ln in unsailed(plan, [])] == ["a", "b"]


def test_reached_is_the_sensors_the_coil_came_within_a_depth_of(tmp_path):
    from arraycal.data import Layout, Nav
    from arraycal.nextline import reached

    t = np.arange(0.0, 100.0)
    pose = np.zeros((100, 6))
    pose[:, 1] = np.linspace(-50, 50, 100)  # a line north along x = 0
    nav = Nav(t, pose, np.where((t > 10) & (t < 90), 25.0, 0.0))

    class P:
        pass

    p = P()
    p.nav = nav
    layout = Layout(
        ["near", "edge", "far"],
        np.array([[10.0, 0, -20, 0, 0, 0], [29.0, 0, -30, 0, 0, 0], [45.0, 0, -30, 0, 0, 0]]),
        np.full((3, 2), np.nan),
    )
    assert reached([p], layout) == [0, 1]


def test_remaining_plan_drops_a_line_that_serves_no_sensor_short(tmp_path):
    from arraycal.geometry import PlanLine
    from arraycal.io.passdir import read_layout
    from arraycal.plan import remaining_plan

    small_pass(tmp_path)
    layout = read_layout(tmp_path / "layout.csv")
    config = read_plan_config(tmp_path / "plan.toml")
    over = [PlanLine(f"o{k}", a, b) for k, (a, b) in enumerate(LINES)]
    away = PlanLine("away", (-110.0, -80.0), (-110.0, 80.0))  # far from every sensor
    plan = remaining_plan(
        layout, {}, over + [away], config.survey, area=config.area, settings=config.settings
    )
    kept = {ln.track_id for ln in plan.lines}
    assert "away" not in kept and kept & {"o0", "o1", "o2"}
