"""A logger, replayed: a small simulated pass appended to a folder row by row in time order, as
nav, sensor and monitor loggers write it (for the tests of ``arraycal watch``).

The pass is made here by code (seeded): four sensors of the built-in array24 scenario under three
lines, so that a solve takes a fraction of a second.
"""

import copy
import time
import tomllib
from pathlib import Path

import numpy as np

from arraycal.arrays import line_pass
from arraycal.examples import scenario_path
from arraycal.io.passdir import write_layout, write_pass
from arraycal.scenario import _merge, scenario_from_dict
from arraycal.simulate import simulate

SENSORS = ("A008", "A009", "A014", "A015")
LINES = (
    ((-25.0, -45.0), (-25.0, 45.0)),
    ((15.0, 0.0), (-75.0, 0.0)),
    ((-50.0, 45.0), (-50.0, -45.0)),
)
PLAN_FILE = """format = "arraycal-plan/1"
[survey]
speed_mps = 2.0
turn_s = 30.0
background_s = 20.0
sample_hz = 5.0
[target]
position_m = 0.02
attitude_deg = 0.1
[coil]
side_x_m = 1.8
side_y_m = 1.8
turns = 200
current_A = 25.0
[noise]
grade = "low"
[area]
boundary = [[-120, -90], [60, -90], [60, 90], [-120, 90]]
"""


def small_pass(out, seed=3):
    """Simulate the small pass into ``out/source/pass1`` with ``out/layout.csv`` and
    ``out/plan.toml``; returns the source pass directory."""
    path = scenario_path("array24.toml")
    d = tomllib.loads(Path(path).read_text())
    base = tomllib.loads(Path(path).with_name(d.pop("base")).read_text())
    d = copy.deepcopy(_merge(base, d))
    d["sensors"] = [s for s in d["sensors"] if s["id"] in SENSORS]
    d["passes"] = [line_pass("pass1", LINES, 2.0, off_s=20.0)]
    scenario = scenario_from_dict(d, path)
    passes, _, layout = simulate(scenario, scenario.config(None), seed, 1)
    out = Path(out)
    write_pass(passes[0], out / "source" / "pass1", ["replay source"])
    write_layout(layout, out / "layout.csv", ["nominal layout"])
    (out / "plan.toml").write_text(PLAN_FILE)
    return out / "source" / "pass1"


def _rows(path):
    """(head lines, [(time, line)]) of a CSV file of the contract, the rows in time order."""
    lines = Path(path).read_text().splitlines(keepends=True)
    k = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    head, body = lines[: k + 1], lines[k + 1 :]
    times = np.array([float(ln.split(",", 1)[0]) for ln in body])
    order = np.argsort(times, kind="stable")
    return head, [(times[i], body[i]) for i in order]


class Replay:
    """Append ``source``'s rows to ``target`` in chunks of pass time, as loggers would.

    ``advance(t)`` appends every row up to pass time ``t`` (a stream in ``stalled`` held back);
    the last row of nav.csv is written in two halves, the second at the next call (a row being
    written); ``restart(name)`` truncates a file and writes what it had again (a logger
    restarted)."""

    def __init__(self, source, target):
        self.source, self.target = Path(source), Path(target)
        self.target.mkdir(parents=True, exist_ok=True)
        (self.target / "pass.toml").write_text((self.source / "pass.toml").read_text())
        self.files = {}
        for name in ("nav.csv", "sensors.csv", "monitor.csv"):
            head, rows = _rows(self.source / name)
            self.files[name] = {"rows": rows, "next": 0, "half": ""}
            (self.target / name).write_text("".join(head))
        self.stalled = set()

    def end_s(self):
        return max(f["rows"][-1][0] for f in self.files.values())

    def advance(self, t):
        for name, f in self.files.items():
            if name in self.stalled:
                continue
            k = f["next"]
            while k < len(f["rows"]) and f["rows"][k][0] <= t:
                k += 1
            text = f["half"] + "".join(line for _, line in f["rows"][f["next"] : k])
            f["half"] = ""
            if name == "nav.csv" and k < len(f["rows"]):
                line = f["rows"][k][1]
                f["half"] = line[len(line) // 2 :]
                text += line[: len(line) // 2]
                k += 1
            f["next"] = k
            with open(self.target / name, "a") as fh:
                fh.write(text)

    def restart(self, name):
        path = self.target / name
        text = path.read_text()
        path.write_text("")
        time.sleep(0.3)
        path.write_text(text)


def ends_of_lines(source):
    """The pass times (s) at which each coil-on run of ``source``'s nav.csv ends."""
    _, rows = _rows(Path(source) / "nav.csv")
    t = np.array([r[0] for r in rows])
    cur = np.array([float(r[1].rstrip().split(",")[-1]) for r in rows])
    on = cur != 0
    edges = np.flatnonzero(on[:-1] & ~on[1:])
    return t[edges]
