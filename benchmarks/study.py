"""The study of the demo's first-pass plan (issue 18): speed on the Dask engine, and the measured
p_all_meet beside what the plan's Fisher prediction says.

1. ``arraycal demo --out DEMO`` (or an existing demo output given with ``--demo DEMO``).
2. RUNS runs of ``arraycal.study.run_once`` on DEMO/plan1 in scenarios/array24.toml, five
   ways: a serial loop (the baseline, in a fresh process, imports not timed) with the kernels
   on every core and on one thread; an embedded cluster of one worker with its kernels on every
   core (as the engine sets them for one worker) and on one thread; two workers (one thread
   each). Wall times end to end (cluster start and the workers' imports and warm-up included);
   the speed-up from one to two workers at one kernel thread each, and from the one worker on
   every core; each worker's overhead against the serial loop at the same threads; the CPU
   each way used and the cores' worth it got (on a shared machine the speed-up is only as good
   as the second core the others leave). The five give the same study (checked).
3. p_all_meet and, over the sensors the plan predicts to meet the target, p_predicted_meet,
   with Wilson intervals; per sensor the predicted sigma, p_meet, spread / predicted and NEES.
4. With ``--full``: the same array planned with no sailing-time budget (a plan that predicts
   every sensor to meet the target), studied on two workers: its p_all_meet.

Run: ``python benchmarks/study.py [RUNS] [--demo DIR] [--full]`` (RUNS 30: about 2 minutes per
way on two free cores). Prints ``uptime`` first and last: the machine may be shared.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import psutil

from arraycal.engine import Engine
from arraycal.io.studyfile import read_plan_dir, study_doc
from arraycal.kernels import available_cores
from arraycal.scenario import load_scenario
from arraycal.study import run_once, run_study, study_spec, summarise

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "array24.toml"


def uptime():
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def timed(label, fn):
    t0 = time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t0
    print(f"{label:<44} {wall:7.1f} s", flush=True)
    return out, wall


STARTS, CPU = {}, {}


def process_cpu():
    """CPU seconds this process has used, every thread."""
    t = psutil.Process().cpu_times()
    return t.user + t.system


def on_engine(spec, runs, label, **kw):
    """The runs on an Engine; the time its cluster took to start goes into STARTS[label], the
    CPU its workers used into CPU[label]."""
    t0 = time.perf_counter()
    with Engine(**kw) as engine:
        STARTS[label] = time.perf_counter() - t0
        before = sum(engine.client.run(process_cpu).values())
        out = run_study(spec, runs, engine=engine)
        CPU[label] = sum(engine.client.run(process_cpu).values()) - before
        return out


def serial_loop(demo, runs, threads, tmp):
    """The serial loop in a fresh process whose kernels use ``threads`` OpenMP threads (timed
    there, imports excluded); returns its study as JSON text."""
    out = tmp / f"serial-{threads}.json"
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    cmd = [sys.executable, __file__, "--serial", str(runs), str(demo), str(out)]
    subprocess.run(cmd, env=env, check=True)
    doc = json.loads(out.read_text())
    CPU[f"serial {threads}t"] = doc["cpu"]
    return doc["study"]


def _serial_child(runs, demo, out):
    warnings.simplefilter("ignore")
    plan = read_plan_dir(Path(demo) / "plan1")
    spec = study_spec(plan, load_scenario(SCENARIO))
    cpu = process_cpu()
    results = [run_once(spec, k) for k in range(runs)]
    cpu = process_cpu() - cpu
    doc = json.dumps(study_doc(summarise(spec, results, plan.predicted), {}))
    Path(out).write_text(json.dumps({"study": doc, "cpu": cpu}))


def report(result, label):
    lo, hi = result.p_all_meet_interval
    n = len(result.sensors)
    print(f"\n{label}: {result.runs} runs, target {result.target.position_m} m / "
          f"{result.target.attitude_deg} deg")  # fmt: skip
    print(f"  the plan predicts {result.predicted_meeting} of {n} sensors to meet the target")
    print(f"  p_all_meet       = {result.p_all_meet:.3f}  (95 % Wilson {lo:.3f}-{hi:.3f})")
    if result.p_predicted_meet is not None:
        plo, phi = result.p_predicted_meet_interval
        print(f"  p_predicted_meet = {result.p_predicted_meet:.3f}  (95 % Wilson {plo:.3f}-"
              f"{phi:.3f}): every sensor predicted to meet it does")  # fmt: skip
    expected = sum(s.p_meet for s in result.sensors)
    print(f"  sensors meeting the target per run: {expected:.1f} on average "
          f"(predicted {result.predicted_meeting})")  # fmt: skip
    print(f"  {'sensor':<7} {'pred_m':>7} {'pred':>6} {'p_meet':>6} {'ratio_m':>7} "
          f"{'ratio_deg':>9} {'sig_m':>6} {'NEES':>5}")  # fmt: skip
    for s in sorted(result.sensors, key=lambda s: s.p_meet)[:12]:
        print(
            f"  {s.sensor_id:<7} {s.predicted_sigma_position_m:7.3f} "
            f"{'meets' if s.predicted_meets else 'misses':>6} {s.p_meet:6.2f} "
            f"{s.ratio_position:7.2f} {s.ratio_attitude:9.2f} "
            f"{s.mean_sigma_position_m:6.3f} {s.mean_nees:5.1f}"
        )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="?", type=int, default=30)
    ap.add_argument("--demo", type=Path, default=None, help="an existing `arraycal demo` output")
    ap.add_argument("--full", action="store_true", help="also study a plan with no budget")
    args = ap.parse_args()
    print(uptime())
    print(f"cores available: {available_cores()}")
    tmp = Path(tempfile.mkdtemp(prefix="arraycal-study-bench-"))
    demo = args.demo
    if demo is None:
        demo = tmp / "demo"
        cmd = [sys.executable, "-m", "arraycal", "demo", "--out", str(demo), "--quiet"]
        timed("arraycal demo", lambda: subprocess.run(cmd, check=True))
    plan = read_plan_dir(demo / "plan1")
    spec = study_spec(plan, load_scenario(SCENARIO))
    n = args.runs
    warnings.simplefilter("ignore")
    print(f"\n{n} runs of the demo's first-pass plan ({len(plan.lines)} lines, 24 sensors):")
    cores = available_cores()
    serial, t_serial = timed(
        f"serial loop, {cores} kernel threads", lambda: serial_loop(demo, n, cores, tmp)
    )
    one, t_one = timed(
        f"embedded cluster, 1 worker ({cores} kernel threads)",
        lambda: on_engine(spec, n, 1, workers=1),
    )
    serial_1, t_serial_1 = timed(
        "serial loop, 1 kernel thread", lambda: serial_loop(demo, n, 1, tmp)
    )
    one_1, t_one_1 = timed(
        "embedded cluster, 1 worker, 1 kernel thread",
        lambda: on_engine(spec, n, "1t", workers=1, threads_per_worker=1),
    )
    two, t_two = timed(
        "embedded cluster, 2 workers (1 kernel thread each)",
        lambda: on_engine(spec, n, 2, workers=2),
    )
    print(f"speed-up 1 -> 2 workers, one kernel thread each: {t_one_1 / t_two:.2f}x "
          "(target >= 1.7x)")  # fmt: skip
    print(f"speed-up 1 worker on every core -> 2 workers: {t_one / t_two:.2f}x")
    over, over_1 = 100 * (t_one / t_serial - 1), 100 * (t_one_1 / t_serial_1 - 1)
    print(f"1 worker against the serial loop at the same threads: {over:+.1f} % ({cores} "
          f"threads), {over_1:+.1f} % (1 thread); target <= 10 %")  # fmt: skip
    starts = ", ".join(f"{k}: {v:.1f} s" for k, v in STARTS.items())
    print(f"(of which the cluster's start, before any run: {starts})")
    walls = {"serial 2t": t_serial, 1: t_one, "serial 1t": t_serial_1, "1t": t_one_1, 2: t_two}
    used = ", ".join(f"{k}: {CPU[k]:.0f} s CPU, {CPU[k] / walls[k]:.2f} cores" for k in walls)
    print(f"CPU of the runs and the cores' worth the machine gave them: {used}")
    docs = [
        json.dumps(study_doc(summarise(spec, r, plan.predicted), {})) for r in (one, one_1, two)
    ]
    agree = all(d == serial == serial_1 for d in docs)
    print(f"the five give the same study: {agree}")
    report(summarise(spec, two, plan.predicted), "demo first pass (plan1)")
    if args.full:
        from arraycal.api import plan_to_dir

        cfg = tmp / "site-nobudget.toml"
        text = (ROOT / "scenarios" / "array24-site.toml").read_text()
        cfg.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("budget_s")))
        timed(
            "plan with no budget",
            lambda: plan_to_dir(plan.layout_path, tmp / "full", config_path=cfg),
        )
        full = read_plan_dir(tmp / "full")
        fspec = study_spec(full, load_scenario(SCENARIO))
        res, _ = timed("study of it, 2 workers", lambda: on_engine(fspec, n, "full", workers=2))
        report(summarise(fspec, res, full.predicted), f"no-budget plan ({len(full.lines)} lines)")
    print("\n" + uptime())


if __name__ == "__main__":
    if sys.argv[1:2] == ["--serial"]:
        _serial_child(int(sys.argv[2]), sys.argv[3], sys.argv[4])
    else:
        main()
