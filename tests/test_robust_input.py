"""Bad values and broken files a field crew meets (issue 15): each case through ``arraycal solve``
with its exit code and its one line on stderr (file, line or column, what is wrong); files cut
by a copy made while the logger was writing, a byte order mark and monitor spikes are read with
a warning; the pass structure (tables, directories, links, a pass given twice) is checked."""

import json
import os
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from arraycal.cli.main import main

from .test_bad_input import edit, set_cell


@pytest.fixture(scope="module")
def clean_pose(good, tmp_path_factory):
    out = tmp_path_factory.mktemp("clean") / "out"
    r = solve(good / "pass1", out, good / "layout.csv")
    assert r.exit_code == 0, r.stderr
    return pose_of(out)


def solve(pass_dir, out, layout=None, *more):
    args = ["solve", *map(str, [pass_dir, *more]), "--out", str(out)]
    if layout is not None:
        args += ["--array", str(layout)]
    return CliRunner().invoke(main, args)


def pose_of(out):
    s = json.loads((out / "solution.json").read_text())["sensors"][0]
    return np.array([s[c] for c in ("x_m", "y_m", "z_m")])


def copy(good, tmp_path):
    work = tmp_path / "in"
    shutil.copytree(good, work)
    return work


def replace_in(path, old, new):
    text = path.read_text()
    assert old in text, (path, old)
    path.write_text(text.replace(old, new, 1))


def cut_last_line(path, chars):
    """The file as a copy made while its logger was writing the last line: no line end and
    ``chars`` characters short."""
    text = path.read_text().rstrip("\n")
    path.write_text(text[:-chars])


def data_line(row):
    """The file line number of data row ``row`` (0-based) of a CSV that ``write_pass`` wrote
    without comments (the header on line 1)."""
    return row + 2


P, NAV, SEN, MON, LAY = "pass.toml", "nav.csv", "sensors.csv", "monitor.csv", "layout.csv"

# (mutation of the copied inputs, exit code, text the one line on stderr contains)
REFUSED = {
    "position 1e308": (
        lambda d: edit(d / "pass1" / NAV, set_cell("x_m", 2, "1e308")),
        "nav.csv, line 4, column 'x_m': 1e+308 m is out of range",
    ),
    "position beyond 1e7 m": (
        lambda d: edit(d / "pass1" / NAV, set_cell("y_m", 3, "-2.5e7")),
        "nav.csv, line 5, column 'y_m': -25000000.0 m is out of range",
    ),
    "current 1e308": (
        lambda d: edit(d / "pass1" / NAV, set_cell("current_A", 9, "1e308")),
        "nav.csv, line 11, column 'current_A': 1e+308 A is out of range",
    ),
    "time 1e308 in sensors": (
        lambda d: edit(d / "pass1" / SEN, set_cell("time_s", 998, "1e308")),
        "sensors.csv, line 1000, column 'time_s': 1e+308 s is out of range",
    ),
    "field over 1e6 nT": (
        lambda d: edit(d / "pass1" / SEN, set_cell("bz_nT", 4, "-4346451.2")),
        "sensors.csv, line 6, column 'bz_nT': -4346451.2 nT is out of range",
    ),
    "sensors nan text": (
        lambda d: edit(d / "pass1" / SEN, set_cell("by_nT", 6, "nan")),
        "sensors.csv, line 8, column 'by_nT': not a finite number",
    ),
    "monitor 1e308": (
        lambda d: edit(d / "pass1" / MON, set_cell("be_nT", 2, "1e308")),
        "monitor.csv, line 4, column 'be_nT': 1e+308 nT is out of range",
    ),
    "monitor inf text": (
        lambda d: edit(d / "pass1" / MON, set_cell("bu_nT", 7, "-inf")),
        "monitor.csv, line 9, column 'bu_nT': not a finite number",
    ),
    "layout position 1e308": (
        lambda d: edit(d / LAY, set_cell("x_m", 0, "1e308")),
        "layout.csv, line 2, column 'x_m': 1e+308 m is out of range",
    ),
    "junk line over 131072 characters": (
        lambda d: edit(d / "pass1" / NAV, lambda ls: ls[:40] + ["x" * 140_000] + ls[40:]),
        "nav.csv, line 41: not CSV from this line on (field larger than field limit",
    ),
    "stray quote": (
        lambda d: edit(d / "pass1" / NAV, set_cell("x_m", 5, '"-49.5')),
        'nav.csv, line 7: a quote (") opened on this line is never closed',
    ),
    "coil a string": (
        lambda d: replace_in(
            d / "pass1" / P,
            "[coil]\nside_x_m = 1.8\nside_y_m = 1.8\nturns = 200\n",
            'coil = "1.8 m square, 200 turns"\n',
        ),
        "pass.toml: coil must be a table ([coil] and its keys below it)",
    ),
    "noise a number": (
        lambda d: (d / "pass1" / P).write_text(
            'format = "arraycal-pass/1"\nnoise = 0.5\n[coil]\nturns = 200\n'
        ),
        "pass.toml: noise must be a table ([noise] and its keys below it), got 0.5",
    ),
    "coil side 1e308": (
        lambda d: replace_in(d / "pass1" / P, "side_x_m = 1.8", "side_x_m = 1e308"),
        "[coil] side_x_m must be a positive number (at most 100), got 1e+308",
    ),
    "turns 0.5": (
        lambda d: replace_in(d / "pass1" / P, "turns = 200", "turns = 0.5"),
        "[coil] turns must be a positive whole number (at most 100000), got 0.5",
    ),
    "turns 1e300": (
        lambda d: replace_in(d / "pass1" / P, "turns = 200", "turns = 1e300"),
        "[coil] turns must be a positive whole number (at most 100000), got 1e+300",
    ),
    "turns 0": (
        lambda d: replace_in(d / "pass1" / P, "turns = 200", "turns = 0"),
        "[coil] turns must be a positive whole number",
    ),
    "sensor lag true": (
        lambda d: replace_in(d / "pass1" / P, "sensor_lag_s = 0.1", "sensor_lag_s = true"),
        "[timing] sensor_lag_s must be a number of seconds (at most 60), got True",
    ),
    "pass.toml a directory": (
        lambda d: ((d / "pass1" / P).unlink(), (d / "pass1" / P).mkdir()),
        "pass.toml: cannot read: Is a directory",
    ),
    "nav.csv one row": (
        lambda d: edit(
            d / "pass1" / NAV, lambda ls: [ls[0], next(x for x in ls[1:] if x[-3:] != "0.0")]
        ),
        "nav.csv: 1 navigation epoch: at least two are needed",
    ),
    "monitor.csv a dangling link": (
        lambda d: (
            (d / "pass1" / MON).unlink(),
            (d / "pass1" / MON).symlink_to(d / "gone.csv"),
        ),
        "monitor.csv: a symbolic link to",
    ),
    "[monitor] without its file": (
        lambda d: (
            (d / "pass1" / MON).unlink(),
            replace_in(d / "pass1" / P, "[timing]", '[monitor]\nformat = "csv"\n\n[timing]'),
        ),
        "monitor.csv: file not found",
    ),
}


