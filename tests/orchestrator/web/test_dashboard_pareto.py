"""The dashboard's Pareto view of a campaign with two objectives, against a real server.

Independent truths: the trials read with Python's ``sqlite3``, their non-dominated set found
here by pairwise comparison (``tests.testing.fronts.non_dominated``), each trial's
feasibility computed here from its stored tip deflection, the dominated area of that set by
the staircase sum (``hypervolume_2d``), and ``tentacle results pareto --json``'s
hypervolume after each trial.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.testing.campaign import rows, write_campaign
from tests.testing.cli import run_tentacle
from tests.testing.dashboard import PAIR_MAX_TIP_DEG, serving, two_objective_db
from tests.testing.fronts import hypervolume_2d, non_dominated


@pytest.fixture(scope="module")
def pair_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return two_objective_db(tmp_path_factory.mktemp("pareto"))


def test_the_pareto_view_is_the_stored_trials_front(pair_db: Path) -> None:
    stored = rows(pair_db, "status = 'completed'")
    with serving(pair_db) as srv:
        doc = srv.json("/api/campaigns/pair/pareto")
        status, _, page = srv.get("/campaigns/pair")
    assert status == 200 and b'id="plot-pareto"' in page
    assert [o["metric"] for o in doc["objectives"]] == ["twi", "thrust"]
    t = doc["trials"]
    assert t["index"] == [r["idx"] for r in stored]
    # Display units: TWI has none, thrust is shown in N (its SI unit).
    assert t["values"][0] == pytest.approx([r["twi"] for r in stored])
    assert t["values"][1] == pytest.approx([r["thrust_mean_n"] for r in stored])
    feasible = [math.degrees(r["tip_deflection_rad"]) <= PAIR_MAX_TIP_DEG for r in stored]
    assert t["feasible"] == feasible
    assert 0 < sum(feasible) < len(stored)  # the constraint bites, and not everywhere
    y = np.array([[r["twi"], r["thrust_mean_n"]] for r in stored])
    on_front = np.zeros(len(stored), dtype=bool)
    keep = np.flatnonzero(feasible)
    on_front[keep[non_dominated(y[keep])]] = True
    assert t["on_front"] == on_front.tolist()
    # The hypervolume after each trial: the CLI's, and at the end the staircase area of the
    # front above the reference point.
    cli = run_tentacle("results", "pareto", "pair", "--db", str(pair_db), "--json")
    assert cli.returncode == 0, cli.stderr
    expected = json.loads(cli.stdout)["hypervolume"]
    assert doc["hypervolume"]["index"] == [h["index"] for h in expected]
    assert doc["hypervolume"]["value"] == pytest.approx([h["hypervolume"] for h in expected])
    ref = np.array(doc["reference_point"])
    assert doc["hypervolume"]["value"][-1] == pytest.approx(hypervolume_2d(y[on_front], ref))


def test_a_one_objective_campaign_has_no_pareto_view(tmp_path: Path) -> None:
    path = write_campaign(tmp_path, trials=2, cycles=3, name="one")
    assert run_tentacle("run", str(path), cwd=tmp_path).returncode == 0
    with serving(tmp_path / "r.db") as srv:
        doc = srv.json("/api/campaigns/one/pareto")
        status, _, page = srv.get("/campaigns/one")
    assert doc == {"objectives": [{"metric": "twi", "label": "TWI", "direction": "maximize"}]}
    assert status == 200 and b"plot-pareto" not in page
