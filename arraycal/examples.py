"""The built-in scenarios, shipped inside the package (``arraycal/scenarios/``; the clone's
top-level ``scenarios/`` links to the same files), and the example folders written from them.

``arraycal example array24 --out DIR`` writes what the README's step-by-step closed loop starts
from: the scenario (``array24.toml`` and its base ``paper.toml``), the site's plan file
(``array24-site.toml``: area, keep-out zone, equipment, target) and the nominal layout
(``layout.csv``, what the crew believes), the same files ``arraycal demo`` starts from.
``realism24`` is that array surveyed on two days by 40 m lawnmowers at headings 90 deg apart
(``realism24.toml`` and its bases), where the real sea's departures (``arraycal.realism``) are
tried.
"""

from importlib.resources import files
from pathlib import Path

from .errors import InputError
from .io.atomic import prepare_output_dir, removed_on_failure, write_text
from .io.passdir import write_layout
from .scenario import load_scenario
from .simulate import nominal_layout

# name -> (scenario files, in the order written; the plan file or None)
EXAMPLES = {
    "array24": (("array24.toml", "paper.toml"), "array24-site.toml"),
    "paper": (("paper.toml",), None),
    "realism24": (("realism24.toml", "array24.toml", "paper.toml"), None),
}
DEMO_SEED = 3  # the seed of ``arraycal demo`` and of the README's step-by-step


def scenario_path(filename):
    """Path of a built-in scenario or plan file (``paper.toml``, ``array24.toml``,
    ``array24-site.toml``) inside the installed package."""
    path = Path(str(files("arraycal") / "scenarios" / filename))
    if not path.is_file():
        raise InputError("no such built-in scenario file", path)
    return path


def layout_comment(scenario_name, seed):
    """The comment line of a nominal layout written for ``scenario_name`` at ``seed``."""
    return f"nominal layout of {scenario_name}, seed {seed}: what the crew believes"


@removed_on_failure()
def write_example(name, out, seed=DEMO_SEED, overwrite=False):
    """Write the example ``name`` (a key of ``EXAMPLES``) into directory ``out``: its scenario
    files, its plan file and, for a scenario with a site (``array24``), the nominal layout
    ``layout.csv`` drawn at ``seed`` (the layout ``simulate --seed SEED --noise-seed N``
    writes). Existing files are refused unless ``overwrite``. Returns the paths written (under
    ``out`` as given)."""
    if name not in EXAMPLES:
        raise InputError(f"unknown example {name!r} (available: {', '.join(EXAMPLES)})")
    scenarios, plan_file = EXAMPLES[name]
    out = Path(out)
    targets = [out / f for f in scenarios + ((plan_file,) if plan_file else ())]
    if plan_file:
        targets.append(out / "layout.csv")
    if not overwrite:
        for path in targets:
            if path.exists():
                raise InputError(
                    "exists already; arraycal example does not overwrite files "
                    "(remove it or choose another --out)",
                    path,
                )
    prepare_output_dir(out)
    for filename in scenarios + ((plan_file,) if plan_file else ()):
        write_text(out / filename, scenario_path(filename).read_text(encoding="utf-8"))
    if plan_file:
        scenario = load_scenario(out / scenarios[0])
        write_layout(
            nominal_layout(scenario, None, seed),
            out / "layout.csv",
            [layout_comment(scenarios[0], seed)],
        )
    return targets


@removed_on_failure()
def demo(out, seed=DEMO_SEED, progress=None):
    """``arraycal demo``: write the ``array24`` example into ``out`` (its files are the demo's
    own, so they are rewritten) and run the closed loop on it there, with the reports; the
    same files and steps as the README's step-by-step. Returns the ``loop.LoopResult``."""
    from .loop import closed_loop

    write_example("array24", out, seed, overwrite=True)
    out = Path(out)
    return closed_loop(
        out / "array24.toml",
        out / "array24-site.toml",
        out,
        config=None,
        seed=seed,
        progress=progress,
        report=True,
    )
