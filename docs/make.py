"""Regenerate the README's figures and the numbers it quotes.

Run from the repository (about 5 minutes on 2 cores)::

    python docs/make.py            # everything
    python docs/make.py --quick    # the demo only (figures and its numbers; ~20 s)

It runs ``arraycal demo`` (the README's step-by-step closed loop, seed 3), the two solves of the
README's table of what each survey geometry separates, and ``arraycal reproduce`` (Table 4: 50
runs with --seed 0; 200 runs with --seed 0 and --seed 1), copies the
figures the README shows into docs/ (plan1_map.png, plan2_map.png, loop_map.png, fit_A001.png,
table4.png; table4.csv and table4.json beside them), and writes docs/numbers.json: every phrase
with a number that the README quotes, which it also prints. ``tests/test_readme.py`` checks that
the README contains each phrase, re-derives the demo's phrases and figures from the README's
step-by-step run, and the Table 4 phrases from docs/table4.json (whose first run of each
configuration it re-computes).
"""

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
NEES_BAND_50 = (5.04, 6.96)  # 95 % band of the mean NEES of 50 runs: chi-square(300) / 50


def _json(path):
    return json.loads(Path(path).read_text(encoding="utf-8"))


def _truth(path):
    """{sensor_id: pose (6,) m/deg} from a truth.csv."""
    from arraycal.io.passdir import read_layout

    t = read_layout(path)
    return {sid: np.concatenate([p[:3], np.degrees(p[3:])]) for sid, p in zip(t.ids, t.pose)}


def against_truth(solution_json, truth_csv):
    """Per sensor of a solution.json: (status, meets the target, error within 3 sigma, NEES),
    the measures of ``arraycal.loop``: 3-D position error against 3 x the 3-D sigma, the
    largest attitude error against 3 x the largest attitude sigma."""
    doc, truth = _json(solution_json), _truth(truth_csv)
    target = doc["settings"]["target_position_m"], doc["settings"]["target_attitude_deg"]
    rows = {}
    for s in doc["sensors"]:
        pose = np.array([s[k] for k in s["covariance"]["order"]], float)
        cov = np.array(s["covariance"]["matrix"], float)
        err = pose - truth[s["sensor_id"]]
        err[3:] = (err[3:] + 180.0) % 360.0 - 180.0
        sp = float(np.sqrt(np.trace(cov[:3, :3])))
        sa = float(np.sqrt(np.diag(cov)[3:]).max())
        ep, ea = float(np.linalg.norm(err[:3])), float(np.abs(err[3:]).max())
        rows[s["sensor_id"]] = {
            "status": s["status"],
            "meets": sp <= target[0] and sa <= target[1],
            "within_3_sigma": ep <= 3 * sp and ea <= 3 * sa,
            "nees": float(err @ np.linalg.solve(cov, err)),
        }
    return rows


def _ids(ids):
    ids = list(ids)
    return " and ".join([", ".join(ids[:-1]), ids[-1]] if len(ids) > 1 else ids)


def demo_quotes(folder):
    """The README's phrases about the closed loop, from the folder the README's step-by-step
    (or ``arraycal demo``) wrote: plan1/, solution1/, plan2/, solution2/, day1/truth.csv."""
    folder = Path(folder)
    p1, p2 = _json(folder / "plan1" / "plan.json"), _json(folder / "plan2" / "plan.json")
    first = against_truth(folder / "solution1" / "solution.json", folder / "day1" / "truth.csv")
    final = against_truth(folder / "solution2" / "solution.json", folder / "day1" / "truth.csv")
    from arraycal.io.csvfile import read_table

    table = read_table(folder / "plan1" / "predicted.csv")
    sigma = dict(zip(table.text("sensor_id"), table.number("sigma_position_m")))
    pred = {sid: float(sigma[sid]) for sid in p1["missing_target"]}
    n = len(final)
    short = [sid for sid, r in first.items() if not r["meets"]]
    solver = {
        _json(folder / d / "solution.json")["solver"]["return_status"]
        for d in ("solution1", "solution2")
    }
    return {
        "first_pass_plan": f"{p1['lines']} lines, {p1['coil_on_length_m']:.0f} m coil-on, "
        f"{p1['sailing_time_s'] / 60:.1f} min",
        "first_pass_predicted_short": f"predicts {len(pred)} sensors short of the target",
        "first_pass_predicted_sigmas": ", ".join(f"{k} {v:.3f} m" for k, v in sorted(pred.items())),
        "first_pass_solved_short": f"finds {_ids(sorted(short))} short",
        "follow_up_plan": f"{p2['lines']} lines, {p2['coil_on_length_m']:.0f} m coil-on "
        f"({100 * p2['coil_on_length_m'] / p1['coil_on_length_m']:.0f} % of the first pass), "
        f"{p2['sailing_time_s'] / 60:.1f} min",
        "final_ok": f"{sum(r['status'] == 'ok' for r in final.values())} of {n} sensors `ok`",
        "final_meet": f"{sum(r['meets'] for r in final.values())} of {n} inside the target",
        "final_within": f"{sum(r['within_3_sigma'] for r in final.values())} of {n} true errors "
        "within 3 reported sigma",
        "final_nees": f"mean NEES {np.mean([r['nees'] for r in final.values()]):.1f} for 6",
        "solver_status": "every solve here ends `" + "`, `".join(sorted(solver)) + "`",
    }


