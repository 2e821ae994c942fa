"""The path file, ``"format": "mocap-path/1"``: a curve in Blender world space plus the fit.

    {"format": "mocap-path/1", "space": "world", "up": "Z",
     "curve": {"type": "NURBS", "order": 4, "endpoint": true,
               "points": [[x, y, z], ...], "weights": [...]},
     "fit": {"degree": 3, "control_points": 8, "order": 4, "method": "POLYNOMIAL",
             "curve": "NURBS", "frames": [first, last], "bone": "Hips",
             "follow_height": false, "scale": 0.01, "progress": "PROJECTED",
             "rms": 0.01, "max": 0.03}}

A Bezier curve is ``{"type": "BEZIER", "points": [{"co": [...], "left": [...],
"right": [...]}, ...]}``, a polyline ``{"type": "POLY", "points": [[x, y, z], ...]}``;
any of the three may say ``"cyclic": true`` (closed: the motion walks round it), a NURBS
``"bezier": true`` (Blender's Bezier knots). World
is Blender's world after import with the importer's default axes (BVH +Y up becomes +Z:
Blender (x, y, z) = BVH (x, -z, y)), times the scale.

A file with a ``curve`` and no ``fit`` section is a drawn curve to follow: the clip is
fitted with the add-on's defaults (``DEFAULT_FIT``: Auto, NURBS, the scale guessed) and
the motion bent onto the curve, starting at its start, facing along it.

Every value is checked on reading (``read_path_file``) and refused, never coerced, with
the file, the key and what was expected: coordinates finite and at most ``MAX_COORDINATE``
metres in size, at most ``MAX_POINTS`` points, weights finite in
[``MIN_WEIGHT``, ``MAX_WEIGHT``], whole numbers where the fit needs them (``true`` and
``3.7`` are not), ``follow_height`` a boolean, ``scale`` 0 (guess) to ``MAX_SCALE``.

Timing (optional, ``read_timing``; the batch's ``--mark``, ``--end-frame``, ``--length``
and ``--speed`` override it): ``"timing": [{"distance": 4.5, "frame": 120},
{"distance": "end", "frame": 240}]`` marks (metres along the curve, 0 or more, or
``"end"``: the curve's end; whole scene frames), ``"length": "clip"`` or ``"curve"`` and
``"speed": 1.0`` (above 0, x the clip's).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .curves import BezierCurve, NurbsCurve, PolyCurve
from .fit import CURVE_TYPES, METHODS
from .progress import PROGRESS_MODES

FORMAT = "mocap-path/1"
MAX_COORDINATE = 1e5  # metres: Blender keeps curve points in float32 (about 1 cm there)
MAX_POINTS = 100_000  # control points or Bezier points of one path
MIN_WEIGHT, MAX_WEIGHT = 1e-6, 1e6
MAX_SCALE = 1000.0  # metres per BVH unit
# the panel's ranges (never clamped): whole numbers of the fit section
FIT_RANGES = {"degree": (1, 12), "control_points": (0, 64), "order": (2, 6)}
FIT_CHOICES = {"method": METHODS, "curve": CURVE_TYPES, "progress": PROGRESS_MODES}
CURVE_KINDS = ("NURBS", "BEZIER", "POLY")
# a curve-only file (no fit section): Fit Path's defaults (blender.properties)
DEFAULT_FIT = {"method": "AUTO", "curve": "NURBS", "degree": 3, "control_points": 0,
               "order": 4, "follow_height": False, "scale": 0.0}


class PathFileError(ValueError):
    """A path file that cannot be used; the message names the file and the problem."""


def _shown(value) -> str:
    """A value as the file spells it, shortened."""
    try:
        text = json.dumps(value, allow_nan=True)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    return text if len(text) <= 40 else text[:40] + "..."


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _whole(value, where: str, low: int, high: int) -> int:
    """``value`` if it is a whole number (not a boolean, not 3.0) in [low, high]."""
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise PathFileError(f"{where}: expected a whole number {low} to {high}, "
                            f"got {_shown(value)}")
    return value


def _finite(value, where: str, low: float, high: float) -> float:
    """``value`` if it is a number (not a boolean) in [low, high] (so not NaN)."""
    if not _is_number(value):
        raise PathFileError(f"{where}: expected a number, got {_shown(value)}")
    try:
        number = float(value)
    except OverflowError:
        number = float("inf")
    if not low <= number <= high:  # NaN fails too
        raise PathFileError(f"{where}: expected a number {low:g} to {high:g}, "
                            f"got {_shown(value)}")
    return number


def validate_fit(fit, where: str) -> dict:
    """The fit section, every known key checked (unknown keys are kept, unread)."""
    if not isinstance(fit, dict):
        raise PathFileError(f"{where}: expected an object, got {_shown(fit)}")
    for key, (low, high) in FIT_RANGES.items():
        if fit.get(key) is not None:
            _whole(fit[key], f"{where}: {key}", low, high)
    for key, choices in FIT_CHOICES.items():
        value = fit.get(key)
        if value is not None and (not isinstance(value, str) or value.upper() not in choices):
            raise PathFileError(f"{where}: {key}: expected one of {', '.join(choices)}, "
                                f"got {_shown(value)}")
    frames = fit.get("frames")
    if frames is not None:
        whole = isinstance(frames, list) and len(frames) == 2 and all(
            isinstance(frame, int) and not isinstance(frame, bool) for frame in frames)
        if not (whole and 1 <= frames[0] < frames[1]):
            raise PathFileError(f"{where}: frames: expected [first, last], whole frame numbers "
                                f"with 1 <= first < last, got {_shown(frames)}")
    if fit.get("bone") is not None and not isinstance(fit["bone"], str):
        raise PathFileError(f"{where}: bone: expected a bone name, got {_shown(fit['bone'])}")
    if "follow_height" in fit and not isinstance(fit["follow_height"], bool):
        raise PathFileError(f"{where}: follow_height: expected true or false, "
                            f"got {_shown(fit['follow_height'])}")
    if fit.get("scale") is not None:
        _finite(fit["scale"], f"{where}: scale (metres per BVH unit, 0 to guess)", 0.0,
                MAX_SCALE)
    for key in ("rms", "max"):
        if fit.get(key) is not None:
            _finite(fit[key], f"{where}: {key} (metres)", 0.0, MAX_COORDINATE)
    return fit


def curve_to_dict(curve) -> dict:
    """The ``curve`` object of a path file (``cyclic`` only when the curve is closed)."""
    if isinstance(curve, BezierCurve):
        data = {
            "type": "BEZIER",
            "points": [
                {"co": co.tolist(), "left": left.tolist(), "right": right.tolist()}
                for co, left, right in zip(curve.co, curve.left, curve.right, strict=True)
            ],
        }
    elif isinstance(curve, PolyCurve):
        data = {"type": "POLY", "points": curve.points.tolist()}
    else:
        data = {
            "type": "NURBS",
            "order": int(curve.order),
            "endpoint": bool(curve.endpoint),
            "points": curve.points.tolist(),
            "weights": curve.weights.tolist(),
        }
        if curve.bezier:
            data["bezier"] = True
    if curve.cyclic:
        data["cyclic"] = True
    return data


def _vectors(values, where: str) -> np.ndarray:
    """(N, 3) coordinates: lists of three numbers (no booleans), each finite and at most
    MAX_COORDINATE in size."""
    if not isinstance(values, list) or not all(
            isinstance(row, list) and len(row) == 3 and all(map(_is_number, row))
            for row in values):
        raise PathFileError(f"{where}: points must be [x, y, z] triples of numbers")
    try:
        array = np.array(values, dtype=float).reshape(-1, 3)
    except OverflowError:
        array = np.full((1, 3), np.inf)
    bad = ~(np.abs(array) <= MAX_COORDINATE)  # NaN and infinity too
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        raise PathFileError(f"{where}: point {row}: expected finite coordinates at most "
                            f"{MAX_COORDINATE:g} m in size, got {_shown(values[row])}")
    return array


def curve_from_dict(data: dict, where: str = "curve"):
    """The curve of a path file's ``curve`` object; PathFileError names what is wrong."""
    if not isinstance(data, dict):
        raise PathFileError(f"{where}: must be an object with a type and points")
    kind = data.get("type")
    points = data.get("points")
    if not isinstance(points, list):
        raise PathFileError(f"{where}: no points list")
    if len(points) > MAX_POINTS:
        raise PathFileError(f"{where}: {len(points)} points: at most {MAX_POINTS} are "
                            "supported")
    if kind not in CURVE_KINDS:
        raise PathFileError(f"{where}: unknown curve type {_shown(kind)} (use "
                            f"{', '.join(CURVE_KINDS)})")
    cyclic = data.get("cyclic", False)
    if not isinstance(cyclic, bool):
        raise PathFileError(f"{where}: cyclic: expected true or false, got {_shown(cyclic)}")
    try:
        curve = _curve_of_kind(kind, data, points, cyclic, where)
    except PathFileError:
        raise
    except ValueError as error:
        raise PathFileError(f"{where}: {error}") from error
    _check_extent(curve, where)
    return curve