def assert_refused(result, message, out):
    err = result.stderr
    assert result.exit_code == 3, (result.exit_code, err, result.output)
    assert err.startswith("arraycal: error: ") and err.count("\n") == 1, err
    assert message in err, err
    assert "Traceback" not in err
    assert not (out / "solution.json").exists()


@pytest.mark.parametrize("name", list(REFUSED))
def test_bad_value_or_structure_is_refused_naming_where(good, tmp_path, name):
    mutate, message = REFUSED[name]
    work = copy(good, tmp_path)
    mutate(work)
    out = tmp_path / "out"
    assert_refused(solve(work / "pass1", out, work / LAY), message, out)


def test_a_pass_directory_that_is_a_symlink_loop_is_refused(good, tmp_path):
    work = copy(good, tmp_path)
    os.symlink(work / "loop", work / "loop")
    out = tmp_path / "out"
    assert_refused(solve(work / "loop", out, work / LAY), "loop: cannot follow the path", out)


def test_out_under_an_existing_file_is_refused(good, tmp_path):
    (tmp_path / "notes.txt").write_text("mine\n")
    out = tmp_path / "notes.txt" / "sub"
    result = solve(good / "pass1", out, good / LAY)
    assert_refused(result, "--out lies under", tmp_path)
    assert str(tmp_path / "notes.txt") in result.stderr
    assert (tmp_path / "notes.txt").read_text() == "mine\n"


def test_the_same_pass_twice_is_refused(good, tmp_path):
    out = tmp_path / "out"
    result = solve(good / "pass1", out, good / LAY, good / "pass1")
    assert_refused(result, "pass given twice (the same directory as", out)
    # by another path to it
    os.symlink(good / "pass1", tmp_path / "link")
    result = solve(good / "pass1", out, good / LAY, tmp_path / "link")
    assert_refused(result, "pass given twice (the same directory as", out)


def test_a_copy_of_a_pass_under_another_name_is_refused(good, tmp_path):
    work = copy(good, tmp_path)
    shutil.copytree(work / "pass1", work / "pass2")
    out = tmp_path / "out"
    result = solve(work / "pass1", out, work / LAY, work / "pass2")
    assert_refused(result, "pass2: pass given twice (a copy of its data as", out)