def table4_quotes(table4_json):
    """The README's Table 4 rows and the sentences about them, from a table4.json."""
    doc = _json(table4_json)
    by = {}
    for r in doc["results"]:
        by.setdefault(r["config"], {})[r["method"]] = r
    out = {}
    dev_s, dev_o, under = 0.0, 0.0, []
    for name, m in by.items():
        paper, full = m["paper"], m["full"]
        ps, po = paper["paper"]
        ts, to = full["target"]
        nees = float(np.nanmean(np.array(full["nees"], float)))

        def cell(r):
            s, o = np.array(r["e_s_m"], float), np.array(r["e_o_deg"], float)
            return f"{s.mean():.3f} ({s.std():.3f}) / {o.mean():.3f} ({o.std():.3f})"

        out[f"row {name}"] = (
            f"| {name} | {ps:.2f} / {po:.2f} | {cell(paper)} | {cell(full)} | {ts:g} / {to:g} "
            f"| {nees:.2f} |"
        )
        dev_s = max(dev_s, abs(np.mean(paper["e_s_m"]) - ps))
        dev_o = max(dev_o, abs(np.mean(paper["e_o_deg"]) - po))
        if nees < NEES_BAND_50[0]:
            under.append(name)
    runs = len(next(iter(by.values()))["full"]["e_s_m"])
    out["paper_deviation"] = f"within {dev_s:.3f} m and {dev_o:.3f} deg of every value"
    out["under_band"] = (
        f"{_ids(under)} come out just under it on these {runs} runs"
        if under
        else f"every configuration is inside it on these {runs} runs"
    )
    return out


def nees_range(table4_json):
    """'lo-hi' of the full method's mean NEES over the configurations of a table4.json."""
    doc = _json(table4_json)
    nees = [np.nanmean(np.array(r["nees"], float)) for r in doc["results"] if r["method"] == "full"]
    return f"{min(nees):.2f}-{max(nees):.2f}"


def _calibration_sigma(doc):
    """Median over sensors and axes of the scale (relative) and non-orthogonality (deg) sigmas."""
    cal = [s["calibration"] for s in doc["sensors"]]
    return (
        float(np.median([c["sigma_scale_rel"] for c in cal])),
        float(np.median([c["sigma_nonorth_deg"] for c in cal])),
    )


def geometry_quotes(paper_solution, array_solution):
    """The cells of the README's table of what each survey geometry separates, from the
    solution.json of the paper's scenario (H-H(5), seed 1) and of array24 (seed 1); either may
    be None."""
    out = {}
    for tag, path in (("paper", paper_solution), ("array", array_solution)):
        if path is None:
            continue
        doc = _json(path)
        shared = doc["shared"]
        (pas,) = [v for k, v in shared.items() if k.startswith("pass ")]
        moment = 100 * shared["moment_scale_error"]["sigma"]
        tilt = max(pas["pitch_bias_deg"]["sigma"], pas["roll_bias_deg"]["sigma"])
        tilt_prior = pas["pitch_bias_deg"]["prior_sigma"]
        tilt_det = pas["pitch_bias_deg"]["determined"] and pas["roll_bias_deg"]["determined"]
        head, head_prior = pas["heading_bias_deg"]["sigma"], pas["heading_bias_deg"]["prior_sigma"]
        clock = 1000 * pas["time_offset_s"]["sigma"]
        scale, nonorth = _calibration_sigma(doc)
        if tag == "paper":
            out["paper moment"] = f"sigma {moment:.2f} %, set by the sensor's scale priors"
            out["paper tilt"] = f"({tilt:.3f} of {tilt_prior:g} deg, high grade): reported " + (
                "determined" if tilt_det else "not determined"
            )
            out["paper heading"] = f"({head:.2f} of {head_prior:g} deg)"
            out["paper clock"] = f"(sigma {clock:.0f} ms)"
            out["paper calibration"] = f"(sigma {100 * scale:.2f} %, {nonorth:.2f} deg)"
        else:
            n = len(doc["sensors"])
            out["array moment"] = f"sigma {moment:.2f} %, set mostly by the {n} sensors'"
            out["array tilt"] = f"sigma {tilt:.3f} deg (prior {tilt_prior:g})"
            out["array heading"] = f"sigma {head:.3f} deg (prior {head_prior:g})"
            out["array clock"] = f"sigma {clock:.1f} ms"
            out["array calibration"] = f"median sigma {100 * scale:.2f} %, {nonorth:.2f} deg"
    return out