def _check_extent(curve, where: str) -> None:
    """Refuse a curve all of whose points are at one place: it has no length to follow."""
    if isinstance(curve, BezierCurve):
        points = np.vstack((curve.co, curve.left, curve.right))
    else:
        points = curve.points
    if np.ptp(points, axis=0).max() == 0.0:
        raise PathFileError(f"{where}: all its points are at one place {_shown(points[0].tolist())}"
                            ": the curve has no length to follow")


def _curve_of_kind(kind: str, data: dict, points: list, cyclic: bool, where: str):
    """The curve of a checked ``type``; ValueError or PathFileError when unusable."""
    if kind == "POLY":
        co = _vectors(points, where)
        if len(co) < 2:
            raise PathFileError(f"{where}: a Poly path needs at least 2 points, got {len(co)}")
        return PolyCurve(co, cyclic=cyclic)
    if kind == "BEZIER":
        if len(points) < 2:
            raise PathFileError(f"{where}: a Bezier path needs at least 2 points, "
                                f"got {len(points)}")
        if not all(isinstance(p, dict) and {"co", "left", "right"} <= p.keys()
                   for p in points):
            raise PathFileError(f"{where}: Bezier points need co, left and right")
        co, left, right = (_vectors([p[key] for p in points], f"{where}: {key}")
                           for key in ("co", "left", "right"))
        return BezierCurve(co, left, right, cyclic=cyclic)
    order = _whole(data.get("order", 4), f"{where}: order", 2, 6)
    for flag in ("endpoint", "bezier"):
        if not isinstance(data.get(flag, flag == "endpoint"), bool):
            raise PathFileError(f"{where}: {flag}: expected true or false, "
                                f"got {_shown(data[flag])}")
    co = _vectors(points, where)
    if len(co) < order:
        raise PathFileError(
            f"{where}: {len(co)} points are too few for order {order}: "
            f"a NURBS path needs at least {order}"
        )
    weights = data.get("weights")
    if weights is not None:
        if not isinstance(weights, list) or len(weights) != len(co):
            raise PathFileError(f"{where}: weights: expected one number per point "
                                f"({len(co)})")
        weights = [_finite(w, f"{where}: weights: {i}", MIN_WEIGHT, MAX_WEIGHT)
                   for i, w in enumerate(weights)]
    return NurbsCurve(co, order=order, weights=weights, endpoint=data.get("endpoint", True),
                      cyclic=cyclic, bezier=data.get("bezier", False))


