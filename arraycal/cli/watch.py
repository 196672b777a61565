"""``arraycal watch``: follow a pass directory at sea, solve line by line, say which line to
sail next (``arraycal.watch``), and show it on a page (``arraycal.serve``)."""

from pathlib import Path

import click

from ..errors import EXIT_OK
from .common import EXIT_CODES, LAYOUT, OUT, _emit, _guard, _output_options, _say, exit_code
from .main import main


def _address(ctx, param, value):
    if value is None:
        return None
    from ..serve import parse_address

    try:
        return parse_address(value)
    except ValueError as err:
        raise click.BadParameter(f"{value!r}: {err} (expected [HOST:]PORT)") from None


@main.command(
    epilog="Examples:\n\n  arraycal watch day1/pass1 --array layout.csv --config site.toml "
    "--out live1 --serve 8080\n\n  (then open http://127.0.0.1:8080/ on the bridge)\n\n"
    "  arraycal watch day1/pass1 --array layout.csv --out live1 --idle-exit 120\n\n" + EXIT_CODES
)
@click.argument("pass_dir", type=click.Path(file_okay=False))
@LAYOUT
@OUT
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="plan.toml: the target, the budget, the area and the equipment the next line is "
    "planned with.",
)
@click.option(
    "--idle-exit",
    "idle_exit_s",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Stop after this many seconds without a new row, and write solution.csv and "
    "solution.json as `solve` does. Without it the watch runs until Ctrl-C.",
)
@click.option(
    "--serve",
    callback=_address,
    default=None,
    metavar="[HOST:]PORT",
    help="Show the page on this port (on 127.0.0.1 unless a host is given; read-only).",
)
@click.option(
    "--settle-s",
    type=click.FloatRange(min=0, min_open=True),
    default=5.0,
    show_default=True,
    help="Coil off this long (pass time) after a run: the line has ended.",
)
@_output_options
@_guard
def watch(*, pass_dir, layout, out, config_path, idle_exit_s, serve, settle_s):
    """Follow PASS_DIR while its loggers write it: after each line, re-solve every sensor,
    plan the next line, and write OUT/live.json (pose, sigma and status of every sensor, the
    next line or done)."""
    from ..watch import watch_pass as run

    seen = [0]

    def tell(doc):
        for entry in doc["log"][seen[0] :] if len(doc["log"]) > seen[0] else doc["log"][-1:]:
            _say(f"{entry['time_utc'][11:19]} {entry['kind']}: {entry['message']}")
        seen[0] = len(doc["log"])

    if serve is not None:
        _say(f"page: http://{serve[0]}:{serve[1]}/" if serve[1] else "page: on a free port")
    result = run(
        Path(pass_dir),
        out,
        layout,
        config_path=config_path,
        idle_exit_s=idle_exit_s,
        serve=serve,
        settle_s=settle_s,
        on_update=tell,
    )
    _emit(
        {
            "out": str(out),
            "lines_seen": len(result.lines),
            "updates": len(result.updates),
            "final": result.final is not None,
        }
    )
    if result.final is None:
        return EXIT_OK
    return exit_code(s.status for s in result.final.sensors)
