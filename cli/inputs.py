"""The clips the batch reads, without Blender: which files are clips, the output format a
folder run writes for each, and the frame rate of a glTF file.

BVH clips are read by the core (and Blender's BVH importer on the Blender route); FBX,
glTF and .blend clips only through Blender (``blender.clip_import``).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

INPUT_SUFFIXES = (".bvh", ".fbx", ".glb", ".gltf", ".blend")
# a folder run's output format when --format is not given: the input's own
OWN_FORMAT = {".bvh": "bvh", ".fbx": "fbx", ".glb": "glb", ".gltf": "glb", ".blend": "blend"}
GLB_MAGIC = b"glTF"
GLB_JSON_CHUNK = 0x4E4F534A  # "JSON"


def is_clip(path: Path) -> bool:
    """Whether ``path`` names a file the batch reads as a clip (by its extension)."""
    return path.suffix.lower() in INPUT_SUFFIXES


def clips_in(folder: Path) -> list[Path]:
    """The clip files in ``folder`` (not its subfolders), sorted by name."""
    return sorted(path for path in folder.iterdir() if is_clip(path) and path.is_file())


def output_format(input_path: Path, asked: str | None) -> str:
    """The format a folder run writes ``input_path`` as: ``asked`` (--format), else the
    input's own (a .gltf clip is written as .glb)."""
    return asked or OWN_FORMAT.get(input_path.suffix.lower(), "bvh")


def _gltf_document(path: Path) -> dict:
    data = path.read_bytes()
    if not data.startswith(GLB_MAGIC):
        return json.loads(data.decode("utf-8"))
    length, kind = struct.unpack_from("<II", data, 12)
    if kind != GLB_JSON_CHUNK:
        raise ValueError("the GLB's first chunk is not its JSON")
    return json.loads(data[20:20 + length].decode("utf-8"))


def gltf_frame_rate(path: Path) -> float | None:
    """Frames per second of a glTF or GLB file's animation, or None when it has none.

    glTF keys are times in seconds (a sampler's ``input`` accessor, whose ``min`` and
    ``max`` the format requires); Blender's importer puts them on the scene's frames, so
    the scene must run at the clip's rate for its keys to land on whole frames. The rate
    is that of the most densely keyed sampler: ``(count - 1) / (max - min)``. ValueError
    for a file that is not glTF.
    """
    try:
        document = _gltf_document(path)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, struct.error) as error:
        raise ValueError(f"not a glTF file ({error})") from error
    accessors = document.get("accessors", [])
    best = None
    for animation in document.get("animations", []):
        for sampler in animation.get("samplers", []):
            accessor = accessors[sampler["input"]]
            count = int(accessor.get("count", 0))
            span = float(accessor.get("max", [0.0])[0]) - float(accessor.get("min", [0.0])[0])
            if count >= 2 and span > 0 and (best is None or count > best[0]):
                best = (count, (count - 1) / span)
    return None if best is None else best[1]
