"""Lock Feet in the add-on: contacts found at Fit Path, planted feet kept put on a bent
path, live through the handler, undone exactly, and in the batch CLI's report.

Every test starts from ``clean_scene`` (the add-on enabled from the working tree) and
drives it the way a user does: ``mocap_path.import_bvh``, the ``lock_feet`` and
``foot_bones`` settings, the contact rows and operators, control points dragged followed
by ``view_layer.update()``. Motion is read back by evaluating the pose
(``scene.frame_set``, ``ob.matrix_world @ pose_bone.matrix``), not through the add-on's
readers.

Clips: the generated walk of ``core.sample_clip`` (its plants are known by construction,
``walk_contacts()``, frame 0 of the clip is scene frame 1 after import) and two real walks
from ../shared/mocap (those cases skip without the shared data).

Foot slide here is the mean horizontal distance the ankle moves between consecutive frames
that are both inside one of the stored contacts of its foot (world units, metres).
"""

from __future__ import annotations

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_extras import anim_utils

from core.sample_clip import walk_contacts
from tests.blender.test_live_drag import clip_keyed_on_twos

REPO_ROOT = Path(__file__).resolve().parents[2]
BANDAI_TURN = "bandai2_walk_turn_left_normal_007.bvh"
CMU_WALK = "cmu_02_01_walk_straight.bvh"
SAMPLE = "sample"


# ---------------------------------------------------------------------------------------
# Clips, binding, edits
# ---------------------------------------------------------------------------------------


@pytest.fixture
def mp(clean_scene, addon):
    """The add-on package."""
    return addon.module()


def clip_path(name: str, sample_walk_bvh: Path, shared_clip) -> Path:
    return sample_walk_bvh if name == SAMPLE else shared_clip(name)


def import_bvh(path: Path, fit: bool = True):
    """``mocap_path.import_bvh`` as the user runs it; returns the new (active) armature."""
    assert bpy.ops.mocap_path.import_bvh(filepath=str(path), fit=fit) == {"FINISHED"}
    ob = bpy.context.active_object
    assert ob is not None and ob.type == "ARMATURE"
    if fit:
        assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
    return ob


def rotate_points(curve_object, degrees: float = 90.0) -> None:
    """Turn every control point after the middle one by ``degrees`` (left) about it."""
    points = curve_object.data.splines[0].points
    middle = len(points) // 2
    px, py = points[middle].co[0], points[middle].co[1]
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    for point in list(points)[middle + 1:]:
        x, y, z, w = point.co
        point.co = (px + c * (x - px) - s * (y - py), py + s * (x - px) + c * (y - py), z, w)
    bpy.context.view_layer.update()  # what the viewport does after a drag step


def move_point(curve_object, index: int, delta) -> None:
    point = curve_object.data.splines[0].points[index]
    x, y, z, w = point.co
    point.co = (x + delta[0], y + delta[1], z + delta[2], w)
    bpy.context.view_layer.update()


def frames_of(settings) -> np.ndarray:
    return np.arange(round(settings.fitted_frame_start), round(settings.fitted_frame_end) + 1)


def contacts_of(settings) -> dict[str, list[tuple[int, int]]]:
    result: dict[str, list[tuple[int, int]]] = {}
    for row in settings.contacts:
        result.setdefault(row.foot, []).append((row.frame_start, row.frame_end))
    return {foot: sorted(rows) for foot, rows in result.items()}


def leg_chain(ob, ankle: str) -> tuple[str, str, str, str | None]:
    """(hip, knee, ankle, toe) bone names above and below the ankle bone."""
    bones = ob.data.bones

    def distinct_parent(bone):
        parent = bone.parent
        while parent is not None and (parent.head_local - bone.head_local).length < 1e-6:
            parent = parent.parent
        return parent

    knee = distinct_parent(bones[ankle])
    hip = distinct_parent(knee)
    toe = next((child.name for child in bones[ankle].children), None)
    return hip.name, knee.name, ankle, toe


def leg_length(ob, ankle: str) -> float:
    hip, knee, ankle, _toe = leg_chain(ob, ankle)
    bones = ob.data.bones
    rest = ((bones[hip].head_local - bones[knee].head_local).length
            + (bones[knee].head_local - bones[ankle].head_local).length)
    return rest * min(ob.matrix_world.to_scale())


def evaluate(ob, names, frames) -> dict[str, np.ndarray]:
    """World positions (N, 3) of the heads of ``names``, by evaluating the pose."""
    scene = bpy.context.scene
    out = {name: np.empty((len(frames), 3)) for name in names}
    for i, frame in enumerate(frames):
        scene.frame_set(int(frame))
        world = np.array(ob.matrix_world)
        for name in names:
            out[name][i] = (world @ np.array(ob.pose.bones[name].matrix))[:3, 3]
    return out


def contact_mask(intervals, frames: np.ndarray) -> np.ndarray:
    mask = np.zeros(len(frames), dtype=bool)
    for first, last in intervals:
        mask |= (frames >= first) & (frames <= last)
    return mask


def slide(positions: np.ndarray, intervals, frames: np.ndarray) -> np.ndarray:
    """Horizontal ankle steps between consecutive frames both inside a contact."""
    mask = contact_mask(intervals, frames)
    steps = np.linalg.norm(np.diff(positions[:, :2], axis=0), axis=1)
    return steps[mask[1:] & mask[:-1]]


def mean_slide(ob, contacts, frames) -> float:
    """Mean ankle slide during contacts over both feet (metres per frame)."""
    positions = evaluate(ob, list(contacts), frames)
    return float(np.mean(np.concatenate([slide(positions[foot], rows, frames)
                                         for foot, rows in contacts.items()])))


