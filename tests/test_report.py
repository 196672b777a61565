"""Figures, the HTML report and the command line's output modes (--json, --quiet)."""

import json
import shutil
import subprocess
import sys
from html.parser import HTMLParser

import numpy as np
import pytest

from .conftest import PAPER, ROOT


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "arraycal", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags, self.images, self.external, self.rows = [], [], [], 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        self.rows += tag == "tr"
        if tag == "img":
            self.images.append(a.get("src", ""))
        for key in ("src", "href"):
            if a.get(key, "").startswith(("http:", "https:", "//", "file:")):
                self.external.append(a[key])


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    d = tmp_path_factory.mktemp("rep")
    assert run("simulate", PAPER, "--out", d / "sim", "--seed", "2", "--quiet").returncode == 0
    r = run("solve", d / "sim" / "pass1", "--out", d / "sol", "--report", "--json")
    assert r.returncode == 0, r.stderr
    return d, r


def test_json_summary_is_the_only_stdout(solved):
    _, r = solved
    doc = json.loads(r.stdout)
    assert doc["converged"] and doc["status"] == {"ok": 1}
    assert doc["sensors"][0]["sensor_id"] == "S1" and len(doc["sensors"][0]["sigma_m_deg"]) == 6


def test_quiet_prints_nothing_on_success(tmp_path):
    r = run("simulate", PAPER, "--out", tmp_path / "s", "--quiet")
    assert r.returncode == 0 and r.stdout == ""


def test_report_is_self_contained_with_table_and_figures(solved):
    d, _ = solved
    page = _Page()
    page.feed((d / "sol" / "report.html").read_text())
    assert page.rows >= 2 and "table" in page.tags
    assert len(page.images) >= 2  # survey map and the sensor's fit
    assert all(src.startswith("data:image/png;base64,") for src in page.images)
    assert not page.external and "script" not in page.tags
    text = (d / "sol" / "report.html").read_text()
    assert "S1" in text and "moment_scale_error" in text and "sha256" in text


