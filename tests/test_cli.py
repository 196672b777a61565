"""The command line end to end, as a user runs it (subprocess: real exit codes, no traceback)."""

import json
import os
import subprocess
import sys

import pytest

from .conftest import PAPER


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "arraycal", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    r = run("simulate", PAPER, "--out", out, "--config", "L-L5", "--seed", "3")
    assert r.returncode == 0, r.stderr
    return out


def test_simulate_writes_the_contract(simulated):
    for f in ("pass.toml", "nav.csv", "sensors.csv", "monitor.csv"):
        assert (simulated / "pass1" / f).is_file()
    for f in ("layout.csv", "truth.csv", "truth.json"):
        assert (simulated / f).is_file()
    assert json.loads((simulated / "truth.json").read_text())["config"] == "L-L(5)"


def test_simulate_replaces_its_own_files_but_never_anothers(tmp_path):
    out = tmp_path / "sim"
    assert run("simulate", PAPER, "--out", out, "--quiet").returncode == 0
    first = (out / "pass1" / "nav.csv").read_bytes()
    # a second simulate into the same --out replaces what the first wrote
    r = run("simulate", PAPER, "--out", out, "--seed", "4", "--quiet")
    assert r.returncode == 0, r.stderr
    assert (out / "pass1" / "nav.csv").read_bytes() != first
    # a file of the user's where simulate would write: refused, left as it was, nothing written
    (out / "pass1" / "sensors.csv").write_text("time_s,sensor_id,bx_nT,by_nT,bz_nT\n")
    nav = (out / "pass1" / "nav.csv").read_bytes()
    r = run("simulate", PAPER, "--out", out, "--seed", "5", "--quiet")
    assert r.returncode == 3 and r.stderr.count("\n") == 1, r.stderr
    assert (
        f"{out / 'pass1' / 'sensors.csv'}: exists and no `arraycal simulate` wrote it" in r.stderr
    )
    assert (out / "pass1" / "sensors.csv").read_text() == "time_s,sensor_id,bx_nT,by_nT,bz_nT\n"
    assert (out / "pass1" / "nav.csv").read_bytes() == nav


