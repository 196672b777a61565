"""What every command shares: one-line errors with the documented exit codes, --json and
--quiet, progress on stderr."""

import functools
import json
import sys
import warnings

import click

from ..errors import (
    EXIT_INTERNAL,
    EXIT_MISFIT,
    EXIT_MOVED,
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    EXIT_UNOBSERVABLE,
    ArraycalError,
)
from .progress import Progress

EXIT_CODES = """Exit codes: 0 success; 1 internal error; 2 usage error; 3 bad input (the message
names the file, line or column); 4 some sensor failed (the solver did not converge, or its
channel is dead); 5 some sensor is unobservable from the data (its row says so); 6 some
sensor's fit fails the goodness-of-fit gates (misfit: wrong data or metadata, its note says
what the residuals look like); 7 some sensor moved between passes (its pose per pass is in
solution.json)."""


def _guard(func):
    """Turn library errors into one line on stderr and the documented exit code; no traceback."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                code = func(*args, **kwargs)
            except ArraycalError as err:
                click.echo(f"arraycal: error: {err}", err=True)
                sys.exit(err.exit_code)
            except click.ClickException:  # a usage error found by the command: exit 2
                raise
            except KeyboardInterrupt:
                click.echo("arraycal: interrupted", err=True)
                sys.exit(130)
            except Exception as err:  # a bug: say so in one line
                click.echo(
                    f"arraycal: internal error: {type(err).__name__}: {err} (please report it)",
                    err=True,
                )
                sys.exit(EXIT_INTERNAL)
            finally:  # each once (a solve's rounds meet the same data again)
                for message in dict.fromkeys(str(w.message) for w in caught):
                    click.echo(f"arraycal: warning: {message}", err=True)
        sys.exit(code or EXIT_OK)

    return wrapper


# options several commands take, alike
OUT = click.option(
    "--out", required=True, type=click.Path(file_okay=False), help="Output directory."
)
LAYOUT = click.option(
    "--array", "layout", required=True, type=click.Path(dir_okay=False), help="Nominal layout.csv."
)


def _output_options(func):
    """--json (a machine-readable summary on stdout, nothing else there) and --quiet (no text,
    no progress; errors still go to stderr) for a command."""

    @functools.wraps(func)
    def wrapper(*args, json_out=False, quiet=False, **kwargs):
        meta = click.get_current_context().meta
        meta["arraycal.json"], meta["arraycal.quiet"] = json_out, quiet or json_out
        return func(*args, **kwargs)

    wrapper = click.option(
        "--json", "json_out", is_flag=True, help="Print a JSON summary on stdout instead of text."
    )(wrapper)
    return click.option("--quiet", is_flag=True, help="No text and no progress on success.")(
        wrapper
    )


def _say(text):
    if not click.get_current_context().meta.get("arraycal.quiet"):
        click.echo(text)


def _emit(doc):
    if click.get_current_context().meta.get("arraycal.json"):
        from ..io.solution import json_safe

        click.echo(json.dumps(json_safe(doc), indent=1))


def _progress(label):
    return Progress(
        label, False if click.get_current_context().meta.get("arraycal.quiet") else None
    )


def exit_code(statuses):
    """The exit code of a run whose sensors ended with ``statuses``: 4 if any failed, else 6 if
    any is misfit, else 7 if any moved, else 5 if any is unobservable, else 0."""
    status = set(statuses)
    if "failed" in status:
        return EXIT_NOT_CONVERGED
    if "misfit" in status:
        return EXIT_MISFIT
    if "moved" in status:
        return EXIT_MOVED
    if "unobservable" in status:
        return EXIT_UNOBSERVABLE
    return EXIT_OK