def fcurve_keys(fcurve, handles: bool = True) -> np.ndarray:
    """co, both handles (unless not ``handles``) and interpolation of every key."""
    points = fcurve.keyframe_points
    parts = []
    for attribute in ("co", "handle_left", "handle_right")[:3 if handles else 1]:
        values = np.empty(2 * len(points), dtype=np.float32)
        points.foreach_get(attribute, values)
        parts.append(values)
    interpolation = np.empty(len(points), dtype=np.int32)
    points.foreach_get("interpolation", interpolation)
    return np.concatenate(parts + [interpolation.astype(np.float32)])


def action_keys(action, slot_identifier: str, handles: bool = True) -> dict:
    """(data_path, index) -> keys, for every F-curve of the action's slot."""
    bag = anim_utils.action_get_channelbag_for_slot(action, action.slots[slot_identifier])
    return {(fc.data_path, fc.array_index): fcurve_keys(fc, handles) for fc in bag.fcurves}


def changed_bones(before: dict, after: dict) -> set[str]:
    assert set(before) == set(after), "F-curves were added or removed"
    return {path.split('"')[1] for path, index in before
            if not np.array_equal(before[path, index], after[path, index])}


def output_keys(settings, handles: bool = True) -> dict:
    return action_keys(settings.output_action, settings.source_slot, handles)


def source_keys(settings, handles: bool = True) -> dict:
    return action_keys(settings.source_action, settings.source_slot, handles)


