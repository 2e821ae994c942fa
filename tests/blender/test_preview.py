"""The batch preview (``blender.preview``): a top view, straight down, of the source and
the result overlaid, with a legend, a scale bar, numbered frames and footprints; drawn
from the bones that walk only. Checked on the drawn objects, and rendered once small
(no pixel asserts)."""

from __future__ import annotations

import importlib
from pathlib import Path

import bpy
import numpy as np
import pytest

BANDAI_TURN = "bandai2_walk_turn_left_normal_007.bvh"  # a static joint_Root above Hips
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def modules(clean_scene, addon):
    name = addon.module_name
    return (importlib.import_module(f"{name}.blender.preview"),
            importlib.import_module(f"{name}.blender.io"))


def bent_walk(path: Path):
    """The clip imported and fitted (the panel's Import BVH), every point after the
    middle one turned 90 degrees left, Lock Feet on; the armature and its two bags."""
    assert bpy.ops.mocap_path.import_bvh(filepath=str(path)) == {"FINISHED"}
    ob = bpy.context.active_object
    settings = ob.mocap_path
    assert settings.status == "LIVE", settings.status_message
    points = settings.curve.data.splines[0].points
    middle = len(points) // 2
    px, py = points[middle].co[0], points[middle].co[1]
    for point in list(points)[middle + 1:]:
        x, y, z, w = point.co
        point.co = (px - (y - py), py + (x - px), z, w)
    settings.lock_feet = True
    bpy.context.view_layer.update()
    return ob


def bags(io, ob):
    settings = ob.mocap_path
    slot = settings.source_slot
    return (io.channelbag(settings.source_action, settings.source_action.slots.get(slot)),
            io.channelbag(settings.output_action, settings.output_action.slots.get(slot)))


def spline_points(ob) -> list[np.ndarray]:
    return [np.array([p.co[:3] for p in spline.points]) for spline in ob.data.splines]


def test_preview_draws_legend_scale_frames_and_footprints(modules, sample_walk_bvh):
    preview, io = modules
    ob = bent_walk(sample_walk_bvh)
    source_bag, output_bag = bags(io, ob)
    drawing = preview.draw(bpy.context.scene, ob, source_bag, output_bag, figures=6)
    try:
        objects = drawing.objects
        # straight down: the camera's view axis (its -Z) is the world's -Z
        view = np.array(drawing.camera.matrix_world)[:3, 2]
        np.testing.assert_allclose(view, [0.0, 0.0, 1.0], atol=1e-9)
        assert drawing.camera.data.type == "ORTHO"
        # a legend naming both colours
        legend = " ".join(o.data.body for o in objects["legend"] if o.type == "FONT")
        assert "source" in legend and "result" in legend
        # a scale bar as long as its label says
        label = next(o.data.body for o in objects["scale_bar"] if o.type == "FONT")
        assert label.endswith(" m")
        bar = next(o for o in objects["scale_bar"] if o.type == "CURVE")
        ends = spline_points(bar)[0]
        assert np.linalg.norm(ends[1] - ends[0]) == pytest.approx(float(label[:-2]), rel=1e-6)
        # the picked frames numbered
        frames = io.bone_key_frames(source_bag, ob.mocap_path.fitted_bone)
        picks = np.linspace(0, len(frames) - 1, 6).round().astype(int)
        numbers = {o.data.body for o in objects["frame_labels"]}
        assert numbers == {str(int(round(frames[i]))) for i in picks}
        # a footprint per contact, for the source and for the result
        contacts = len(ob.mocap_path.contacts)
        assert contacts > 0 and len(objects["footprints"]) == 2
        assert [len(o.data.splines) for o in objects["footprints"]] == [contacts, contacts]
    finally:
        drawing.remove()


def test_preview_draws_only_the_bones_that_walk(modules, shared_clip):
    """Bandai's static joint_Root (at the origin, above the moving Hips) is not drawn."""
    preview, io = modules
    ob = bent_walk(shared_clip(BANDAI_TURN))
    source_bag, output_bag = bags(io, ob)
    motion = ob.mocap_path.fitted_bone
    assert motion == "Hips" and ob.data.bones[motion].parent is not None
    drawing = preview.draw(bpy.context.scene, ob, source_bag, output_bag)
    try:
        ancestors = set(b.name for b in ob.data.bones[motion].parent_recursive)
        assert ancestors and not ancestors & set(drawing.figure_bones)
        assert motion in drawing.figure_bones
    finally:
        drawing.remove()


def test_render_preview_writes_a_png_and_leaves_nothing(modules, sample_walk_bvh, tmp_path):
    preview, io = modules
    ob = bent_walk(sample_walk_bvh)
    source_bag, output_bag = bags(io, ob)
    before = (len(bpy.data.objects), len(bpy.data.curves), len(bpy.data.materials),
              len(bpy.data.cameras), len(bpy.data.collections))
    target = tmp_path / "preview.png"
    preview.render_preview(target, bpy.context.scene, ob, source_bag, output_bag,
                           resolution=(320, 200))
    data = target.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert (int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")) == (320, 200)
    assert (len(bpy.data.objects), len(bpy.data.curves), len(bpy.data.materials),
            len(bpy.data.cameras), len(bpy.data.collections)) == before
