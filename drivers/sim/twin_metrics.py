"""The twin's true metrics: every candidate definition of TWI and tip deflection, taken on
the chain's true state (drivers/sim/twin.py), and the project's definition picked from them.

The truth of a trial is scored exactly as the estimate is (estimators.metrics), once on the
body itself and once on the affine fit a camera pipeline would make, in the lab and the root
frame, so a study can ask which definition the paper's numbers follow.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from drivers.sim import physics

if TYPE_CHECKING:
    from estimators.shape import Frame

METRIC_RATE_HZ = 200.0  # truth metrics are taken on the state decimated to about this rate
FRAMES: tuple[Frame, ...] = ("lab", "root")
SHAPE_SOURCES = ("body", "affine")
FIELDS = ("displacement", "angle", "curvature")  # estimators.types.METRIC_FIELDS


def twi_key(field: str, frame: str, source: str) -> str:
    """The ``truth.extra`` key of a TWI candidate: ``twi_<frame>_<source>`` for the
    displacement (the keys before other fields existed), ``twi_angle_<frame>_<source>``,
    and ``twi_curvature_<source>`` in every frame (a rigid rotation bends nothing)."""
    if field == "displacement":
        return f"twi_{frame}_{source}"
    if field == "curvature":
        return f"twi_curvature_{source}"
    return f"twi_{field}_{frame}_{source}"


def candidate_metrics(
    lengths: NDArray[np.float64],
    length: float,
    t: NDArray[np.float64],
    servo: NDArray[np.float64],
    phi: NDArray[np.float64],
    thrust: NDArray[np.float64],
    start_s: float,
    stop_s: float,
    frequency_hz: float | None = None,
) -> dict[str, float]:
    """Every candidate metric definition over [start_s, stop_s): lab/root x body/affine.

    TWI of every field (``twi_key``: the displacement ``twi_<frame>_<source>``, the
    tangent angle ``twi_angle_<frame>_<source>``, the curvature ``twi_curvature_<source>``)
    and ``tip_deflection_<frame>_<source>`` (rad), plus ``thrust_mean`` and
    ``thrust_std`` (N) and ``servo_amplitude_rad`` (half range).
    With the wave's ``frequency_hz`` (the window then holds whole cycles of it) the tip
    deflection is taken on the average cycle, as ``estimators.metrics`` scores a trial.

    ``lengths`` are the chain's link lengths and ``length`` the body's (m).
    """
    from estimators.fields import curvature, tangent_angle
    from estimators.metrics import (
        CycleWindow,
        cycle_average,
        tip_deflection,
    )
    from estimators.shape import fit_affine, lateral_displacement

    fs = 1.0 / (t[1] - t[0])
    step = max(1, round(fs / METRIC_RATE_HZ))
    sel = np.flatnonzero((t >= start_s - 1e-9) & (t < stop_s - 1e-9))
    if sel.size < 4:
        raise ValueError("the metric window holds fewer than 4 samples")
    idx = sel[::step]
    rel = phi[idx] - servo[idx, None]
    pts_root = physics.centerline(lengths, rel)[:, 1:, :]
    q = fit_affine(pts_root, length)
    cycles = None
    if frequency_hz is not None:
        n_cycles = round((stop_s - start_s) * frequency_hz)
        cycles = CycleWindow(start_s, start_s + n_cycles / frequency_hz, n_cycles)
    out: dict[str, float] = {}
    for frame in FRAMES:
        base = servo[idx] if frame == "lab" else np.zeros(idx.size)
        body = physics.centerline(lengths, rel + base[:, None])[:, 1:, 0]
        affine = lateral_displacement(q, length, "affine", 50, frame, base)[:, 1:]
        for source, disp in (("body", body), ("affine", affine)):
            out[twi_key("displacement", frame, source)] = _twi_or_zero(disp, length)
            tip = disp[:, -1]
            if cycles is not None and frequency_hz is not None:
                tip = cycle_average(t[idx], tip, frequency_hz, cycles)
            out[f"tip_deflection_{frame}_{source}"] = float(tip_deflection(tip, length))
        # The body's tangent angle: each link's angle, along the arc (links are equal).
        angles = {
            "body": rel + base[:, None],
            "affine": tangent_angle(q, length, "affine", 50, frame, base),
        }
        for source, alpha in angles.items():
            out[twi_key("angle", frame, source)] = _twi_or_zero(alpha, 1.0)
    bends = {"body": _body_curvature(servo[idx], phi[idx]), "affine": curvature(q, length)}
    for source, kappa in bends.items():
        out[twi_key("curvature", "lab", source)] = _twi_or_zero(kappa, 1.0)
    out["thrust_mean"] = float(np.mean(thrust[sel]))
    out["thrust_std"] = float(np.std(thrust[sel]))
    out["servo_amplitude_rad"] = float(0.5 * np.ptp(servo[sel]))
    return out


def _twi_or_zero(values: NDArray[np.float64], scale: float) -> float:
    """TWI of a field; 0 for a body at rest (the tare's zero-amplitude wave has no wave)."""
    from estimators.metrics import traveling_wave_index

    still = float(np.ptp(values, axis=0).max()) < 1e-9 * scale
    return 0.0 if still else float(traveling_wave_index(values))


def _body_curvature(servo: NDArray[np.float64], phi: NDArray[np.float64]) -> NDArray[np.float64]:
    """The chain's curvature (rad per body length) at its joints: each joint's bending angle
    over the joints' spacing (1/n of the body; the clamp joint's over the half link)."""
    theta = np.diff(np.concatenate([servo[:, None], phi], axis=1), axis=1)
    spacing = np.full(theta.shape[1], 1.0 / theta.shape[1])
    spacing[0] *= 0.5
    return theta / spacing


def project_metrics(cand: dict[str, float]) -> dict[str, float]:
    """``twi``, ``tip_deflection``, ``thrust_mean`` under the project's metric definition
    (estimators.metrics' defaults: TWI field and frame, tip frame, shape source), picked from the
    candidates, so the twin's truth is scored exactly as the estimate is."""
    from estimators.metrics import (
        DEFAULT_FIELD,
        DEFAULT_FRAME,
        DEFAULT_SHAPE_SOURCE,
        DEFAULT_TIP_FRAME,
    )

    return {
        "twi": cand[twi_key(DEFAULT_FIELD, DEFAULT_FRAME, DEFAULT_SHAPE_SOURCE)],
        "tip_deflection": cand[f"tip_deflection_{DEFAULT_TIP_FRAME}_{DEFAULT_SHAPE_SOURCE}"],
        "thrust_mean": cand["thrust_mean"],
    }