def knee_angles(positions, hip: str, knee: str, ankle: str) -> np.ndarray:
    """Knee bend (degrees) per frame."""
    up = positions[hip] - positions[knee]
    down = positions[ankle] - positions[knee]
    cos = np.sum(up * down, axis=1) / np.linalg.norm(up, axis=1) / np.linalg.norm(down, axis=1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


# ---------------------------------------------------------------------------------------
# (1) contact detection at Fit Path
# ---------------------------------------------------------------------------------------


def test_fit_path_detects_the_sample_walks_plants(clean_scene, sample_walk_bvh):
    ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    found = contacts_of(settings)
    truth = {foot: [(a + 1, b + 1) for a, b in rows]  # clip frame 0 is scene frame 1
             for foot, rows in walk_contacts().items()}
    assert set(found) == set(truth) == {"LeftFoot", "RightFoot"}
    frames = frames_of(settings)
    for foot, rows in truth.items():
        detected, known = contact_mask(found[foot], frames), contact_mask(rows, frames)
        overlap = np.sum(detected & known)
        assert overlap >= 0.9 * known.sum(), (foot, found[foot], rows)  # recall
        assert overlap >= 0.9 * detected.sum(), (foot, found[foot], rows)  # precision
        # every plant of 3+ frames is found, its ends within 3 frames; nothing spurious
        for first, last in rows:
            if last - first < 2:
                continue  # the one-frame plant cut by the clip's end
            assert any(abs(a - first) <= 3 and abs(b - last) <= 3 for a, b in found[foot]), \
                (foot, (first, last), found[foot])
        for a, b in found[foot]:
            assert any(abs(a - first) <= 3 and abs(b - last) <= 3 for first, last in rows), \
                (foot, (a, b), rows)


def test_refit_with_feet_locked_resolves_once(mp, sample_walk_bvh, monkeypatch):
    """Storing the contact rows does not re-solve per row (three times per row, each
    planning the lock on a half-filled list: 34 re-solves on the sample, 217 on the
    3,602-frame dance, 36 s there with Lock Feet on)."""
    ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    settings.lock_feet = True
    rows = contacts_of(settings)
    forced = []
    resolve = mp.blender.solver.resolve

    def counting(ob, force=True):
        forced.append(force)
        return resolve(ob, force=force)

    monkeypatch.setattr(mp.blender.solver, "resolve", counting)
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert forced.count(True) == 1  # the handler's unforced calls find nothing to do
    assert contacts_of(settings) == rows and settings.status == "LIVE"


@pytest.mark.parametrize("name", [BANDAI_TURN, CMU_WALK])
def test_fit_path_contacts_on_real_walks_are_plausible(clean_scene, shared_clip, name):
    ob = import_bvh(shared_clip(name))
    settings = ob.mocap_path
    found = contacts_of(settings)
    assert len(found) == 2, found
    frames = frames_of(settings)
    for foot, rows in found.items():
        duty = contact_mask(rows, frames).mean()
        assert 0.35 <= duty <= 0.8, (foot, duty)  # a walk: each foot down about half the time
        assert len(rows) >= 3, (foot, rows)
    # the feet alternate: the landings, in order, go left, right, left, ...
    landings = sorted((first, foot) for foot, rows in found.items() for first, _ in rows)
    same = sum(a[1] == b[1] for a, b in zip(landings, landings[1:]))
    assert same == 0, landings


# ---------------------------------------------------------------------------------------
# (2) live locking on a bent path
# ---------------------------------------------------------------------------------------


def assert_plants_hold(ob, contacts, frames) -> None:
    """Each planted ankle stays within 1% of the leg of where its contact began."""
    ankles = evaluate(ob, list(contacts), frames)
    leg = leg_length(ob, "LeftFoot")
    for foot, rows in contacts.items():
        for first, last in rows:
            inside = ankles[foot][(frames >= first) & (frames <= last), :2]
            assert np.linalg.norm(inside - inside[0], axis=1).max() < 0.01 * leg, (foot, first)


def test_lock_feet_plants_the_feet_on_a_bent_path_live(clean_scene, sample_walk_bvh, addon):
    ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    contacts, frames = contacts_of(settings), frames_of(settings)
    source = mean_slide(ob, contacts, frames)
    rotate_points(settings.curve, 90.0)
    unlocked = mean_slide(ob, contacts, frames)
    settings.lock_feet = True
    assert settings.status == "LIVE", settings.status_message
    locked = mean_slide(ob, contacts, frames)
    print(f"\nsample, bent 90: slide source {source:.2e} m, unlocked {unlocked:.2e}, "
          f"locked {locked:.2e}; panel {settings.slide_before:.4f}% -> "
          f"{settings.slide_after:.4f}%")
    assert unlocked > 5.0 * source  # the bend makes the feet skate: the problem solved
    assert locked <= 2.0 * source
    assert locked <= 0.1 * unlocked
    # the panel's figures (ankle or toe, % of leg): measured on this solve, and lower
    assert 0.0 < settings.slide_after <= 2.0 * settings.slide_before
    assert settings.skating_after == 0.0
    # the rest of the panel's table: largest slides, scene units, skating before
    assert settings.slide_max_before >= settings.slide_before > 0.0
    assert settings.slide_max_after >= settings.slide_after
    assert settings.slide_max_after <= 1.0  # % of a leg in one frame
    assert settings.skating_before >= settings.skating_after
    leg = leg_length(ob, "LeftFoot")
    for length, share in ((settings.slide_length_before, settings.slide_before),
                          (settings.slide_length_after, settings.slide_after)):
        assert length == pytest.approx(share / 100.0 * leg, rel=0.05)  # hip-to-ankle legs
    # and the text the panel shows, in the scene's units (Blender's own formatting)
    panel = addon.module().ui.panel
    scene = bpy.context.scene
    rows = panel.slide_rows(scene, settings)
    assert rows[0] == ("Foot slide", "Source", "Locked")
    assert rows[1][1] == f"{settings.slide_before:.3f}%"
    assert rows[2][1].endswith("m") and rows[2][1] != rows[2][2]  # metric lengths
    scene.unit_settings.system = "NONE"
    assert float(panel.length_text(scene, 0.25)) == pytest.approx(0.25)

    assert_plants_hold(ob, contacts, frames)

    # drag again: the handler re-solves with the lock and the plants still hold
    hips_before = evaluate(ob, ["Hips"], frames[-1:])["Hips"]
    move_point(settings.curve, -1, (0.0, 0.2 * settings.original_length, 0.0))
    assert settings.status == "LIVE", settings.status_message
    assert np.linalg.norm(evaluate(ob, ["Hips"], frames[-1:])["Hips"] - hips_before) > 0.1
    dragged = mean_slide(ob, contacts, frames)
    assert_plants_hold(ob, contacts, frames)
    settings.lock_feet = False
    dragged_unlocked = mean_slide(ob, contacts, frames)
    print(f"after the drag: locked {dragged:.2e}, unlocked {dragged_unlocked:.2e}")
    assert dragged <= 2.0 * source
    assert dragged <= 0.1 * dragged_unlocked


# ---------------------------------------------------------------------------------------
# (3), (4) undoing the lock: Lock Feet off, Remove Path
# ---------------------------------------------------------------------------------------


def test_lock_feet_off_restores_the_unlocked_result_exactly(clean_scene, sample_walk_bvh):
    ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    rotate_points(settings.curve, 90.0)
    unlocked = output_keys(settings, handles=False)
    assert changed_bones(source_keys(settings, handles=False), unlocked) == {"Hips"}
    bones = [bone.name for bone in ob.data.bones]
    frames = frames_of(settings)
    pose = evaluate(ob, bones, frames)
    settings.lock_feet = True
    locked = output_keys(settings, handles=False)
    legs = {f"{side}{part}" for side in ("Left", "Right") for part in ("UpLeg", "Leg", "Foot")}
    assert changed_bones(unlocked, locked) == legs | {"Hips"}
    settings.lock_feet = False
    assert settings.status == "LIVE", settings.status_message
    restored = output_keys(settings, handles=False)
    assert not changed_bones(unlocked, restored)  # key for key: frames, values, interpolation
    assert changed_bones(source_keys(settings, handles=False), restored) == {"Hips"}
    restored_pose = evaluate(ob, bones, frames)
    for bone in bones:
        assert np.array_equal(restored_pose[bone], pose[bone]), bone


def test_lock_feet_off_restores_the_source_handles_too(clean_scene, sample_walk_bvh):
    ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    rotate_points(settings.curve, 90.0)
    settings.lock_feet = True
    settings.lock_feet = False
    assert changed_bones(source_keys(settings), output_keys(settings)) == {"Hips"}


def test_remove_path_with_feet_locked_restores_the_source(clean_scene, sample_walk_bvh):
    ob = import_bvh(sample_walk_bvh, fit=False)
    action, slot = ob.animation_data.action, ob.animation_data.action_slot.identifier
    keys = action_keys(action, slot)
    bones = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightFoot", "RightToeBase"]
    frames = np.arange(1, 190, 11)
    pose = evaluate(ob, bones, frames)
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    settings = ob.mocap_path
    rotate_points(settings.curve, 90.0)
    settings.lock_feet = True
    move_point(settings.curve, -1, (0.3, 0.0, 0.0))
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert ob.animation_data.action == action
    assert ob.animation_data.action_slot.identifier == slot
    assert not changed_bones(keys, action_keys(action, slot))
    assert not settings.is_bound and len(bpy.data.curves) == 0
    assert [a.name for a in bpy.data.actions] == [action.name]
    restored = evaluate(ob, bones, frames)
    for bone in bones:
        assert np.array_equal(restored[bone], pose[bone]), bone


# ---------------------------------------------------------------------------------------
# (5) the rig stays intact: no stretch, no NaN, no knee pops
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "edit"), [
    (SAMPLE, "bend"), (BANDAI_TURN, "bend"), (CMU_WALK, "bend"), (SAMPLE, "hairpin"),
    (SAMPLE, "out_of_reach"),
])
def test_locked_legs_keep_their_lengths_and_knees(clean_scene, sample_walk_bvh, shared_clip, name,
                                                   edit):
    """bend: 90 degrees; hairpin: 160; out_of_reach: 90, and one left contact stretched
    over the next step, so that its target lies a stride away from where the hip goes.
    The edits were set on the cubic polynomial's path (the default when written): pinned
    there, as the Auto fit's fewer points bend sharper under the same rotation."""
    ob = import_bvh(clip_path(name, sample_walk_bvh, shared_clip))
    settings = ob.mocap_path
    settings.method = "POLYNOMIAL"
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    if edit == "out_of_reach":
        left = [row for row in settings.contacts if row.foot == "LeftFoot"]
        left[-2].frame_end = left[-1].frame_end
    degrees = 160.0 if edit == "hairpin" else 90.0
    contacts, frames = contacts_of(settings), frames_of(settings)
    chains = [leg_chain(ob, foot) for foot in contacts]
    names = sorted({settings.bone} | {b for chain in chains for b in chain if b})
    leg = np.mean([leg_length(ob, foot) for foot in contacts])
    source = evaluate(ob, list(contacts), frames)
    rotate_points(settings.curve, degrees)
    unlocked = evaluate(ob, names, frames)  # the legs as in the source: only the root moved
    settings.lock_feet = True
    assert settings.status == "LIVE", settings.status_message
    locked = evaluate(ob, names, frames)

    # no NaN (or inf) in any key the add-on wrote
    bag = anim_utils.action_get_channelbag_for_slot(
        settings.output_action, settings.output_action.slots[settings.source_slot])
    for fcurve in bag.fcurves:
        co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
        fcurve.keyframe_points.foreach_get("co", co)
        assert np.all(np.isfinite(co)), fcurve.data_path
    # no stretch: every leg segment (pelvis to hip included) keeps its length each frame
    for hip, knee, ankle, toe in chains:
        for a, b in ((settings.bone, hip), (hip, knee), (knee, ankle), (ankle, toe)):
            if b is None:
                continue
            before = np.linalg.norm(unlocked[a] - unlocked[b], axis=1)
            after = np.linalg.norm(locked[a] - locked[b], axis=1)
            assert np.abs(after - before).max() < 1e-4 * leg, (a, b)
    # the root gives way to far targets by at most 15% of a leg (core's MAX_ROOT_OFFSET)
    shift = np.linalg.norm(locked[settings.bone] - unlocked[settings.bone], axis=1).max()
    assert shift <= 0.151 * leg, shift / leg
    # no knee pops: the knee bends no faster per frame than the source's fastest + 5 deg
    steps = []
    for hip, knee, ankle, _toe in chains:
        own = np.abs(np.diff(knee_angles(unlocked, hip, knee, ankle))).max()
        ours = np.abs(np.diff(knee_angles(locked, hip, knee, ankle))).max()
        steps.append(f"{ankle} {own:.1f} -> {ours:.1f} deg")
        assert ours <= own + 5.0, (ankle, own, ours)
    print(f"\n{name} {edit}: knee step max {', '.join(steps)}; root shift "
          f"{100 * shift / leg:.2f}% of leg")
    for foot, rows in contacts.items():
        own, bent, ours = (slide(p[foot], rows, frames).mean() for p in (source, unlocked, locked))
        print(f"  {foot} slide: source {own:.2e}, unlocked {bent:.2e}, locked {ours:.2e} m")
        if edit == "bend":  # planted as well as the actor planted them
            assert ours <= 2.0 * own, (foot, own, ours)


