"""``fit_twin`` on a hidden rig: a Dragon Skin twin whose stiffness, drag and servo lag are
perturbed by known factors the fit never sees. The truth is the hidden twin's parameters
and its own noise-free metrics (``Twin.true_metrics``) at settings the fit was not given.

Tolerances (docs/twin-calibration.md, "Fitting the twin to a rig"): each identifiable
parameter within 5 % of the hidden value; held-out TWI within 0.01, tip deflection and mean
thrust within 3 % and 5 % of the hidden twin's.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from drivers.sim.presets import PRESETS
from drivers.sim.twin import Twin
from drivers.sim.twin_fit import FitResult, fit_twin
from drivers.waveform import Waveform
from tests.testing.recordings import rig_recording

BASE = PRESETS["dragonskin"]
# Stiffer (f0 x1.2), less drag (x0.75), a servo 30 % slower to follow (lag = 1 / gain).
HIDDEN = replace(
    BASE,
    f0_hz=BASE.f0_hz * 1.2,
    drag_coefficient=BASE.drag_coefficient * 0.75,
    servo_gain_per_s=BASE.servo_gain_per_s / 1.3,
)
RECORDED = [(1.0, 0.35), (2.0, 0.35), (3.0, 0.25)]  # (Hz, rad), 1 + 3 cycles each
HELD_OUT = [(1.5, 0.3), (2.5, 0.4)]
PARAMETER_TOL = 0.05
TWI_TOL = 0.01
TIP_TOL = 0.03
THRUST_TOL = 0.05


@pytest.fixture(scope="module")
def fitted() -> FitResult:
    hidden = Twin(HIDDEN, seed=5)
    waves = [Waveform(f, a, warmup_cycles=1, measured_cycles=3) for f, a in RECORDED]
    return fit_twin(BASE, [rig_recording(hidden, w, k) for k, w in enumerate(waves)])


def test_the_perturbed_parameters_are_identified_and_recovered(fitted: FitResult) -> None:
    for name in ("f0_hz", "drag_coefficient", "servo_gain_per_s"):
        assert name not in fitted.unidentifiable
        truth = getattr(HIDDEN, name)
        assert fitted.fitted[name] == pytest.approx(truth, rel=PARAMETER_TOL), name
        # The perturbation is larger than the tolerance: the fit moved, not the base.
        assert abs(getattr(BASE, name) / truth - 1) > 2 * PARAMETER_TOL
    for name in fitted.fitted:
        if name not in fitted.unidentifiable:
            assert fitted.relative_sd[name] <= 0.1
            assert getattr(fitted.params, name) == fitted.fitted[name]
    assert fitted.rms["angle"] < fitted.rms_start["angle"]
    assert fitted.rms["pressure"] < fitted.rms_start["pressure"]


def test_held_out_metrics_are_predicted(fitted: FitResult) -> None:
    hidden, model, base = Twin(HIDDEN), Twin(fitted.params), Twin(BASE)
    base_err = 0.0
    for f, a in HELD_OUT:
        truth, pred = hidden.true_metrics(f, a), model.true_metrics(f, a)
        assert pred["twi"] == pytest.approx(truth["twi"], abs=TWI_TOL)
        assert pred["tip_deflection"] == pytest.approx(truth["tip_deflection"], rel=TIP_TOL)
        assert pred["thrust_mean"] == pytest.approx(truth["thrust_mean"], rel=THRUST_TOL)
        unfitted = base.true_metrics(f, a)
        base_err = max(base_err, abs(unfitted["thrust_mean"] / truth["thrust_mean"] - 1))
    assert base_err > THRUST_TOL  # the base preset alone would not have met it


def test_a_parameter_the_fit_cannot_move_is_refused() -> None:
    with pytest.raises(ValueError, match="cannot fit 'length_m'"):
        fit_twin(
            BASE, [rig_recording(Twin(BASE), Waveform(1.0, 0.2, 0, 1), 0)], parameters=("length_m",)
        )
    with pytest.raises(ValueError, match="at least one recording"):
        fit_twin(BASE, [])
