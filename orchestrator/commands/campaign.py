"""``tentacle run FILE``, ``tentacle resume NAME`` and ``tentacle check FILE [--rig]``.

Exit statuses: 0 the campaign reached its budget (or a grid ran out); 1 it failed (failure
budget spent, rig gone for good); 2 bad input (file, arguments, database, a resume the file
does not allow); 75 the database stopped answering for longer than ``database_outage_s``;
130 stopped by Ctrl-C (either stage) and 143 by SIGTERM, 128 + the signal's number as shells
report it: the campaign is resumable after 75, 130 and 143.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig

FileArg = Annotated[Path, typer.Argument(help="campaign YAML file", show_default=False)]
DbOpt = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="results database: SQLAlchemy URL or file path (default: the file's)",
        metavar="URL",
    ),
]


AllowEstimatorOpt = Annotated[
    bool,
    typer.Option(
        "--allow-estimator-change",
        help="resume even though the estimator's content hash differs from the campaign's "
        "(the change is recorded)",
    ),
]
LeaseGraceOpt = Annotated[
    float,
    typer.Option(
        "--lease-grace",
        min=0.2,
        help="seconds without a heartbeat after which another process may take the "
        "campaign over (default 60)",
    ),
]


WorkerOpt = Annotated[
    str | None,
    typer.Option(
        "--worker",
        help="join the campaign as one of several workers under this name (default "
        "host:port; docs/multi-rig.md)",
        metavar="NAME",
    ),
]
RigPortOpt = Annotated[
    str | None,
    typer.Option("--rig", help="this worker's rig port (overrides rig.port)", metavar="PORT"),
]
ResumeIfStartedOpt = Annotated[
    bool,
    typer.Option(
        "--resume-if-started",
        help="start the campaign, or resume it if the database has it already (what a "
        "service runs after a reboot: tentacle service install)",
    ),
]


def _url(db: str | None) -> str | None:
    """A plain path means an SQLite file, as for ``tentacle results --db``."""
    if db is None:
        return None
    from orchestrator.commands.results_common import db_url

    return db_url(db)


def _finish(outcome: Any) -> None:
    from orchestrator.console.terminal import stderr_console

    err = stderr_console()
    counts = ", ".join(f"{n} {s}" for s, n in sorted(outcome.counts.items())) or "no trials"
    err.print(f"{outcome.campaign}: {outcome.stop_reason} ({counts})")
    if outcome.log_path is not None:
        err.print(f"log: {outcome.log_path}")
    if outcome.exit_code:
        err.print(
            outcome.restart_hint
            or f"resume with: tentacle resume {outcome.campaign}"
            + (f" --db {outcome.database}" if outcome.database else "")
        )
        raise typer.Exit(outcome.exit_code)


def _guarded(fn: Any, *args: Any, **kwargs: Any) -> Any:
    from orchestrator.campaign.interrupts import TrialAborted

    try:
        return fn(*args, **kwargs)
    except (TrialAborted, KeyboardInterrupt):
        # Ctrl-C before the campaign's handlers were installed (while starting up), or a
        # second one after the trial was closed (while shutting down): still a user stop.
        raise typer.Exit(130) from None


def run(
    file: FileArg,
    resume: Annotated[
        bool, typer.Option("--resume", help="continue the campaign of this name")
    ] = False,
    extend: Annotated[
        bool,
        typer.Option("--extend", help="with --resume: accept a larger budget in the file"),
    ] = False,
    db: DbOpt = None,
    allow_estimator_change: AllowEstimatorOpt = False,
    lease_grace: LeaseGraceOpt = 60.0,
    worker: WorkerOpt = None,
    rig: RigPortOpt = None,
    resume_if_started: ResumeIfStartedOpt = False,
) -> None:
    """Run a campaign: propose, run the trial, estimate, score, store, until the budget.

    Examples:

      tentacle run campaigns/dry-run.yaml
      tentacle run my-campaign.yaml --db sqlite:///tank.db
      tentacle run my-campaign.yaml --resume --extend   (after raising budget.max_trials)

    Ctrl-C once finishes the trial in progress and stops; twice aborts it and parks the servo.
    Exit statuses: 0 budget reached; 1 the run failed; 2 bad input; 75 the database stopped
    answering, 130 Ctrl-C, 143 SIGTERM (resumable).
    """
    from orchestrator.campaign.runner import run_file
    from orchestrator.errors import UserInputError
    from orchestrator.plain_text import check_name

    # Before anything is opened or stored: the names are echoed in logs, panels, the dashboard.
    for option, value in (("--worker", worker), ("--rig", rig)):
        if value is not None:
            check_name(value, option)
    if resume_if_started:
        if resume:
            raise UserInputError("--resume-if-started already resumes: give one of the two")
        from orchestrator.campaign.runner import already_started

        resume = already_started(file, _url(db))
        extend = extend and resume
    if extend and not resume:
        raise UserInputError("--extend only applies with --resume (to continue a campaign)")
    from orchestrator.campaign.worker import run_worker_file, worker_mode

    if worker_mode(file, worker, rig):
        if resume or extend or allow_estimator_change:
            raise UserInputError(
                "--resume, --extend and --allow-estimator-change are for a single-rig run; "
                "a worker joins its campaign as it is (docs/multi-rig.md)"
            )
        outcome = _guarded(
            run_worker_file, file, worker=worker, rig_port=rig, db_url=_url(db), grace_s=lease_grace
        )
        _finish(outcome)
        return
    outcome = _guarded(
        run_file,
        file,
        resume=resume,
        extend=extend,
        db_url=_url(db),
        allow_estimator_change=allow_estimator_change,
        lease_grace_s=lease_grace,
    )
    _finish(outcome)


def resume(
    name: Annotated[str, typer.Argument(help="campaign name", show_default=False)],
    db: Annotated[
        str,
        typer.Option("--db", help="results database: SQLAlchemy URL or file path", metavar="URL"),
    ] = "results.db",
    extend: Annotated[
        bool, typer.Option("--extend", help="accepted for symmetry; see docs/campaigns.md")
    ] = False,
    allow_estimator_change: AllowEstimatorOpt = False,
    lease_grace: LeaseGraceOpt = 60.0,
) -> None:
    """Continue an interrupted campaign from the database (after a crash, kill or Ctrl-C).

    Examples:

      tentacle resume dry-run
      tentacle resume ds-tank-2026-12-12 --db sqlite:///tank.db

    Exit statuses: 0 budget reached; 1 the run failed; 2 bad input (no such campaign or
    database); 75 the database stopped answering, 130 Ctrl-C, 143 SIGTERM (resumable).
    """
    from orchestrator.campaign.runner import resume_named

    outcome = _guarded(
        resume_named,
        name,
        db_url=_url(db) or "sqlite:///results.db",
        extend=extend,
        allow_estimator_change=allow_estimator_change,
        lease_grace_s=lease_grace,
    )
    _finish(outcome)


def check(
    file: FileArg,
    rig: Annotated[
        bool, typer.Option("--rig", help="also talk to the rig: identify, tare, a short stream")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="one JSON document on stdout")] = False,
) -> None:
    """Validate a campaign file (and with --rig, the rig) without running a trial.

    Examples:

      tentacle check campaigns/dragonskin.yaml
      tentacle check my-campaign.yaml --rig --json

    Exit statuses: 0 valid; 1 the rig check failed; 2 the file is not valid (with --json,
    the errors are in the JSON document on stdout).
    """
    from orchestrator.errors import RunFailed, UserInputError

    try:
        _check(file, rig, as_json)
    except (UserInputError, RunFailed) as exc:
        if as_json:  # the one JSON document promised, saying what is wrong; stderr says it too
            print(json.dumps(_refusal(file, exc)))
        raise


def _refusal(file: Path, exc: Exception) -> dict[str, Any]:
    """``check --json`` when the file or the rig is refused: the errors, one per line."""
    from orchestrator.errors import RigCheckFailed

    errors = [line for line in str(exc).splitlines() if line.strip()]
    doc: dict[str, Any] = {"file": str(file), "valid": isinstance(exc, RigCheckFailed)}
    if isinstance(exc, RigCheckFailed):
        doc["rig"] = {"ok": False, "error": str(exc)}
    doc["errors"] = errors
    return doc


def _check(file: Path, rig: bool, as_json: bool) -> None:
    from orchestrator.campaign.runner import plan_for
    from orchestrator.config import config_hash, load_campaign

    config = load_campaign(file)
    f_lo, f_hi = config.frequency_bounds_hz
    a_lo, a_hi = config.amplitude_bounds_deg
    example = plan_for(config, 0, f_lo, a_lo)
    report: dict[str, Any] = {
        "file": str(file),
        "valid": True,
        "name": config.name,
        "config_hash": config_hash(config),
        "database": config.database,
        "port": config.rig.port,
        "simulated": config.rig.simulated,
        "objective": f"{config.objective.direction} {config.objective.metric}",
        "acquisition": _acquisition(config),
        "frequency_hz": [f_lo, f_hi],
        "amplitude_deg": [a_lo, a_hi],
        "estimator": str(config.estimator_checkpoint_path()),
        "max_trials": config.budget.max_trials,
        "trial_plan_at_lowest_setting": example.describe(),
        "trial_seconds_at_lowest_setting": example.physical_seconds,
        "speed_limit_removes_fraction": config.speed_limit_removes(),
    }
    from orchestrator.campaign.setup import check_trial_length

    estimator = _estimator_without_torch(config)
    from orchestrator.campaign.estimator_choice import check_estimator_fits

    warning = check_estimator_fits(config, estimator, str(file))
    report["warnings"] = [] if warning is None else [warning]
    check_trial_length(config, estimator, str(file))
    from orchestrator.campaign.setup import check_search_space

    check_search_space(config, str(file))
    report["estimator_hash"] = estimator.content_hash
    report["port_present"] = _port_present(config.rig.port)
    if rig:
        report["rig"] = _check_rig(config)
    if as_json:
        print(json.dumps(report))
        return
    from orchestrator.console.number_format import plain
    from orchestrator.console.terminal import stderr_console, styled

    out = stderr_console()
    out.print(styled("ok", "green", f": {file} is a valid campaign {config.name!r}"))
    for key, value in report.items():
        if key in (
            "file",
            "valid",
            "trial_plan_at_lowest_setting",
            "rig",
            "speed_limit_removes_fraction",
            "warnings",
        ):
            continue
        out.print(f"  {key}: {plain(value)}")
    out.print("  a trial (lowest setting): " + "; ".join(example.describe()))
    from orchestrator.config.space_coverage import describe

    removed = report["speed_limit_removes_fraction"]
    out.print("  " + describe(removed, config.max_speed_deg_s, config.max_speed_field))
    for warning in report["warnings"]:
        out.print(styled("  warning", "yellow", f": {warning}"))
    if report["port_present"] is False:
        out.print(
            styled(
                "  warning",
                "yellow",
                f": rig.port {config.rig.port} does not exist on this machine: `run` refuses "
                "a rig it cannot open (plug it in or fix rig.port; --rig talks to it)",
            )
        )
    if rig:
        for key, value in report["rig"].items():
            out.print(f"  rig.{key}: {value}")


def _port_present(port: str) -> bool | None:
    """Whether the rig's device exists here (None: a network URL, which only --rig can tell).

    Only a warning in ``check``: whether the rig is plugged in is not a property of the
    file, and a file may be checked on another machine than the rig's.
    """
    if port.startswith("sim://"):
        return True
    if "://" in port:
        return None
    if os.name == "nt":
        from serial.tools.list_ports import comports

        return port.upper() in {p.device.upper() for p in comports()}
    return Path(port).exists()


def _estimator_without_torch(config: Any) -> Any:
    """The frozen estimator, hash and metadata verified, its network not built.

    ``check`` must stay torch-free (fast, and usable on a host without torch); the network's
    tensors are checked against its metadata when ``run`` loads it.
    """
    from estimators.checkpoint import load_checkpoint
    from estimators.estimator import FrozenEstimator
    from orchestrator.errors import UserInputError

    try:
        return FrozenEstimator(load_checkpoint(config.estimator_checkpoint_path()))
    except (ValueError, OSError) as exc:
        raise UserInputError(f"estimator.checkpoint: {exc}") from None


def _check_rig(config: Any) -> dict[str, Any]:
    """Identify, tare and stream one second at rest (amplitude 0: the servo stays parked)."""
    from drivers.errors import CalibrationMismatchError, RigError
    from drivers.waveform import Waveform
    from orchestrator.campaign.runner import open_rig
    from orchestrator.campaign.setup import check_robot_identity, warn_calibration
    from orchestrator.errors import RigCheckFailed, UserInputError

    try:
        rig = open_rig(config)
        try:
            ident = rig.identify()
            warn_calibration(config, ident)
            check_robot_identity(config, ident, str(config.source or config.name))
            rig.tare(trial_index=0)
            rec = rig.run(
                Waveform(1.0, 0.0, 0.0, warmup_cycles=0, measured_cycles=1), trial_index=0
            )
            rig.park()
        finally:
            rig.close()
    except CalibrationMismatchError as exc:
        raise UserInputError(f"rig.calibration: {exc}") from None
    except RigError as exc:
        raise RigCheckFailed(f"rig {config.rig.port}: {type(exc).__name__}: {exc}") from None
    q = rec.quality
    return {
        "identity": (
            f"{ident.firmware} (protocol {ident.protocol_version}, {ident.adc_bits}-bit ADC, "
            f"up to {ident.max_rate_hz} Hz, channels {', '.join(ident.channels)})"
        ),
        "samples": int(rec.t_s.shape[0]),
        "frames_dropped": q.frames_dropped,
        "crc_errors": q.crc_errors,
        "valid": q.valid,
        "pressure_kpa_mean": [float(x) for x in rec.pressure_kpa.mean(axis=0)],
        "thrust_n_std": float(rec.thrust_n.std()),
    }


def register(app: typer.Typer) -> None:
    app.command("run")(run)
    app.command("resume")(resume)
    app.command("check")(check)


def _acquisition(config: CampaignConfig) -> str:
    """The acquisition a campaign proposes with: a search over the wave's is log_ei."""
    return "log_ei" if config.search_space.searches_wave else config.optimiser.acquisition
