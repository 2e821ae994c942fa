"""Quality on the shared real clips: fit error, identity, a 90° bend, standing drift.

Every length is in metres (see ``bench/clips.py`` for axes and units) and every
tolerance is a fraction of the clip's leg length (hip height), never absolute.

Definitions
-----------
* **Fit error**: horizontal distance from the root to the path point at the same
  normalized time, RMS and max over the frames (computed here, independent of
  ``core.fit.fit_error``).
* **Identity**: bind, then solve on the *unedited* curve; max |position error| and max
  rotation angle error against the source.
* **Bend**: the control points after the middle one rotated 90° left about it.
* **Speed kept**: horizontal root speed per frame (central differences), relative error
  ``|v' - v| / v`` against the source on the moving frames (those not standing).
* **Path following**: mean horizontal distance of the root from its curve (closest
  point on a dense polyline of the curve): the new root from the bent curve against the
  source root from the fitted curve.
* **Standing**: a 0.25 s window is standing when the root's net horizontal displacement
  across it is below 0.1 m/s × 0.25 s; a frame is standing when a standing window
  covers it. **Drift** over a standing run: max horizontal distance of the root from
  where it was at the run's first frame, for the result and for the source.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from bench import clips as clip_io
from bench.metrics import (
    distance_to_path,
    horizontal_speed,
    rotation_angle,
    run_drift,
    runs,
    standing_mask,
)
from bench.report import Section, Table, verdict
from bench.speed import bend_points
from core.curves import NurbsCurve
from core.fit import default_control_points, fit_path, fit_polynomial
from core.progress import PROGRESS_MODES
from core.solve import bind, solve

ORDER = 4
DEFAULT_DEGREE = 3
FIT_TOLERANCE = 0.05  # RMS fit error, fraction of the leg length, for the defaults
IDENTITY_TOLERANCE = 1e-9  # position error relative to the clip's extent; rotation in rad
SPEED_KEPT = 0.02  # median relative speed error that counts as "speed kept", for the defaults
ARTEFACT_TIE = 0.005  # artefacts closer than this (fraction of leg length) tie
CONTROL_COUNTS = (4, 8, 16, 32)
FITS = ("POLYNOMIAL", "BSPLINE")


@dataclass
class ClipResult:
    """Numbers per clip, kept for the defaults paragraph."""

    name: str
    leg: float
    poly_rms: dict[int, float] = field(default_factory=dict)
    spline_rms: dict[str, float] = field(default_factory=dict)
    default_points: int = 0
    bend: dict[tuple[str, str], dict[str, float]] = field(default_factory=dict)
    drift: dict[tuple[str, str], float] = field(default_factory=dict)  # worst excess / leg


Results = dict[str, ClipResult]


def _fit(clip: clip_io.Clip, method: str, points: int, degree: int = DEFAULT_DEGREE):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_path(clip.track, degree, points, ORDER, method=method)


def _pair(rms: float, worst: float) -> str:
    return f"{100 * rms:.1f} / {100 * worst:.1f}"


def same_time_error(track, points: np.ndarray) -> tuple[float, float]:
    """RMS and max horizontal distance from the root to the path point at the same u."""
    distance = np.linalg.norm((track.positions - points)[:, :2], axis=1)
    return float(np.sqrt(np.mean(distance**2))), float(distance.max())


def fit_tables(loaded: list[clip_io.Clip], quick: bool, results: Results) -> list[Table]:
    degrees = (1, 3, 5) if quick else tuple(range(1, 9))
    tolerance = f"lowest with RMS ≤ {FIT_TOLERANCE:g} leg"
    poly = Table(
        "Polynomial fit error by degree: RMS / max (cm), the polynomial itself",
        ["clip", "leg m", *(f"deg {d}" for d in degrees), f"degree {tolerance}"],
    )
    spline = Table(
        "Direct B-spline fit error by control points: RMS / max (cm)",
        ["clip", *(f"{k} pts" for k in CONTROL_COUNTS), "default rule", f"points {tolerance}"],
    )
    for clip in loaded:
        result = results[clip.name]
        track = clip.track
        limit = FIT_TOLERANCE * clip.leg_length
        cells = []
        for degree in degrees:
            path, _ = fit_polynomial(track, degree)
            rms, worst = same_time_error(track, path.evaluate(track.time_parameter))
            result.poly_rms[degree] = rms
            cells.append(_pair(rms, worst))
        good = [d for d in degrees if result.poly_rms[d] <= limit]
        poly.add(clip.short, clip.leg_length, *cells, good[0] if good else f"> {degrees[-1]}")
        cells = []
        counts = [(str(k), k) for k in CONTROL_COUNTS] + [("default", result.default_points)]
        for key, count in counts:
            if count > len(track):
                cells.append("–")
                continue
            fit = _fit(clip, "BSPLINE", count)
            rms, worst = same_time_error(track, fit.curve.evaluate(track.time_parameter, 0)[0])
            result.spline_rms[key] = rms
            cells.append(_pair(rms, worst))
        cells[-1] = f"{result.default_points} pts: {cells[-1]}"
        good = [k for k in CONTROL_COUNTS if result.spline_rms.get(str(k), np.inf) <= limit]
        spline.add(clip.short, *cells, good[0] if good else f"> {CONTROL_COUNTS[-1]}")
    poly.notes = [
        "The polynomial itself (Legendre least squares, `core.fit.fit_polynomial`); a degree "
        "≥ 4 polynomial is then approximated by the cubic NURBS the animator drags.",
    ]
    spline.notes = [
        "Both fit tables measure the horizontal distance from the root to the path point at "
        "the same normalized time (Gleicher's fit error), computed here, not "
        "`PathFit.rms` (which core now measures to the closest point near that time).",
        "Default rule: `core.fit.default_control_points(track, 4, units_per_metre=1, fps, "
        "method='POLYNOMIAL')`, "
        "about one point per metre of travel or per second, whichever is more (4 to 48).",
    ]
    return [poly, spline]


def identity_table(loaded: list[clip_io.Clip], results: Results) -> tuple[Table, bool]:
    table = Table(
        "Identity (unedited path): max position error (m) / max rotation error (rad)",
        ["clip", "fit", *PROGRESS_MODES, "float precision"],
    )
    ok = True
    for clip in loaded:
        extent = float(np.abs(clip.track.positions).max())
        for method in FITS:
            fit = _fit(clip, method, results[clip.name].default_points)
            cells = []
            worst = 0.0
            for mode in PROGRESS_MODES:
                solved = solve(bind(clip.track, fit.curve, mode, fps=clip.fps,
                                    parameter_frames=fit.parameter_frames), fit.curve)
                position = float(np.abs(solved.positions - clip.track.positions).max())
                angle = float(rotation_angle(solved.rotations, clip.track.rotations).max())
                worst = max(worst, position / extent, angle)
                cells.append(f"{position:.1e} / {angle:.1e}")
            met = worst <= IDENTITY_TOLERANCE
            ok &= met
            table.add(clip.short, method, *cells, verdict(met))
    table.notes = [
        f"Float precision: position error ≤ {IDENTITY_TOLERANCE:g} × the clip's largest "
        f"coordinate and rotation error ≤ {IDENTITY_TOLERANCE:g} rad.",
    ]
    return table, ok


def bend_table(loaded: list[clip_io.Clip], results: Results) -> Table:
    table = Table(
        "Path bent 90°: speed kept and path following",
        [
            "clip",
            "fit",
            "progress",
            "speed err median %",
            "speed err p95 %",
            "length new/old",
            "frames past end %",
            "mean dist old cm",
            "mean dist new cm",
            "new / old",
            "max step new / src",
        ],
    )
    for clip in loaded:
        track = clip.track
        source_speed = horizontal_speed(track.positions, clip.fps)
        moving = ~standing_mask(track.positions, clip.fps)
        source_step = max_step(track.positions)
        for method in FITS:
            fit = _fit(clip, method, results[clip.name].default_points)
            bent = NurbsCurve(bend_points(fit.curve.points), order=ORDER)
            old_distance = float(distance_to_path(track.positions, fit.curve).mean())
            for mode in PROGRESS_MODES:
                binding = bind(track, fit.curve, mode, fps=clip.fps,
                               parameter_frames=fit.parameter_frames)
                solved = solve(binding, bent)
                speed = horizontal_speed(solved.positions, clip.fps)
                median = p95 = float("nan")
                if moving.any():
                    error = np.abs(speed[moving] - source_speed[moving]) / source_speed[moving]
                    median, p95 = float(np.median(error)), float(np.percentile(error, 95))
                past = 0.0
                if mode != "TIME":
                    past = float(np.mean(binding.distance > solved.path_length))
                new_distance = float(distance_to_path(solved.positions, bent).mean())
                ratio = new_distance / old_distance if old_distance > 0 else float("nan")
                step = max_step(solved.positions)
                results[clip.name].bend[(method, mode)] = {
                    "median": median,
                    "p95": p95,
                    "follow": ratio,
                    "jump": (step - source_step) / clip.leg_length,
                }
                table.add(
                    clip.short,
                    method,
                    mode,
                    100 * median if moving.any() else "no moving frames",
                    100 * p95 if moving.any() else "–",
                    solved.path_length / binding.original_length,
                    100 * past,
                    100 * old_distance,
                    100 * new_distance,
                    ratio,
                    step / source_step,
                )
    table.notes = [
        "Speed error on the frames that are not standing. TIME progress changes the speed "
        "where the path stretches; ARC_LENGTH and PROJECTED should keep it. Distances are to "
        "the curve extended straight past its ends (where the solver puts frames whose arc "
        "length is beyond a shorter edited path); 'frames past end' counts those frames. "
        "Max step: the largest horizontal root move between two frames, result over source "
        "(a jump of the root shows as a large ratio).",
    ]
    return table


def max_step(positions: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(positions[:, :2], axis=0), axis=1).max())


def drift_tables(loaded: list[clip_io.Clip], results: Results) -> list[Table]:
    tables = []
    for method in FITS:
        table = Table(
            f"Standing drift after the 90° bend ({method} fit), % of leg length",
            [
                "clip",
                "standing runs",
                "source worst",
                *(f"{m} worst / excess" for m in PROGRESS_MODES),
                "worst-excess run (ARC_LENGTH)",
            ],
        )
        for clip in loaded:
            track = clip.track
            standing = runs(standing_mask(track.positions, clip.fps))
            if not standing:
                continue
            fit = _fit(clip, method, results[clip.name].default_points)
            bent = NurbsCurve(bend_points(fit.curve.points), order=ORDER)
            source = np.array([run_drift(track.positions, a, b) for a, b in standing])
            leg = clip.leg_length
            cells = []
            where = ""
            for mode in PROGRESS_MODES:
                solved = solve(bind(track, fit.curve, mode, fps=clip.fps,
                                    parameter_frames=fit.parameter_frames), bent)
                drift = np.array([run_drift(solved.positions, a, b) for a, b in standing])
                excess = drift - source
                results[clip.name].drift[(method, mode)] = float(excess.max()) / leg
                cells.append(f"{100 * drift.max() / leg:.1f} / {100 * excess.max() / leg:.1f}")
                if mode == "ARC_LENGTH":
                    start, stop = standing[int(np.argmax(excess))]
                    offset = clip.dropped_tpose / clip.fps
                    where = f"{start / clip.fps + offset:.2f}–{stop / clip.fps + offset:.2f} s"
            table.add(clip.short, len(standing), 100 * source.max() / leg, *cells, where)
        table.notes = [
            "Worst: the largest drift over any standing run. Excess: the largest amount by "
            "which a run drifts more than the same run in the source. Times are file times.",
        ]
        tables.append(table)
    return tables


def pause_note(loaded: list[clip_io.Clip]) -> list[str]:
    notes = []
    for clip in loaded:
        if clip.name.startswith(("cmu_131_02", "cmu_01_01")):
            offset = clip.dropped_tpose / clip.fps
            spans = [
                f"{a / clip.fps + offset:.2f}–{(b - 1) / clip.fps + offset:.2f}"
                for a, b in runs(standing_mask(clip.track.positions, clip.fps))
            ]
            notes.append(f"Standing runs in {clip.short} (s): {', '.join(spans)}.")
    return notes


def _reduce(values: list[float], how) -> float:
    array = np.array(values, dtype=float)
    return float(how(array[np.isfinite(array)])) if np.isfinite(array).any() else float("nan")


def progress_winner(results: list[ClipResult], method: str) -> tuple[str, dict[str, dict]]:
    """Lexicographic: keeps speed, then the smallest worst artefact, then p95 speed error.

    A mode keeps speed when its median relative speed error is <= SPEED_KEPT on every clip
    with moving frames. The artefact of a clip is the larger of the standing-drift excess
    and the jump excess (largest root step beyond the source's), in leg lengths; the
    worst over the clips counts, and values within ARTEFACT_TIE of the best tie.
    """
    stats: dict[str, dict] = {}
    for mode in PROGRESS_MODES:
        rows = [r.bend[(method, mode)] for r in results]
        drift = [r.drift.get((method, mode), np.nan) for r in results]
        jump = [row["jump"] for row in rows]
        artefact = [np.nanmax([d, j]) for d, j in zip(drift, jump)]
        stats[mode] = {
            "worst median speed err": _reduce([row["median"] for row in rows], np.max),
            "worst drift excess": _reduce(drift, np.max),
            "worst jump excess": _reduce(jump, np.max),
            "worst artefact": _reduce(artefact, np.max),
            "median p95 speed err": _reduce([row["p95"] for row in rows], np.median),
        }
        stats[mode]["keeps speed"] = bool(stats[mode]["worst median speed err"] <= SPEED_KEPT)
    pool = [m for m in PROGRESS_MODES if stats[m]["keeps speed"]] or list(PROGRESS_MODES)
    best = min(stats[m]["worst artefact"] for m in pool)
    pool = [m for m in pool if stats[m]["worst artefact"] <= best + ARTEFACT_TIE]
    winner = min(pool, key=lambda m: (stats[m]["median p95 speed err"], PROGRESS_MODES.index(m)))
    return winner, stats


def defaults(results: list[ClipResult]) -> tuple[Table, list[str]]:
    """Which progress mode and control-point rule the numbers favour, by stated criteria."""
    table = Table(
        "Defaults: progress-mode criteria (all %, over the clips)",
        [
            "fit",
            "progress",
            "worst median speed err",
            "keeps speed",
            "worst drift excess (% leg)",
            "worst jump excess (% leg)",
            "worst artefact (% leg)",
            "median p95 speed err",
        ],
    )
    lines = [
        "Progress mode, criterion: (1) it keeps speed — median relative speed error on the "
        f"moving frames ≤ {100 * SPEED_KEPT:g}% on every clip; (2) among those, the smallest "
        "worst artefact over the clips, the artefact of a clip being the larger of its "
        "standing-drift excess and its jump excess (largest root step between two frames "
        f"beyond the source's), in leg lengths, within {100 * ARTEFACT_TIE:g}% of a leg length "
        "counting as a tie; (3) then the lowest median p95 speed error.",
    ]
    winners = {}
    artefacts = {}
    for method in FITS:
        winner, stats = progress_winner(results, method)
        winners[method] = winner
        artefacts[method] = stats[winner]["worst artefact"]
        for mode in PROGRESS_MODES:
            row = stats[mode]
            table.add(
                method,
                f"**{mode}**" if mode == winner else mode,
                100 * row["worst median speed err"],
                row["keeps speed"],
                100 * row["worst drift excess"],
                100 * row["worst jump excess"],
                100 * row["worst artefact"],
                100 * row["median p95 speed err"],
            )
    best_fit = min(FITS, key=lambda m: artefacts[m])
    lines.append(
        "**Progress mode: "
        + "; ".join(f"{winners[m]} with the {m} fit" for m in FITS)
        + f"** (over {len(results)} clips). Smallest worst artefact of the two: "
        f"**{winners[best_fit]} with the {best_fit} fit** "
        f"({100 * artefacts[best_fit]:.1f}% of a leg length)."
    )
    rules = [str(k) for k in CONTROL_COUNTS] + ["default"]
    scored = []
    for rule in rules:
        met = [r for r in results if r.spline_rms.get(rule, np.inf) <= FIT_TOLERANCE * r.leg]
        counts = [r.default_points if rule == "default" else int(rule) for r in results]
        scored.append((rule, len(met), float(np.mean(counts))))
    scored.sort(key=lambda item: (-item[1], item[2]))
    rule, met, mean_points = scored[0]
    name = "the default rule" if rule == "default" else f"{rule} points"
    lines.append(
        f"Control points, criterion: the direct B-spline fit RMS ≤ {FIT_TOLERANCE:g} leg "
        "lengths on the most clips, ties to the fewest points on average. "
        f"**Control points: {name}**, within tolerance on {met} of {len(results)} clips with "
        f"{mean_points:.1f} points on average. All rules (clips within / mean points): "
        + ", ".join(f"{r} {m}/{len(results)} ({p:.1f})" for r, m, p in scored)
        + "."
    )
    tighter = sum(
        1
        for r in results
        if r.spline_rms.get("default", np.inf) < r.poly_rms.get(DEFAULT_DEGREE, np.inf)
    )
    lines.append(
        "Fit method: at the default control points the direct B-spline fit has a lower RMS "
        f"than the cubic polynomial on {tighter} of {len(results)} clips."
    )
    return table, lines


def run(quick: bool) -> tuple[Section, dict]:
    section = Section("Quality on the shared clips")
    paths, note = clip_io.available(quick)
    if note:
        section.text.append(f"Note: {note}.")
    section.text.append(
        "These tables fit with the methods named in them (the cubic polynomial, Gleicher's "
        "and the default before Auto, and the direct B-spline) at the polynomial rule's "
        "control points, set explicitly so that their figures stay comparable; the default "
        "fit, Auto, is measured in *Fit at default settings*.")
    if not paths:
        return section, {"ok": True, "results": [], "defaults": []}
    loaded = [clip_io.load(p) for p in paths]
    table = Table(
        "Clips (motion joint, Z-up metres, leading T-pose frames dropped)",
        ["clip", "joint", "frames", "fps", "units", "leg m", "travel m", "default pts"],
    )
    results: dict[str, ClipResult] = {}
    for clip in loaded:
        points = default_control_points(clip.track, ORDER, units_per_metre=1.0, fps=clip.fps,
                                        method="POLYNOMIAL")
        results[clip.name] = ClipResult(clip.name, clip.leg_length, default_points=points)
        table.add(
            clip.short,
            clip.joint,
            f"{len(clip.track)} (−{clip.dropped_tpose})",
            round(clip.fps, 3),
            clip.scale_source,
            clip.leg_length,
            clip.track.travel(),
            points,
        )
    section.tables.append(table)
    section.tables.extend(fit_tables(loaded, quick, results))
    identity, ok = identity_table(loaded, results)
    section.tables.append(identity)
    section.tables.append(bend_table(loaded, results))
    drifts = drift_tables(loaded, results)
    drifts[0].notes.extend(pause_note(loaded))
    section.tables.extend(drifts)
    values = list(results.values())
    defaults_table, lines = defaults(values)
    return section, {
        "ok": ok,
        "results": values,
        "defaults": lines,
        "defaults_table": defaults_table,
        "loaded": loaded,
    }