def test_solve_end_to_end(simulated, tmp_path):
    r = run(
        "solve", simulated / "pass1", "--out", tmp_path / "sol", "--array", simulated / "layout.csv"
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "sol" / "solution.json").read_text())
    assert doc["solver"]["return_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    s = doc["sensors"][0]
    assert s["sensor_id"] == "S1" and s["status"] in ("ok", "weak")
    assert abs(s["x_m"] + 5) < 0.2 and abs(s["z_m"] + 30) < 0.2
    assert len(s["covariance"]["matrix"]) == 6
    assert (tmp_path / "sol" / "survey_map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = (tmp_path / "sol" / "solution.csv").read_text().splitlines()[0].split(",")
    assert header == [
        "sensor_id",
        "x_m",
        "y_m",
        "z_m",
        "heading_deg",
        "pitch_deg",
        "roll_deg",
        "sigma_x_m",
        "sigma_y_m",
        "sigma_z_m",
        "sigma_heading_deg",
        "sigma_pitch_deg",
        "sigma_roll_deg",
        "rms_nT",
        "samples",
        "status",
    ]


def test_same_inputs_give_byte_identical_outputs(simulated, tmp_path):
    for k in (1, 2):
        assert run("solve", simulated / "pass1", "--out", tmp_path / f"s{k}").returncode == 0
    f = "fits.csv.gz"
    assert (tmp_path / "s1" / f).read_bytes() == (tmp_path / "s2" / f).read_bytes()
    for f in ("solution.csv", "solution.json"):
        a = (tmp_path / "s1" / f).read_text().replace(str(tmp_path / "s1"), "")
        b = (tmp_path / "s2" / f).read_text().replace(str(tmp_path / "s2"), "")
        assert a == b


def test_bad_input_is_one_line_with_exit_code_3(simulated, tmp_path):
    r = run("solve", tmp_path / "nothing", "--out", tmp_path / "sol")
    assert r.returncode == 3
    assert r.stderr.count("\n") == 1 and "pass directory not found" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "sol" / "solution.json").exists()


def test_output_inside_an_input_directory_is_refused(simulated):
    r = run("solve", simulated / "pass1", "--out", simulated / "pass1" / "sol")
    assert r.returncode == 3 and "inside input" in r.stderr
    assert not (simulated / "pass1" / "sol").exists()


def test_usage_error_exit_code_2():
    r = run("solve")
    assert r.returncode == 2


def test_unknown_config_is_bad_input(tmp_path):
    r = run("simulate", PAPER, "--out", tmp_path, "--config", "X-Y(7)")
    assert r.returncode == 3 and "no configuration 'X-Y(7)'" in r.stderr


def test_reproduce_small(tmp_path):
    r = run("reproduce", PAPER, "--runs", "2", "--workers", "1", "--out", tmp_path / "t4")
    assert r.returncode == 0, r.stderr
    assert "L-L(5)" in r.stdout and "H-H(100)" in r.stdout
    for f in ("table4.csv", "table4.json", "table4.png"):
        assert (tmp_path / "t4" / f).is_file()


def test_a_refused_command_leaves_no_output_folder(simulated, tmp_path):
    r = run("solve", tmp_path / "nosuchdir", "--out", tmp_path / "x1")
    assert r.returncode == 3 and not (tmp_path / "x1").exists()
    r = run("plan", "--array", tmp_path / "nosuch.csv", "--out", tmp_path / "x2")
    assert r.returncode == 3 and not (tmp_path / "x2").exists()
    (tmp_path / "bad.csv").write_text("time_s\n1\n")
    r = run("simulate", PAPER, "--plan", tmp_path / "bad.csv", "--out", tmp_path / "x3")
    assert r.returncode == 3 and not (tmp_path / "x3").exists()
    r = run("solve", tmp_path / "nosuchdir", "--out", tmp_path / "x4" / "deep" / "er")
    assert r.returncode == 3 and not (tmp_path / "x4").exists()
    # a folder that existed before is left as it was
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    r = run("solve", tmp_path / "nosuchdir", "--out", tmp_path / "mine")
    assert r.returncode == 3 and (tmp_path / "mine" / "notes.txt").read_text() == "keep"


def test_start_search_is_honoured_with_a_layout(simulated, tmp_path):
    lay = simulated / "layout.csv"
    for start, expect in ((None, "layout"), ("search", "search"), ("layout", "layout")):
        extra = ["--start", start] if start else []
        out = tmp_path / f"s-{start}"
        r = run("solve", simulated / "pass1", "--array", lay, "--out", out, "--quiet", *extra)
        assert r.returncode == 0, r.stderr
        assert json.loads((out / "solution.json").read_text())["settings"]["start"] == expect
    r = run("solve", simulated / "pass1", "--out", tmp_path / "n", "--quiet")
    assert json.loads((tmp_path / "n" / "solution.json").read_text())["settings"]["start"] == (
        "search"
    )
    r = run("solve", simulated / "pass1", "--start", "layout", "--out", tmp_path / "x")
    assert r.returncode == 3 and "--array" in r.stderr and not (tmp_path / "x").exists()


def test_simulate_json_paths_are_given_alike(tmp_path):
    r = run("simulate", PAPER, "--out", "sim", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["passes"] == ["sim/pass1"] and doc["layout"] == "sim/layout.csv"
    for p in doc["passes"] + [doc["layout"]]:
        assert (tmp_path / p).exists()


def test_the_command_keeps_numpy_from_asking_for_huge_pages():
    # their compaction stalls cost the 100-sensor command a third of its time; a user's own
    # NUMPY_MADVISE_HUGEPAGE wins
    code = (
        "import arraycal.cli; from numpy._core.multiarray import _set_madvise_hugepage as s; "
        "print(s(True))"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.stdout.strip() == "False", out.stderr
    env["NUMPY_MADVISE_HUGEPAGE"] = "1"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.stdout.strip() == "True", out.stderr


def test_a_warning_met_twice_is_printed_once():
    # a solve's rounds meet the same data again, and warn of it again
    import warnings

    import click
    from click.testing import CliRunner

    from arraycal.cli.common import _guard

    @click.command()
    @_guard
    def cmd():
        for text in ("the same", "another", "the same"):
            warnings.warn(text, UserWarning, stacklevel=1)

    r = CliRunner().invoke(cmd, [])
    assert r.exit_code == 0
    assert r.stderr.splitlines() == ["arraycal: warning: the same", "arraycal: warning: another"]
