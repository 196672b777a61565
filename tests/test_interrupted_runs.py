"""A run's outputs are its own (issue 15): Ctrl-C during the solve stops it and leaves no
solution.json; a run into an existing --out first removes the earlier run's solution.json (and
its other outputs), so one that then fails or is killed leaves none; a killed run's temporaries
are cleared by the next run. The signals are real: a subprocess sends itself SIGINT or SIGKILL
from inside IPOPT (a callback of the NLP)."""

import json
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from click.testing import CliRunner

from arraycal.cli.main import main

ROOT = Path(__file__).resolve().parents[1]

# the CLI, with the NLP's linearisation sending ``SIGNAL`` to the process on its third call:
# in the middle of IPOPT's iterations
DRIVER = textwrap.dedent(
    """
    import os, signal, sys
    import arraycal.joint as joint
    calls = [0]
    original = joint.JointNLP.linearisation
    def linearisation(self, xs):
        calls[0] += 1
        if calls[0] == 3:
            os.kill(os.getpid(), getattr(signal, sys.argv[1]))
        return original(self, xs)
    joint.JointNLP.linearisation = linearisation
    from arraycal.cli.main import main
    main(sys.argv[2:], prog_name="arraycal")
    """
)


@pytest.fixture
def finished(good, tmp_path):
    """An --out holding a finished earlier run (solution.json, solution.csv, report.html)."""
    out = tmp_path / "out"
    r = CliRunner().invoke(main, solve_args(good, out) + ["--report"])
    assert r.exit_code == 0, r.stderr
    for name in ("solution.json", "solution.csv", "report.html", "survey_map.png"):
        assert (out / name).is_file()
    return out


def solve_args(good, out, pass_dir=None):
    return [
        "solve",
        str(pass_dir or good / "pass1"),
        "--out",
        str(out),
        "--array",
        str(good / "layout.csv"),
    ]


def run_signalled(sig, args):
    return subprocess.run(
        [sys.executable, "-c", DRIVER, sig, *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**__import__("os").environ, "PYTHONPATH": str(ROOT)},
        # a shell's background job ignores SIGINT; the CLI's user has it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        timeout=300,
    )


def test_ctrl_c_during_the_solve_stops_and_leaves_no_solution(good, finished):
    r = run_signalled("SIGINT", solve_args(good, finished))
    assert r.returncode == 130, (r.returncode, r.stderr)
    assert r.stderr.strip().splitlines()[-1] == "arraycal: interrupted", r.stderr
    assert "CasADi" not in r.stderr and "Traceback" not in r.stderr
    assert not (finished / "solution.json").exists()
    assert not (finished / "solution.csv").exists()
    assert not (finished / "report.html").exists()
    assert not list(finished.glob(".*.tmp"))


def test_a_killed_run_leaves_no_earlier_solution_behind(good, finished):
    r = run_signalled("SIGKILL", solve_args(good, finished))
    assert r.returncode == -signal.SIGKILL, (r.returncode, r.stderr)
    assert not (finished / "solution.json").exists()


def test_a_refused_run_into_an_old_out_removes_its_solution(good, finished, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(good / "pass1", bad)
    (bad / "nav.csv").write_text("time_s,x_m\n")
    r = CliRunner().invoke(main, solve_args(good, finished, bad))
    assert r.exit_code == 3, r.stderr
    for name in ("solution.json", "solution.csv", "report.html", "survey_map.png"):
        assert not (finished / name).exists(), name


def test_the_next_run_clears_a_killed_runs_temporaries(good, finished):
    stale = [finished / ".survey_map.png.k2x9_7qa.tmp", finished / ".solution.json.abcdefgh.tmp"]
    for path in stale:
        path.write_bytes(b"half a figure")
    mine = [finished / "notes.tmp", finished / ".notes.tmp", finished / "keep.txt"]
    for path in mine:
        path.write_text("the user's\n")
    r = CliRunner().invoke(main, solve_args(good, finished))
    assert r.exit_code == 0, r.stderr
    assert not any(p.exists() for p in stale)
    assert all(p.read_text() == "the user's\n" for p in mine)  # not ours: left alone
    doc = json.loads((finished / "solution.json").read_text())
    assert doc["sensors"][0]["status"] == "ok"
