"""The ``tentacle`` command line: run, resume, check, results, estimator, twin, label, demo.

Exit statuses: 0 success, 2 bad input (config, arguments, database path), 1 failed run.
Listing commands take ``--json`` and then print exactly one JSON document on stdout.
"""

from __future__ import annotations

import importlib
import sys
from typing import Annotated

import typer

# typer bundles its own click: its usage errors are these classes.
from typer._click.exceptions import ClickException, NoArgsIsHelpError

from orchestrator.console.cli_help import HELP_OPTION_NAMES, make_readable
from orchestrator.console.terminal import stderr_console, styled
from orchestrator.errors import RunFailed, UserInputError

EXIT_STATUSES = (
    "Exit statuses: 0 done; 1 the run failed (its failure budget spent, the rig gone); "
    "2 bad input (a file, an argument, a database); 130 stopped by Ctrl-C and 143 by SIGTERM "
    "(the campaign is resumable)."
)

HELP = """Closed-loop Bayesian optimisation of a sensorised soft tentacle in a tank.

Examples:

  tentacle demo                        (a dry run on the simulated rig, no tank needed)
  tentacle check my-campaign.yaml --rig
  tentacle run my-campaign.yaml
  tentacle resume my-campaign-name
  tentacle results show my-campaign-name

Every command takes -h for its own help; docs/quickstart-real-rig.md starts from a rig on the
bench.
"""

app = typer.Typer(
    name="tentacle",
    help=HELP,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": HELP_OPTION_NAMES},
)

# Command groups live in orchestrator/commands/<name>.py, each exposing `app` (a sub-group)
# or `register(app)` (top-level commands). Every one is part of the program: a missing or
# broken module is a broken install, so its ImportError stops the CLI at start-up.
_GROUPS = ("twin", "estimator", "results", "label", "rig", "service", "sim")
_TOP_LEVEL = ("campaign", "demo", "serve", "researcher")


def _load_commands() -> None:
    for name in _GROUPS:
        app.add_typer(importlib.import_module(f"orchestrator.commands.{name}").app, name=name)
    for name in _TOP_LEVEL:
        importlib.import_module(f"orchestrator.commands.{name}").register(app)


def _print_version(value: bool) -> None:
    if value:
        from orchestrator import __version__

        print(f"tentacle {__version__}")
        raise typer.Exit()


@app.callback(epilog=EXIT_STATUSES)
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", help="Print the version and exit.", is_eager=True, callback=_print_version
        ),
    ] = False,
) -> None:
    """Closed-loop Bayesian optimisation of a sensorised soft tentacle in a tank."""


@app.command()
def version() -> None:
    """Print the software version."""
    from orchestrator import __version__

    print(__version__)


_load_commands()


def main(argv: list[str] | None = None) -> None:
    """Entry point: usage errors and our own exceptions become exit statuses and one line."""
    err = stderr_console()  # literal text (the message quotes the user), never hard-wrapped
    if argv is None:  # the program itself, not a caller in its own process (a test)
        from orchestrator.campaign.interrupts import install_program_handler

        install_program_handler()
    command = make_readable(typer.main.get_command(app))
    try:
        # Not standalone: click's usage errors come here instead of typer's rich box, and
        # are printed as every other error is (one ``error:`` line, exit 2).
        code = command.main(args=argv, prog_name="tentacle", standalone_mode=False)
    except NoArgsIsHelpError:
        sys.exit(2)  # the help was printed: no error to add
    except ClickException as exc:
        err.print(styled("error:", "bold red", f" {_usage_error(exc)}"))
        ctx = getattr(exc, "ctx", None)
        if ctx is not None:
            err.print(f"Try '{ctx.command_path} {HELP_OPTION_NAMES[0]}' for help.")
        sys.exit(exc.exit_code)
    except typer.Abort:
        err.print(styled("error:", "bold red", " aborted"))
        sys.exit(1)
    except UserInputError as exc:
        err.print(styled("error:", "bold red", f" {exc}"))
        sys.exit(2)
    except RunFailed as exc:
        err.print(styled(exc.label, "bold red", f" {exc}"))
        sys.exit(exc.exit_status)
    # As in standalone mode, the program always ends by SystemExit: a typer.Exit(code) the
    # command raised comes back here as its code, a command that returned as 0.
    sys.exit(code if isinstance(code, int) else 0)


def _usage_error(exc: ClickException) -> str:
    """``tentacle serve: No such option: --bogus`` (the command, then click's message)."""
    ctx = getattr(exc, "ctx", None)
    message = " ".join(exc.format_message().split())  # one line, whatever click folded
    return f"{ctx.command_path}: {message}" if ctx is not None else message
