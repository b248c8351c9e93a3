"""The campaign runner: propose -> plan -> rig -> estimate -> score -> store, until a budget.

The entry points (``tentacle run``/``resume``) live here; the parts are split by job:
``setup`` (proposer, rig, estimator, plan), ``opening`` (create or resume in
the store), ``loop`` (slots, budgets, store writes), ``trial_measure`` (one trial
measured and its status settled), ``rig_session`` (connect, reconnect, park), ``slots``
(the stored attempts reduced). Their public names are re-exported from here.

One loop, one writer. Every decision the runner takes is made from what the database holds,
never from what this process happens to remember, so a campaign killed at any point (kill -9,
power loss) and resumed proposes and measures exactly what the uninterrupted one would have:

- Trials are *slots* ``index = 0, 1, 2, ...``; each slot has one or more *attempts*. The
  index, not a counter of this process, is what the rig receives as the trial's tag, so on the
  simulated rig trial k's physics are a function of (port seed, k) whatever happened before.
- On start-up every attempt left ``running`` is settled (``interrupted``) first; an interrupted
  slot is re-run with the same setting and the same proposal details.
- The optimiser sees the completed and abandoned slots in index order (a pure function of the
  campaign seed and that history), warm-started from the hyperparameters *stored* with the
  previous proposal, which is also what the uninterrupted run used.

Failures (rig errors, invalid recordings, an estimator refusal or an out-of-distribution
input) are stored as ``failed`` and never reach the model; a failed setting is retried
``failure_budget.retries`` times, then avoided like an abandoned one. A setting the rig's
safety limits refuse is ``abandoned`` and never proposed again. A rig lost mid-trial is not
the setting's fault: the attempt is kept ``interrupted`` (no retry, no failure budget spent)
and re-run; the run reconnects once, or stops resumably (docs/campaigns.md). The failure budget
(consecutive and total failed attempts) stops a campaign that keeps failing with
:class:`~orchestrator.errors.RunFailed`.

Stops: the trial budget (``max_trials`` slots), ``max_hours`` of trial wall time (all runs of
the campaign together), ``stop_at`` (a trial that would end after it is not started), an
exhausted grid, a first Ctrl-C/SIGTERM (after the current trial), a second Ctrl-C (at once:
the servo is parked and the attempt marked ``interrupted``). The servo is parked on every
exit path.
"""

from __future__ import annotations

import logging
from pathlib import Path

from orchestrator import __version__, alerts
from orchestrator.campaign.estimator_choice import campaign_estimator_hash, estimator_for_resume
from orchestrator.campaign.interrupts import InterruptGuard
from orchestrator.campaign.loop import CampaignRunner, RunOutcome, TrialTiming
from orchestrator.campaign.opening import check_estimator, open_campaign
from orchestrator.campaign.rig_session import RigLoss
from orchestrator.campaign.setup import (
    attach_log,
    build_proposer,
    build_search_space,
    check_before_start,
    check_search_space,
    check_single_rig,
    check_trial_length,
    connect_rig,
    line_of,
    load_estimator,
    log_path_for,
    open_rig,
    open_store_after_rig,
    plan_for,
)
from orchestrator.campaign.slots import SlotState, slot_state
from orchestrator.campaign.trial_measure import (
    TRIAL_EXCEPTIONS,
    TrialRefused,
    TrialResult,
    classify,
    measure_trial,
    objective_of,
    refusing,
    score,
)
from orchestrator.config import CampaignConfig, config_from_stored, config_hash, load_campaign
from orchestrator.console.display import CampaignDisplay
from orchestrator.errors import UserInputError
from orchestrator.faults import FAULT_FIELDS
from orchestrator.store.leases import DEFAULT_GRACE_S, Heartbeat, new_owner
from orchestrator.store.outage import give_up_when, resumable
from orchestrator.store.store import Store, StoreError

log = logging.getLogger("tentacle.campaign")
_SlotState = SlotState  # the name before slots.py
_line_of = line_of
_attach_log = attach_log
_refusing = refusing


