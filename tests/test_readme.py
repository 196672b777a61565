"""The README as a new user follows it: its step-by-step closed loop runs as written in an empty
folder and gives the demo's result; the numbers and figures it quotes are what docs/make.py
produces; README.md and docs/*.md link nowhere outside the repository."""

import importlib.util
import json
import os
import re
import shlex
import tomllib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from matplotlib.image import imread

from arraycal.cli import main
from arraycal.examples import EXAMPLES, scenario_path, write_example
from arraycal.io.passdir import read_layout

from .conftest import ROOT

README = ROOT / "README.md"
DOCS = ROOT / "docs"
PREFIX = ["python3", "-m", "arraycal"]


def _make():
    spec = importlib.util.spec_from_file_location("docs_make", DOCS / "make.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


make = _make()


def readme_steps():
    """The commands of the README's step-by-step block, as argument lists after the prefix."""
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## The closed loop, step by step") :]
    block = re.search(r"```sh\n(.*?)```", section, re.S).group(1)
    steps = [shlex.split(line) for line in block.splitlines() if line.strip()]
    for s in steps:
        assert s[:3] == PREFIX, s
    return [s[3:] for s in steps]


def _invoke(args):
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, (args, result.exit_code, result.output, result.stderr)
    return result


@pytest.fixture(scope="module")
def steps(tmp_path_factory):
    """The README's steps, run as written in an empty folder (in-process: the same entry point
    as ``python3 -m arraycal``)."""
    folder = tmp_path_factory.mktemp("readme")
    assert list(folder.iterdir()) == []
    here = os.getcwd()
    os.chdir(folder)
    try:
        for args in readme_steps():
            _invoke(args)
    finally:
        os.chdir(here)
    return folder


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    result = _invoke(["demo", "--out", str(out)])
    return out, result.stdout


def test_the_step_by_step_block_starts_from_the_example():
    steps = readme_steps()
    assert steps[0][:2] == ["example", "array24"] and len(steps) == 7
    assert sum(s[0] == "simulate" for s in steps) == 2
    for s in steps:
        if s[0] == "simulate":
            assert "--noise-seed" in s and s[s.index("--seed") + 1] == "3"


def test_demo_runs_the_closed_loop(demo):
    out, stdout = demo
    assert "follow-up" in stdout and "error against the truth" in stdout
    for f in (
        "array24.toml",
        "paper.toml",
        "array24-site.toml",
        "layout.csv",
        "plan1/plan.csv",
        "solution1/solution.json",
        "solution2/solution.json",
        "loop.json",
        "solution2/report.html",
        "plan2/report.html",
    ):
        assert (out / f).is_file(), f


def _data(path):
    """A file's lines without its comment lines (which name the paths a step was given)."""
    return [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]


def test_the_steps_give_the_demo(steps, demo):
    out, _ = demo
    for f in (
        "layout.csv",
        "array24.toml",
        "plan1/plan.csv",
        "plan2/plan.csv",
        "day1/pass1/sensors.csv",
        "day2/pass2/nav.csv",
        "solution1/solution.csv",
        "solution2/solution.csv",
    ):
        assert _data(steps / f) == _data(out / f), f
    # simulate --noise-seed writes the layout the example wrote
    a, b = read_layout(steps / "layout.csv"), read_layout(steps / "day1" / "layout.csv")
    assert a.ids == b.ids and np.array_equal(a.pose[:, :3], b.pose[:, :3])


def test_readme_quotes_what_the_steps_give(steps):
    quotes = make.demo_quotes(steps)
    recorded = json.loads((DOCS / "numbers.json").read_text())["demo"]
    assert quotes == recorded, "run python docs/make.py and update the README"
    text = " ".join(README.read_text(encoding="utf-8").split())
    for key, phrase in quotes.items():
        assert phrase in text, (key, phrase)


def test_the_quotes_agree_with_the_loop_summary(demo):
    """docs/make.py re-derives the loop's numbers from the files; arraycal.loop from memory."""
    out, _ = demo
    quotes = make.demo_quotes(out)
    final = json.loads((out / "loop.json").read_text())["final"]
    n = final["sensors"]
    assert quotes["final_meet"] == f"{final['meet_target']} of {n} inside the target"
    assert quotes["final_within"].startswith(f"{final['within_3_sigma']} of {n} true errors")
    assert quotes["final_nees"] == f"mean NEES {final['mean_nees']:.1f} for 6"


def _same_picture(a, b):
    x, y = imread(a), imread(b)
    assert x.shape == y.shape, (a, b)
    assert float(np.abs(x - y).mean()) < 0.01, (a, b)


def test_readme_figures_are_the_steps_figures(steps, tmp_path):
    for name, src in make.DEMO_FIGURES.items():
        _same_picture(DOCS / name, steps / src)
    make.fit_figure(steps / "solution2", make.FIT_SENSOR, tmp_path / "fit.png")
    _same_picture(DOCS / f"fit_{make.FIT_SENSOR}.png", tmp_path / "fit.png")


def test_every_figure_the_readme_shows_is_made_by_make_py():
    text = README.read_text(encoding="utf-8")
    shown = set(re.findall(r"!\[[^\]]*\]\(docs/([^)]+)\)", text))
    made = set(make.DEMO_FIGURES) | {f"fit_{make.FIT_SENSOR}.png", "table4.png"}
    assert shown and shown <= made, shown - made
    for name in shown:
        assert (DOCS / name).is_file(), name


def test_every_recorded_number_is_in_the_readme():
    text = " ".join(README.read_text(encoding="utf-8").split())
    numbers = json.loads((DOCS / "numbers.json").read_text())
    assert set(numbers) == {"demo", "geometry", "table4"}
    for group in numbers.values():
        for key, phrase in group.items():
            assert phrase in text, (key, phrase)


def test_geometry_quotes_of_the_paper_case_are_what_arraycal_computes_now(tmp_path):
    from arraycal.api import simulate_to_dir, solve_dirs

    passes = simulate_to_dir(scenario_path("paper.toml"), tmp_path / "sim", config="H-H(5)", seed=1)
    solve_dirs(passes, tmp_path / "sol")
    quotes = make.geometry_quotes(tmp_path / "sol" / "solution.json", None)
    recorded = json.loads((DOCS / "numbers.json").read_text())["geometry"]
    assert quotes == {k: v for k, v in recorded.items() if k.startswith("paper")}


def test_table4_quotes_follow_from_table4_json():
    quotes = make.table4_quotes(DOCS / "table4.json")
    recorded = json.loads((DOCS / "numbers.json").read_text())["table4"]
    assert {k: v for k, v in recorded.items() if k in quotes} == quotes
    assert len(quotes) == 8  # six rows and two sentences


def test_table4_json_is_what_arraycal_computes_now():
    """The first Monte Carlo run of every configuration, computed afresh, is the run that
    docs/table4.json (and so the README's Table 4) holds."""
    from arraycal.reproduce import default_methods, run_one
    from arraycal.scenario import load_scenario

    doc = json.loads((DOCS / "table4.json").read_text())
    assert doc["seed"] == 0 and doc["runs"] == 50
    sc = load_scenario(scenario_path("paper.toml"))
    methods = default_methods(sc)
    by = {(r["config"], r["method"]): r for r in doc["results"]}
    for config in sc.configs:
        fresh = run_one(sc, config, 0, methods)
        for method, (e_s, e_o, _, nees, _) in fresh.items():
            r = by[(config, method)]
            np.testing.assert_allclose(
                [e_s, e_o, nees], [r["e_s_m"][0], r["e_o_deg"][0], r["nees"][0]], rtol=1e-4
            )


LINK = re.compile(r"\]\(([^)\s]+)\)|<img[^>]+src=\"([^\"]+)\"")


@pytest.mark.parametrize(
    "doc", [README] + sorted(DOCS.glob("*.md")), ids=lambda p: p.relative_to(ROOT).as_posix()
)
def test_documents_link_nothing_outside_the_repository(doc):
    text = doc.read_text(encoding="utf-8")
    assert "shared/spec" not in text
    for a, b in LINK.findall(text):
        target = (a or b).split("#")[0]
        if not target or re.match(r"^[a-z]+://", target):
            assert not target.startswith("file:"), target
            continue
        path = (doc.parent / target).resolve()
        assert ROOT.resolve() in path.parents, (doc.name, target)
        assert path.exists(), (doc.name, target)


def test_docs_are_linked_from_the_readme():
    text = README.read_text(encoding="utf-8")
    assert "(docs/formats.md)" in text and "(docs/model.md)" in text


def test_formats_md_names_every_extension_arraycal_reads():
    text = (DOCS / "formats.md").read_text(encoding="utf-8")
    from arraycal.noise import NoiseSpec

    for key in NoiseSpec().to_table() | {f: 0 for f in NoiseSpec.__dataclass_fields__}:
        assert f"`{key}`" in text, key
    for word in (
        "[site]",
        "[nav]",
        "[monitor]",
        "[time]",
        "lever_arm_m",
        "mounting_deg",
        "drop_quality",
        "rtklib",
        "iaga2002",
        "[area]",
        "[[area.keep_out]]",
        "[followup]",
        "[survey]",
        "[target]",
        "budget_s",
        "fits.csv.gz",
        "arraycal-plan/1",
        "arraycal-scenario/1",
    ):
        assert word in text, word


def test_builtin_scenarios_ship_in_the_package_and_scenarios_links_to_them():
    names = {f for files, plan in EXAMPLES.values() for f in files + ((plan,) if plan else ())}
    for name in names:
        assert scenario_path(name).parent == ROOT / "arraycal" / "scenarios"
        assert (ROOT / "scenarios" / name).read_bytes() == scenario_path(name).read_bytes()
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    globs = data["tool"]["setuptools"]["package-data"]["arraycal"]
    assert any(Path("scenarios", n).match(g) for g in globs for n in names)


def test_example_writes_what_the_steps_start_from_and_refuses_to_overwrite(tmp_path):
    written = write_example("array24", tmp_path / "ex")
    assert {p.name for p in written} == {
        "array24.toml",
        "paper.toml",
        "array24-site.toml",
        "layout.csv",
    }
    r = CliRunner().invoke(main, ["example", "array24", "--out", str(tmp_path / "ex")])
    assert r.exit_code == 3 and "exists already" in r.stderr and "array24.toml" in r.stderr
    r = CliRunner().invoke(main, ["example", "paper", "--out", str(tmp_path / "p"), "--json"])
    assert r.exit_code == 0 and json.loads(r.stdout)["files"] == [
        str(tmp_path / "p" / "paper.toml")
    ]
