"""Errors the CLI maps to exit statuses: bad input is 2, a failed run is 1."""

from __future__ import annotations


class UserInputError(Exception):
    """Bad input from the user (file, argument, database path). The CLI exits with 2.

    The message must say what is wrong and where (file, line, field path).
    """


class RunFailed(Exception):
    """A run that could not complete (failure budget spent, rig gone). The CLI exits with 1."""

    label = "run failed:"  # how the CLI's one line on stderr begins


class RigCheckFailed(RunFailed):
    """``tentacle check --rig`` could not identify, tare or stream from the rig (exit 1)."""

    label = "rig check failed:"
