"""FBX, glTF and .blend clips in the batch, and root motion in FBX and GLB outputs.

The clips are BVH files imported with Blender's BVH importer and written with Blender's
FBX and glTF exporters in this process (the generated walk; the shared
``bandai2_walk_turn_left_normal_007``, a static ``joint_Root`` above the moving ``Hips``
as in Mixamo rigs, skips without ../shared/mocap). The batch runs in subprocesses, as a
user runs it; its outputs are read back with Blender's importers here.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import bpy
import numpy as np
import pytest

from cli.inputs import gltf_frame_rate
from core import bvh
from core.units import guess_scale, scene_rate
from tests.blender.test_batch import (
    _turn_degrees,
    bend_nurbs,
    check_ok,
    leg_length,
    run_cli,
    to_blender,
)

SHARED = Path(__file__).resolve().parents[3] / "shared" / "mocap"
TURNING = "bandai2_walk_turn_left_normal_007.bvh"


def reset() -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)


def import_bvh(path: Path, mixamo: bool = False):
    """``path`` with Blender's BVH importer at the scale the batch guesses; the armature.
    ``mixamo``: as Blender imports a Mixamo FBX: the armature in the file's centimetres
    and Y up, turned up by the object (90 degrees about X, scale 0.01), its bones named
    ``mixamorig:<joint>``."""
    clip = bvh.parse_bvh(path)
    before = set(bpy.data.objects)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = scene_rate(clip.frame_time)
    axes = {"axis_forward": "Y", "axis_up": "Z"} if mixamo else {}  # no axis change
    bpy.ops.import_anim.bvh(filepath=str(path), frame_start=1, use_fps_scale=False,
                            global_scale=1.0 if mixamo else guess_scale(clip.skeleton)[0],
                            update_scene_fps=False, update_scene_duration=False,
                            rotate_mode="NATIVE", **axes)
    scene.frame_start, scene.frame_end = 1, clip.num_frames
    ob = next(ob for ob in bpy.data.objects if ob.type == "ARMATURE" and ob not in before)
    if mixamo:
        for bone in ob.data.bones:
            bone.name = f"mixamorig:{bone.name}"
        ob.rotation_euler, ob.scale = (np.pi / 2, 0.0, 0.0), (0.01, 0.01, 0.01)
        bpy.context.view_layer.update()
    return ob


def export(ob, path: Path) -> None:
    """``ob`` and its action with Blender's FBX or glTF exporter."""
    for other in bpy.context.view_layer.objects:
        other.select_set(other == ob)
    bpy.context.view_layer.objects.active = ob
    if path.suffix == ".fbx":
        bpy.ops.export_scene.fbx(filepath=str(path), use_selection=True, add_leaf_bones=False,
                                 bake_anim_use_all_actions=False,
                                 bake_anim_use_nla_strips=False,
                                 bake_anim_simplify_factor=0.0)  # every frame's key
    else:
        bpy.ops.export_scene.gltf(filepath=str(path), export_format="GLB",
                                  use_selection=True, export_animation_mode="ACTIVE_ACTIONS")


def read_back(path: Path) -> tuple[list[str], dict[str, str | None], np.ndarray]:
    """An exported clip read with Blender's importer: bone names, each bone's parent and
    every bone's world head (N frames, B bones, 3), metres, over the action's keys."""
    reset()
    if path.suffix == ".fbx":
        bpy.ops.import_scene.fbx(filepath=str(path))
    else:  # glTF keys are seconds: the scene at the file's rate puts them on whole frames
        scene = bpy.context.scene
        scene.render.fps, scene.render.fps_base = scene_rate(1.0 / gltf_frame_rate(path))
        bpy.ops.import_scene.gltf(filepath=str(path))
    ob = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    first, last = (int(round(f)) for f in ob.animation_data.action.frame_range)
    scene = bpy.context.scene
    heads = []
    for frame in range(first, last + 1):
        scene.frame_set(frame)
        matrix = np.array(ob.matrix_world)
        heads.append([matrix[:3, :3] @ np.array(b.head) + matrix[:3, 3] for b in ob.pose.bones])
    parents = {b.name: b.parent.name if b.parent else None for b in ob.data.bones}
    return [b.name for b in ob.pose.bones], parents, np.array(heads)


