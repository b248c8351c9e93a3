"""A worker: one rig's process on a campaign that several rigs run at once (docs/multi-rig.md).

``tentacle run FILE --worker NAME [--rig PORT] [--db URL]``, the same command on each rig's
computer. The first worker creates the campaign; the others join it. Each loop turn claims a
trial atomically (store/claims.py: the proposal sees what the other rigs are running), runs
it on this worker's rig in the single-rig runner's own loop (loop.CampaignRunner with the
trial source trial_sources.Claimed), and closes it under the trial's lease (fenced: a worker
that lost the lease writes nothing). A heartbeat thread renews the worker's row and the
trial's lease; a worker that dies loses them after the grace period (at once on the same
host: its pid is gone) and another worker settles its trial as interrupted and re-runs the
slot. A restarted worker joins again under its name.

Without ``--worker`` (and ``budget.max_concurrent: 1``) ``tentacle run`` is the single-rig
runner, unchanged, with its exact resume.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

from orchestrator import alerts
from orchestrator.campaign.estimator_choice import estimator_for_resume
from orchestrator.campaign.interrupts import InterruptGuard
from orchestrator.campaign.loop import CampaignRunner, RunOutcome
from orchestrator.campaign.setup import (
    attach_log,
    check_before_start,
    connect_rig,
    load_estimator,
    log_path_for,
    open_store_after_rig,
)
from orchestrator.campaign.trial_sources import Claimed
from orchestrator.config import CampaignConfig, compare_configs, config_from_stored, config_hash
from orchestrator.console.display import CampaignDisplay
from orchestrator.errors import UserInputError
from orchestrator.store.claims import WorkerInfo
from orchestrator.store.coordination import Beat, Coordinator
from orchestrator.store.leases import LeaseHeld
from orchestrator.store.liveness import this_host
from orchestrator.store.outage import give_up_when, resumable
from orchestrator.store.store import CampaignExists, CampaignRecord, Store

log = logging.getLogger("tentacle.campaign")

# Fields each worker may set for its own rig: the port (--rig, or its own override's port).
# Everything else, the rigs section included, is the campaign's: the same file everywhere.
PER_RIG = ("rig.port",)


def default_name(port: str) -> str:
    return f"{this_host()}:{port}"


def with_port(config: CampaignConfig, port: str | None) -> CampaignConfig:
    """The campaign with this worker's rig port (``--rig`` overrides the file's)."""
    if port is None:
        return config
    rig = config.rig.model_copy(update={"port": port})
    out = config.model_copy(update={"rig": rig})
    out._source = config.source
    return out


def join_campaign(
    store: Store, config: CampaignConfig, yaml_text: str, where: str, worker: str | None = None
) -> CampaignRecord:
    """The campaign of this name: created by the first worker, the same for the others.

    ``config`` is the campaign file's (with ``--rig``), not the worker's overridden one.
    """
    from orchestrator import __version__

    for _ in range(2):
        record = store.get_campaign(config.name)
        if record is not None:
            break
        source = config.source.resolve().parent if config.source is not None else None
        try:
            return store.create_campaign(
                config.name,
                yaml_text,
                config_hash(config),
                __version__,
                source_dir=None if source is None else str(source),
            )
        except CampaignExists:
            continue  # another worker created it this moment: join that one
    assert record is not None
    stored = config_from_stored(record.yaml_text, f"{config.name} (stored)")
    diff = compare_configs(stored, config)
    own = (*PER_RIG, f"rigs.overrides.{worker}.port") if worker is not None else PER_RIG
    differs = [p for p in diff.allowed + diff.refused if p not in own]
    if differs:
        raise UserInputError(
            f"{where}: campaign {config.name!r} was started from another file: "
            f"{', '.join(differs)} differ; every worker must run the same campaign file "
            "(only the rig port may differ, with --rig)"
        )
    return record


def rig_info(
    rig: Any, config: CampaignConfig, name: str, estimator_hash: str, grace_s: float
) -> WorkerInfo:
    identity = getattr(rig, "identity", None)
    calibration = config.rig.calibration.model_dump(mode="json")
    return WorkerInfo(
        name=name,
        rig=config.rig.port,
        rig_identity=None if identity is None else _identity_text(identity),
        calibration=calibration,
        estimator_hash=estimator_hash,
        grace_seconds=grace_s,
    )


def _identity_text(identity: Any) -> str:
    if dataclasses.is_dataclass(identity) and not isinstance(identity, type):
        fields = dataclasses.asdict(identity)
        return ", ".join(f"{k}={v}" for k, v in fields.items())
    return str(identity)


def run_worker(
    config: CampaignConfig,
    yaml_text: str,
    *,
    worker: str | None,
    rig_port: str | None = None,
    db_url: str | None = None,
    display: CampaignDisplay | None = None,
    grace_s: float = 60.0,
) -> RunOutcome:
    """Join (or start) the campaign as one worker and run trials until it is done.

    The worker runs with its own ``rigs.overrides`` entry applied
    (orchestrator/campaign/worker_rig.py);
    the campaign it creates or joins is the file's.
    """
    from orchestrator.campaign.worker_rig import worker_config

    campaign_file = with_port(config, rig_port)
    url = db_url or config.database
    where = str(config.source) if config.source else config.name
    name = worker or default_name(campaign_file.rig.port)
    config = worker_config(config, name, rig_port)
    # A campaign begun before the default estimator followed the material keeps its own.
    config = estimator_for_resume(config, url)
    estimator = _worker_estimator(config, name, where)
    check_before_start(config, estimator, where)
    rig = connect_rig(config, where)  # an exclusive open: a port another worker has is refused
    store = open_store_after_rig(config, url, rig, where)
    beat: Beat | None = None
    handler: logging.Handler | None = None
    coordinator: Coordinator | None = None
    try:
        record = join_campaign(store, campaign_file, yaml_text, where, name)
        info = rig_info(rig, config, name, estimator.content_hash, grace_s)
        coordinator = Coordinator(store, record.id, info)
        try:
            coordinator.join()
        except LeaseHeld as exc:
            raise UserInputError(f"{where}: campaign {config.name!r}: {exc}") from None
        beat = Beat(coordinator).start()
        path = log_path_for(url, config.name)
        handler = attach_log(path)
        own = " with its own rigs.overrides entry" if name in config.rigs.overrides else ""
        log.info("%s: worker %s joined (rig %s)%s", config.name, name, config.rig.port, own)
        display = display or CampaignDisplay()
        display.after_stop = (
            "then this worker stops (the others go on; start it again to rejoin)",
            "the next claim of any worker re-runs it",
        )
        notice = getattr(display, "stop_requested", None)
        with InterruptGuard(on_first=notice) as guard, display:
            give_up_when(lambda: guard.stop_requested)  # a stop waits on no database lock
            source = Claimed(coordinator)
            runner = CampaignRunner(
                config,
                store,
                record,
                guard=guard,
                display=display,
                estimator=estimator,
                source=source,
            )
            runner.rig = rig
            try:
                with resumable(where, config.database_outage_s, source.rejoin_command(runner)):
                    outcome = runner.run()
            except LeaseHeld as exc:
                raise UserInputError(f"{where}: campaign {config.name!r}: {exc}") from None
        outcome.log_path = Path(path)
        outcome.database = url
        return outcome
    finally:
        rig.close()
        _leave(store, beat, coordinator, handler, config)


def _leave(
    store: Store,
    beat: Beat | None,
    coordinator: Coordinator | None,
    handler: Any,
    config: CampaignConfig,
) -> None:
    """A worker's way out, whatever stopped it: heartbeat, membership, alerts, log, database."""
    if beat is not None:
        beat.stop()
    if coordinator is not None:
        try:
            coordinator.leave()
        except Exception as exc:
            log.warning("leaving the campaign failed (the worker expires by itself): %s", exc)
    alerts.drain_at_exit(config.alerts)  # bounded, after the worker left the campaign
    give_up_when(None)
    if handler is not None:
        log.removeHandler(handler)
        handler.close()
    store.close()