# ---------------------------------------------------------------------------------------
# (6) foot bones given by name
# ---------------------------------------------------------------------------------------


def test_foot_bones_override_and_an_unknown_name(clean_scene, sample_walk_bvh):
    ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    rotate_points(settings.curve, 90.0)
    unlocked = output_keys(settings, handles=False)
    settings.lock_feet = True
    automatic = output_keys(settings)

    settings.foot_bones = "LeftFoot, RightFoot"  # the same feet, named: the same result
    assert settings.status == "LIVE", settings.status_message
    assert not changed_bones(automatic, output_keys(settings))

    settings.foot_bones = "LeftFoot"  # only the left foot is locked
    assert settings.status == "LIVE", settings.status_message
    left_only = output_keys(settings)
    assert changed_bones(unlocked, output_keys(settings, handles=False)) == {
        "Hips", "LeftUpLeg", "LeftLeg", "LeftFoot"}  # the right leg's lock is undone

    settings.foot_bones = "LeftFoot,Nope"  # a typo: broken, said clearly, nothing raised
    assert settings.status == "BROKEN"
    assert "Nope" in settings.status_message and ob.name in settings.status_message
    assert not changed_bones(left_only, output_keys(settings))  # nothing half-written

    settings.foot_bones = ""
    assert settings.status == "LIVE", settings.status_message
    assert not changed_bones(automatic, output_keys(settings))


def test_other_foot_bones_get_their_own_contacts(clean_scene, sample_walk_bvh):
    """Choosing other foot bones after the fit detects their contacts: the rows name the
    new feet and Lock Feet locks them (before, the old rows matched nothing and the
    panel showed a perfect 0%)."""
    ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    rotate_points(settings.curve, 90.0)
    settings.lock_feet = True
    settings.foot_bones = "LeftToeBase,RightToeBase"
    assert settings.status == "LIVE", settings.status_message
    feet = {row.foot for row in settings.contacts}
    assert feet == {"LeftToeBase", "RightToeBase"}, feet
    assert settings.locked_bones  # legs were written
    assert settings.slide_before > 0.0
    settings.foot_bones = ""  # back to the automatic feet and their contacts
    assert {row.foot for row in settings.contacts} == {"LeftFoot", "RightFoot"}
    assert settings.status == "LIVE", settings.status_message
    # an edited row of a foot still chosen stays; a typo changes no row
    row = next(r for r in settings.contacts if r.foot == "LeftFoot")
    row.frame_end = row.frame_end - 2
    edited = [(r.foot, r.frame_start, r.frame_end) for r in settings.contacts]
    settings.foot_bones = "LeftFoot,RightFoot"
    assert [(r.foot, r.frame_start, r.frame_end) for r in settings.contacts] == edited
    settings.foot_bones = "LeftFoot,Nope"
    assert settings.status == "BROKEN" and "Nope" in settings.status_message
    assert [(r.foot, r.frame_start, r.frame_end) for r in settings.contacts] == edited


