"""Campaign files built for a test, and the campaign's database read back with ``sqlite3``.

``campaign_yaml`` starts from one short campaign on the simulated rig and takes keyword
overrides per top-level key: a dict is merged into that section (a ``None`` in it drops that
key of the section), ``None`` drops the key, any other value replaces it. ``bare=True``
starts instead from only what every campaign file must have (``BARE``: a name, the
tentacle, the rig's port and the search space), for a test about a file's defaults.
``shipped_yaml`` does the same to a shipped campaign file. Tests whose point is a particular
YAML text write that text.
"""

from __future__ import annotations

import json
import sqlite3
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

# Short trials: device time is virtual on the simulator, so a trial costs milliseconds of
# physics plus the host's own work; realtime=1 (signal tests) paces it to the wall clock.
DEFAULT: dict[str, Any] = {
    "name": "e2e",
    "tentacle": {"material": "dragonskin"},
    "rig": {"port": "sim://dragonskin?seed=3", "sample_rate_hz": 500},
    "search_space": {
        "frequency": {"min": 0.3, "max": 0.8, "unit": "ratio"},
        "amplitude_deg": {"values": [10, 20, 30]},
    },
    "objective": {"metric": "twi", "direction": "maximize"},
    "optimiser": {
        "acquisition": "ei_plus",
        "exploration_ratio": 0.8,
        "initial_design": 3,
        "seed": 5,
    },
    "protocol": {
        "tare": True,
        "settle_s": 0,
        "warmup_cycles": 1,
        "measured_cycles": 5,
        "rest_s": 0,
    },
    "budget": {"max_trials": 6},
    "failure_budget": {"max_consecutive": 4, "max_total": 12, "retries": 2},
}
# What every campaign file must have, and nothing else: the defaults stand for the rest.
BARE: dict[str, Any] = {
    "name": DEFAULT["name"],
    "tentacle": DEFAULT["tentacle"],
    "rig": {"port": DEFAULT["rig"]["port"]},
    "search_space": DEFAULT["search_space"],
}
# A trial's columns that a resumed or reconnected campaign must repeat exactly.
COMPARED = (
    "idx",
    "frequency_hz",
    "amplitude_deg",
    "objective",
    "twi",
    "tip_deflection_rad",
    "thrust_mean_n",
    "thrust_std_n",
    "proposal_phase",
    "acquisition_value",
    "posterior_mean",
    "posterior_std",
)


def campaign_yaml(*, bare: bool = False, **sections: Any) -> str:
    """The default (or ``bare``) campaign with ``sections`` overridden (see the module's
    docstring)."""
    return _merged(BARE if bare else DEFAULT, sections)


def _merged(base: dict[str, Any], sections: dict[str, Any]) -> str:
    """``base`` with ``sections`` overridden (the module's docstring says how), as YAML."""
    spec: dict[str, Any] = {}
    for key in dict.fromkeys([*base, *sections]):
        value = sections.get(key, base.get(key))
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            value = {k: v for k, v in {**base[key], **value}.items() if v is not None}
        if value is not None:
            spec[key] = value
    return yaml.dump(spec, Dumper=_Plain, sort_keys=False, default_flow_style=None, width=10_000)


def shipped_yaml(path: Path, **sections: Any) -> str:
    """A shipped campaign file (``campaigns/...``) with ``sections`` overridden as
    ``campaign_yaml`` overrides its base (a shortened or reshaped copy for a test)."""
    return _merged(yaml.safe_load(path.read_text(encoding="utf-8")), sections)


class _Plain(yaml.SafeDumper):
    """A value that stands twice (a shared section) is written out twice, not as an alias."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def line_of(text: str, words: str) -> int:
    """The number of ``text``'s first line holding ``words`` (1 for the first line)."""
    return next(n for n, line in enumerate(text.splitlines(), 1) if words in line)


def write_campaign(
    folder: Path,
    *,
    query: str = "",
    trials: int = 6,
    cycles: int = 5,
    consecutive: int = 4,
    db: str = "r.db",
    file: str = "campaign.yaml",
    extra: str = "",
    **sections: Any,
) -> Path:
    """``folder/file``: the default campaign on ``sim://dragonskin?seed=3QUERY`` into
    ``sqlite:///folder/db``, ``extra`` (YAML text) appended."""
    overrides: dict[str, Any] = {
        "rig": {"port": f"sim://dragonskin?seed=3{query}"},
        "protocol": {"measured_cycles": cycles},
        "budget": {"max_trials": trials},
        "failure_budget": {"max_consecutive": consecutive},
        "database": f"sqlite:///{folder / db}",
    }
    for key, value in sections.items():
        both_dicts = isinstance(value, dict) and isinstance(overrides.get(key), dict)
        overrides[key] = {**overrides[key], **value} if both_dicts else value
    path = folder / file
    path.write_text(campaign_yaml(**overrides) + extra, encoding="utf-8")
    return path