def one_error(result, code: int = 2) -> str:
    assert result.returncode == code, f"exit {result.returncode}\n{result.stderr}"
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, result.stderr
    return errors[0]


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> Path:
    """A folder with walk.bvh (the generated walk) and its FBX, Mixamo-style FBX
    (``import_bvh``) and GLB exports, the shared
    turning walk and its FBX when present, a .blend of two animated armatures, and the
    bad inputs: an FBX of a mesh alone and a .blend whose armature has no action."""
    from core.sample_clip import make_walk_clip

    folder = tmp_path_factory.mktemp("inputs")
    bvh.write_bvh(folder / "walk.bvh", make_walk_clip())
    sources = [folder / "walk.bvh"]
    if (SHARED / TURNING).is_file():
        (folder / TURNING).write_bytes((SHARED / TURNING).read_bytes())
        sources.append(folder / TURNING)
    for source in sources:
        reset()
        ob = import_bvh(source)
        export(ob, source.with_suffix(".fbx"))
        if source.stem == "walk":
            export(ob, source.with_suffix(".glb"))
            other = import_bvh(source)
            other.name = "walk_b"
            ob.animation_data.action.name, other.animation_data.action.name = "a", "b"
            bpy.ops.wm.save_as_mainfile(filepath=str(folder / "two.blend"), copy=True)
    reset()
    export(import_bvh(folder / "walk.bvh", mixamo=True), folder / "mixamo.fbx")
    reset()
    mesh = bpy.data.objects.new("cube", bpy.data.meshes.new("cube"))
    bpy.context.scene.collection.objects.link(mesh)
    export(mesh, folder / "mesh_only.fbx")
    armature = bpy.data.objects.new("still", bpy.data.armatures.new("still"))
    bpy.context.scene.collection.objects.link(armature)
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "still.blend"), copy=True)
    reset()
    return folder


def bent_path(clips: Path, tmp_path: Path, clip: str, *options) -> Path:
    """``fit`` of ``clip`` into tmp_path, bent 90 degrees left (``bend_nurbs``)."""
    fitted = tmp_path / f"{Path(clip).name}.json"
    check_ok(run_cli(tmp_path, "fit", clips / clip, "--out", fitted, *options))
    bent = tmp_path / f"{Path(clip).name}_bent.json"
    bent.write_text(json.dumps(bend_nurbs(json.loads(fitted.read_text()))))
    return bent


def clip_names(clips: Path) -> list[str]:
    return ["walk"] + ([Path(TURNING).stem] if (clips / TURNING).is_file() else [])


# --- FBX and GLB in, the same result as the BVH route -------------------------------------
# Tolerance: ROUTE_TOLERANCE of a leg on the motion bone's world position, every frame.
# FBX and glTF store key values as 32-bit floats (1e-7 relative: 1e-5 cm on a 100 cm
# hip height, and as much on each rotation down the chain), and each route fits and
# bends its own copy of the motion; measured: 2.2e-6 (walk, FBX and GLB) and 8.7e-6
# (the Bandai turn) of a leg. 1e-4 is ten times that, and 100 times below the 0.7% the
# FBX exporter's default key simplify cost (which the batch turns off).
ROUTE_TOLERANCE = 1e-4


@pytest.mark.parametrize(("clip", "name", "prefix"), [
    ("walk.fbx", "walk", ""), ("walk.glb", "walk", ""), ("mixamo.fbx", "walk", "mixamorig:"),
    (Path(TURNING).with_suffix(".fbx").name, Path(TURNING).stem, "")])
