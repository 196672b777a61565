"""A corpus of broken inputs: each is refused with one line naming the file (and line or column),
exit code 3, no traceback and no solution written."""

import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from arraycal.cli.main import main
from arraycal.io import csvfile


@pytest.fixture(autouse=True, params=["row by row", "pyarrow"])
def reader(request, monkeypatch):
    """Every case through both CSV readers: the C parser must hand each broken file to the
    row-by-row reader, whose message stands."""
    monkeypatch.setattr(csvfile, "FAST_MIN_BYTES", 0 if request.param == "pyarrow" else 1 << 62)


def lines_of(path):
    return path.read_text().splitlines()


def edit(path, func):
    path.write_text("\n".join(func(lines_of(path))) + "\n")


def set_cell(column, row, value):
    """Replace one cell (data row index ``row``) of a CSV, by column name."""

    def f(lines):
        k = lines[0].split(",").index(column)
        cells = lines[1 + row].split(",")
        cells[k] = value
        lines[1 + row] = ",".join(cells)
        return lines

    return f


def map_columns(columns, func):
    """Apply ``func`` to every data cell of the named columns."""

    def f(lines):
        idx = [lines[0].split(",").index(c) for c in columns]
        out = [lines[0]]
        for line in lines[1:]:
            cells = line.split(",")
            for k in idx:
                cells[k] = func(cells[k])
            out.append(",".join(cells))
        return out

    return f


def scale_columns(columns, factor):
    return map_columns(columns, lambda c: repr(float(c) * factor))


def shift_time(delta):
    return map_columns(["time_s"], lambda c: repr(float(c) + delta))


def set_column(column, value):
    return map_columns([column], lambda c: value)


def drop_column(column):
    def f(lines):
        k = lines[0].split(",").index(column)
        return [",".join(c for j, c in enumerate(line.split(",")) if j != k) for line in lines]

    return f


