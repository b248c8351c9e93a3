"""``tentacle enqueue`` and ``tentacle approve``: the researcher in a running campaign's loop.

Both write to the campaign's database (store/researcher.py), so they work while the
campaign runs, from any computer that reaches the database, and are kept for a resume.
``enqueue`` checks the setting against the stored campaign's search space and the rig's
limits (the optimiser's own feasibility test and speed guard) before anything is written.
Bad input exits 2 with one line naming what is wrong.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import typer

from orchestrator.commands.results_common import JsonOption, NameArg, emit_json
from orchestrator.errors import UserInputError

DbOpt = Annotated[
    str,
    typer.Option("--db", help="results database: SQLAlchemy URL or file path", metavar="URL"),
]


def enqueue(
    name: NameArg,
    frequency: Annotated[
        float, typer.Option("--frequency", help="frequency in Hz", show_default=False)
    ],
    amplitude_deg: Annotated[
        float, typer.Option("--amplitude-deg", help="amplitude in degrees", show_default=False)
    ],
    note: Annotated[str | None, typer.Option("--note", help="why (kept with the trial)")] = None,
    db: DbOpt = "results.db",
    as_json: JsonOption = False,
) -> None:
    """Run a setting next, before the optimiser's next proposal (also while it runs)."""
    from orchestrator.commands.results_common import campaign_in, stored_config
    from orchestrator.store import researcher

    with campaign_in(name, db, readonly=False) as (store, record):
        config = stored_config(record)
        if config is None:
            raise UserInputError(f"campaign {name!r}: its stored campaign file no longer validates")
        check_setting(config, frequency, amplitude_deg)
        queued = researcher.enqueue(store, record.id, frequency, amplitude_deg, note)
        with store.reading() as s:
            position = len(researcher.queue_of(s, record.id))
    if as_json:
        emit_json({**queued.__dict__, "campaign": name, "position": position})
        return
    from orchestrator.console.terminal import say

    say(
        f"enqueued for {name}: {frequency:g} Hz, {amplitude_deg:g} deg (position {position}); "
        "it runs before the optimiser's next proposal"
    )


def check_setting(config: Any, frequency_hz: float, amplitude_deg: float) -> None:
    """UserInputError unless the setting is one the optimiser itself could propose: inside
    the search space (bounds, listed values), within the rig's limits and speed guard."""
    from orchestrator.campaign.setup import build_search_space

    for option, value in (("--frequency", frequency_hz), ("--amplitude-deg", amplitude_deg)):
        if not math.isfinite(value):
            raise UserInputError(f"{option}: must be a finite number, got {value!r}")
    limits = config.rig.limits
    if frequency_hz <= 0:
        raise UserInputError(f"--frequency: must be above 0 Hz, got {frequency_hz:g}")
    if frequency_hz > limits.max_frequency_hz:
        raise UserInputError(
            f"--frequency {frequency_hz:g} Hz: above the rig's limit "
            f"(rig.limits.max_frequency_hz = {limits.max_frequency_hz:g})"
        )
    if amplitude_deg > limits.max_amplitude_deg:
        raise UserInputError(
            f"--amplitude-deg {amplitude_deg:g}: above the rig's limit "
            f"(rig.limits.max_amplitude_deg = {limits.max_amplitude_deg:g})"
        )
    space = build_search_space(config)
    if not bool(space.speed_allowed(frequency_hz, amplitude_deg)):
        raise UserInputError(
            f"--frequency {frequency_hz:g} Hz with --amplitude-deg {amplitude_deg:g}: faster "
            f"than the servo may move (4*A*f = {4 * amplitude_deg * frequency_hz:g} deg/s; "
            f"rig.limits.max_speed_deg_s = {space.max_speed_deg_s:g})"
        )
    if not bool(space.feasible([frequency_hz, amplitude_deg])):
        raise UserInputError(
            f"--frequency {frequency_hz:g} Hz, --amplitude-deg {amplitude_deg:g}: outside the "
            f"campaign's search space ({_describe(space)})"
        )


def _describe(space: Any) -> str:
    from orchestrator.optimiser.space import Choice

    def dim(d: Any, unit: str) -> str:
        if isinstance(d, Choice):
            return "one of " + ", ".join(f"{v:g}" for v in d.values) + f" {unit}"
        return f"{d.low:g} to {d.high:g} {unit}"

    return f"frequency {dim(space.frequency_hz, 'Hz')}, amplitude {dim(space.amplitude_deg, 'deg')}"


def approve(
    name: NameArg,
    reject: Annotated[
        str | None,
        typer.Option("--reject", help="reject the proposal, with this reason", metavar="REASON"),
    ] = None,
    trial: Annotated[
        int | None, typer.Option("--trial", help="only the proposal of this trial (index)")
    ] = None,
    db: DbOpt = "results.db",
    as_json: JsonOption = False,
) -> None:
    """Let the waiting proposal run (optimiser.approve), or --reject it with a reason."""
    from orchestrator.commands.results_common import campaign_in
    from orchestrator.store import researcher
    from orchestrator.trial_state import ApprovalState

    if reject is not None and not reject.strip():
        raise UserInputError("--reject: give a reason (it is kept with the trial)")
    state = ApprovalState.APPROVED if reject is None else ApprovalState.REJECTED
    with campaign_in(name, db, readonly=False) as (store, record):
        with store.reading() as s:
            waiting = researcher.waiting(s, record.id)
        if trial is not None:
            waiting = [w for w in waiting if w.index == trial]
        if not waiting:
            which = f"trial {trial} of " if trial is not None else ""
            raise UserInputError(f"no proposal of {which}campaign {name!r} waits for approval")
        done = researcher.decide(store, record.id, state, reject, trial)
    if as_json:
        emit_json({"campaign": name, "decided": [d.__dict__ for d in done]})
        return
    from orchestrator.console.terminal import say

    for d in done:
        say(f"trial {d.index} ({d.frequency_hz:g} Hz, {d.amplitude_deg:g} deg): {d.state}")


def register(app: typer.Typer) -> None:
    app.command("enqueue")(enqueue)
    app.command("approve")(approve)
