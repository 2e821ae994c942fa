"""Import a BVH clip with Blender's importer and sensible defaults.

Scale: the file's units are guessed from the skeleton's standing height (centimetres,
inches, CMU units or metres). The scene's frame rate is set exactly from the file's
frame time, and the scene range to the clip's frames.
"""

from __future__ import annotations

import codecs
import contextlib
import tempfile
from pathlib import Path

import bpy

from ..core import bvh
from ..core.units import KNOWN_UNITS, STANDING_HEIGHT, guess_scale, scene_rate  # noqa: F401


def import_clip(filepath: str, scale: float = 0.0, scene=None, frame_start: int = 1):
    """Import ``filepath``; returns ``(armature object, clip, scale)``.

    ``scale`` 0 guesses it. Raises ``bvh.BvhError`` for a malformed file, before
    anything is added to the scene.
    """
    clip = bvh.parse_bvh(filepath)  # validates the file with line numbers
    if scale <= 0.0:
        scale, _unit = guess_scale(clip.skeleton)
    scene = scene or bpy.context.scene
    before = set(bpy.data.objects)
    with _readable_by_blender(filepath, clip) as readable:
        result = bpy.ops.import_anim.bvh(
            filepath=readable,
            global_scale=scale,
            frame_start=frame_start,
            use_fps_scale=False,
            update_scene_fps=False,
            update_scene_duration=False,
            rotate_mode="NATIVE",
        )
    created = [ob for ob in bpy.data.objects if ob not in before and ob.type == "ARMATURE"]
    if "FINISHED" not in result or not created:
        raise bvh.BvhError(f"{Path(filepath).name}: Blender's BVH importer failed")
    _use_bone_names(created[0], clip)
    scene.render.fps, scene.render.fps_base = scene_rate(clip.frame_time)
    scene.frame_start = frame_start
    scene.frame_end = frame_start + len(clip.motion) - 1
    return created[0], clip, scale


@contextlib.contextmanager
def _readable_by_blender(filepath: str, clip: bvh.BvhClip):
    """A path Blender's importer reads as the core did: the file itself, or, for a UTF-8
    byte order mark or a Latin-1 file, a UTF-8 copy without the mark (line ends kept)."""
    data = Path(filepath).read_bytes()
    if clip.encoding == "utf-8" and not data.startswith(codecs.BOM_UTF8):
        yield str(filepath)
        return
    text = data.decode(clip.encoding).removeprefix("\ufeff")
    with tempfile.TemporaryDirectory(prefix="mocap_path_bvh_") as folder:
        copy = Path(folder) / Path(filepath).name  # Blender names the armature after it
        copy.write_text(text, encoding="utf-8", newline="")
        yield str(copy)


def _use_bone_names(ob, clip: bvh.BvhClip) -> None:
    """Name the clip's joints as Blender named their bones, joint j being bone j.

    Blender joins the words of a name with ``_`` and cuts names at 63 bytes; keyed by
    Blender's names, nothing looks up a bone that is not there. The file's text (written
    back verbatim) keeps the original names. A skeleton Blender built differently is
    removed and refused.
    """
    bones = list(ob.data.bones)
    index = {bone.name: i for i, bone in enumerate(bones)}
    parents = [index[bone.parent.name] if bone.parent else -1 for bone in bones]
    if parents != clip.skeleton.parents.tolist():
        armature = ob.data
        bpy.data.objects.remove(ob)
        if armature.users == 0:
            bpy.data.armatures.remove(armature)
        raise bvh.BvhError(f"Blender's BVH importer built {len(bones)} bones of the file's "
                           f"{clip.skeleton.num_joints} joints in another hierarchy",
                           clip.source)
    clip.skeleton.names = [bone.name for bone in bones]