# ---------------------------------------------------------------------------------------
# (7) editing the contacts
# ---------------------------------------------------------------------------------------


def test_editing_a_contact_row_resolves(clean_scene, sample_walk_bvh):
    ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    rotate_points(settings.curve, 90.0)
    settings.lock_feet = True
    frames = frames_of(settings)
    before = output_keys(settings)
    # a step on the bent half of the path: cut it short, its second half slides again
    index, row = next((i, row) for i, row in enumerate(settings.contacts)
                      if row.foot == "LeftFoot" and row.frame_start > 0.6 * frames[-1])
    foot, first, last = row.foot, row.frame_start, row.frame_end
    assert last - first >= 12
    middle = (first + last) // 2
    cut = [(middle + 4, last)]  # past the blend
    held = slide(evaluate(ob, [foot], frames)[foot], cut, frames).mean()
    settings.contacts[index].frame_end = middle
    assert settings.status == "LIVE", settings.status_message
    shortened = output_keys(settings)
    legs = {f"{side}{part}" for side in ("Left", "Right") for part in ("UpLeg", "Leg", "Foot")}
    assert {"LeftUpLeg", "LeftLeg", "LeftFoot"} <= changed_bones(before, shortened) <= \
        legs | {"Hips"}  # the right leg moves only where the root does
    released = slide(evaluate(ob, [foot], frames)[foot], cut, frames).mean()
    print(f"\n{foot} frames {cut[0]}: slide held {held:.2e}, released {released:.2e} m")
    assert released > 5.0 * held, (held, released)
    settings.contacts[index].frame_end = last
    assert not changed_bones(before, output_keys(settings))  # the same solve again


def test_contact_add_and_remove_operators(clean_scene, sample_walk_bvh):
    ob = import_bvh(sample_walk_bvh, fit=False)
    for name in ("contact_add", "contact_remove"):
        operator = getattr(bpy.ops.mocap_path, name)
        assert not operator.poll()
        with pytest.raises(RuntimeError, match=r"\.poll\(\)") as info:
            operator()
        assert f"'{ob.name}' has no path: press Fit Path first" in str(info.value)
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    settings = ob.mocap_path
    rotate_points(settings.curve, 90.0)
    settings.lock_feet = True
    before, count = output_keys(settings), len(settings.contacts)
    # a plant of the left foot where it swings (frames 20-30): the lock pins it there
    settings.contact_index = 0
    assert settings.contacts[0].foot == "LeftFoot"
    clean_scene.frame_set(20)
    assert bpy.ops.mocap_path.contact_add() == {"FINISHED"}
    assert len(settings.contacts) == count + 1 and settings.contact_index == count
    added = settings.contacts[count]
    assert (added.foot, added.frame_start, added.frame_end) == ("LeftFoot", 20, 30)
    assert settings.status == "LIVE", settings.status_message
    assert "LeftFoot" in changed_bones(before, output_keys(settings))
    assert bpy.ops.mocap_path.contact_remove() == {"FINISHED"}
    assert len(settings.contacts) == count and settings.contact_index == count - 1
    assert not changed_bones(before, output_keys(settings))
    # a refit that finds fewer contacts leaves the active index past the end
    settings.contact_index = len(settings.contacts) + 5
    settings.frame_end = 100
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    count = len(settings.contacts)
    assert settings.contact_index >= count
    last = settings.contacts[count - 1].foot
    assert bpy.ops.mocap_path.contact_add() == {"FINISHED"}  # copies the last row's foot
    assert len(settings.contacts) == count + 1 and settings.contacts[count].foot == last
    settings.contact_index = count + 5
    assert bpy.ops.mocap_path.contact_remove() == {"FINISHED"}  # removes the last row
    assert len(settings.contacts) == count and settings.contact_index == count - 1
    while settings.contacts:
        assert bpy.ops.mocap_path.contact_remove() == {"FINISHED"}
    operator = bpy.ops.mocap_path.contact_remove
    assert not operator.poll()
    with pytest.raises(RuntimeError, match="There is no contact to remove"):
        operator()
    assert settings.status == "LIVE", settings.status_message


# ---------------------------------------------------------------------------------------
# (8) the batch CLI: apply --feet lock --report
# ---------------------------------------------------------------------------------------


def run_cli(cwd: Path, *args) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, str(REPO_ROOT / "batch.py"), *map(str, args)],
                            cwd=cwd, capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stdout}\n{result.stderr}"
    return result


def bend_document(path: Path, degrees: float = 90.0) -> dict:
    document = json.loads(path.read_text())
    points = np.array(document["curve"]["points"])
    middle = len(points) // 2
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    points[middle + 1:] = (points[middle + 1:] - points[middle]) @ rotation.T + points[middle]
    document["curve"]["points"] = points.tolist()
    return document


def batch_feet(source: Path, folder: Path, *options) -> dict:
    """fit, bend 90 degrees, ``apply --feet lock --report``: the report's contacts and
    feet sections."""
    folder.mkdir()
    run_cli(folder, "fit", source, "--out", "path.json")
    (folder / "bent.json").write_text(json.dumps(bend_document(folder / "path.json")))
    run_cli(folder, "apply", source, "--path", "bent.json", "--out", "out.bvh",
            "--feet", "lock", "--report", "r.json", *options)
    report = json.loads((folder / "r.json").read_text())
    return {"contacts": report["contacts"], "feet": report["feet"]}


NAMED = "sample, --foot-bones"


