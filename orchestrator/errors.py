"""Errors the CLI maps to exit statuses: bad input is 2, a failed run is 1, and 75 a run
stopped because the results database stopped answering (resumable, nothing is wrong with it).
"""

from __future__ import annotations


class UserInputError(Exception):
    """Bad input from the user (file, argument, database path). The CLI exits with 2.

    The message must say what is wrong and where (file, line, field path).
    """


class RunFailed(Exception):
    """A run that could not complete (failure budget spent, rig gone). The CLI exits with 1."""

    label = "run failed:"  # how the CLI's one line on stderr begins
    exit_status = 1


class RigCheckFailed(RunFailed):
    """``tentacle check --rig`` could not identify, tare or stream from the rig (exit 1)."""

    label = "rig check failed:"


# sysexits.h's EX_TEMPFAIL: "a temporary failure; the user is invited to retry later".
RESUMABLE_EXIT = 75
