"""The batch's clip from any file it reads: the armature and its action in a scene.

* ``.bvh``: ``bvh_import`` (the core's reader, Blender's importer); the only armature.
* ``.fbx``: Blender's FBX importer (it sets the scene's frame rate from the file).
* ``.glb`` / ``.gltf``: Blender's glTF importer, the scene first set to the file's rate
  (``cli.inputs.gltf_frame_rate``) so its keys (seconds) land on whole frames.
* ``.blend``: the file opened as it was saved (its scenes, rate and units); never saved
  back (outputs go elsewhere).

The clip is an armature's active action: ``--object NAME`` names the armature; without
it, the only armature in the scene that has an action. The scene's range becomes the
action's key range (the exporters bake it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import bpy

from ..cli.inputs import gltf_frame_rate
from ..core import bvh
from ..core.units import scene_rate
from . import bvh_import

BLENDER_INPUTS = (".fbx", ".glb", ".gltf", ".blend")


class InputError(ValueError):
    """The file holds no clip the batch can use: one ``error:`` line, exit code 2."""


@dataclass
class ImportedClip:
    """An imported clip: the armature ``ob``, its ``num_frames`` (first to last key, both
    counted), ``last_frame`` (the scene frame of its last key), ``frame_time`` (s), the
    skeleton's ``depth`` (joints on the longest chain), the BVH ``source`` (None for the
    other formats) and ``scale`` (metres per BVH unit; 0 for the others, whose units the
    importer sets)."""

    ob: object
    num_frames: int
    last_frame: int
    frame_time: float
    depth: int
    source: bvh.BvhClip | None
    scale: float


def fresh_scene():
    """An empty scene: a .blend opened before is left for the empty file, then every
    object, armature, curve, action, mesh, material, camera and light is removed."""
    if bpy.data.filepath:
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    for collection in (bpy.data.objects, bpy.data.armatures, bpy.data.curves,
                       bpy.data.actions, bpy.data.meshes, bpy.data.materials,
                       bpy.data.cameras, bpy.data.lights):
        for datablock in list(collection):
            collection.remove(datablock)
    return bpy.context.scene


def import_clip(path: Path, scale: float = 0.0, object_name: str | None = None):
    """``(scene, ImportedClip)`` of ``path``. ``scale``: metres per BVH unit (0: guessed;
    BVH only). Raises InputError (``bvh.BvhError`` for a malformed BVH)."""
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        if object_name:  # (batch.uses_core refuses it first)
            raise InputError(f"{path}: --object picks an armature in an .fbx, .glb, .gltf "
                             "or .blend file; a BVH file holds one skeleton")
        scene = fresh_scene()
        ob, clip, scale = bvh_import.import_clip(str(path), scale, scene)
        depth = int(clip.skeleton.depths.max()) + 1
        return scene, ImportedClip(ob, clip.num_frames, clip.num_frames, clip.frame_time,
                                   depth, clip, scale)
    if suffix not in BLENDER_INPUTS:
        raise InputError(f"{path}: unknown clip format (use .bvh, .fbx, .glb, .gltf or "
                         ".blend)")
    scene = _read(path, suffix)
    ob = pick_armature(scene, path, object_name)
    first, last = (int(round(frame)) for frame in ob.animation_data.action.frame_range)
    scene.frame_start, scene.frame_end = first, last
    fps = scene.render.fps / scene.render.fps_base
    return scene, ImportedClip(ob, last - first + 1, last, 1.0 / fps, _depth(ob), None, 0.0)


def _read(path: Path, suffix: str):
    """The scene holding ``path``'s objects (Blender's importer, or the .blend opened)."""
    if suffix == ".blend":
        try:
            bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
        except RuntimeError as error:
            raise InputError(f"{path}: Blender cannot open it ({_first_line(error)})") from error
        return bpy.context.scene
    scene = fresh_scene()
    try:
        if suffix == ".fbx":
            result = bpy.ops.import_scene.fbx(filepath=str(path))
        else:
            rate = gltf_frame_rate(path)
            if rate is not None:
                scene.render.fps, scene.render.fps_base = scene_rate(1.0 / rate)
            result = bpy.ops.import_scene.gltf(filepath=str(path))
    except (RuntimeError, ValueError) as error:
        raise InputError(f"{path}: Blender's importer cannot read it "
                         f"({_first_line(error)})") from error
    if "FINISHED" not in result:
        raise InputError(f"{path}: Blender's importer cannot read it")
    return scene


def _first_line(error: Exception) -> str:
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[-1] if lines else type(error).__name__


def _has_action(ob) -> bool:
    return ob.animation_data is not None and ob.animation_data.action is not None


def pick_armature(scene, path: Path, object_name: str | None):
    """The clip's armature in ``scene``: ``object_name``'s, else the only one with an
    action. InputError naming the candidates when there is none or more than one."""
    armatures = sorted((ob for ob in scene.objects if ob.type == "ARMATURE"),
                       key=lambda ob: ob.name)
    listed = ", ".join(repr(ob.name) for ob in armatures)
    if object_name:
        ob = scene.objects.get(object_name)
        if ob is None or ob.type != "ARMATURE":
            what = "no object" if ob is None else f"a {ob.type.lower()}, not an armature:"
            raise InputError(f"{path}: --object {object_name!r}: {what} in the scene "
                             f"{scene.name!r} (armatures: {listed or 'none'})")
    else:
        if not armatures:
            raise InputError(f"{path}: no armature in the file: the clip is an armature's "
                             "action")
        animated = [ob for ob in armatures if _has_action(ob)]
        if len(animated) > 1:
            names = ", ".join(repr(ob.name) for ob in animated)
            raise InputError(f"{path}: {len(animated)} armatures have an action ({names}): "
                             "pick one with --object NAME")
        ob = animated[0] if animated else armatures[0]
    if not _has_action(ob):
        raise InputError(f"{path}: the armature {ob.name!r} has no action: assign the clip "
                         "as its active action")
    if ob.mocap_path.is_bound:
        raise InputError(f"{path}: the armature {ob.name!r} already has a path (Mocap "
                         "Path): Remove Path in the file first, or give its source clip")
    return ob


def _depth(ob) -> int:
    """Joints on the armature's longest parent chain."""
    depths: dict[str, int] = {}
    for bone in ob.data.bones:  # parents come before their children
        depths[bone.name] = 1 if bone.parent is None else depths[bone.parent.name] + 1
    return max(depths.values(), default=0)


def export_bvh(ob, scene, path: Path) -> None:
    """The armature's playing action as BVH with Blender's exporter, over the scene's
    range: Blender's bones and channels in the armature's own space (the exporter leaves
    the object's transform out: a Mixamo rig's Y-up centimetres, a Blender Z-up rig's
    Z up)."""
    for other in bpy.context.view_layer.objects:
        other.select_set(other == ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.export_anim.bvh(filepath=str(path), frame_start=scene.frame_start,
                            frame_end=scene.frame_end, root_transform_only=False)