def test_fbx_and_glb_clips_round_trip_onto_the_bent_curve_as_the_bvh_route(
        clip, name, prefix, clips, tmp_path):
    if name not in clip_names(clips):
        pytest.skip(f"{TURNING} needs ../shared/mocap")
    source = clips / clip
    suffix = source.suffix
    before = digest(source)
    bent = bent_path(clips, tmp_path, source.name)
    out = tmp_path / f"bent{suffix}"
    check_ok(run_cli(tmp_path, "apply", source, "--path", bent, "--out", out))
    assert digest(source) == before
    reference_bent = bent_path(clips, tmp_path, f"{name}.bvh")
    check_ok(run_cli(tmp_path, "apply", clips / f"{name}.bvh", "--path", reference_bent,
                     "--out", tmp_path / "bent.bvh"))
    fit = json.loads(reference_bent.read_text())["fit"]
    assert json.loads(bent.read_text())["fit"]["bone"] == prefix + fit["bone"]
    reference = bvh.parse_bvh(tmp_path / "bent.bvh")
    expected = to_blender(bvh.joint_positions(reference)[:, reference.skeleton.index(
        fit["bone"])], fit["scale"])
    names, _parents, heads = read_back(out)
    written = heads[:, names.index(prefix + fit["bone"])]
    assert written.shape == expected.shape
    leg = leg_length(reference.skeleton) * fit["scale"]
    error = np.linalg.norm(written - expected, axis=1).max() / leg
    print(f"{clip}: motion bone {error:.2e} of a leg from the BVH route")
    assert error < ROUTE_TOLERANCE
    if name == "walk":  # it walks the bent path, not the straight source
        assert _turn_degrees(written) == pytest.approx(90.0, abs=25.0)
    if suffix == ".fbx" and name == "walk":  # .bvh asked for by name: Blender's exporter,
        # in the armature's own space (walk.fbx: Blender's metres, Z up; mixamo.fbx: the
        # file's centimetres, Y up, which its object turns and scales into the world)
        check_ok(run_cli(tmp_path, "apply", source, "--path", bent, "--out", "bent_out.bvh"))
        exported = bvh.parse_bvh(tmp_path / "bent_out.bvh")
        joint = bvh.joint_positions(exported)[:, exported.skeleton.index(prefix + fit["bone"])]
        world = to_blender(joint, 0.01) if prefix else joint
        error = np.linalg.norm(world - expected, axis=1).max() / leg
        print(f"{clip} -> .bvh: motion bone {error:.2e} of a leg from the BVH route")
        assert error < ROUTE_TOLERANCE


def test_a_folder_of_fbx_and_glb_clips_writes_each_in_its_own_format(clips, tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    for name in ("walk.fbx", "walk.glb"):
        (folder / name.replace("walk", name[-3:])).write_bytes((clips / name).read_bytes())
    check_ok(run_cli(tmp_path, "fit", folder, "--out", tmp_path, "--jobs", "1"))
    assert sorted(p.name for p in tmp_path.glob("*.json")) == ["fbx.json", "glb.json"]
    (tmp_path / "out").mkdir()
    check_ok(run_cli(tmp_path, "apply", folder, "--path", tmp_path, "--out", "out",
                     "--jobs", "2"))
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert written == ["fbx.fbx", "glb.glb"]


# --- .blend in ----------------------------------------------------------------------------


def test_blend_input_takes_the_armature_named_by_object_and_refuses_a_guess(clips, tmp_path):
    source = clips / "two.blend"
    before = digest(source)
    error = one_error(run_cli(tmp_path, "fit", source, "--out", "path.json"))
    assert "'walk'" in error and "'walk_b'" in error and "--object" in error
    assert not list(tmp_path.iterdir())
    check_ok(run_cli(tmp_path, "fit", source, "--object", "walk_b", "--out", "path.json"))
    document = json.loads((tmp_path / "path.json").read_text())
    assert document["fit"]["bone"] == "Hips"
    (tmp_path / "bent.json").write_text(json.dumps(bend_nurbs(document)))
    check_ok(run_cli(tmp_path, "apply", source, "--object", "walk_b", "--path", "bent.json",
                     "--out", "bent.blend"))
    assert digest(source) == before
    error = one_error(run_cli(tmp_path, "fit", source, "--object", "nobody", "--out", "x.json"))
    assert "'nobody'" in error and "'walk'" in error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bent.blend", "bent.json",
                                                           "path.json"]
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "bent.blend"))
    playing = {ob.name: ob.animation_data.action.name for ob in bpy.data.objects
               if ob.type == "ARMATURE"}
    assert playing == {"walk": "a", "walk_b": "b_path"}  # the output of b; a left alone
    reset()


@pytest.mark.parametrize(("clip", "words"), [("mesh_only.fbx", "no armature"),
                                             ("still.blend", "has no action")])
def test_a_file_without_a_clip_is_one_error_line_and_no_output(clip, words, clips, tmp_path):
    path = tmp_path / "paths" / "line.json"  # a curve alone: a straight 3 m line
    path.parent.mkdir()
    path.write_text(json.dumps({"format": "mocap-path/1", "space": "world", "up": "Z",
                                "curve": {"type": "POLY", "points": [[0, 0, 0], [3, 0, 0]]}}))
    (tmp_path / "out").mkdir()
    for command in (["fit", clips / clip, "--out", "out/path.json"],
                    ["apply", clips / clip, "--path", path, "--out", "out/x.fbx"]):
        error = one_error(run_cli(tmp_path, *command))
        assert words in error, error
        assert not list((tmp_path / "out").iterdir())


