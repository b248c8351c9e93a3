"""Rules that tie several fields of a campaign file together (range forms, limits, grids).

Each rule returns ``(field path, message)`` pairs; ``cross_checks`` runs them in the order a
reader meets the fields, so the messages come out in that order.
"""

from __future__ import annotations

from drivers.limits import speed_within_limit
from estimators.shipped import default_for_material, shipped_names
from orchestrator.config.campaign import CampaignConfig
from orchestrator.config.outcomes import outcome_checks
from orchestrator.config.robot_checks import robot_checks
from orchestrator.config.wave_checks import wave_checks

Problem = tuple[tuple[str | int, ...], str]


def cross_checks(config: CampaignConfig) -> list[Problem]:
    """Rules that tie several fields together (range forms, limits, grid settings)."""
    ss = config.search_space
    errors: list[Problem] = []
    for name, axis in (("frequency", ss.frequency), ("amplitude_deg", ss.amplitude_deg)):
        errors += [(("search_space", name, *p), m) for p, m in axis.form_errors()]
    if errors:  # the bounds below are meaningless for a malformed range
        return errors
    return [
        *_space_within_limits(config),
        *_abandoned_regions(config),
        *_simulated_rate(config),
        *_offset(config),
        *_tentacle(config),
        *_grid(config),
        *_budget(config),
        *_prior(config),
        *wave_checks(config),
        *robot_checks(config),
        *outcome_checks(
            config.objectives,
            config.constraints,
            "objective" in config.model_fields_set,
            config.optimiser.acquisition,
            "acquisition" in config.optimiser.model_fields_set,
        ),
    ]


def _space_within_limits(config: CampaignConfig) -> list[Problem]:
    ss, limits = config.search_space, config.rig.limits
    errors: list[Problem] = []
    f_lo, f_hi = config.frequency_bounds_hz
    if f_hi > limits.max_frequency_hz:
        key = "values" if ss.frequency.values is not None else "max"
        errors.append(
            (
                ("search_space", "frequency", key),
                f"reaches {f_hi:g} Hz, above rig.limits.max_frequency_hz = "
                f"{limits.max_frequency_hz:g} Hz",
            )
        )
    a_lo, a_hi = config.amplitude_bounds_deg
    if a_hi > limits.max_amplitude_deg:
        key = "values" if ss.amplitude_deg.values is not None else "max"
        errors.append(
            (
                ("search_space", "amplitude_deg", key),
                f"reaches {a_hi:g} deg, above rig.limits.max_amplitude_deg = "
                f"{limits.max_amplitude_deg:g} deg",
            )
        )
    # The slowest, smallest corner must be playable, or nothing in the space is (under the
    # robot servos' limit when that is the lower one).
    max_speed, field = config.max_speed_deg_s, config.max_speed_field
    if 4.0 * a_lo * f_lo > max_speed:
        errors.append(
            (
                ("search_space",),
                f"even the slowest setting ({f_lo:g} Hz, {a_lo:g} deg) needs "
                f"{4 * a_lo * f_lo:g} deg/s, above {field}",
            )
        )
    elif config.speed_limit_removes() >= 1.0 - 1e-12:
        # Only the corner itself is on the limit: a space of zero area.
        errors.append(
            (
                tuple(field.split(".")),
                f"{max_speed:g} deg/s leaves none of the search space: only "
                f"the slowest corner ({f_lo:g} Hz, {a_lo:g} deg) is at the limit",
            )
        )
    return errors


def _abandoned_regions(config: CampaignConfig) -> list[Problem]:
    errors: list[Problem] = []
    for i, region in enumerate(config.search_space.abandoned):
        for name, bounds in (
            ("frequency", region.frequency),
            ("amplitude_deg", region.amplitude_deg),
        ):
            if bounds.min is not None and bounds.max is not None and bounds.min > bounds.max:
                errors.append(
                    (
                        ("search_space", "abandoned", i, name, "max"),
                        f"expected max >= min, got min={bounds.min:g} and max={bounds.max:g}",
                    )
                )
    return errors


def _simulated_rate(config: CampaignConfig) -> list[Problem]:
    if not config.rig.simulated:
        return []
    from drivers.sim.firmware import MAX_RATE_HZ

    if config.rig.sample_rate_hz <= MAX_RATE_HZ:
        return []
    return [
        (
            ("rig", "sample_rate_hz"),
            f"{config.rig.sample_rate_hz:g} Hz is above the simulated rig's maximum "
            f"of {MAX_RATE_HZ} Hz",
        )
    ]


