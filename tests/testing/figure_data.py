"""Stored campaigns to draw figures from: real SQLite stores, trials with recordings, shapes
and the twin's truth, written through ``Store`` as the campaign loop writes them.

The numbers are made up (closed forms of the setting), chosen so that the figures have
what a campaign gives them: many amplitudes (more than Fig. 5 has series), clusters of
near-duplicate trials, a regular sweep, a best measured trial whose true value is worse
than an earlier one's.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from drivers.recording import GroundTruth, Recording, RecordingQuality
from drivers.waveform import Waveform
from orchestrator.store import Store
from tests.testing import campaign

F0 = 3.2
CAMPAIGNS = Path(__file__).resolve().parents[2] / "campaigns"
CONTINUOUS: dict[str, Any] = {
    "frequency": {"min": 0.5, "max": 5.0},
    "amplitude_deg": {"min": 10, "max": 30},
}
# More distinct amplitudes than Fig. 5 draws series: the old figure binned them.
AMPLITUDES = (10.0, 11.0, 12.5, 14.0, 16.0, 18.0, 20.8, 25.0, 30.0)


def campaign_yaml(name: str, seed: int = 1, space: dict[str, Any] | None = None) -> str:
    """The stored file of a figure campaign ``name`` on ``sim://dragonskin?seed=SEED``."""
    return campaign.campaign_yaml(
        bare=True,
        name=name,
        rig={"port": f"sim://dragonskin?seed={seed}"},
        search_space=space or CONTINUOUS,
        objective={"metric": "tip_deflection", "direction": "maximize"},
        protocol={"warmup_cycles": 1, "measured_cycles": 2},
    )


def recording(f_hz: float, amp_deg: float, seed: int, truth: GroundTruth | None) -> Recording:
    """Three pressure channels and the servo angle of one trial, 200 Hz."""
    rng = np.random.default_rng(seed)
    wave = Waveform(f_hz, math.radians(amp_deg), warmup_cycles=1, measured_cycles=2)
    n = int(wave.duration_s * 200)
    t = np.arange(n) / 200.0
    angle = wave.angle(t)
    return Recording(
        t_s=t,
        commanded_angle_rad=angle,
        measured_angle_rad=angle,
        pressure_kpa=101.3 + np.outer(angle, [1.0, -0.5, 0.3]) + rng.normal(0, 0.01, (n, 3)),
        thrust_n=rng.normal(0.02, 0.005, n),
        pressure_counts=rng.integers(1000, 3000, (n, 3)).astype(np.int32),
        load_counts=rng.integers(-1000, 1000, n).astype(np.int32),
        sample_rate_hz=200.0,
        waveform=wave,
        quality=RecordingQuality(frames_expected=n, frames_received=n),
        truth=truth,
        source="sim://dragonskin?seed=1",
    )


class Shape:
    """What the estimator hands the loop: affine coordinates of a wave, on its clock."""

    def __init__(self, rec: Recording, travel: float) -> None:
        self.t_s = rec.t_s[::4]
        assert rec.waveform is not None
        phase = 2 * np.pi * rec.waveform.frequency_hz * self.t_s
        self.coords = np.stack([0.6 * np.sin(phase), -0.4 * travel * np.sin(phase - 1.2)], axis=1)
        self.base_angle_rad = rec.measured_angle_rad[::4]
        self.model = "affine"
        self.length_m = 0.22


def truth(tip_rad: float, twi: float, thrust: float) -> GroundTruth:
    return GroundTruth(
        t_s=np.arange(5) / 60.0,
        q=np.zeros((5, 2)),
        poly_c=np.zeros((5, 3)),
        base_angle_rad=np.zeros(5),
        twi=twi,
        tip_deflection_rad=tip_rad,
        thrust_mean_n=thrust,
    )


def add_campaign(
    store: Store,
    name: str,
    settings: list[tuple[float, float, float, float]],
    yaml_text: str | None = None,
) -> None:
    """A campaign of completed trials: (f Hz, A deg, measured tip rad, true tip rad) each."""
    c = store.create_campaign(name, yaml_text or campaign_yaml(name), "a" * 64, "0.1.0")
    for i, (f, a, tip, true_tip) in enumerate(settings):
        tid = store.begin_trial(c.id, i, f, a, f / F0, {"phase": "initial"})
        twi = 0.2 + 0.6 * i / max(len(settings) - 1, 1)
        thrust = 0.01 + 0.002 * a * f / F0
        rec = recording(f, a, i, truth(true_tip, twi, thrust))
        store.finish_trial(
            tid,
            "completed",
            recording=rec,
            shape=Shape(rec, travel=twi),
            scores={"twi": twi, "tip_deflection_rad": tip, "thrust_mean_n": thrust},
            objective=tip,
            estimator_hash="e" * 64,
        )


def tip_of(f_hz: float, a_deg: float) -> float:
    """A smooth made-up tip deflection (rad): peaks near f0, grows with the amplitude."""
    return math.radians(a_deg) * (1.0 + 0.8 * math.exp(-(((f_hz / F0) - 0.9) ** 2) / 0.1))


def irregular_settings() -> list[tuple[float, float, float, float]]:
    """An optimiser's samples: every amplitude of ``AMPLITUDES``, distinct frequencies, and
    a cluster of three near-duplicates at 20.8 deg."""
    out = []
    for k, a in enumerate(AMPLITUDES):
        f = 0.6 + 0.45 * k
        out.append((f, a, tip_of(f, a), tip_of(f, a)))
    for df in (0.002, 0.004):
        f = 0.6 + 0.45 * 6 + df
        out.append((f, 20.8, tip_of(f, 20.8), tip_of(f, 20.8)))
    return out