def _worker_estimator(config: CampaignConfig, name: str, where: str) -> Any:
    """The estimator this worker scores with; an override's bad checkpoint is named as such."""
    from orchestrator.campaign.worker_rig import override_path

    try:
        return load_estimator(config)
    except UserInputError as exc:
        path = override_path(config, name, "estimator")
        if path is None:
            raise
        raise UserInputError(f"{where}: {path}: {exc}") from None


def worker_mode(path: str | Path, worker: str | None, rig_port: str | None) -> bool:
    """Whether ``tentacle run`` runs as a worker: ``--worker``/``--rig`` given, or a file
    that lets several trials run at once (``budget.max_concurrent`` > 1) or whose rigs
    differ (``rigs.differ``: every trial must name its rig)."""
    if worker is not None or rig_port is not None:
        return True
    from orchestrator.config import load_campaign

    config = load_campaign(path)
    return config.budget.max_concurrent > 1 or config.rigs.differ


def run_worker_file(
    path: str | Path,
    *,
    worker: str | None,
    rig_port: str | None = None,
    db_url: str | None = None,
    grace_s: float = 60.0,
) -> RunOutcome:
    """``tentacle run FILE --worker NAME``: validate the file completely, then work."""
    from orchestrator.config import load_campaign

    config = load_campaign(path)
    text = Path(path).read_text(encoding="utf-8")
    return run_worker(
        config, text, worker=worker, rig_port=rig_port, db_url=db_url, grace_s=grace_s
    )