def _offset(config: CampaignConfig) -> list[Problem]:
    limits = config.rig.limits
    errors: list[Problem] = []
    if limits.min_offset_deg > limits.max_offset_deg:
        errors.append((("rig", "limits", "max_offset_deg"), "expected max_offset_deg >= min"))
    off = config.protocol.offset_deg
    if not limits.min_offset_deg <= off <= limits.max_offset_deg:
        errors.append(
            (
                ("protocol", "offset_deg"),
                f"{off:g} deg lies outside rig.limits offset range "
                f"[{limits.min_offset_deg:g}, {limits.max_offset_deg:g}] deg",
            )
        )
    _, a_hi = config.amplitude_bounds_deg
    if off + a_hi > 90 or off - a_hi < -90:
        errors.append((("protocol", "offset_deg"), "offset plus amplitude exceeds +-90 deg"))
    return errors


def _tentacle(config: CampaignConfig) -> list[Problem]:
    errors: list[Problem] = []
    material = config.tentacle.material
    if material == "other" and config.tentacle.f0_hz is None:
        errors.append((("tentacle", "f0_hz"), "required when material is 'other'"))
    if config.estimator.checkpoint is None and default_for_material(material) is None:
        errors.append(
            (
                ("estimator", "checkpoint"),
                f"required when tentacle.material is {material!r}: no shipped estimator is "
                f"trained on it (shipped: {', '.join(shipped_names())}); train one "
                "(docs/estimator.md)",
            )
        )
    return errors


def _grid(config: CampaignConfig) -> list[Problem]:
    opt, limits = config.optimiser, config.rig.limits
    errors: list[Problem] = []
    if opt.acquisition == "grid":
        if opt.grid is None and opt.sweep is None:
            errors.append(
                (("optimiser", "acquisition"), "acquisition 'grid' needs optimiser.grid or .sweep")
            )
        if opt.grid is not None and opt.sweep is not None:
            errors.append((("optimiser", "sweep"), "give either grid or sweep, not both"))
    elif opt.grid is not None or opt.sweep is not None:
        key = "grid" if opt.grid is not None else "sweep"
        errors.append(
            (("optimiser", key), f"only used with acquisition 'grid', not {opt.acquisition!r}")
        )
    for i, (f, a) in enumerate(opt.grid_points()):
        f_hz = config.frequency_to_hz(f)
        if f_hz > limits.max_frequency_hz or a > limits.max_amplitude_deg:
            where: tuple[str | int, ...] = (
                ("optimiser", "grid", i) if opt.grid is not None else ("optimiser", "sweep")
            )
            errors.append((where, f"setting ({f_hz:g} Hz, {a:g} deg) is outside rig.limits"))
            break
        if not bool(speed_within_limit(f_hz, a, config.max_speed_deg_s)):
            where = ("optimiser", "grid", i) if opt.grid is not None else ("optimiser", "sweep")
            errors.append((where, _over_speed(config, f_hz, a)))
            break
    if opt.sweep is not None and opt.sweep.frequency_stop < opt.sweep.frequency_start:
        errors.append((("optimiser", "sweep", "frequency_stop"), "expected stop >= start"))
    return errors


def _over_speed(config: CampaignConfig, f_hz: float, a_deg: float) -> str:
    """Why the rig's guard refuses a listed setting on speed."""
    speed, limit = 4.0 * a_deg * f_hz, config.max_speed_deg_s
    on_limit = (
        " (on the limit: the wire's float32 rounding lifts it over)" if speed <= limit else ""
    )
    return (
        f"setting ({f_hz:g} Hz, {a_deg:g} deg) needs 4*A*f = {speed:g} deg/s, above "
        f"{config.max_speed_field} = {limit:g} deg/s{on_limit}: the rig's guard refuses it"
    )


def _budget(config: CampaignConfig) -> list[Problem]:
    b = config.budget
    if b.max_trials is None and b.max_hours is None and b.stop_at is None:
        return [(("budget",), "give at least one of max_trials, max_hours, stop_at")]
    return []


def _prior(config: CampaignConfig) -> list[Problem]:
    """A twin prior needs a model acquisition and one model for all rigs."""
    if config.optimiser.prior is None:
        return []
    if config.optimiser.acquisition in ("random", "grid"):
        return [
            (
                ("optimiser", "prior"),
                f"a twin prior needs a model acquisition, not {config.optimiser.acquisition!r}",
            )
        ]
    if config.rigs.differ:
        return [(("optimiser", "prior"), "a twin prior cannot be combined with rigs.differ")]
    if config.objectives or config.constraints:  # the outcome proposer has no second task
        return [
            (
                ("optimiser", "prior"),
                "a twin prior works with one objective, not with objectives: or constraints:",
            )
        ]
    return []