P, NAV, SEN, MON, LAY = (
    "pass1/pass.toml",
    "pass1/nav.csv",
    "pass1/sensors.csv",
    "pass1/monitor.csv",
    "layout.csv",
)
CASES = {
    "pass directory missing": (lambda d: shutil.rmtree(d / "pass1"), "pass directory not found"),
    "pass.toml missing": (lambda d: (d / P).unlink(), "pass.toml: file not found"),
    "nav.csv missing": (lambda d: (d / NAV).unlink(), "nav.csv: file not found"),
    "sensors.csv missing": (lambda d: (d / SEN).unlink(), "sensors.csv: file not found"),
    "pass.toml not TOML": (lambda d: (d / P).write_text("format = [\n"), "not valid TOML"),
    "pass.toml wrong version": (
        lambda d: (d / P).write_text('format = "arraycal-pass/2"\n'),
        "format = 'arraycal-pass/2'",
    ),
    "pass.toml no format": (lambda d: (d / P).write_text("[coil]\nturns = 200\n"), "format = None"),
    "coil side negative": (
        lambda d: edit(
            d / P, lambda ls: [x.replace("side_x_m = 1.8", "side_x_m = -1.8") for x in ls]
        ),
        "side_x_m must be a positive number",
    ),
    "lag not a number": (
        lambda d: edit(
            d / P, lambda ls: [x.replace("sensor_lag_s = 0.1", 'sensor_lag_s = "x"') for x in ls]
        ),
        "sensor_lag_s",
    ),
    "noise negative": (
        lambda d: edit(
            d / P,
            lambda ls: [x.replace("nav_position_m = 0.05", "nav_position_m = -1.0") for x in ls],
        ),
        "[noise] nav_position_m",
    ),
    "nav empty": (lambda d: (d / NAV).write_text(""), "nav.csv: empty file"),
    "nav header only": (lambda d: edit(d / NAV, lambda ls: ls[:1]), "no data rows"),
    "nav missing current": (
        lambda d: edit(d / NAV, drop_column("current_A")),
        "missing column 'current_A'",
    ),
    "nav not a number": (
        lambda d: edit(d / NAV, set_cell("x_m", 7, "abc")),
        "line 9, column 'x_m': not a number",
    ),
    "nav NaN": (
        lambda d: edit(d / NAV, set_cell("heading_deg", 3, "nan")),
        "line 5, column 'heading_deg': not a finite number",
    ),
    "nav inf": (lambda d: edit(d / NAV, set_cell("z_m", 4, "inf")), "column 'z_m': not a finite"),
    "nav duplicate time": (
        lambda d: edit(d / NAV, set_cell("time_s", 6, "1.0")),
        "line 8, column 'time_s': duplicate",
    ),
    "nav backwards time": (
        lambda d: edit(d / NAV, set_cell("time_s", 6, "0.5")),
        "line 8, column 'time_s': backwards",
    ),
    "nav ragged row": (
        lambda d: edit(d / NAV, lambda ls: ls[:5] + [ls[5] + ",1"] + ls[6:]),
        "nav.csv, line 6: 9 fields, header has 8",
    ),
    "current always zero": (
        lambda d: edit(d / NAV, set_column("current_A", "0")),
        "coil was never on",
    ),
    "current never zero": (
        lambda d: edit(d / NAV, set_column("current_A", "25")),
        "coil-off samples",
    ),
    "angles in radians": (
        lambda d: edit(
            d / NAV, scale_columns(["heading_deg", "pitch_deg", "roll_deg"], np.pi / 180)
        ),
        "look like radians",
    ),
    "sensors no id column": (
        lambda d: edit(d / SEN, drop_column("sensor_id")),
        "missing column 'sensor_id'",
    ),
    "sensors separated by semicolons": (  # a spreadsheet's export: said, not only "missing"
        lambda d: edit(d / SEN, lambda ls: [x.replace(",", ";") for x in ls]),
        "missing column 'time_s' (columns found: time_s;sensor_id;bx_nT;by_nT;bz_nT); the "
        "header's names are separated by ';': the contract's CSV files use commas",
    ),
    "layout with decimal commas": (
        lambda d: edit(d / LAY, lambda ls: [x.replace(",", ";").replace(".", ",") for x in ls]),
        "fields, header has 1; the header's names are separated by ';'",
    ),
    "sensors empty id": (
        lambda d: edit(d / SEN, set_cell("sensor_id", 2, "")),
        "line 4, column 'sensor_id': empty value",
    ),
    "sensors NaN field": (
        lambda d: edit(d / SEN, set_cell("by_nT", 5, "nan")),
        "line 7, column 'by_nT': not a finite number",
    ),
    "sensors field out of range": (
        lambda d: edit(d / SEN, set_cell("bz_nT", 4, "1e300")),
        "line 6, column 'bz_nT': 1e+300 nT is out of range",
    ),
    "sensors in microtesla": (
        lambda d: edit(d / SEN, scale_columns(["bx_nT", "by_nT", "bz_nT"], 1e-3)),
        "microtesla",
    ),
    "sensors backwards time": (
        lambda d: edit(d / SEN, set_cell("time_s", 9, "0.0")),
        "for sensor 'S1'",
    ),
    "sensors not UTF-8": (
        lambda d: (d / SEN).write_bytes(b"time_s,sensor_id\n\xff\xfe\n"),
        "not UTF-8",
    ),
    "sensors and nav do not overlap": (  # named: the stream whose times are off
        lambda d: edit(d / SEN, shift_time(1e5)),
        "sensors.csv: sensor 'S1' samples",
    ),
    "monitor in tesla": (
        lambda d: edit(d / MON, scale_columns(["be_nT", "bn_nT", "bu_nT"], 1e-9)),
        "monitor.csv: median field magnitude",
    ),
    "monitor not overlapping": (lambda d: edit(d / MON, shift_time(1e5)), "do not overlap"),
    "monitor not a number": (
        lambda d: edit(d / MON, set_cell("bu_nT", 1, "--")),
        "monitor.csv, line 3, column 'bu_nT'",
    ),
    "layout duplicate id": (
        lambda d: edit(d / LAY, lambda ls: ls + [ls[-1]]),
        "duplicate sensor_id 'S1'",
    ),
    "layout above surface": (
        lambda d: edit(d / LAY, set_cell("z_m", 0, "5")),
        "above the sea surface",
    ),
    "layout missing z": (lambda d: edit(d / LAY, drop_column("z_m")), "missing column 'z_m'"),
    "layout in another frame": (  # a UTM zone off: it solved to nonsense, 'unobservable'
        lambda d: edit(d / LAY, map_columns(["x_m"], lambda c: repr(float(c) + 5e5))),
        "the coil's track comes no nearer than 499.9 km to any sensor of the layout",
    ),
    "layout without the data's sensor": (
        lambda d: edit(d / LAY, set_cell("sensor_id", 0, "X9")),
        "not in the layout",
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_broken_input_is_refused_cleanly(good, tmp_path, name):
    mutate, message = CASES[name]
    work = tmp_path / "in"
    shutil.copytree(good, work)
    mutate(work)
    out = tmp_path / "out"
    result = CliRunner().invoke(
        main, ["solve", str(work / "pass1"), "--out", str(out), "--array", str(work / "layout.csv")]
    )
    err = result.stderr
    assert result.exit_code == 3, (name, result.exit_code, err, result.output)
    assert err.startswith("arraycal: error: ") and err.count("\n") == 1, err
    assert message in err, err
    assert "Traceback" not in err
    assert not (out / "solution.json").exists() and not (out / "solution.csv").exists()
    assert not out.exists(), sorted(out.iterdir())  # a refused solve leaves no --out behind


def test_the_corpus_has_at_least_30_kinds():
    assert len(CASES) >= 30