@pytest.fixture(scope="module")
def batch_reports(sample_walk_bvh, tmp_path_factory) -> dict:
    """The feet sections for the sample (feet found, and named with a stray comma) and
    the real turning walk, run side by side."""
    folder = tmp_path_factory.mktemp("feet_batch")
    real = Path(__file__).resolve().parents[2].parent / "shared" / "mocap" / BANDAI_TURN
    runs = {SAMPLE: (sample_walk_bvh,),
            NAMED: (sample_walk_bvh, "--foot-bones", "LeftFoot, RightFoot,")}
    if real.is_file():
        runs[BANDAI_TURN] = (real,)
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {name: pool.submit(batch_feet, path, folder / f"run{i}", *options)
                   for i, (name, (path, *options)) in enumerate(runs.items())}
        return {name: future.result() for name, future in futures.items()}


def test_batch_foot_bones_by_name(batch_reports):
    assert batch_reports[NAMED] == batch_reports[SAMPLE]


@pytest.mark.parametrize("name", [SAMPLE, BANDAI_TURN])
def test_batch_apply_feet_lock_report(batch_reports, shared_clip, name):
    if name != SAMPLE:
        shared_clip(name)  # skips without the shared clips
    feet, contacts = batch_reports[name]["feet"], batch_reports[name]["contacts"]
    assert set(feet) == {"source", "unlocked", "locked"}
    assert set(feet["source"]) == set(feet["locked"]) and len(feet["locked"]) == 2
    for foot, locked in feet["locked"].items():
        source, unlocked = feet["source"][foot], feet["unlocked"][foot]
        # the contacts are listed once, for all three: source, unlocked and locked
        assert contacts[foot]["intervals"] and contacts[foot]["frame_count"] > 0
        mean = {key: report["slide"]["mean_pct"] for key, report in
                (("source", source), ("unlocked", unlocked), ("locked", locked))}
        print(f"\n{name} {foot}: slide % of leg per frame {mean}")
        assert all(np.isfinite(list(mean.values())))
        assert mean["locked"] <= mean["unlocked"]
        assert mean["locked"] <= 2.0 * mean["source"]
        assert locked["slide"]["skating_ratio"] == 0.0


@pytest.fixture
def live_drags(mp):
    """Drags as in the UI: the current frame locked live, the rest when they stop."""
    mp.blender.solver.LIVE_DRAGS = True
    yield mp
    mp.blender.solver.LIVE_DRAGS = None


def current_pose(ob) -> np.ndarray:
    """World matrices (B, 4, 4) of every bone as evaluated now (no frame change: that
    would finish a drag's lock first)."""
    bpy.context.view_layer.update()
    world = np.array(ob.matrix_world)
    return np.array([world @ np.array(bone.matrix) for bone in ob.pose.bones])


def locked_walk(path: Path, degrees: float | None = None):
    """The clip imported and fitted, its path bent ``degrees`` (if given), Lock Feet on:
    the armature and its settings."""
    ob = import_bvh(path)
    settings = ob.mocap_path
    if degrees is not None:
        rotate_points(settings.curve, degrees)
    settings.lock_feet = True
    return ob, settings


def drag_live(ob, frame: float, share: float) -> None:
    """A drag step in the viewport on ``frame`` (a subframe too): the last but one
    control point moved sideways by ``share`` of the path's length; no frame change, no
    settle timer run."""
    scene = bpy.context.scene
    if scene.frame_current_final != frame:
        scene.frame_set(int(frame), subframe=frame - int(frame))
    move_point(ob.mocap_path.curve, -2, (0.0, share * ob.mocap_path.original_length, 0.0))


def whole_lock(mp, ob) -> tuple[dict, np.ndarray]:
    """The output keys and the pose on screen of a whole re-solve, what a drag must
    settle to; the binding is left that way."""
    live = mp.blender.solver.LIVE_DRAGS
    mp.blender.solver.LIVE_DRAGS = False
    try:
        mp.blender.solver.resolve(ob)  # forced: the whole clip, measured
    finally:
        mp.blender.solver.LIVE_DRAGS = live
    return output_keys(ob.mocap_path, handles=False), current_pose(ob)


def assert_keys_equal(got: dict, expected: dict) -> None:
    assert set(got) == set(expected)
    for key in expected:
        np.testing.assert_allclose(got[key], expected[key], atol=2e-5, err_msg=str(key))