# --- root motion in FBX and GLB -------------------------------------------------------------
JOINT_TOLERANCE = 1e-4  # of a leg: every joint's world, with and without the root bone


@pytest.mark.parametrize(("clip", "suffix", "hips"), [
    ("mixamo.fbx", ".fbx", "mixamorig:Hips"), ("walk.bvh", ".glb", "Hips")])
def test_root_motion_adds_a_ground_root_and_keeps_every_joint_where_it_was(
        clip, suffix, hips, clips, tmp_path):
    source = clips / clip
    bent = bent_path(clips, tmp_path, source.name)
    outputs = {}
    for option in ("", "--root-motion", "--in-place"):
        out = tmp_path / f"walk{option.replace('-', '_')}{suffix}"
        check_ok(run_cli(tmp_path, "apply", source, "--path", bent, "--out", out,
                         *([option] if option else [])))
        outputs[option] = read_back(out)
    names, parents, heads = outputs[""]
    root_names, root_parents, root_heads = outputs["--root-motion"]
    assert "root" in root_names and "root" not in names
    assert root_parents["root"] is None and root_parents[hips] == "root"
    root = root_heads[:, root_names.index("root")]
    np.testing.assert_allclose(root[:, 2], 0.0, atol=1e-6)  # on the ground, every frame
    leg = leg_length(bvh.parse_bvh(clips / "walk.bvh").skeleton) * 0.01
    kept = root_heads[:, [root_names.index(name) for name in names]]
    error = np.linalg.norm(kept - heads, axis=2).max() / leg
    print(f"{clip} -> {suffix} --root-motion: joints {error:.2e} of a leg from without")
    assert error < JOINT_TOLERANCE
    moved = heads[:, names.index(hips)]
    assert np.linalg.norm(root[:, :2] - moved[:, :2], axis=1).max() < 0.5 * leg
    travel = np.linalg.norm(moved[-1, :2] - moved[0, :2])
    assert travel > 3 * leg  # the bent walk goes somewhere (3.4 m, end to end)
    in_place_names, _parents, in_place = outputs["--in-place"]
    assert in_place_names == names
    still = in_place[:, names.index(hips), :2]
    assert np.linalg.norm(still, axis=1).max() < 0.5 * leg  # the travel is gone
    np.testing.assert_allclose(in_place[:, :, 2], heads[:, :, 2], atol=JOINT_TOLERANCE * leg)


def test_root_motion_is_refused_for_a_blend_output(clips, tmp_path):
    bent = bent_path(clips, tmp_path, "walk.fbx")
    for option in ("--root-motion", "--in-place"):
        error = one_error(run_cli(tmp_path, "apply", clips / "walk.fbx", "--path", bent,
                                  "--out", "walk.blend", option))
        assert option in error and ".blend" in error
    assert not (tmp_path / "walk.blend").exists()


def test_options_of_the_other_formats_are_refused(clips, tmp_path):
    error = one_error(run_cli(tmp_path, "fit", clips / "walk.bvh", "--object", "walk",
                              "--out", "path.json"))
    assert "--object" in error and "BVH" in error
    error = one_error(run_cli(tmp_path, "fit", clips / "walk.fbx", "--scale", "0.01",
                              "--out", "path.json"))
    assert "--scale" in error and ".fbx" in error
    assert not list(tmp_path.iterdir())


def test_root_motion_refuses_a_timed_binding_and_leaves_no_copy(clean_scene, addon,
                                                                sample_walk_bvh):
    import importlib

    from tests.blender.test_timing import bound_walk

    root_motion = importlib.import_module(f"{addon.module_name}.blender.root_motion")
    ob = bound_walk(sample_walk_bvh)
    with root_motion.exported(ob, "ROOT_MOTION") as copy:
        assert copy.data.bones["root"].children[0].name == "Hips"
    assert [o.name for o in bpy.data.objects if o.type == "ARMATURE"] == [ob.name]
    ob.mocap_path.speed = 2.0  # timed: its frames are the timed solve's
    with pytest.raises(ValueError, match="timed"):
        root_motion.baked_copy(ob, "ROOT_MOTION")
    assert [o.name for o in bpy.data.objects if o.type == "ARMATURE"] == [ob.name]
