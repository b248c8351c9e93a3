"""The ``tentacle`` command line: run, resume, check, results, estimator, twin, label, demo.

Exit statuses: 0 success, 2 bad input (config, arguments, database path), 1 failed run.
Listing commands take ``--json`` and then print exactly one JSON document on stdout.
"""

from __future__ import annotations

import importlib
import sys

import typer

from orchestrator.errors import RunFailed, UserInputError
from orchestrator.terminal import stderr_console, styled

app = typer.Typer(
    name="tentacle",
    help="Closed-loop Bayesian optimisation of a sensorised soft tentacle in a tank.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Command groups live in orchestrator/commands/<name>.py, each exposing `app` (a sub-group)
# or `register(app)` (top-level commands). A missing module is skipped so the CLI works
# while the project grows.
_GROUPS = ("twin", "estimator", "results", "label")
_TOP_LEVEL = ("campaign", "demo")


def _load_commands() -> None:
    for name in _GROUPS:
        try:
            module = importlib.import_module(f"orchestrator.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"orchestrator.commands.{name}":
                continue
            raise
        app.add_typer(module.app, name=name)
    for name in _TOP_LEVEL:
        try:
            module = importlib.import_module(f"orchestrator.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"orchestrator.commands.{name}":
                continue
            raise
        module.register(app)


@app.callback()
def _root() -> None:
    """Closed-loop Bayesian optimisation of a sensorised soft tentacle in a tank."""


@app.command()
def version() -> None:
    """Print the software version."""
    from orchestrator import __version__

    print(__version__)


_load_commands()


def main(argv: list[str] | None = None) -> None:
    """Entry point: typer handles usage errors (exit 2); we map our own exceptions."""
    err = stderr_console()  # literal text (the message quotes the user), never hard-wrapped
    try:
        app(args=argv, prog_name="tentacle")
    except UserInputError as exc:
        err.print(styled("error:", "bold red", f" {exc}"))
        sys.exit(2)
    except RunFailed as exc:
        err.print(styled("run failed:", "bold red", f" {exc}"))
        sys.exit(1)
