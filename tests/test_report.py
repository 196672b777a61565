"""Figures, the HTML report and the command line's output modes (--json, --quiet)."""

import json
import shutil
import subprocess
import sys
from html.parser import HTMLParser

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
    for cmd in ("simulate", "solve", "plan", "report", "reproduce", "loop", "demo", "study"):
        r = run(cmd, "--help")
        assert r.returncode == 0 and "Exit codes" in r.stdout, cmd
        assert cmd == "demo" or "Example" in r.stdout, cmd