def test_report_command_on_a_plan_directory(tmp_path):
    lay = tmp_path / "layout.csv"
    assert (
        run(
            "simulate", ROOT / "scenarios" / "array24.toml", "--out", tmp_path / "s", "--quiet"
        ).returncode
        == 0
    )
    shutil.copy(tmp_path / "s" / "layout.csv", lay)
    assert run("plan", "--array", lay, "--out", tmp_path / "p", "--quiet").returncode == 0
    r = run("report", tmp_path / "p")
    assert r.returncode == 0, r.stderr
    page = _Page()
    page.feed((tmp_path / "p" / "report.html").read_text())
    assert page.rows > 24 and len(page.images) == 1
    r = run("report", tmp_path / "nothing-here")
    assert r.returncode == 3 and "nothing-here: no such directory" in r.stderr
    (tmp_path / "empty").mkdir()
    r = run("report", tmp_path / "empty")
    assert r.returncode == 3 and "no solution.json or plan.json" in r.stderr
    (tmp_path / "p" / "plan.json").write_text('{"kind": "initial"')  # cut short
    r = run("report", tmp_path / "p")
    assert r.returncode == 3 and "plan.json" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.skipif(
    not any(shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome")),
    reason="Chromium is not installed",
)
def test_report_renders_in_headless_chromium(solved):
    d, _ = solved
    browser = next(
        shutil.which(b)
        for b in ("chromium", "chromium-browser", "google-chrome")
        if shutil.which(b)
    )
    r = subprocess.run(
        [
            browser,
            "--headless",
            "--disable-gpu",
            "--no-sandbox",
            "--dump-dom",
            (d / "sol" / "report.html").as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert "<table" in r.stdout and "data:image/png;base64," in r.stdout


def test_every_command_has_an_example_and_the_exit_codes():
    for cmd in (
        "simulate",
        "solve",
        "plan",
        "report",
        "reproduce",
        "loop",
        "demo",
        "example",
        "study",
    ):
        r = run(cmd, "--help")
        assert r.returncode == 0 and "Exit codes" in r.stdout, cmd
        assert "Example" in r.stdout, cmd
    r = run("reproduce", "--help")
    for option, words in (
        ("--runs", "Monte Carlo runs per configuration"),
        ("--seed", "Seed of the runs"),
        ("--workers", "Processes"),
    ):
        line = next(ln for ln in r.stdout.splitlines() if ln.strip().startswith(option))
        assert words in " ".join(line.split()), line


def test_report_draws_the_fits_of_a_plain_solve(tmp_path):
    """`arraycal report DIR` after a solve without --report: the fit of every sensor is drawn
    from the solve's fits.csv.gz, and it holds what the solver fitted."""
    from arraycal.io.fitfile import read_fit_series

    assert (
        run("simulate", PAPER, "--out", tmp_path / "sim", "--seed", "2", "--quiet").returncode == 0
    )
    r = run("solve", tmp_path / "sim" / "pass1", "--out", tmp_path / "sol", "--quiet")
    assert r.returncode == 0, r.stderr
    assert (
        not (tmp_path / "sol" / "fits").exists() and not (tmp_path / "sol" / "report.html").exists()
    )
    series = read_fit_series(tmp_path / "sol" / "fits.csv.gz")
    doc = json.loads((tmp_path / "sol" / "solution.json").read_text())
    ((name, t, measured, modelled),) = series["S1"]
    assert name == "pass1" and len(t) == doc["sensors"][0]["samples"]
    rms = np.sqrt(np.mean((measured - modelled) ** 2))
    assert abs(rms - doc["sensors"][0]["rms_nT"]) < 1e-4
    r = run("report", tmp_path / "sol")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "sol" / "fits" / "S1.png").read_bytes()[:4] == b"\x89PNG"
    page = _Page()
    page.feed((tmp_path / "sol" / "report.html").read_text())
    assert len(page.images) == 2  # the survey map and the fit of S1
    assert "fit of S1" in (tmp_path / "sol" / "report.html").read_text()


def test_report_says_when_a_solve_has_no_fit_series(tmp_path, solved):
    d, _ = solved
    shutil.copytree(d / "sol", tmp_path / "old")
    (tmp_path / "old" / "fits.csv.gz").unlink()
    shutil.rmtree(tmp_path / "old" / "fits")
    assert run("report", tmp_path / "old").returncode == 0
    text = (tmp_path / "old" / "report.html").read_text()
    assert "No fits.csv.gz" in text and "fit of S1" not in text


def test_fit_figure_draws_the_model_over_the_measured_dots():
    from arraycal.estimate import Fit
    from arraycal.plots import sensor_fit_figure

    t = np.arange(200) * 0.2
    model = np.column_stack([np.sin(t / 5), np.cos(t / 5), t / 40]) * 30
    rng = np.random.default_rng(0)
    fit = Fit("pass1", t, model + rng.normal(0, 0.5, model.shape), model)
    fig = sensor_fit_figure([fit], sensor_id="S1", status="ok", rms_nT=0.5, samples=200)
    top = fig.axes[0]
    dots = [ln for ln in top.lines if ln.get_linestyle() == "None"]
    lines = [ln for ln in top.lines if ln.get_linestyle() == "-"]
    assert len(dots) == 3 and len(lines) == 3
    assert min(ln.get_zorder() for ln in lines) > max(d.get_zorder() for d in dots)
    assert all(ln.get_path_effects() for ln in lines)  # a white edge against the dots
    assert all(d.get_alpha() <= 0.5 for d in dots)


def test_plan_map_colour_bar_is_labelled_readably():
    from arraycal.plots import sigma_ticks

    assert sigma_ticks(0.0125, 0.12, 0.05) == [0.02, 0.03, 0.05, 0.1]
    assert sigma_ticks(0.01, 0.1, 0.05) == [0.01, 0.02, 0.03, 0.05, 0.1]
    ticks = sigma_ticks(0.02, 0.5, 0.1)
    assert 0.1 in ticks and len(ticks) >= 4 and all(0.02 <= v <= 0.5 for v in ticks)
