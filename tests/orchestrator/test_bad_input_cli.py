"""Bad input at the command line and in the campaign file: refused with exit 2, nothing stored.

Each case is a finding of issue 14: something ``check`` passed, or a ``run`` that reported
success while storing nothing. The program is driven as a user drives it (a subprocess, the
shell's exit status) and the folder it ran in is listed before and after: a refused command
leaves no database, no log, no campaign behind.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from tests.testing.campaign import line_of
from tests.testing.cli import REPO
from tests.testing.refusals import CAMPAIGN, campaign, exit_out_err, refused

# ---------------------------------------------------------------------------- --db


IN_MEMORY = ["", "sqlite://", "sqlite:///", "sqlite:///:memory:"]


@pytest.mark.parametrize("db", IN_MEMORY, ids=["empty", "sqlite-2", "sqlite-3", "memory"])
def test_run_into_an_in_memory_database_is_refused(tmp_path: Path, db: str) -> None:
    # Before the fix the campaign ran, said "2 completed", exited 0 and stored nothing.
    (tmp_path / "c.yaml").write_text(CAMPAIGN)
    refused(["run", "c.yaml", "--db", db], tmp_path, f"--db {db!r}")


@pytest.mark.parametrize(
    ("command", "db"),
    [
        (["resume", "bad-input"], ""),
        (["results", "list"], "sqlite://"),
        (["results", "show", "bad-input"], ""),
        (["results", "best", "bad-input"], "sqlite:///:memory:"),
        (["results", "trial", "bad-input", "0"], "sqlite:///"),
        (["results", "export", "bad-input", "--out", "x.csv"], ""),
    ],
    ids=lambda c: "-".join(c[:2]) if isinstance(c, list) else repr(c),
)
def test_every_db_option_refuses_an_in_memory_database(
    tmp_path: Path, command: list[str], db: str
) -> None:
    err = refused([*command, "--db", db], tmp_path, f"--db {db!r}")
    assert "empty" in err or "in-memory" in err


def test_campaign_file_database_in_memory_is_refused_by_check(tmp_path: Path) -> None:
    text = campaign(database="sqlite://")
    (tmp_path / "c.yaml").write_text(text)
    line = line_of(text, "database: ")
    for command in ("check", "run"):
        refused([command, "c.yaml"], tmp_path, f"c.yaml:{line}: database:", "in-memory")


# ---------------------------------------------------------------------------- YAML aliases


@pytest.mark.parametrize("kind", ["bomb", "recursive"])
def test_alias_bombs_and_recursive_aliases_exit_2(tmp_path: Path, kind: str) -> None:
    if kind == "bomb":  # nine levels of nine aliases: 9**9 strings once expanded
        lines = ["l0: &l0 [" + ", ".join(["lol"] * 9) + "]"]
        lines += [f"l{k}: &l{k} [" + ", ".join([f"*l{k - 1}"] * 9) + "]" for k in range(1, 9)]
        text = CAMPAIGN + "\n".join(lines) + "\n"
        expected = "alias bomb"
    else:
        text = CAMPAIGN + "x: &a [*a]\n"
        expected = "recursive alias"
    (tmp_path / "c.yaml").write_text(text)
    for command in ("check", "run"):
        refused([command, "c.yaml"], tmp_path, "c.yaml:", expected)


# ---------------------------------------------------------------------------- check == run


@pytest.mark.parametrize(
    ("sections", "words"),
    [
        ({"rig": {"port": "sim://dragonskin?seed=1&drop=2"}}, "rig.port: sim URL option drop='2'"),
        ({"rig": {"port": "sim://dragonskin?seed=abc"}}, "rig.port: sim URL option seed='abc'"),
        ({"rig": {"port": "sim://silicone?seed=1"}}, "no twin preset 'silicone'"),
        ({"rig": {"sample_rate_hz": 0.4}}, "rig.sample_rate_hz: expected a whole"),
        (
            {"search_space": {"abandoned": [{"reason": "all of it"}]}},
            "search_space.abandoned: no feasible setting: the abandoned settings cover",
        ),
        (
            {"search_space": {"abandoned": [{"frequency": {"min": 0.7, "max": 0.5}}]}},
            "search_space.abandoned[0].frequency.max: expected max >= min",
        ),
    ],
    ids=["drop", "seed", "host", "rate", "all-abandoned", "backwards-region"],
)
def test_what_run_would_refuse_check_refuses(
    tmp_path: Path, sections: dict[str, Any], words: str
) -> None:
    # Before the fix `check` passed these and `run` left a failed campaign and a traceback.
    (tmp_path / "c.yaml").write_text(campaign(**sections))
    for command in ("check", "run"):
        refused([command, "c.yaml"], tmp_path, "c.yaml:", words)


def test_stop_at_with_a_utc_offset_runs(tmp_path: Path) -> None:
    # Before the fix: TypeError (offset-aware vs naive) after the campaign was stored.
    text = campaign(budget={"max_trials": 1, "stop_at": "2099-01-01T00:00+05:00"})
    (tmp_path / "c.yaml").write_text(text)
    rc, _out, err = exit_out_err("run", "c.yaml", cwd=tmp_path, timeout=300)
    assert rc == 0, err
    assert "Traceback" not in err and "budget reached: 1 trials (1 completed)" in err
    # The start-up log says how much of the space the speed limit takes (none here).
    assert (
        "(rig.limits.max_speed_deg_s) removes 0.0% of the search space"
        in (tmp_path / "r.log").read_text()
    )


# ---------------------------------------------------------------------------- messages


def test_a_trial_found_running_is_rerun_with_its_reason_said_once(tmp_path: Path) -> None:
    from orchestrator import __version__
    from orchestrator.config import config_hash, parse_campaign
    from orchestrator.store import Store

    # A campaign whose first trial was left running (the process died under it).
    store = Store.open(f"sqlite:///{tmp_path / 'r.db'}")
    try:
        cfg = parse_campaign(CAMPAIGN, "c.yaml")
        c = store.create_campaign(cfg.name, CAMPAIGN, config_hash(cfg), __version__)
        proposal = {
            "setting": {"frequency_hz": 1.5, "amplitude_deg": 10.0},
            "phase": "initial",
            "acquisition": "ei_plus",
        }
        store.begin_trial(c.id, 0, 1.5, 10.0, 1.5 / 3.2, proposal)
    finally:
        store.close()
    rc, _out, err = exit_out_err("resume", "bad-input", "--db", "r.db", cwd=tmp_path, timeout=300)
    assert rc == 0, err
    # Before the fix: "re-running trial 0 (interrupted: interrupted: found running at start-up)".
    assert "re-running trial 0 (interrupted: found running at start-up)" in err
    assert "interrupted: interrupted" not in err


def test_check_says_how_much_of_the_space_the_speed_limit_removes(tmp_path: Path) -> None:
    # The dry run's space (0.1..1.5 f/f0 of 3.2 Hz; 10, 20, 30 deg) at 300 deg/s: A f <= 75
    # keeps all of 10 deg, loses f > 3.75 Hz at 20 deg and f > 2.5 Hz at 30 deg, of 0.32..4.8.
    expected = ((4.8 - 3.75) / 4.48 + (4.8 - 2.5) / 4.48) / 3  # 0.2493
    text = (REPO / "campaigns" / "dry-run.yaml").read_text()
    text = text.replace("max_speed_deg_s: 720", "max_speed_deg_s: 300")
    (tmp_path / "c.yaml").write_text(text)
    rc, out, err = exit_out_err("check", "c.yaml", cwd=tmp_path)
    assert rc == 0, err
    assert f"4*A*f <= 300 deg/s (rig.limits.max_speed_deg_s) removes {100 * expected:.1f}%" in err
    rc, out, err = exit_out_err("check", "c.yaml", "--json", cwd=tmp_path)
    assert rc == 0, err
    assert json.loads(out)["speed_limit_removes_fraction"] == pytest.approx(expected)