# ---------------------------------------------------------------------------- entry points


def run_campaign(
    config: CampaignConfig,
    yaml_text: str,
    *,
    resume: bool = False,
    extend: bool = False,
    db_url: str | None = None,
    display: CampaignDisplay | None = None,
    where: str | None = None,
    allow_estimator_change: bool = False,
    lease_grace_s: float = DEFAULT_GRACE_S,
) -> RunOutcome:
    """Run (or resume) a validated campaign. Raises UserInputError / RunFailed.

    The campaign's lease is held from its opening to the end (renewed by a heartbeat
    thread), so a second process on the same campaign is refused (see store/leases.py).
    """
    url = db_url or config.database
    where = where or (str(config.source) if config.source else config.name)
    if resume:  # a campaign from before the default estimator followed the material
        config = estimator_for_resume(config, url)
    # Everything that can refuse the campaign is checked before the database is written.
    estimator = load_estimator(config)
    warning = check_before_start(config, estimator, where)  # also logged below
    check_single_rig(config, where)
    rig = connect_rig(config, where)
    # A resume never creates a database.
    store = open_store_after_rig(config, url, rig, where, create=not resume)
    handler: logging.Handler | None = None
    heartbeat: Heartbeat | None = None
    try:
        record = open_campaign(
            store,
            config,
            yaml_text,
            resume=resume,
            extend=extend,
            where=where,
            lease_owner=new_owner(),
            lease_grace_s=lease_grace_s,
            estimator_hash=estimator.content_hash,
            allow_estimator_change=allow_estimator_change,
        )
        if store.lease is not None:
            heartbeat = Heartbeat(store, store.lease).start()
        path = log_path_for(url, config.name)
        handler = attach_log(path)
        _log_start(store, config, url, resume)
        if warning is not None:
            log.warning("%s", warning)
        display = display or CampaignDisplay()
        notice = getattr(display, "stop_requested", None)  # says on screen what Ctrl-C does
        guard = InterruptGuard(on_first=notice)
        # Once a stop is asked for, no write waits on another process's lock (lock_wait.py),
        # the lease's release included.
        give_up_when(lambda: guard.stop_requested)
        with guard, display:
            runner = CampaignRunner(
                config, store, record, guard=guard, display=display, estimator=estimator
            )
            runner.rig = rig
            shown = store.url.render_as_string(hide_password=True)
            again = f"tentacle resume {config.name} --db {shown}"
            with resumable(where, config.database_outage_s, again):
                outcome = runner.run()
        outcome.log_path = path
        outcome.database = url
        return outcome
    finally:
        rig.close()  # idempotent: the runner parked and closed it on its own way out
        _let_go(store, heartbeat)
        # After the lease is let go, so a stuck alert target cannot hold the campaign; before
        # the log closes, so what became of each alert is in it.
        alerts.drain_at_exit(config.alerts)
        if handler is not None:
            log.removeHandler(handler)
            handler.close()
        store.close()
        give_up_when(None)


def _log_start(store: Store, config: CampaignConfig, url: str, resume: bool) -> None:
    """The run's first lines in the campaign's log: the lease, the versions, the space."""
    from orchestrator.config.space_coverage import describe

    if store.lease is not None and store.lease.taken_over:
        log.warning("%s: took over the stale lease of %s", config.name, store.lease.taken_over)
    log.info(
        "%s: %s (config %s, software %s, database %s)",
        config.name,
        "resumed" if resume else "started",
        config_hash(config)[:12],
        __version__,
        url,
    )
    log.info(
        "%s: %s",
        config.name,
        describe(config.speed_limit_removes(), config.max_speed_deg_s, config.max_speed_field),
    )


def _let_go(store: Store, heartbeat: Heartbeat | None) -> None:
    """Stop renewing and release the lease; a failure here (the disk is full) only means
    the lease expires by itself after its grace period."""
    if heartbeat is not None:
        heartbeat.stop()
    lease = store.lease
    if lease is None:
        return
    try:
        store.release_lease(lease)
    except Exception as exc:
        log.warning("releasing the campaign's lease failed (it expires by itself): %s", exc)