def test_a_drag_locks_the_current_frame_live_and_the_rest_when_it_settles(
        clean_scene, sample_walk_bvh, live_drags):
    mp = live_drags
    handlers = mp.blender.handlers
    ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    contacts, frames = contacts_of(settings), frames_of(settings)
    rotate_points(settings.curve, 60.0)
    settings.lock_feet = True  # a settings change: the whole clip
    assert not settings.feet_pending
    measured = settings.slide_after
    frame = int(frames[len(frames) // 2])
    before = output_keys(settings, handles=False)
    drag_live(ob, frame, 0.3)
    assert settings.status == "LIVE", settings.status_message
    assert settings.feet_pending and handlers.has_pending()
    assert bpy.app.timers.is_registered(handlers._on_settled)
    assert settings.slide_after == measured  # measured once the drag stops
    panel = mp.ui.panel
    assert "when you stop" in panel.pending_text(settings)
    live, live_pose = output_keys(settings, handles=False), current_pose(ob)
    assert settings.feet_pending  # reading the pose finished nothing
    whole, whole_pose = whole_lock(mp, ob)
    # on the frame shown the live lock is the whole lock's, to float32 keys
    np.testing.assert_allclose(live_pose, whole_pose, atol=1e-4)
    differs = [key for key in whole if not np.allclose(live[key], whole[key], atol=1e-5)]
    assert differs, "the drag moved nothing"
    # it is shown on the pose bones: no key was written (issue 17: a key write costs the
    # whole action's copy), the frame on screen is exact in the pose above
    assert_keys_equal(live, before)
    # elsewhere the legs wait: the settle timer locks the whole clip, as a forced re-solve
    drag_live(ob, frame, -0.3)
    assert settings.feet_pending
    half = output_keys(settings, handles=False)
    assert handlers._on_settled() is None  # the timer's one shot, run by hand
    assert not settings.feet_pending and not handlers.has_pending()
    assert panel.pending_text(settings) is None
    settled = output_keys(settings, handles=False)
    assert any(not np.allclose(half[key], settled[key], atol=1e-5) for key in settled)
    assert_keys_equal(settled, whole_lock(mp, ob)[0])
    assert settings.slide_after == pytest.approx(measured, rel=0.5)
    assert_plants_hold(ob, contacts, frames)
    handlers.unregister()  # no timer or handler left behind
    assert not bpy.app.timers.is_registered(handlers._on_settled)
    assert handlers.on_frame_change_or_save not in bpy.app.handlers.frame_change_pre
    handlers.register()


def test_a_frame_change_or_a_save_finishes_a_drags_lock(clean_scene, sample_walk_bvh, live_drags,
                                                        tmp_path):
    mp = live_drags
    ob, settings = locked_walk(sample_walk_bvh)
    frames = frames_of(settings)
    frame = int(frames[len(frames) // 3])
    drag_live(ob, frame, 0.1)
    assert settings.feet_pending
    half = output_keys(settings, handles=False)
    watcher = mp.blender.handlers.on_frame_change_or_save
    assert watcher in bpy.app.handlers.frame_change_pre  # only while a lock is pending
    bpy.context.scene.frame_set(frame + 5)  # scrubbing shows another frame: locked first
    assert not settings.feet_pending and not mp.blender.handlers.has_pending()
    scrubbed = output_keys(settings, handles=False)
    assert any(not np.allclose(half[key], scrubbed[key], atol=1e-5) for key in scrubbed)
    assert_keys_equal(scrubbed, whole_lock(mp, ob)[0])
    assert bpy.app.timers.is_registered(mp.blender.handlers._unwatch_frames)
    mp.blender.handlers._unwatch_frames()  # the timer's one shot, run by hand
    bpy.app.timers.unregister(mp.blender.handlers._unwatch_frames)
    assert watcher not in bpy.app.handlers.frame_change_pre

    drag_live(ob, frame + 5, -0.1)
    assert settings.feet_pending
    half = output_keys(settings, handles=False)
    path = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    assert not settings.feet_pending  # the file holds the whole lock
    saved, name = output_keys(settings, handles=False), ob.name
    assert any(not np.allclose(half[key], saved[key], atol=1e-5) for key in saved)
    assert_keys_equal(saved, whole_lock(mp, ob)[0])
    bpy.ops.wm.open_mainfile(filepath=str(path))
    ob = bpy.data.objects[name]
    assert not ob.mocap_path.feet_pending and not mp.blender.handlers.has_pending()
    assert_keys_equal(output_keys(ob.mocap_path, handles=False), saved)


def test_a_state_stored_half_locked_is_locked_whole_after_undo_or_load(
        clean_scene, sample_walk_bvh, live_drags):
    mp = live_drags
    ob, settings = locked_walk(sample_walk_bvh)
    frame = int(frames_of(settings)[10])
    drag_live(ob, frame, 0.4)
    assert settings.feet_pending
    half = output_keys(settings, handles=False)
    # what undo or a load brings back: the drag's keys and its flag, in a fresh Python
    # state (the cache and the pending set are gone)
    mp.blender.handlers.on_load_or_undo()
    assert mp.blender.handlers.has_pending()
    assert bpy.app.timers.is_registered(mp.blender.handlers._on_settled)
    assert mp.blender.handlers.on_frame_change_or_save in bpy.app.handlers.frame_change_pre
    mp.blender.handlers._on_settled()
    assert not settings.feet_pending and not mp.blender.handlers.has_pending()
    settled = output_keys(settings, handles=False)
    assert any(not np.allclose(half[key], settled[key], atol=1e-5) for key in settled)
    assert_keys_equal(settled, whole_lock(mp, ob)[0])
    assert mp.blender.handlers.on_frame_change_or_save not in bpy.app.handlers.frame_change_pre


def _eased_clip_on_twos(sample_walk_bvh):
    """The sample walk keyed on every other frame (30 fps into a 60 fps scene) with
    eased (Bezier, auto-clamped) keys: a frame between two keys shows their handles."""
    return clip_keyed_on_twos(sample_walk_bvh, "BEZIER", "AUTO_CLAMPED")


@pytest.mark.parametrize("eased", [False, True])
def test_a_drag_between_keys_or_on_a_subframe_shows_the_whole_lock(
        clean_scene, sample_walk_bvh, live_drags, eased):
    """Between two keys (a clip on twos, a subframe) the pose blends both: both are
    written, and eased keys (whose handles a key-by-key write would leave stale) get a
    whole write instead."""
    mp = live_drags
    if eased:
        ob = _eased_clip_on_twos(sample_walk_bvh)
    else:
        ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    rotate_points(settings.curve, 60.0)
    settings.lock_feet = True
    first, last = round(settings.fitted_frame_start), round(settings.fitted_frame_end)
    for step, frame in enumerate(np.linspace(first + 1.5, last - 1.5, 5)):
        frame = float(round(frame)) + (0.0 if eased else 0.5)
        if eased and round(frame) % 2 == round(first) % 2:
            frame += 1.0  # between two keys of the clip on twos
        drag_live(ob, frame, (-1) ** step * 0.2)
        assert settings.feet_pending
        live_pose = current_pose(ob)
        np.testing.assert_allclose(live_pose, whole_lock(mp, ob)[1], atol=1e-4,
                                   err_msg=f"frame {frame}")


def test_a_frame_handler_that_updates_the_view_layer_skips_no_other(
        clean_scene, sample_walk_bvh, live_drags):
    """Another add-on's frame-change handler that updates the view layer runs the
    depsgraph handler inside the frame-change list: ours stays in it (removed by a
    timer later), so the handler after theirs still runs."""
    mp = live_drags
    ob, settings = locked_walk(sample_walk_bvh)
    probe = bpy.data.objects.new("probe", None)
    bpy.context.scene.collection.objects.link(probe)
    calls = []

    def theirs(*_args):
        calls.append("theirs")
        probe.location.x += 1.0
        bpy.context.view_layer.update()

    def third(*_args):
        calls.append("third")

    drag_live(ob, 80, 0.2)
    frame_handlers = bpy.app.handlers.frame_change_pre
    assert mp.blender.handlers.on_frame_change_or_save in frame_handlers
    frame_handlers.append(theirs)
    frame_handlers.append(third)
    try:
        bpy.context.scene.frame_set(90)
        assert calls == ["theirs", "third"]
        assert not settings.feet_pending
    finally:
        for function in (theirs, third):
            while function in frame_handlers:
                frame_handlers.remove(function)


def test_remove_path_while_a_drag_is_pending_leaves_nothing_pending(
        clean_scene, sample_walk_bvh, live_drags):
    mp = live_drags
    ob, settings = locked_walk(sample_walk_bvh)
    drag_live(ob, 80, 0.2)
    assert settings.feet_pending
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert not settings.feet_pending and not mp.blender.handlers.has_pending()


def test_a_drag_on_a_take_played_by_an_nla_strip_shows_the_whole_lock(
        clean_scene, sample_walk_bvh, live_drags):
    """A strip starting later shows other action frames than the scene's: each drag step
    then locks the whole clip, so the frame on screen follows the drag."""
    mp = live_drags
    ob, settings = locked_walk(sample_walk_bvh, 60.0)
    data = ob.animation_data
    strip = data.nla_tracks.new().strips.new("walk", 41, data.action)
    strip.action_slot = data.action_slot
    data.action = None
    for step in range(3):
        drag_live(ob, 120, (-1) ** step * 0.25)
        np.testing.assert_allclose(current_pose(ob), whole_lock(mp, ob)[1], atol=1e-4)


def test_lock_feet_refuses_keyed_scale_above_the_legs_and_a_later_uneven_scale(
        clean_scene, sample_walk_bvh):
    ob = import_bvh(sample_walk_bvh, fit=False)
    settings = ob.mocap_path
    hips = ob.pose.bones["Hips"]
    for frame, size in ((1, 1.0), (60, 1.1)):  # into the source action
        hips.scale = (size, size, size)
        hips.keyframe_insert("scale", frame=frame)
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    settings.lock_feet = True
    assert settings.status == "BROKEN"
    assert "unscaled over the clip" in settings.status_message

    ob, settings = locked_walk(sample_walk_bvh)
    assert settings.status == "LIVE", settings.status_message
    ob.scale = (1.0, 1.4, 1.0)  # after the binding was cached
    bpy.context.view_layer.update()
    assert settings.status == "BROKEN"
    assert "scaled alike" in settings.status_message


def test_the_settle_waits_for_drags_not_for_other_updates(clean_scene, sample_walk_bvh,
                                                          live_drags, monkeypatch):
    mp = live_drags
    ob, settings = locked_walk(sample_walk_bvh)
    probe = bpy.data.objects.new("probe", None)
    bpy.context.scene.collection.objects.link(probe)
    drag_live(ob, 70, 0.2)
    assert settings.feet_pending
    restarts = []
    original = mp.blender.handlers.complete_when_settled
    monkeypatch.setattr(mp.blender.handlers, "complete_when_settled",
                        lambda: (restarts.append(1), original()))
    for _ in range(5):
        probe.location.x += 1.0
        bpy.context.view_layer.update()
    assert not restarts  # another add-on's updates do not postpone the lock
    drag_live(ob, 70, -0.2)
    assert restarts == [1]


def test_a_failed_load_or_another_file_leaves_the_timers_right(clean_scene, sample_walk_bvh,
                                                              live_drags, tmp_path):
    mp = live_drags
    handlers = mp.blender.handlers
    good = tmp_path / "good.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(good))
    broken = tmp_path / "broken.blend"
    broken.write_bytes(good.read_bytes()[: good.stat().st_size // 3])
    ob, settings = locked_walk(sample_walk_bvh)
    drag_live(ob, 70, 0.2)
    assert settings.feet_pending
    with pytest.raises(RuntimeError):
        bpy.ops.wm.open_mainfile(filepath=str(broken))
    assert mp.blender.handlers.has_pending()  # this file stays, its lock still to finish
    assert bpy.app.timers.is_registered(handlers._on_settled)
    bpy.ops.wm.open_mainfile(filepath=str(good))  # another file: nothing left to finish
    assert not mp.blender.handlers.has_pending()
    assert not bpy.app.timers.is_registered(handlers._on_settled)
    assert handlers.on_frame_change_or_save not in bpy.app.handlers.frame_change_pre


def test_a_frame_change_off_the_main_thread_writes_nothing(clean_scene, sample_walk_bvh,
                                                           live_drags):
    """A render job calls frame handlers from its own thread: keys are written on the
    main thread only (the settle timer finishes the lock there)."""
    import threading

    mp = live_drags
    ob, settings = locked_walk(sample_walk_bvh)
    drag_live(ob, 70, 0.2)
    half = output_keys(settings, handles=False)
    worker = threading.Thread(target=mp.blender.handlers.on_frame_change_or_save,
                              args=(bpy.context.scene,))
    worker.start()
    worker.join()
    assert settings.feet_pending and mp.blender.handlers.has_pending()
    assert_keys_equal(output_keys(settings, handles=False), half)
    mp.blender.handlers.on_frame_change_or_save(bpy.context.scene)  # the main thread: finished
    assert not settings.feet_pending
