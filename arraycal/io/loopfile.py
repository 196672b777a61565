"""loop.json: the closed loop's plans, what the first pass left short, and every sensor against
the truth."""

import dataclasses
import json

from .atomic import write_text
from .planfile import summary_doc
from .solution import json_safe


def loop_doc(result):
    """A ``loop.LoopResult`` as loop.json (and ``arraycal loop --json``) write it."""
    return {
        "scenario": result.scenario,
        "plan_config": result.plan_config,
        "seed": result.seed,
        "first_pass": {
            "plan": summary_doc(result.first_plan),
            "solution_sensors_missing_target": result.first_short,
        },
        "follow_up": {
            "plan": summary_doc(result.followup_plan),
            "coil_on_ratio": result.coil_on_ratio,
        },
        "final": {
            "sensors": len(result.final),
            "meet_target": result.meet_target,
            "within_3_sigma": result.within_3_sigma,
            "mean_nees": result.mean_nees,
            "status": result.status_counts,
            "solver": result.solver,
        },
        "sensors": [dataclasses.asdict(r) for r in result.final],
    }


def write_loop(result, path):
    write_text(path, json.dumps(json_safe(loop_doc(result)), indent=1))