def make_document(curve, fit: dict) -> dict:
    return {"format": FORMAT, "space": "world", "up": "Z", "curve": curve_to_dict(curve),
            "fit": fit}


def read_path_file(path: str | os.PathLike) -> tuple[object, dict]:
    """The curve and the fit section of a path file; ``PathFileError`` if unusable.

    A file without a fit section (a drawn curve) gets a copy of ``DEFAULT_FIT``."""
    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as error:
        raise PathFileError(f"{name}: cannot read the path file ({error.strerror})") from error
    except UnicodeDecodeError as error:
        raise PathFileError(f"{name}: not a text file (byte {error.start} is not UTF-8)") from error
    try:
        document = json.loads(text)
    except json.JSONDecodeError as error:
        raise PathFileError(
            f"{name}:{error.lineno}: not valid JSON ({error.msg})"
        ) from error
    except ValueError as error:  # e.g. an integer of more than 4300 digits
        raise PathFileError(f"{name}: not a usable JSON file ({error})") from error
    except RecursionError as error:  # the decoder recurses once per nested [ or {
        raise PathFileError(f"{name}: JSON nested too deeply (a path file is 4 levels "
                            "deep)") from error
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        found = document.get("format") if isinstance(document, dict) else None
        raise PathFileError(f"{name}: not a {FORMAT} path file (format is {found!r})")
    if document.get("space", "world") != "world" or document.get("up", "Z") != "Z":
        raise PathFileError(f"{name}: only world space with Z up is supported")
    if "curve" not in document:
        raise PathFileError(f"{name}: no curve section (a path file holds the curve to "
                            "follow, and optionally the fit)")
    fit = document.get("fit", dict(DEFAULT_FIT))
    validate_fit(fit, f"{name}: fit section")
    curve = curve_from_dict(document.get("curve"), f"{name}: curve")
    return curve, fit


