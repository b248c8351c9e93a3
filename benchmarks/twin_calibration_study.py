"""The twin's calibration study: which physics and which metric definition match Fig. 5.

For each variant of the physically free parameters (fluid drag and added-mass coefficients,
material damping and its model, the taper) it sweeps f/f0 over [0.1, 1.5] at 10, 20 and
30 deg and records every candidate metric (the TWI of the displacement, the tangent angle
or the curvature, and the tip deflection, in the lab or root frame, from the body or its
affine fit) and the thrust. For each candidate it then reports the
paper's Fig. 5 tests: where the TWI peaks and how far that moves with amplitude, whether
the tip deflection plateaus past f/f0 ~ 0.6 with its maximum later for smaller amplitude,
and whether the thrust grows with f and A.

Run (reproducible, ~1 min per variant on one core):

    .venv/bin/python -m benchmarks.twin_calibration_study --out study.json [--variants base cd3]

docs/twin-calibration.md reports its output.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from drivers.sim.twin import Twin
from drivers.sim.twin_metrics import FIELDS, FRAMES, SHAPE_SOURCES, twi_key

AMPLITUDES_DEG = (10.0, 20.0, 30.0)
RATIOS = tuple(np.round(np.arange(0.1, 1.5001, 0.1), 3))

# Physically plausible ranges: Cd of a cylinder in oscillatory flow 0.6..3 (Sarpkaya's
# data at Keulegan-Carpenter numbers 5..30), Ca 0.6..1.5, silicone loss ratio 0.02..0.15,
# tip diameter 4..16 mm for a 24 mm root.
# Every variant starts from the textbook values below (Cd 1.2 of a steady cylinder, an 8 mm
# tip) and changes one or two; "calibrated" is the shipped preset as it is.
TEXTBOOK: dict[str, Any] = {"drag_coefficient": 1.2, "tip_diameter_m": 0.008}
_CHANGES: dict[str, dict[str, Any]] = {
    "base": {},
    "cd0.6": {"drag_coefficient": 0.6},
    "cd2": {"drag_coefficient": 2.0},
    "cd2.5": {"drag_coefficient": 2.5},
    "cd3": {"drag_coefficient": 3.0},
    "ca0.6": {"added_mass_coefficient": 0.6},
    "ca1.5": {"added_mass_coefficient": 1.5},
    "zeta0.1": {"damping_ratio": 0.1},
    "kv0.1": {"damping_ratio": 0.1, "damping_model": "kelvin-voigt"},
    "tip4": {"tip_diameter_m": 0.004},
    "tip16": {"tip_diameter_m": 0.016},
    # The sensing voids weaken the root: a softer clamp joint (E re-solved for f0).
    "root0.3": {"root_stiffness_factor": 0.3},
    "root0.3-cd2": {"root_stiffness_factor": 0.3, "drag_coefficient": 2.0},
    "root0.1-cd2": {"root_stiffness_factor": 0.1, "drag_coefficient": 2.0},
    "cd3-zeta0.1": {"drag_coefficient": 3.0, "damping_ratio": 0.1},
    "cd3-ca1.5": {"drag_coefficient": 3.0, "added_mass_coefficient": 1.5},
    "cd2.5-tip4": {"drag_coefficient": 2.5, "tip_diameter_m": 0.004},
    "cd3-tip4": {"drag_coefficient": 3.0, "tip_diameter_m": 0.004},
    "cd2-tip2": {"drag_coefficient": 2.0, "tip_diameter_m": 0.002},
    "cd3-tip2": {"drag_coefficient": 3.0, "tip_diameter_m": 0.002},
}
VARIANTS: dict[str, dict[str, Any]] = {k: {**TEXTBOOK, **v} for k, v in _CHANGES.items()}
VARIANTS["calibrated"] = {}
# Discretisation check: the calibrated twin with fewer and more links (E re-solved each time).
VARIANTS["calibrated-n8"] = {"n_links": 8}
VARIANTS["calibrated-n20"] = {"n_links": 20}


def sweep(
    material: str, overrides: dict[str, Any], ratios=RATIOS, amplitudes=AMPLITUDES_DEG
) -> dict[str, Any]:
    """All candidate metrics on the grid: {key: [[per ratio] per amplitude]}."""
    twin = Twin.from_preset(material, **overrides)
    table: dict[str, list[list[float]]] = {}
    for amp in amplitudes:
        rows = [twin.true_metrics(r * twin.params.f0_hz, np.deg2rad(amp)) for r in ratios]
        for key in rows[0]:
            table.setdefault(key, []).append([float(row[key]) for row in rows])
    return {
        "material": material,
        "overrides": overrides,
        "ratios": list(ratios),
        "amplitudes_deg": list(amplitudes),
        "youngs_modulus_pa": twin.youngs_modulus_pa,
        "metrics": table,
    }


def candidates() -> list[tuple[str, str, str]]:
    """Every TWI candidate (field, frame, source); the curvature once per source."""
    return [
        (field, frame, source)
        for field in FIELDS
        for frame in (FRAMES if field != "curvature" else ("lab",))
        for source in SHAPE_SOURCES
    ]


def candidate_name(field: str, frame: str, source: str) -> str:
    """``lab_affine`` (the displacement, as before), ``angle_lab_affine``, ``curvature_affine``."""
    return twi_key(field, frame, source).removeprefix("twi_")


def refined_peak(ratios: np.ndarray, row: np.ndarray) -> float:
    """The peak's f/f0 from a parabola through the grid's maximum and its two neighbours
    (the grid maximum itself at an end of the grid: no interior peak)."""
    k = int(np.argmax(row))
    if k == 0 or k == row.size - 1:
        return float(ratios[k])
    y0, y1, y2 = row[k - 1], row[k], row[k + 1]
    h = ratios[k + 1] - ratios[k]
    denom = y0 - 2 * y1 + y2
    return float(ratios[k] + (0.5 * h * (y0 - y2) / denom if denom < 0 else 0.0))


def summarise(result: dict[str, Any]) -> dict[str, Any]:
    """The Fig. 5 tests for every candidate definition of one sweep."""
    ratios = np.asarray(result["ratios"])
    m = {k: np.asarray(v) for k, v in result["metrics"].items()}
    out: dict[str, Any] = {}
    for field, frame, source in candidates():
        twi = m[twi_key(field, frame, source)]
        peaks = ratios[np.argmax(twi, axis=1)]
        fitted = np.array([refined_peak(ratios, row) for row in twi])
        values = twi.max(axis=1)
        entry: dict[str, Any] = {
            "twi_peak_ratio": peaks.tolist(),
            "twi_peak_ratio_fit": fitted.tolist(),
            "twi_peak_value": values.tolist(),
            "twi_peak_interior": bool(np.all((peaks > ratios[0]) & (peaks < ratios[-1]))),
            "twi_peak_error": float(np.max(np.abs(fitted - 0.4))),
            "twi_peak_spread": float(np.ptp(fitted)),
            # How far the curves' maxima collapse: their range over their mean.
            "twi_peak_value_spread": float(np.ptp(values) / np.mean(values)),
        }
        if field == "displacement":
            tip = m[f"tip_deflection_{frame}_{source}"]
            entry.update(
                {
                    # Tip plateau: first ratio reaching 90% of each amplitude's maximum.
                    "tip_plateau_ratio": [
                        float(ratios[np.argmax(row >= 0.9 * row.max())]) for row in tip
                    ],
                    "tip_peak_ratio": ratios[np.argmax(tip, axis=1)].tolist(),
                    "tip_grows_with_amplitude": bool(np.all(np.diff(tip, axis=0) > 0)),
                }
            )
        out[candidate_name(field, frame, source)] = entry
    thrust = m["thrust_mean"]
    out["thrust"] = {
        "grows_with_f": float(np.mean(np.diff(thrust, axis=1) > 0)),
        "grows_with_a": float(np.mean(np.diff(thrust, axis=0) > 0)),
        "max_n": float(thrust.max()),
    }
    return out


def _load(paths: list[str]) -> dict[str, Any]:
    """Variants from study JSONs, each re-summarised with this code (new candidates too)."""
    results: dict[str, Any] = {}
    for path in paths:
        with open(path) as fh:
            for name, res in json.load(fh).items():
                results[name] = {**res, "summary": summarise(res)}
    return results


def _fmt(values: list[float], digits: int = 1) -> str:
    return "/".join(f"{v:.{digits}f}" for v in values)


def report(paths: list[str]) -> str:
    """A markdown table of the Fig. 5 tests from one or more study JSON files."""
    lines = [
        "| variant | TWI peak f/f0 at 10/20/30 deg: lab body | lab affine | root body "
        "| root affine | root tip: 90% of max at | root tip max at | thrust grows (f, A) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, res in _load(paths).items():
        s = res["summary"]
        lines.append(
            f"| {name} | {_fmt(s['lab_body']['twi_peak_ratio'])} "
            f"| {_fmt(s['lab_affine']['twi_peak_ratio'])} "
            f"| {_fmt(s['root_body']['twi_peak_ratio'])} "
            f"| {_fmt(s['root_affine']['twi_peak_ratio'])} "
            f"| {_fmt(s['root_affine']['tip_plateau_ratio'])} "
            f"| {_fmt(s['root_affine']['tip_peak_ratio'])} "
            f"| {s['thrust']['grows_with_f']:.2f}, {s['thrust']['grows_with_a']:.2f} |"
        )
    return "\n".join(lines)


FIELD_COLUMNS = ("angle_lab_affine", "angle_lab_body", "angle_root_affine", "curvature_affine")


def report_fields(paths: list[str]) -> str:
    """The angle and curvature candidates: the peak's f/f0 per amplitude (parabola through
    the grid maximum), its spread, and the peak values with their range over their mean."""
    head = " | ".join(
        f"{c}: peak f/f0 10/20/30 (spread) | peak TWI (collapse)" for c in FIELD_COLUMNS
    )
    lines = [f"| variant | {head} |", "|---|" + "---|---|" * len(FIELD_COLUMNS)]
    for name, res in _load(paths).items():
        cells = []
        for c in FIELD_COLUMNS:
            e = res["summary"][c]
            cells.append(
                f"{_fmt(e['twi_peak_ratio_fit'], 2)} ({e['twi_peak_spread']:.2f}) "
                f"| {_fmt(e['twi_peak_value'], 2)} ({100 * e['twi_peak_value_spread']:.0f}%)"
            )
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_study(result: dict[str, Any], path: str) -> None:
    """Fig. 5 with every candidate: thrust, tip deflection and the TWI of every field."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [
        ("thrust_mean", "thrust (N)"),
        ("tip_deflection_root_affine", "tip deflection, root frame (rad)"),
        ("tip_deflection_lab_affine", "tip deflection, lab frame (rad)"),
        ("twi_lab_affine", "TWI, lab frame, affine"),
        ("twi_lab_body", "TWI, lab frame, body"),
        ("twi_root_affine", "TWI, root frame, affine"),
        ("twi_angle_lab_affine", "TWI of alpha, lab frame, affine"),
        ("twi_angle_lab_body", "TWI of alpha, lab frame, body"),
        ("twi_angle_root_affine", "TWI of alpha, root frame, affine"),
        ("twi_curvature_affine", "TWI of the curvature, affine"),
    ]
    fig, axes = plt.subplots(2, 5, figsize=(20, 6.4), constrained_layout=True)
    ratios = result["ratios"]
    for ax, (key, label) in zip(axes.ravel(), panels, strict=True):
        for amp, row in zip(result["amplitudes_deg"], result["metrics"][key], strict=True):
            ax.plot(ratios, row, marker="o", ms=3, label=f"A = {amp:g} deg")
        ax.axvline(0.4, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("f / f0")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"twin {result['material']}: every candidate metric (dotted: f/f0 = 0.4)")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--material", default="dragonskin")
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS))
    parser.add_argument("--out", default="twin_study.json")
    parser.add_argument("--report", nargs="*", help="print the markdown table of these JSONs")
    parser.add_argument(
        "--fields", action="store_true", help="with --report: the angle and curvature table"
    )
    parser.add_argument("--plot", help="draw the first variant's candidates to this PNG")
    args = parser.parse_args(argv)
    if args.report:
        print(report_fields(args.report) if args.fields else report(args.report))
        return
    unknown = [v for v in args.variants if v not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; known: {sorted(VARIANTS)}")
    results = {}
    for name in args.variants:
        t0 = time.perf_counter()
        res = sweep(args.material, VARIANTS[name])
        res["summary"] = summarise(res)
        results[name] = res
        s = res["summary"]
        line = " ".join(f"{k}:{s[k]['twi_peak_ratio']}" for k in FIELD_COLUMNS)
        print(f"{name} ({time.perf_counter() - t0:.0f} s) {line} thrust={s['thrust']}", flush=True)
        with open(args.out, "w") as fh:
            json.dump(results, fh, indent=1)
    if args.plot:
        plot_study(results[args.variants[0]], args.plot)
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
