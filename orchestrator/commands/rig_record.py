"""``tentacle rig record PLAN.yaml --out SESSION/``: a training session on the rig.

Plays the plan's waves one after another, the sync LED flashing at samples 0, N, 2N, ...
of each (protocol v2), and writes the session folder: one sensor recording per wave
(``wave-000.npz``: the format ``tentacle label --recording`` reads, with the sync flags),
``session.json`` (the rig's identity, the plan, each wave and its quality) and the plan's
own text. ``tentacle label VIDEO --recording SESSION/ --out LABELS/`` then labels every wave
from one video of the whole session. No torch here.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import time
from pathlib import Path
from typing import Any

from orchestrator.errors import RunFailed, UserInputError

SESSION_FORMAT = "tentacle-session"
SESSION_VERSION = 1


# Each wave flashes at its own period (sync_every + 0..4 samples): two waves whose trains
# would have the same length and period could otherwise swap places in the video.
PERIOD_STEPS = 5


def sync_period(sync_every: int, index: int) -> int:
    return sync_every + index % PERIOD_STEPS if sync_every else 0


def wave_file(index: int) -> str:
    return f"wave-{index:03d}.npz"


def record_session(
    port: str, plan_path: Path, out: Path, announce: Any, *, overwrite: bool = False
) -> dict[str, Any]:
    """Record every wave of the plan into ``out``; the session document written last."""
    from drivers.errors import RigError
    from drivers.rig import SerialRig
    from drivers.rig_settings import RigSettings
    from drivers.waveform import Waveform
    from orchestrator.config.record_plan import load_plan

    plan = load_plan(plan_path)
    waves = plan.all_waves()
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise UserInputError(f"--out {out}: the folder is not empty (give another, or --overwrite)")
    out.mkdir(parents=True, exist_ok=True)
    limits = plan.limits.to_safety_limits()
    settings = RigSettings(sample_rate_hz=plan.sample_rate_hz)
    try:
        rig = SerialRig(port, limits=limits, settings=settings)
    except RigError as exc:
        raise UserInputError(f"PORT: cannot open the rig at {port!r}: {exc}") from None
    entries: list[dict[str, Any]] = []
    started = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    try:
        with rig:
            identity = rig.identity
            rig.tare()
            for index, wave in enumerate(waves):
                shown = f"{wave.frequency_hz:g} Hz, {wave.amplitude_deg:g} deg"
                announce(f"wave {index + 1}/{len(waves)}: {shown}")
                form = Waveform(
                    wave.frequency_hz,
                    math.radians(wave.amplitude_deg),
                    math.radians(wave.offset_deg),
                    warmup_cycles=0,
                    measured_cycles=wave.cycles,
                )
                every = sync_period(plan.sync_every, index)
                rec = rig.run(form, trial_index=index, sync_every=every)
                entries.append(
                    {**_save_wave(out, index, wave, rec, plan.material), "sync_every": every}
                )
                if plan.rest_s and index + 1 < len(waves):
                    time.sleep(plan.rest_s)  # the servo parked: the tentacle comes to rest
    except RigError as exc:
        _write_session(out, plan_path, port, None, started, entries, complete=False)
        raise RunFailed(
            f"rig {port}: {type(exc).__name__}: {exc} ({len(entries)} waves kept)"
        ) from None
    return _write_session(out, plan_path, port, identity, started, entries, complete=True)


def _save_wave(out: Path, index: int, wave: Any, rec: Any, material: str) -> dict[str, Any]:
    from estimators.video.sensors import save_sensor_recording

    save_sensor_recording(rec, out / wave_file(index), material=material, source=rec.source)
    flashes = 0 if rec.sample_flags is None else int((rec.sample_flags & 1).sum())
    return {
        "index": index,
        "file": wave_file(index),
        "frequency_hz": wave.frequency_hz,
        "amplitude_deg": wave.amplitude_deg,
        "offset_deg": wave.offset_deg,
        "cycles": wave.cycles,
        "samples": int(rec.t_s.size),
        "sync_flashes": flashes,
        "valid": bool(rec.quality.valid),
        "reasons": list(rec.quality.reasons),
    }


def _write_session(
    out: Path,
    plan_path: Path,
    port: str,
    identity: Any,
    started: str,
    entries: list[dict[str, Any]],
    *,
    complete: bool,
) -> dict[str, Any]:
    document = {
        "format": SESSION_FORMAT,
        "version": SESSION_VERSION,
        "port": port,
        "identity": None
        if identity is None
        else {
            "firmware": identity.firmware,
            "protocol_version": identity.protocol_version,
            "adc_bits": identity.adc_bits,
        },
        "started_at": started,
        "complete": complete,
        "waves": entries,
    }
    (out / "plan.yaml").write_text(plan_path.read_text(encoding="utf-8"), encoding="utf-8")
    partial = out / "session.json.partial"
    partial.write_text(json.dumps(document, indent=2), encoding="utf-8")
    partial.replace(out / "session.json")
    return document
