"""An outcome constraint on the twin: the best feasible trial meets it on the twin's truth.

Independent truth: the twin's noiseless thrust and tip deflection (``Twin.true_metrics``) at
the best trial's setting, and on a 10 x 6 sweep of the space for the constrained optimum
(the largest thrust whose deflection is at most 20 deg). The campaign maximises thrust with
``tip_deflection <= 20 deg``: stated, the best feasible trial's true deflection is within
0.5 deg of the bound (the shipped estimator reads the deflection up to 0.4 deg low, so the
measured value the campaign tests can pass a true 20.4 deg), its true thrust at least 90 % of
the sweep's constrained optimum, and the trials that missed the constraint are kept and
listed as infeasible, some of them with more thrust than the best (the constraint decided).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.testing.campaign import CONSTRAINED, rows, write_campaign
from tests.testing.cli import run_tentacle
from tests.testing.fronts import twin_truth

F0_HZ = 3.2
BOUND_DEG = 20.0


@pytest.mark.slow
def test_the_best_feasible_trial_meets_its_constraint_on_the_twins_truth(tmp_path: Path) -> None:
    path = write_campaign(tmp_path, trials=20, cycles=3, name="constrained", **CONSTRAINED)
    done = run_tentacle("run", str(path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    best = run_tentacle(
        "results", "best", "constrained", "--db", f"sqlite:///{tmp_path}/r.db", "--json"
    )
    assert best.returncode == 0, best.stderr
    doc = json.loads(best.stdout)
    top = doc["best"]
    setting = (top["frequency_hz"], math.degrees(top["amplitude_rad"]))
    ((thrust, deflection),) = twin_truth("dragonskin", [setting], ("thrust_mean", "tip_deflection"))
    assert math.degrees(deflection) <= BOUND_DEG + 0.5
    sweep = [(r * F0_HZ, a) for r in np.linspace(0.3, 1.2, 10) for a in np.linspace(10, 30, 6)]
    truth = twin_truth("dragonskin", sweep, ("thrust_mean", "tip_deflection"))
    feasible = np.degrees(truth[:, 1]) <= BOUND_DEG
    optimum = float(truth[feasible, 0].max())
    assert thrust >= 0.9 * optimum, (thrust, optimum)
    # Infeasible trials are kept (completed rows) and marked; the constraint mattered.
    stored = [r for r in rows(tmp_path / "r.db") if r["status"] == "completed"]
    over = [r for r in stored if math.degrees(r["tip_deflection_rad"]) > BOUND_DEG]
    assert sorted(doc["infeasible"]) == sorted(r["idx"] for r in over)
    assert any(r["thrust_mean_n"] > top["thrust_mean_n"] for r in over)
    assert doc["constraints"] == ["tip_deflection <= 20 deg"]
