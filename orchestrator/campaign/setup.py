"""Campaign set-up: the parts a run is built from, each checked before anything is stored.

The search space and the proposer (the optimiser), the rig (opened and handshaken), the
frozen estimator, the trial plan of a setting, and the log file beside the database. Each
``check_*``/``connect_*`` refuses bad input with a :class:`UserInputError` naming the
campaign file's line, so a campaign that cannot run stores nothing.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from orchestrator.campaign.plan import TrialPlan, plan_trial
from orchestrator.config import CampaignConfig
from orchestrator.config.outcomes import OUTCOME_ACQUISITIONS
from orchestrator.errors import UserInputError

if TYPE_CHECKING:
    from drivers.rig import SerialRig
    from estimators.estimator import FrozenEstimator
    from orchestrator.optimiser import Proposer, SearchSpace
    from orchestrator.optimiser.space import Dimension
    from orchestrator.optimiser.wave_proposer import WaveProposer
    from orchestrator.protocols import Estimator
    from orchestrator.store.store import Store

log = logging.getLogger("tentacle.campaign")


def build_search_space(config: CampaignConfig) -> SearchSpace:
    """The optimiser's search space (no torch); ValueError when nothing in it is feasible."""
    from orchestrator.optimiser import SearchSpace

    ss = config.search_space
    big = 1e6  # an open side of an abandoned region spans everything
    abandoned = []
    for region in ss.abandoned:
        f_lo = config.frequency_to_hz(region.frequency.min) if region.frequency.min else 0.0
        f_hi = config.frequency_to_hz(region.frequency.max) if region.frequency.max else big
        a_lo = region.amplitude_deg.min if region.amplitude_deg.min is not None else 0.0
        a_hi = region.amplitude_deg.max if region.amplitude_deg.max is not None else big
        abandoned.append({"frequency_hz": [f_lo, f_hi], "amplitude_deg": [a_lo, a_hi]})
    space = SearchSpace.from_config(
        ss.frequency.model_dump(exclude_none=True),
        ss.amplitude_deg.model_dump(exclude_none=True),
        f0_hz=config.f0_hz,
        max_speed_deg_s=config.max_speed_deg_s,
        abandoned=abandoned,
    )
    pull_f, pull_a = _pulls(config)
    return dataclasses.replace(
        space,
        frequency_hz=_pulled(space.frequency_hz, pull_f),
        amplitude_deg=_pulled(space.amplitude_deg, pull_a),
    )


def _pulls(config: CampaignConfig) -> tuple[Callable[[float], float], Callable[[float], float]]:
    """A frequency (Hz) and an amplitude (deg) on a rig limit the wire's float32 rounds past
    (4.8 Hz, 30 deg), pulled a float32 step inside it (``drivers.limits.pull_within``), so
    that the rig's guard plays a setting the file allows; any other value is unchanged."""
    from drivers.limits import pull_within

    lim = config.rig.limits
    return (
        lambda f_hz: pull_within(f_hz, lim.max_frequency_hz),
        lambda a_deg: pull_within(a_deg, lim.max_amplitude_deg, math.pi / 180),
    )


def _pulled(dim: Dimension, pull: Callable[[float], float]) -> Dimension:
    from orchestrator.optimiser.space import Choice, Range

    if isinstance(dim, Choice):
        return Choice(tuple(pull(v) for v in dim.values))
    return Range(pull(dim.low), pull(dim.high))


def check_search_space(config: CampaignConfig, where: str) -> None:
    """Refuse a space the optimiser could not search (all of it abandoned): nothing run."""
    try:
        space = build_search_space(config)
    except ValueError as exc:
        path = ("search_space", "abandoned") if config.search_space.abandoned else ("search_space",)
        line = line_of(config, path)
        raise UserInputError(f"{where}{line}: {'.'.join(path)}: {exc}") from None
    if config.search_space.searches_wave:
        from orchestrator.campaign.wave_setup import check_wave_space

        check_wave_space(config, where, space, line_of)
    from orchestrator.campaign.twin_prior import prior_file_problem

    problem = prior_file_problem(config)  # the twin of optimiser.prior, read (not run)
    if problem is not None:
        line = line_of(config, ("optimiser", "prior", "twin"))
        raise UserInputError(f"{where}{line}: optimiser.prior.twin: {problem}")


def check_single_rig(config: CampaignConfig, where: str) -> None:
    """Refuse ``rigs.differ`` in the single-rig runner (run and resume): with the rig an
    input of the model every trial must name its rig, which only a worker's do."""
    if config.rigs.differ:
        line = line_of(config, ("rigs", "differ"))
        raise UserInputError(
            f"{where}{line}: rigs.differ: true makes the rig an input of the model, so every "
            "trial must be run by a named worker: `tentacle run FILE --worker NAME` "
            "(docs/multi-rig.md); `tentacle resume` is the single-rig runner"
        )