def sweep_settings() -> list[tuple[float, float, float, float]]:
    """A regular sweep at one amplitude (the k = 3 moving average is drawn)."""
    return [(f, 20.0, tip_of(f, 20.0), tip_of(f, 20.0)) for f in np.arange(1.0, 7.01, 1.0)]


def robot_yaml(name: str, configuration: str) -> str:
    """The stored file of a robot figure campaign: the shipped static sweep or free swim."""
    shipped = {"static": "robot-static-sweep.yaml", "free": "robot-free-swim.yaml"}
    return campaign.shipped_yaml(CAMPAIGNS / shipped[configuration], name=name)


def add_robot_campaign(store: Store, name: str, configuration: str) -> None:
    """A robot campaign of completed trials: the paper's sweeps, 1 to 7 Hz at 20 deg (and,
    free, 30 deg to 4 Hz), made-up tips (the sensor 3 % over the truth) and speeds."""
    c = store.create_campaign(name, robot_yaml(name, configuration), "b" * 64, "0.1.0")
    settings = [(f, 20.0) for f in range(1, 8)]
    if configuration == "free":
        settings += [(f, 30.0) for f in range(1, 5)]
    for i, (f, a) in enumerate(settings):
        tid = store.begin_trial(c.id, i, f, a, f / F0, {"phase": "grid"})
        true_tip = tip_of(f, a)
        rec = recording(f, a, i, truth(true_tip, 0.5, 0.01))
        speed = 0.0025 * a * f / (1.0 + 0.1 * f)  # m/s: grows with both, levels off
        scores = {"twi": 0.5, "tip_deflection_rad": 1.03 * true_tip, "thrust_mean_n": 0.01}
        if configuration == "free":
            scores["swim_speed_m_s"] = speed
        store.finish_trial(
            tid,
            "completed",
            recording=rec,
            shape=Shape(rec, travel=0.5),
            scores=scores,
            objective=speed if configuration == "free" else 1.03 * true_tip,
            estimator_hash="e" * 64,
        )


def figure_store(path: Path) -> Path:
    """An SQLite store holding ``irregular``, ``sweep``, two campaigns to compare and the
    robot's ``robot-static`` and ``robot-free``."""
    with Store.open(f"sqlite:///{path}") as store:
        add_campaign(store, "irregular", irregular_settings())
        add_campaign(store, "sweep", sweep_settings())
        add_campaign(store, "cmp-a", irregular_settings()[:6])
        add_campaign(store, "cmp-b", irregular_settings()[3:], campaign_yaml("cmp-b", seed=2))
        add_robot_campaign(store, "robot-static", "static")
        add_robot_campaign(store, "robot-free", "free")
    return path


def drawn(fig: Any, gid: str) -> list[list[tuple[float, float]]]:
    """The (x, y) points of each artist of ``fig`` whose gid is ``gid`` (lines and points),
    as matplotlib holds them: what the figure draws."""
    out = []
    for ax in fig.axes:
        for artist in [*ax.lines, *ax.collections]:
            if artist.get_gid() != gid:
                continue
            xy = artist.get_xydata() if hasattr(artist, "get_xydata") else artist.get_offsets()
            out.append([(float(x), float(y)) for x, y in np.asarray(xy)])
    return out


def compared_runs(db: Path, *names: str) -> list[Any]:
    """The stored campaigns ``names`` of ``db`` as ``results compare`` reads them."""
    from orchestrator.config import config_from_stored
    from orchestrator.reports.compare import Compared

    with Store.open(f"sqlite:///{db}", create=False) as store:
        runs = []
        for name in names:
            record = store.get_campaign(name)
            assert record is not None
            config = config_from_stored(record.yaml_text, name)
            runs.append(Compared(name, str(db), record, store.trials(record.id), config))
    return runs


# A twin campaign's file and trials, and the shape the estimator gives its recordings:
# the results CLI's tests and the store-hardening tests read the same database back.
TWIN_YAML = campaign.campaign_yaml(
    bare=True,
    name="twin-run",
    rig={"port": "sim://dragonskin?seed=1"},
    search_space={"frequency": {"min": 0.5, "max": 5.0}},
    objective={"metric": "twi", "direction": "maximize"},
)
# (frequency_hz, amplitude_deg, twi, tip_deflection_rad, thrust_mean_n): trial 3 has the best TWI.
TWIN_TRIALS = [
    (0.64, 10.0, 0.31, 0.10, 0.010),
    (1.28, 20.0, 0.52, 0.21, 0.025),
    (2.56, 30.0, 0.40, 0.33, 0.060),
    (1.30, 10.0, 0.66, 0.15, 0.012),
    (3.20, 20.0, 0.28, 0.30, 0.048),
    (1.90, 20.0, 0.47, 0.26, 0.031),
]


class AffineShape:
    """What the estimator hands the loop: the affine coordinates on its clock."""

    def __init__(self, rec: Recording) -> None:
        self.t_s = rec.t_s[::4]
        phase = 2 * np.pi * rec.waveform.frequency_hz * self.t_s
        self.coords = np.stack([0.6 * np.sin(phase), -0.4 * np.sin(phase - 0.5)], axis=1)
        self.base_angle_rad = rec.measured_angle_rad[::4]
        self.model = "affine"
        self.length_m = 0.22