def geometry_solutions(work):
    """Simulate and solve the README's two geometry cases into ``work``; their solution.json."""
    from arraycal.api import simulate_to_dir, solve_dirs
    from arraycal.examples import scenario_path

    paths = []
    for name, config in (("paper.toml", "H-H(5)"), ("array24.toml", None)):
        d = Path(work) / f"geometry-{name}"
        passes = simulate_to_dir(scenario_path(name), d / "sim", config=config, seed=1)
        solve_dirs(passes, d / "sol")
        paths.append(d / "sol" / "solution.json")
    return paths


def fit_figure(solution_dir, sensor_id, path):
    """Draw the fit of one sensor from a solve's fits.csv.gz, as the report does."""
    from arraycal.estimate import Fit
    from arraycal.io.fitfile import read_fit_series
    from arraycal.plots import save_figure, sensor_fit_figure

    doc = next(
        s
        for s in _json(Path(solution_dir) / "solution.json")["sensors"]
        if s["sensor_id"] == sensor_id
    )
    fits = read_fit_series(Path(solution_dir) / "fits.csv.gz")[sensor_id]
    fig = sensor_fit_figure(
        [Fit(*f) for f in fits],
        sensor_id=sensor_id,
        status=doc["status"],
        rms_nT=doc["rms_nT"],
        samples=doc["samples"],
    )
    save_figure(fig, path, dpi=80)


# README figure <- file of the demo folder (fit_A001.png is drawn by fit_figure)
DEMO_FIGURES = {
    "plan1_map.png": "plan1/plan_map.png",
    "plan2_map.png": "plan2/plan_map.png",
    "loop_map.png": "solution2/survey_map.png",
}
FIT_SENSOR = "A001"


def make_demo(work):
    from arraycal.examples import demo

    folder = Path(work) / "demo"
    demo(folder)
    for name, src in DEMO_FIGURES.items():
        shutil.copyfile(folder / src, DOCS / name)
    fit_figure(folder / "solution2", FIT_SENSOR, DOCS / f"fit_{FIT_SENSOR}.png")
    return demo_quotes(folder)


def make_table4(work):
    from arraycal.examples import scenario_path
    from arraycal.reproduce import reproduce, write_table

    paper = scenario_path("paper.toml")
    out = {}
    results = reproduce(paper, 50, 0, workers=2)
    write_table(results, DOCS, {"scenario": "paper.toml", "runs": 50, "seed": 0})
    out.update(table4_quotes(DOCS / "table4.json"))
    ranges = {}
    for seed in (1, 0):
        d = Path(work) / f"t200-{seed}"
        write_table(reproduce(paper, 200, seed, workers=2), d, {"runs": 200, "seed": seed})
        ranges[seed] = nees_range(d / "table4.json")
    out["nees_200"] = (
        f"the NEES is {ranges[1]} in every configuration with `--seed 1`, and {ranges[0]} with "
        "`--seed 0`"
    )
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="the demo only, not Table 4")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    numbers_path = DOCS / "numbers.json"
    numbers = _json(numbers_path) if numbers_path.is_file() else {}
    with tempfile.TemporaryDirectory() as work:
        numbers["demo"] = make_demo(work)
        numbers["geometry"] = geometry_quotes(*geometry_solutions(work))
        if not args.quick:
            numbers["table4"] = make_table4(work)
    numbers_path.write_text(json.dumps(numbers, indent=1) + "\n", encoding="utf-8")
    for group, quotes in numbers.items():
        print(f"## {group}\n")
        for key, text in quotes.items():
            print(f"- {key}: {text}")
        print()


if __name__ == "__main__":
    main()
