"""The report JSON of a batch ``apply`` (``REPORT_FORMAT``), built from plain numbers.

One document per clip, the same whichever route measured it (``blender.report`` on the
armature's actions, ``core.take_report`` on the file's channels). Lengths are metres
(Blender's world after the import, Z up), times seconds, frames the scene's frame
numbers; the units of every field are written into the document (``UNITS``). The foot
contacts are listed once, per foot (``contacts``); the slide during them is given for
the source, the new path unlocked and (with ``--feet lock``) locked (``feet``), per frame
and per second (per frame x the scene's frame rate).
"""

from __future__ import annotations

import numpy as np

REPORT_FORMAT = "mocap-path-report/1"
UNITS = {
    "length": "m",
    "time": "s",
    "frames": "scene frame numbers; contact intervals [first, last], both planted",
    "fps": "frames per second: the nearest common rate to 1 / frame_time_s (fps_exact)",
    "slide.mean, slide.max": "m per frame (the planted point's horizontal step)",
    "slide.mean_per_s, slide.max_per_s": "m per second (per frame x fps)",
    "slide.mean_pct, slide.max_pct": "% of the foot's leg_length per frame",
    "slide.max_drift": "m from where the contact started; max_drift_pct: % of leg_length",
    "slide.skating_ratio": "share (0-1) of contact steps over skate_threshold (m per frame)",
}
TIMING_UNITS = {
    "timing.loop.frames": "the loop's first and last scene frames (both played)",
    "timing.loop.seam_error_pct_leg": "% of a leg (the seam's point-cloud distance)",
    "timing.travel_scale": "the strides' stretch (x the clip's ground travel)",
    "timing.playback_rate": "source frames per output frame (x the clip's rate); "
    "time_warp: output frames per source frame (1 / its mean)",
    "timing.marks": "distance and reached: m along the curve on the mark's frame",
    "timing.demanded_speed": "per segment up to each mark: x the clip's speed",
    "timing.contacts": "the timed motion's carried foot contacts, scene frames",
}
SLIDE_KEYS = ("steps", "mean", "max", "mean_pct", "max_pct", "max_drift", "max_drift_pct",
              "skating_ratio", "skate_threshold")
# NTSC rates (n * 1000 / 1001), besides the whole numbers, that a frame time can stand for
_NTSC_BASES = (24, 30, 48, 60, 120, 240)


def nominal_fps(frame_time: float) -> float:
    """The frame rate a frame time (s) stands for: a whole number (30, 120) or an NTSC
    rate (29.97, 59.94) whose frame time is within 1e-4 relative or 5 us of it (BVH files
    write frame times to 5-7 digits: 0.033333 is 30.00003 fps), else ``1 / frame_time``
    to 3 decimals."""
    exact = 1.0 / frame_time
    whole = max(1.0, float(round(exact)))
    candidates = [whole, *(n * 1000.0 / 1001.0 for n in _NTSC_BASES)]
    best = min(candidates, key=lambda rate: abs(1.0 / rate - frame_time))
    if abs(1.0 / best - frame_time) <= max(1e-4 * frame_time, 5e-6):
        return int(best) if best == whole else round(best, 3)
    return round(exact, 3)


def horizontal_travel(positions: np.ndarray) -> float:
    """Summed horizontal (x, y) frame-to-frame step of ``positions`` (N, 3), metres."""
    return float(np.linalg.norm(np.diff(positions[:, :2], axis=0), axis=1).sum())


def timings_seconds(timings: dict[str, float]) -> dict[str, float]:
    """The stages' seconds, to 0.1 ms."""
    return {name: round(value, 4) for name, value in timings.items()}


def foot_contacts(intervals, leg_length: float) -> dict:
    """One foot's contacts: ``intervals`` [first, last] scene frames (both planted), their
    frame count and the leg length (m) the slides' % are of."""
    rows = [[int(round(a)), int(round(b))] for a, b in intervals]
    return {"intervals": rows, "frame_count": int(sum(b - a + 1 for a, b in rows)),
            "leg_length": float(leg_length)}


def slide_figures(slide: dict, fps: float) -> dict:
    """``core.contacts.foot_slide``'s figures kept in the report, with the per-frame
    mean and max also per second (x ``fps``, the scene's frame rate)."""
    kept = {key: slide[key] for key in SLIDE_KEYS if key in slide}
    kept["mean_per_s"] = slide["mean"] * fps
    kept["max_per_s"] = slide["max"] * fps
    return kept