def warnings_of(result):
    return [ln for ln in result.stderr.splitlines() if ln.startswith("arraycal: warning: ")]


def test_a_mistyped_key_in_pass_toml_is_warned_of_once_naming_the_key_it_is_like(
    good, tmp_path, clean_pose
):
    # another program's pass.toml may carry keys of its own (not refused); a typo left silent
    # would leave the default in place (turns 200, no lag)
    work = copy(good, tmp_path)
    path = work / "pass1" / P
    path.write_text(path.read_text().replace("sensor_lag_s", "sensor_lag"))
    result = solve(work / "pass1", tmp_path / "out", work / LAY)
    assert result.exit_code == 0, result.stderr
    said = [w for w in warnings_of(result) if "unknown key" in w]
    assert said == [
        f"arraycal: warning: {path}: [timing] unknown key(s) 'sensor_lag' (did you mean "
        "'sensor_lag_s'?); the keys it takes: sensor_lag_s: ignored"
    ], said


@pytest.mark.parametrize(
    "name, chars",
    [(NAV, 5), (NAV, 40), (SEN, 6), (SEN, 30), (MON, 4)],
    ids=["nav mid-number", "nav fields missing", "sensors mid-number", "sensors fields", "mon"],
)
def test_a_last_line_cut_by_a_copy_is_left_out_with_a_warning(
    good, tmp_path, clean_pose, name, chars
):
    work = copy(good, tmp_path)
    path = work / "pass1" / name
    last = len(path.read_text().splitlines())
    cut_last_line(path, chars)
    out = tmp_path / "out"
    result = solve(work / "pass1", out, work / LAY)
    assert result.exit_code == 0, result.stderr
    said = [w for w in warnings_of(result) if "no line end" in w]
    assert len(said) == 1 and f"{path}, line {last}: the last line has no line end" in said[0]
    assert np.abs(pose_of(out) - clean_pose).max() < 0.002


def test_a_complete_last_line_without_its_line_end_is_still_kept_in_the_layout(good, tmp_path):
    # the layout is not a logger's file: its last sensor stays (no cut, no warning)
    work = copy(good, tmp_path)
    path = work / LAY
    path.write_text(path.read_text().rstrip("\n"))
    out = tmp_path / "out"
    result = solve(work / "pass1", out, path)
    assert result.exit_code == 0, result.stderr
    assert not [w for w in warnings_of(result) if "no line end" in w]


@pytest.mark.parametrize("name", [NAV, SEN, MON, LAY, P])
@pytest.mark.parametrize("comment", [True, False], ids=["before a comment", "before the header"])
def test_a_utf8_byte_order_mark_is_accepted(good, tmp_path, clean_pose, name, comment):
    work = copy(good, tmp_path)
    path = work / name if name == LAY else work / "pass1" / name
    lines = path.read_bytes().split(b"\n")
    if comment:
        lines = [b"# exported by a spreadsheet"] + lines
    path.write_bytes(b"\xef\xbb\xbf" + b"\n".join(lines))
    out = tmp_path / "out"
    result = solve(work / "pass1", out, work / LAY)
    assert result.exit_code == 0, result.stderr
    assert np.array_equal(pose_of(out), clean_pose)


def test_a_monitor_spike_is_left_out_with_a_warning_naming_its_line(good, tmp_path, clean_pose):
    work = copy(good, tmp_path)
    path = work / "pass1" / MON
    # a lost digit in one reading: 33800.9 nT read as 3380.09
    lines = path.read_text().splitlines()
    k = lines[0].split(",").index("bn_nT")
    cells = lines[data_line(400) - 1].split(",")
    cells[k] = repr(float(cells[k]) / 10)
    lines[data_line(400) - 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    result = solve(work / "pass1", out, work / LAY)
    assert result.exit_code == 0, result.stderr
    said = [w for w in warnings_of(result) if "spike" in w]
    assert len(said) == 1 and f"{path}, line {data_line(400)}: 1 monitor reading" in said[0]
    assert np.abs(pose_of(out) - clean_pose).max() < 0.005


def test_no_monitor_at_all_is_warned_of(good, tmp_path):
    from arraycal.cli.common import exit_code

    work = copy(good, tmp_path)
    (work / "pass1" / MON).unlink()
    out = tmp_path / "out"
    result = solve(work / "pass1", out, work / LAY)
    said = [w for w in warnings_of(result) if "no monitor.csv" in w]
    assert len(said) == 1 and "estimated from the array itself" in said[0], said
    assert str(work / "pass1") in said[0]
    statuses = [s["status"] for s in json.loads((out / "solution.json").read_text())["sensors"]]
    assert result.exit_code == exit_code(statuses) != 3