def rows(db: Path, where: str = "1=1") -> list[dict[str, object]]:
    """Trials as sqlite3 sees them (read-only), in index/attempt order."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    con.row_factory = sqlite3.Row
    try:
        cur = con.execute(
            f'SELECT *, "index" AS idx FROM trials WHERE {where} ORDER BY "index", attempt'
        )
        return [dict(r) for r in cur.fetchall()]
    finally:
        con.close()


def campaign_status(db: Path) -> tuple[str, str]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return con.execute("SELECT status, status_reason FROM campaigns").fetchone()
    finally:
        con.close()


def wait_for(
    predicate: Callable[[], bool], proc: subprocess.Popen[str], timeout: float = 180
) -> None:
    """Polls ``predicate`` until true; fails if ``proc`` ends first or time runs out."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            _, err = proc.communicate()
            raise AssertionError(f"process ended early ({proc.returncode}): {err[-3000:]}")
        try:
            if predicate():
                return
        except sqlite3.OperationalError:
            pass  # the database is not created yet
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("timed out waiting for the campaign")


def final_attempts(db: Path) -> list[dict[str, object]]:
    """Each slot's last attempt, in slot order."""
    last: dict[object, dict[str, object]] = {}
    for r in rows(db):
        last[r["idx"]] = r
    return [last[k] for k in sorted(last)]  # type: ignore[type-var]


def decision(r: dict[str, object]) -> dict[str, object]:
    """The proposal details that must repeat exactly (everything but its timings)."""
    d = json.loads(str(r["proposal_json"]))
    d.pop("fit_seconds", None)
    d.pop("generation_seconds", None)
    return d


# A two-objective campaign (TWI and thrust, both maximised) over f/f0 0.3..1.2 at 20 or 30
# deg: the sections to give ``campaign_yaml``/``write_campaign`` (``objective:`` dropped, the
# optimiser's acquisition left to the default for several objectives, qlognehvi).
TWO_OBJECTIVES: dict[str, Any] = {
    "objective": None,
    "objectives": [{"metric": "twi"}, {"metric": "thrust"}],
    "search_space": {
        "frequency": {"min": 0.3, "max": 1.2, "unit": "ratio"},
        "amplitude_deg": {"values": [20, 30]},
    },
    "optimiser": {"acquisition": None, "exploration_ratio": None, "initial_design": 5},
}


# One objective (thrust, maximised) under an outcome constraint (tip deflection at most 20
# deg) over f/f0 0.3..1.2 and 10..30 deg: thrust grows with both, and so does the deflection,
# so the constraint decides the best (qlognei, the default with constraints).
CONSTRAINED: dict[str, Any] = {
    "objective": {"metric": "thrust", "direction": "maximize"},
    "constraints": [{"metric": "tip_deflection", "max_deg": 20}],
    "search_space": {
        "frequency": {"min": 0.3, "max": 1.2, "unit": "ratio"},
        "amplitude_deg": {"min": 10, "max": 30},
    },
    "optimiser": {"acquisition": None, "exploration_ratio": None, "initial_design": 5},
}


# A search over the wave's shape (triangle or sine) and frequency (f/f0 0.3..1.2) at 20 deg,
# thrust maximised, under a speed limit of 300 deg/s that binds each shape at its own
# frequency (the triangle's 4*A*f at 3.75 Hz, the sine's 2*pi*A*f at 2.39 Hz): the sections
# to give ``campaign_yaml``/``write_campaign`` (the acquisition left to the wave's, log_ei).
WAVE_SHAPES: dict[str, Any] = {
    "objective": {"metric": "thrust", "direction": "maximize"},
    "rig": {"limits": {"max_speed_deg_s": 300}},
    "search_space": {
        "frequency": {"min": 0.3, "max": 1.2, "unit": "ratio"},
        "amplitude_deg": {"values": [20]},
        "shape": ["triangle", "sine"],
    },
    "optimiser": {"acquisition": None, "exploration_ratio": None, "initial_design": 4},
}


def run_workers(path: Path, folder: Path, names: str = "abc", timeout: float = 900) -> None:
    """One ``tentacle run PATH --worker NAME`` process per letter of ``names`` on
    ``sqlite:///folder/r.db``, all at once; each must finish with status 0."""
    from tests.testing.cli import finished, tentacle

    db = f"sqlite:///{folder}/r.db"
    procs = [tentacle("run", str(path), "--worker", n, "--db", db, cwd=folder) for n in names]
    for p in procs:
        rc, _, err = finished(p, timeout=timeout)
        assert rc == 0, err[-3000:]