def report_document(
    *,
    frames: int,
    frame_time: float,
    motion_bone: str,
    fitted_frames: tuple[float, float],
    progress: str,
    orientation: str,
    fit_rms: float,
    fit_max: float,
    quality: dict | None,
    path_length: tuple[float, float],
    root_travel: tuple[float, float],
    timings: dict[str, float],
    contacts: dict[str, dict],
    slides: dict[str, dict[str, dict]],
    fps: float,
) -> dict:
    """The report of one applied clip.

    ``frame_time`` s; ``fitted_frames`` the first and last fitted key frames; ``fit_rms``,
    ``fit_max`` m (the fit of the source with the path file's settings) and ``quality``
    its ``FitQuality.as_dict()``; ``path_length`` and ``root_travel`` (original, new) m;
    ``contacts`` per foot (``foot_contacts``); ``slides`` per stage (source, unlocked,
    locked) per foot ``core.contacts.foot_slide``'s dict; ``fps`` the scene's frame rate
    the slides are per second at.
    """
    fit = {"rms": float(fit_rms), "max": float(fit_max)}
    if quality is not None:
        fit["quality"] = quality
    return {
        "format": REPORT_FORMAT,
        "units": dict(UNITS),
        "frames": int(frames),
        "fps": nominal_fps(frame_time),
        "fps_exact": 1.0 / frame_time,
        "frame_time_s": float(frame_time),
        "motion_bone": motion_bone,
        "fitted_frames": [float(fitted_frames[0]), float(fitted_frames[1])],
        "progress": progress,
        "orientation": orientation,
        "fit": fit,
        "path_length": {"original": float(path_length[0]), "new": float(path_length[1])},
        "root_travel": {"original": float(root_travel[0]), "new": float(root_travel[1])},
        "timings_s": timings_seconds(timings),
        "contacts": contacts,
        "feet": {stage: {foot: {"slide": slide_figures(slide, fps)}
                         for foot, slide in per_foot.items()}
                 for stage, per_foot in slides.items()},
    }


def timing_document(timed, speed: float, contacts: dict[str, list], legs: dict[str, float]) -> dict:
    """The report's ``timing`` section of a ``core.timing.TimedMotion``: Length, the
    requested ``speed``, the output's frames, the loop (scene frames, seam error in % of
    a leg, cycles) and its count, the travel scale, the playback rate and time warp,
    the marks met (resolved distance, frame, the distance reached there, m), the speed
    each segment demands (x the clip's) and per foot the carried ``contacts`` (scene
    frame intervals; ``legs`` their leg lengths, m)."""
    first = int(timed.first_frame)
    loop = timed.loop
    times, rates = np.asarray(timed.times, dtype=float), np.asarray(timed.rates, dtype=float)
    mean = float(times[-1] - times[0]) / max(len(times) - 1, 1)
    return {
        "length": str(timed.length),
        "speed": float(speed),
        "first_frame": first,
        "end_frame": int(timed.end_frame),
        "frames": int(len(timed.motion)),
        "loop": None if loop is None else {
            "frames": [first + int(loop.start), first + int(loop.stop) - 1],
            "seam_error_pct_leg": float(loop.error_pct),
            "cycles": int(loop.cycles)},
        "loop_count": int(timed.count),
        "travel_scale": float(timed.travel_scale),
        "playback_rate": {"mean": mean, "min": float(rates.min()), "max": float(rates.max())},
        "time_warp": 1.0 / mean if mean > 0.0 else None,
        "marks": [{"distance": float(mark.distance), "frame": int(mark.frame),
                   "reached": float(reached)}
                  for mark, reached in zip(timed.marks, timed.mark_distances, strict=True)],
        "demanded_speed": [float(value) for value in timed.demanded],
        "contacts": {foot: foot_contacts(rows, legs[foot]) for foot, rows in contacts.items()},
    }


def with_timing(document: dict, timing: dict, slides: dict[str, dict] | None = None,
                travel: float | None = None, fps: float | None = None) -> dict:
    """``document`` of a timed apply: its ``timing`` section and units, the timed stages'
    ``slides`` (per stage per foot ``core.contacts.foot_slide``'s dict, at ``fps``)
    replacing those of the untimed solve, and the root's new ``travel`` (m)."""
    result = {**document, "units": {**document["units"], **TIMING_UNITS}, "timing": timing}
    if slides is not None:
        feet = {"source": document["feet"]["source"]}
        feet.update({stage: {foot: {"slide": slide_figures(slide, fps)}
                             for foot, slide in per_foot.items()}
                     for stage, per_foot in slides.items()})
        result["feet"] = feet
    if travel is not None:
        result["root_travel"] = {**document["root_travel"], "new": float(travel)}
    return result
