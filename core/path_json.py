"""The path file, ``"format": "mocap-path/1"``: a curve in Blender world space plus the fit.

    {"format": "mocap-path/1", "space": "world", "up": "Z",
     "curve": {"type": "NURBS", "order": 4, "endpoint": true,
               "points": [[x, y, z], ...], "weights": [...]},
     "fit": {"degree": 3, "control_points": 8, "order": 4, "method": "POLYNOMIAL",
             "curve": "NURBS", "frames": [first, last], "bone": "Hips",
             "follow_height": false, "scale": 0.01, "progress": "PROJECTED",
             "rms": 0.01, "max": 0.03}}

A Bezier curve is ``{"type": "BEZIER", "points": [{"co": [...], "left": [...],
"right": [...]}, ...]}``. World is Blender's world after import with the importer's
default axes (BVH +Y up becomes +Z: Blender (x, y, z) = BVH (x, -z, y)), times the scale.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .curves import BezierCurve, NurbsCurve

FORMAT = "mocap-path/1"


class PathFileError(ValueError):
    """A path file that cannot be used; the message names the file and the problem."""


def curve_to_dict(curve) -> dict:
    if isinstance(curve, BezierCurve):
        return {
            "type": "BEZIER",
            "points": [
                {"co": co.tolist(), "left": left.tolist(), "right": right.tolist()}
                for co, left, right in zip(curve.co, curve.left, curve.right, strict=True)
            ],
        }
    return {
        "type": "NURBS",
        "order": int(curve.order),
        "endpoint": bool(curve.endpoint),
        "points": curve.points.tolist(),
        "weights": curve.weights.tolist(),
    }


def _vectors(values, where: str) -> np.ndarray:
    try:
        array = np.array(values, dtype=float)
    except (TypeError, ValueError) as error:
        raise PathFileError(f"{where}: points must be [x, y, z] numbers") from error
    if array.ndim != 2 or array.shape[1] != 3:
        raise PathFileError(f"{where}: points must be [x, y, z] triples")
    if not np.all(np.isfinite(array)):
        raise PathFileError(f"{where}: points contain NaN or infinity")
    return array


def curve_from_dict(data: dict, where: str = "curve"):
    if not isinstance(data, dict):
        raise PathFileError(f"{where}: must be an object with a type and points")
    kind = data.get("type")
    points = data.get("points")
    if not isinstance(points, list):
        raise PathFileError(f"{where}: no points list")
    try:
        if kind == "BEZIER":
            if len(points) < 2:
                raise PathFileError(f"{where}: a Bezier path needs at least 2 points, "
                                    f"got {len(points)}")
            try:
                co = _vectors([p["co"] for p in points], where)
                left = _vectors([p["left"] for p in points], where)
                right = _vectors([p["right"] for p in points], where)
            except (KeyError, TypeError) as error:
                raise PathFileError(f"{where}: Bezier points need co, left and right") from error
            return BezierCurve(co, left, right)
        if kind == "NURBS":
            order = data.get("order", 4)
            if not isinstance(order, int):
                raise PathFileError(f"{where}: order must be an integer")
            co = _vectors(points, where)
            if len(co) < order:
                raise PathFileError(
                    f"{where}: {len(co)} points are too few for order {order}: "
                    f"a NURBS path needs at least {order}"
                )
            weights = data.get("weights")
            return NurbsCurve(co, order=order, weights=weights,
                              endpoint=bool(data.get("endpoint", True)))
    except PathFileError:
        raise
    except ValueError as error:
        raise PathFileError(f"{where}: {error}") from error
    raise PathFileError(f"{where}: unknown curve type {kind!r} (use NURBS or BEZIER)")


def make_document(curve, fit: dict) -> dict:
    return {"format": FORMAT, "space": "world", "up": "Z", "curve": curve_to_dict(curve),
            "fit": fit}


def read_path_file(path: str | os.PathLike) -> tuple[object, dict]:
    """The curve and the fit section of a path file; ``PathFileError`` if unusable."""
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
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        found = document.get("format") if isinstance(document, dict) else None
        raise PathFileError(f"{name}: not a {FORMAT} path file (format is {found!r})")
    if document.get("space", "world") != "world" or document.get("up", "Z") != "Z":
        raise PathFileError(f"{name}: only world space with Z up is supported")
    fit = document.get("fit")
    if not isinstance(fit, dict):
        raise PathFileError(f"{name}: no fit section")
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