def run_file(
    path: str | Path,
    *,
    resume: bool = False,
    extend: bool = False,
    db_url: str | None = None,
    display: CampaignDisplay | None = None,
    allow_estimator_change: bool = False,
    lease_grace_s: float = DEFAULT_GRACE_S,
) -> RunOutcome:
    """``tentacle run FILE``: validate the file completely first (nothing touched if bad)."""
    config = load_campaign(path)
    text = Path(path).read_text(encoding="utf-8")
    return run_campaign(
        config,
        text,
        resume=resume,
        extend=extend,
        db_url=db_url,
        display=display,
        allow_estimator_change=allow_estimator_change,
        lease_grace_s=lease_grace_s,
    )


def already_started(path: str | Path, db_url: str | None = None) -> bool:
    """Whether the results database already holds the campaign of this file: what a service's
    restart (``tentacle run FILE --resume-if-started``, docs/quickstart-real-rig.md) asks
    before it starts the campaign or resumes it. A database that does not exist yet holds none.
    """
    from orchestrator.store.store import Store, StoreError

    config = load_campaign(path)
    try:
        store = Store.open(db_url or config.database, create=False, readonly=True)
    except StoreError:
        return False
    try:
        return store.get_campaign(config.name) is not None
    finally:
        store.close()


def resume_named(
    name: str,
    *,
    db_url: str = "sqlite:///results.db",
    extend: bool = False,
    display: CampaignDisplay | None = None,
    allow_estimator_change: bool = False,
    lease_grace_s: float = DEFAULT_GRACE_S,
) -> RunOutcome:
    """``tentacle resume NAME``: continue from the campaign file stored in the database.

    The stored YAML is the campaign's own record of what it is; ``--extend`` is accepted for
    symmetry with ``run --resume`` but has nothing to extend with (give the edited file to
    ``tentacle run FILE --resume --extend`` instead). Relative paths in it (the estimator's
    checkpoint) resolve against the folder the campaign file was in when it started; a
    campaign stored before that folder was recorded resolves them from the current folder.
    """
    try:
        store = Store.open(db_url, create=False, readonly=True)
    except StoreError as exc:
        raise UserInputError(str(exc)) from None
    try:
        record = store.get_campaign(name)
        if record is None:
            known = ", ".join(c.name for c in store.list_campaigns()) or "none"
            raise UserInputError(
                f"no campaign named {name!r} in {db_url} (campaigns there: {known})"
            )
        source_dir, _estimator = store.provenance(record.id)
    finally:
        store.close()
    config = config_from_stored(record.yaml_text, f"{name} (stored in {db_url})")
    if source_dir is not None:
        # The file itself may have changed or gone: only its folder is used (for paths).
        config._source = Path(source_dir) / f"{name}.stored.yaml"
    return run_campaign(
        config,
        record.yaml_text,
        resume=True,
        extend=extend,
        db_url=db_url,
        display=display,
        where=f"{name} (stored in {db_url})",
        allow_estimator_change=allow_estimator_change,
        lease_grace_s=lease_grace_s,
    )


__all__ = [
    "FAULT_FIELDS",
    "TRIAL_EXCEPTIONS",
    "CampaignRunner",
    "RigLoss",
    "RunOutcome",
    "SlotState",
    "TrialRefused",
    "TrialResult",
    "TrialTiming",
    "already_started",
    "build_proposer",
    "build_search_space",
    "campaign_estimator_hash",
    "check_estimator",
    "check_search_space",
    "check_trial_length",
    "classify",
    "connect_rig",
    "load_estimator",
    "log_path_for",
    "measure_trial",
    "objective_of",
    "open_campaign",
    "open_rig",
    "plan_for",
    "refusing",
    "resume_named",
    "run_campaign",
    "run_file",
    "score",
    "slot_state",
]