def write_json_atomic(path: str | os.PathLike, document: dict) -> None:
    """Write JSON to a temporary file beside ``path`` and rename it into place."""
    target = Path(path)
    if not target.parent.is_dir():
        raise FileNotFoundError(f"{target.parent}: output folder does not exist")
    handle, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.",
                                         suffix=".tmp")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            json.dump(document, stream, indent=2)
            stream.write("\n")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp made it 0600
        os.replace(temporary, target)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


TIMING_LENGTHS = ("clip", "curve")
END_DISTANCE = "end"  # a timing entry's distance: the curve's end


def validate_timing(document: dict, where: str) -> dict:
    """The path file's timing keys, checked: ``{"marks": [(distance or None for the end,
    frame), ...] or None, "length": "clip" | "curve" | None, "speed": float | None}``
    (None: not given)."""
    marks = None
    if document.get("timing") is not None:
        entries = document["timing"]
        if not isinstance(entries, list):
            raise PathFileError(f"{where}: timing: expected a list of {{\"distance\": D, "
                                f"\"frame\": F}} marks, got {_shown(entries)}")
        marks = []
        for index, entry in enumerate(entries, start=1):
            at = f"{where}: timing mark {index}"
            if not isinstance(entry, dict) or "distance" not in entry or "frame" not in entry:
                raise PathFileError(f"{at}: expected {{\"distance\": D, \"frame\": F}}, got "
                                    f"{_shown(entry)}")
            distance = entry["distance"]
            if distance == END_DISTANCE:
                distance = None
            elif not _is_number(distance) or not np.isfinite(distance) or distance < 0:
                raise PathFileError(f"{at}: distance: expected metres along the curve, 0 or "
                                    f"more, or \"end\", got {_shown(distance)}")
            frame = entry["frame"]
            if not _is_number(frame) or not float(frame).is_integer():
                raise PathFileError(f"{at}: frame: expected a whole scene frame number, got "
                                    f"{_shown(frame)}")
            marks.append((None if distance is None else float(distance), int(frame)))
    length = document.get("length")
    if length is not None and (not isinstance(length, str)
                               or length.lower() not in TIMING_LENGTHS):
        raise PathFileError(f"{where}: length: expected \"clip\" or \"curve\", got "
                            f"{_shown(length)}")
    speed = document.get("speed")
    if speed is not None and (not _is_number(speed) or not np.isfinite(speed) or speed <= 0):
        raise PathFileError(f"{where}: speed: expected a number above 0 (x the clip's "
                            f"speed), got {_shown(speed)}")
    return {"marks": marks, "length": None if length is None else length.lower(),
            "speed": None if speed is None else float(speed)}


def read_timing(path: str | os.PathLike) -> dict:
    """``validate_timing`` of a path file ``read_path_file`` has read (the same checks of
    the file itself are not repeated)."""
    name = str(path)
    try:
        document = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as error:
        raise PathFileError(f"{name}: cannot read the path file ({error})") from error
    if not isinstance(document, dict):
        raise PathFileError(f"{name}: not a {FORMAT} path file")
    return validate_timing(document, name)