def build_proposer(config: CampaignConfig) -> Proposer | WaveProposer:
    """The optimiser for this campaign (imports torch/BoTorch)."""
    from orchestrator.campaign.twin_prior import build_prior
    from orchestrator.optimiser import Proposer, Setting

    space = build_search_space(config)
    opt = config.optimiser
    grid = None
    if opt.acquisition == "grid":
        pull_f, pull_a = _pulls(config)
        grid = [Setting(pull_f(config.frequency_to_hz(f)), pull_a(a)) for f, a in opt.grid_points()]
    if config.has_outcomes or opt.acquisition in OUTCOME_ACQUISITIONS:
        return build_outcomes_proposer(config, space)
    if config.search_space.searches_wave:  # offset, shape or rise fraction searched
        from orchestrator.campaign.wave_setup import build_wave_proposer

        return build_wave_proposer(config, space)
    return Proposer(
        space,
        acquisition=opt.acquisition,
        exploration_ratio=opt.exploration_ratio,
        initial_design=opt.initial_design,
        seed=opt.seed,
        maximize=config.objective.direction == "maximize",
        grid=grid,
        ucb_beta=opt.ucb_beta,
        # Rigs that differ: the rig is a categorical input of the model (docs/multi-rig.md).
        rig_input=config.rigs.differ,
        prior=build_prior(config, space),  # None without optimiser.prior
    )


def build_outcomes_proposer(config: CampaignConfig, space: SearchSpace) -> Proposer:
    """The outcome proposer of a campaign with ``objectives:`` or ``constraints:``."""
    from orchestrator.config.outcomes import outcome_acquisition
    from orchestrator.optimiser.outcome_proposer import OutcomeProposer, OutcomeSpec

    opt = config.optimiser
    objectives = config.objectives
    spec = OutcomeSpec(
        maximize=tuple(o.direction == "maximize" for o in objectives)
        if objectives
        else (config.objective.direction == "maximize",),
        references=tuple(o.reference_si() for o in objectives) if objectives else (),
        bounds=tuple(c.bounds_si() for c in config.constraints or []),
    )
    given = "acquisition" in opt.model_fields_set
    return OutcomeProposer(
        space,
        spec,
        outcome_acquisition(objectives, opt.acquisition, given),
        initial_design=opt.initial_design,
        seed=opt.seed,
        rig_input=config.rigs.differ,
    )


def open_rig(config: CampaignConfig) -> SerialRig:
    """The rig driver from the campaign's rig section (a real or a ``sim://`` port).

    The constructor opens the port and does the handshake (identify, version, rate); the
    load cell's scale then comes from ``rig.calibration_file`` when the file has this rig's.
    """
    from drivers.rig import RigSettings, SerialRig
    from orchestrator import calibration_file

    limits = config.safety_limits()
    t = config.rig.timeouts
    settings = RigSettings(
        sample_rate_hz=round(config.rig.sample_rate_hz),
        baudrate=config.rig.baud,
        stall_timeout_s=t.read_s,
        stall_abort_s=max(4 * t.read_s, 2.0),
        reconnect_max_backoff_s=max(t.reconnect_backoff_s, 0.05),
        reconnect_budget_s=max(t.reconnect_attempts * t.reconnect_backoff_s, 0.1),
        max_dropped_fraction=config.rig.recording.max_dropped_fraction,
        max_gap_s=config.rig.recording.max_gap_s,
    )
    rig = SerialRig(
        config.rig.port,
        calibration=config.rig.calibration.to_rig_calibration(),
        limits=limits,
        settings=settings,
        length_m=config.length_m,
        adc_bits_from_device=config.rig.calibration.pressure.adc_bits is None,
    )
    try:
        scale, _notes = calibration_file.for_campaign(config, rig.identity)
    except ValueError as exc:
        rig.close()
        raise UserInputError(f"rig.calibration_file: {exc}") from None
    if scale is not None:
        rig.use_load_scale(scale)
    return rig


def connect_rig(config: CampaignConfig, where: str) -> SerialRig:
    """Open the rig before anything is stored: a rig that cannot be opened is bad input.

    A wrong port, a device that does not answer, or another firmware would fail every
    trial; refusing the campaign here (exit 2) stores nothing, so fixing the port and
    running again starts it cleanly.
    """
    from drivers.errors import CalibrationMismatchError, RigError

    try:
        rig = open_rig(config)
        warn_calibration(config, rig.identity)
    except CalibrationMismatchError as exc:
        line = line_of(config, ("rig", "calibration"))
        raise UserInputError(f"{where}{line}: rig.calibration: {exc}") from None
    except RigError as exc:
        line = line_of(config, ("rig", "port"))
        raise UserInputError(
            f"{where}{line}: rig.port: cannot open the rig at {config.rig.port!r}: {exc} "
            "(check the cable and the port name; `tentacle check FILE --rig` tests it)"
        ) from None
    try:
        check_robot_identity(config, rig.identity, where)
    except UserInputError:
        rig.close()
        raise
    return rig


def check_robot_identity(config: CampaignConfig, identity: object, where: str) -> None:
    """Refuse (exit 2) a rig whose IDENTIFY disagrees with the file's robot: section."""
    from orchestrator.config.robot_checks import identity_problem

    problem = identity_problem(config, identity)
    if problem is not None:
        line = line_of(config, ("robot",) if config.robot is not None else ("rig", "port"))
        raise UserInputError(f"{where}{line}: {problem}")


def warn_calibration(config: CampaignConfig, identity: object) -> None:
    """``warning:`` lines for a calibration file that is old or belongs to another rig."""
    from orchestrator import calibration_file
    from orchestrator.console.terminal import warning

    try:
        _scale, notes = calibration_file.for_campaign(config, identity)
    except ValueError:
        return  # open_rig refused it already
    for note in notes:
        warning(f"rig.calibration_file: {note}")


def check_before_start(config: CampaignConfig, estimator: Estimator, where: str) -> str | None:
    """Refuse what the estimator and the space make unrunnable, before the rig or the database.

    Returns the estimator's warning (another material, allowed by the file), already printed
    on the terminal; None when there is none.
    """
    from orchestrator.campaign.estimator_choice import check_estimator_fits
    from orchestrator.console.terminal import stderr_console, styled

    warning = check_estimator_fits(config, estimator, where)
    if warning is not None:
        stderr_console().print(styled("warning", "yellow", f": {where}: {warning}"))
    check_trial_length(config, estimator, where)
    check_search_space(config, where)
    return warning


def open_store_after_rig(
    config: CampaignConfig, url: str, rig: SerialRig, where: str, *, create: bool = True
) -> Store:
    """The results database, opened once the rig is; one that cannot be opened is bad input.

    The rig is closed before the refusal, so nothing is left open by a wrong database URL.
    """
    from orchestrator.store.store import Store, StoreError

    try:
        store = Store.open(url, create=create)
    except StoreError as exc:
        rig.close()
        raise UserInputError(f"{where}: {exc}") from None
    store.outage_s = config.database_outage_s
    return store


def load_estimator(config: CampaignConfig) -> FrozenEstimator:
    from estimators.estimator import FrozenEstimator

    try:
        return FrozenEstimator.load(config.estimator_checkpoint_path())
    except (ValueError, OSError) as exc:
        raise UserInputError(f"estimator.checkpoint: {exc}") from None


def check_trial_length(config: CampaignConfig, estimator: Estimator, where: str) -> None:
    """Refuse a protocol whose shortest trial is too short for the estimator (nothing run).

    The shortest trial is at the highest frequency: (warm-up + measured cycles) / f_max.
    """
    p = config.protocol
    f_max = config.frequency_bounds_hz[1]
    shortest_s = (p.warmup_cycles + p.measured_cycles) / f_max
    needed_s = estimator.min_steps / estimator.sample_rate_hz
    if shortest_s < needed_s:
        line = line_of(config, ("protocol", "measured_cycles"))
        raise UserInputError(
            f"{where}{line}: protocol.measured_cycles: {p.warmup_cycles} + {p.measured_cycles} "
            "cycles "
            f"at the highest frequency, {f_max:.4g} Hz, last {shortest_s:.3g} s, but the "
            f"estimator needs recordings of at least {needed_s:.3g} s: add cycles or lower "
            "search_space.frequency.max"
        )


def line_of(config: CampaignConfig, path: tuple[str, ...]) -> str:
    """``:LINE`` of a field in the campaign's file, or "" when there is no file to point at."""
    from orchestrator.config import marks_of

    if config.source is None or not config.source.is_file():
        return ""
    line = marks_of(config.source.read_text(encoding="utf-8")).line_for(path)
    return f":{line}" if line else ""


def plan_for(
    config: CampaignConfig,
    index: int,
    frequency_hz: float,
    amplitude_deg: float,
    *,
    offset_deg: float | None = None,
    shape: str | None = None,
    rise_fraction: float | None = None,
) -> TrialPlan:
    """The trial plan of one setting under the campaign's protocol (the one place it is made).

    ``offset_deg``, ``shape``, ``rise_fraction``: a setting's own wave (``Setting.wave_fields``,
    a search over the wave); each left None is the protocol's (its offset, the triangle)."""
    p = config.protocol
    return plan_trial(
        index,
        frequency_hz,
        math.radians(amplitude_deg),
        offset_rad=math.radians(
            config.offset_deg_for(amplitude_deg) if offset_deg is None else offset_deg
        ),
        shape=shape or "triangle",
        rise_fraction=0.5 if rise_fraction is None else rise_fraction,
        warmup_cycles=p.warmup_cycles,
        measured_cycles=p.measured_cycles,
        tare=p.tare,
        settle_s=p.settle_s,
        rest_s=p.rest_s,
    )


def log_path_for(db_url: str, campaign: str) -> Path:
    """The log file beside the database (``results.db`` -> ``results.log``)."""
    from sqlalchemy.engine import make_url

    url = make_url(db_url)
    db = url.database if url.get_backend_name() == "sqlite" else None
    if db and db != ":memory:" and not db.startswith("file:"):
        return Path(db).with_suffix(".log")
    return Path(f"tentacle-{campaign}.log")


def attach_log(path: Path) -> logging.Handler:
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    log.propagate = False
    return handler
