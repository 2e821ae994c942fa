"""Foot locking: planted feet stay put on the re-solved motion (no footskate).

One pure function of arrays, called by both the Blender handler and batch:

    plan = plan_foot_lock(skeleton, legs, source_world, source_path, contacts)  # at bind
    basis, report = lock_feet(plan, basis, edited_path, object_matrix)          # per solve

``foot_lock(...)`` does both in one call; ``lock_feet_changes`` returns only the changed
joints (no copy of the whole basis). The plan holds everything that depends only on the
source motion and its contacts (detected once, ``detect_leg_contacts``); the per-solve
part is vectorized over frames (loops run over legs only).

In each contact interval of a leg the foot gets a world target:

* anchor: the edited (re-solved, unlocked) ankle position at the middle of the
  contact, horizontally; its height follows the source frame by frame (offset so that
  it agrees with the edited height at the middle: zero on a flat path). Where that
  puts a target further beyond the leg's reach than the root offset can make up (the
  root runs past a planted foot faster than the legs step), the anchor moves toward
  the middle of the contact's hip track (``_reachable_anchors``);
* orientation: the source foot orientation carried by the path's rotation at the
  middle of the contact, ``R(q'_mid) R(q_mid)^T R_source``: the foot keeps its source
  orientation relative to the path (the toe stays down) and does not pivot with the
  path during the contact;
* pivot: the point of the foot that is planted in the source (ankle, toe, or a point
  between, weighted by which one moves less) stays fixed horizontally, so a foot that
  rolls over its ball (toe-off, walking backwards) rolls as in the source; with the
  ankle planted (a flat foot) the ankle target is simply fixed.

The correction (target minus the unlocked foot, in position and in rotation) applies
fully inside a contact, is held whole on the frames next to it while the source foot is
still near the ground (``hold_mask``: up to ``HOLD_BLENDS`` blend lengths), and blends
out over ``blend_frames`` frames beyond (smoothstep; between close contacts the two
boundary corrections are interpolated): a correction blended near the ground would move
the foot there faster than the source does. A contact whose targets lie far beyond the
leg's reach is released (``release``); one whose unlocked foot jumps off its steady
step splits there (``split_step``).
The hip-knee-ankle chain is then solved with ``leg_ik.two_bone_ik`` (knee kept in its
bend plane, leaning on the knee's hinge axis learnt from the source when straight) and
the ankle's local rotation set so the foot takes the target orientation. Where a target
lies beyond ``reach`` of the leg's extension (or the unlocked pose's own extension, if
straighter), the motion joint is moved toward the targets, spread and smoothed over
the blend frames and capped at ``max_root_offset`` leg lengths (as Kovar et al. 2002
do), instead of over-stretching; where that is not enough (the body runs past a
planted foot: Time progress on a longer path), a pelvis offset moves it further toward
the targets, just enough to reach, eased in and out (``core.pelvis_reach``); what
remains is absorbed by the IK's soft reach limit (the foot then falls short of its
target, reported as ``max_miss``). Only the legs' hip, knee and ankle rotations and
the motion joint's translation change.

Transforms may carry the object's uniform scale; bones carry no scale.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from . import contacts as contacts_module
from . import pelvis_reach
from .easing import smoothstep
from .leg_ik import axis_angle_matrix, hinge_axis, two_bone_ik
from .memo import remembered, remembered_for
from .rotations import quat_from_matrix, quat_to_matrix
from .skeleton import Leg, Skeleton, ancestors, inverse_similarity, world_transforms
from .solve import solve

BLEND_SECONDS = 0.1
SPLIT_STEP = 0.1  # leg lengths: an unlocked foot jumping this far in one frame splits a contact
HOLD_HEIGHT = 0.09  # leg lengths above the point's floor: the foot counts as near the ground
HOLD_BLENDS = 3  # a contact's end correction is held for at most this many blend lengths
RELEASE = (0.25, 0.5)  # leg lengths: corrections this large fade the lock out (broken re-solve)
REACH = 0.98  # share of the leg's full extension a target may ask for without moving the root
MAX_ROOT_OFFSET = 0.15  # leg lengths: the motion joint never moves further than this


@dataclass(frozen=True)
class LegPlan:
    """Per-leg data of a plan. ``frames`` (M,) are the frames the lock touches, the
    ``contact_count`` frames inside contacts first, then the blend frames around them;
    per-frame arrays follow that order. Arrays over contacts are (K, ...)."""

    leg: Leg
    intervals: np.ndarray  # (K, 2) inclusive, sorted, disjoint
    middle: np.ndarray  # (K,) anchor frame of each contact
    frames: np.ndarray  # (M,)
    contact_count: int
    which: np.ndarray  # (Mc,) contact of each contact frame
    before: np.ndarray  # (Mb,) contact ending before each blend frame
    after: np.ndarray  # (Mb,) contact starting after it
    weight_before: np.ndarray  # (Mb,)
    weight_after: np.ndarray  # (Mb,)
    weight: np.ndarray  # (M,) lock weight: 1 inside contacts
    contact_height: np.ndarray  # (Mc,) source ankle heights
    contact_roll: np.ndarray  # (Mc, 2) ankle offsets from the anchor when the foot rolls
    contact_rotation: np.ndarray  # (Mc, 3, 3) source ankle world rotations (unit)
    middle_height: np.ndarray  # (K,)
    boundary_height: np.ndarray  # (2, K) at the starts and the ends
    boundary_roll: np.ndarray  # (2, K, 2)
    boundary_rotation: np.ndarray  # (2, K, 3, 3)
    source_path_middle: np.ndarray  # (K, 3, 3) inverse source path frames at the anchors
    hinge: np.ndarray  # (3,) knee bend axis in the hip joint's frame
    source: LegSource  # per-frame source data, to re-plan contacts split by a jump


@dataclass(frozen=True)
class LegSource:
    """Per-frame (N, ...) source data of one leg."""

    ankle: np.ndarray  # (N, 3)
    rotation: np.ndarray  # (N, 3, 3) unit
    toe: np.ndarray | None  # (N, 3)
    path: np.ndarray  # (N, 4) source path frames
    held: np.ndarray | None = None  # (N,) bool: corrections held here (``hold_mask``)


@dataclass(frozen=True)
class FootLockPlan:
    """Everything ``lock_feet`` needs from the source motion (see ``plan_foot_lock``)."""

    skeleton: Skeleton
    motion_joint: int
    legs: tuple[LegPlan, ...]
    blend_frames: int
    frame_count: int
    reach: float
    max_root_offset: float
    split_step: float
    release: tuple[float, float]
    joints: tuple[int, ...]  # joints FK must give: motion joint's parent, hips, knees, ankles


def _unit_rotations(matrices: np.ndarray) -> np.ndarray:
    """Rotation parts (..., 3, 3) of similarity transforms, scale divided out."""
    linear = matrices[..., :3, :3]
    column = linear[..., :, 0]
    scale = np.sqrt(np.einsum("...i,...i->...", column, column))
    return linear / scale[..., None, None]


def default_blend_frames(fps: float) -> int:
    """``BLEND_SECONDS`` in frames, at least 2."""
    return max(2, int(round(BLEND_SECONDS * fps)))


def path_rotations(binding, curve, parameters: np.ndarray | None = None) -> np.ndarray:
    """Path frame rotations (N, 4) of a binding on ``curve``, exactly as ``core.solve``
    uses them (``SolvedMotion.frame_rotations``). The source frames are
    ``path_rotations(binding, original_curve)``. ``parameters`` is accepted for
    compatibility and ignored: the frames follow from the binding and the curve.
    """
    del parameters
    return solve(binding, curve).frame_rotations


def with_root_motion(
    skeleton: Skeleton,
    basis: np.ndarray,
    motion_joint: int | str,
    positions: np.ndarray,
    rotations: np.ndarray,
    object_matrix: np.ndarray | None = None,
) -> np.ndarray:
    """Copy of ``basis`` whose motion joint has the world ``positions`` (N, 3) and
    ``rotations`` (N, 4) of a ``core.solve.SolvedMotion`` (the object's scale kept)."""
    motion = skeleton.index(motion_joint)
    basis = np.array(basis, dtype=float, copy=True)
    parent = int(skeleton.parents[motion])
    top = np.eye(4) if object_matrix is None else np.asarray(object_matrix, dtype=float)
    if parent >= 0:
        frame = world_transforms(skeleton, basis, object_matrix, [parent])[parent]
        frame = frame @ skeleton.rest_local[motion]
    else:
        frame = np.broadcast_to(top @ skeleton.rest_local[motion], (len(basis), 4, 4))
    scale = np.linalg.norm((frame @ basis[:, motion])[:, :3, 0], axis=1)
    world = np.zeros((len(basis), 4, 4))
    world[:, :3, :3] = quat_to_matrix(rotations) * scale[:, None, None]
    world[:, :3, 3] = positions
    world[:, 3, 3] = 1.0
    basis[:, motion] = inverse_similarity(frame) @ world
    return basis


def detect_leg_contacts(
    legs, source_world: np.ndarray, fps: float, options=None
) -> list[contacts_module.ContactResult]:
    """Contacts of each leg (see ``contacts.detect_contacts``) on the source motion.

    A foot whose own floor lies clearly above the others' (it never touches the
    ground) is measured against the lowest foot's floor instead.
    """
    options = options or contacts_module.ContactOptions()
    source_world = np.asarray(source_world, dtype=float)
    tracks = []
    for leg in legs:
        ankle = source_world[:, leg.ankle, :3, 3]
        toe = None if leg.toe is None else source_world[:, leg.toe, :3, 3]
        tracks.append((ankle, toe))
    percentile = options.floor_percentile
    floors = [float(np.percentile(a[:, 2], percentile)) for a, _ in tracks]
    toe_floors = [
        None if t is None else float(np.percentile(t[:, 2], percentile)) for _, t in tracks
    ]
    lowest = min(floors) if floors else 0.0
    known = [f for f in toe_floors if f is not None]
    lowest_toe = min(known) if known else 0.0
    results = []
    for leg, (ankle, toe), floor, toe_floor in zip(legs, tracks, floors, toe_floors):
        if floor - lowest > options.height_exit * leg.leg_length:
            floor = lowest
        if toe_floor is not None and toe_floor - lowest_toe > options.height_exit * leg.leg_length:
            toe_floor = lowest_toe
        results.append(
            contacts_module.detect_contacts(
                ankle, toe, leg.leg_length, fps, options, floor=floor, toe_floor=toe_floor
            )
        )
    return results


def near_ground(
    ankle: np.ndarray, toe: np.ndarray | None, leg_length: float,
    height: float = HOLD_HEIGHT, percentile: float | None = None,
) -> np.ndarray:
    """(N,) bool: the foot is near the ground, its ankle or its toe (N, 3) less than
    ``height`` leg lengths above the point's own floor (``percentile`` of its height over
    the clip, ``contacts.ContactOptions.floor_percentile`` by default)."""
    if percentile is None:
        percentile = contacts_module.ContactOptions().floor_percentile
    low = np.zeros(len(ankle), dtype=bool)
    if len(ankle) == 0:
        return low
    for point in (ankle, toe):
        if point is not None:
            z = point[:, 2]
            low |= z - np.percentile(z, percentile) < height * leg_length
    return low


def _adjacent_runs(intervals: np.ndarray, mask: np.ndarray) -> tuple:
    """Lengths (K,), (K,) of the runs of ``mask`` frames just before each interval
    starts and just after it ends."""
    frames = np.arange(len(mask))
    ending = frames - np.maximum.accumulate(np.where(mask, -1, frames))
    flipped = mask[::-1]
    starting = (frames - np.maximum.accumulate(np.where(flipped, -1, frames)))[::-1]
    starts, ends = intervals[:, 0], intervals[:, 1]
    before = np.where(starts > 0, ending[np.maximum(starts - 1, 0)], 0)
    after = np.where(ends + 1 < len(mask), starting[np.minimum(ends + 1, len(mask) - 1)], 0)
    return before.astype(np.int64), after.astype(np.int64)


def hold_mask(intervals: np.ndarray, low: np.ndarray, blend: int) -> np.ndarray:
    """(N,) bool: the frames next to a contact over which its boundary correction is
    held whole before it blends out: the run of ``low`` frames (the source foot near
    the ground, ``near_ground``) next to the contact, at most ``HOLD_BLENDS`` blend
    lengths; between two contacts the holds leave at least ``blend`` frames to blend
    from one correction to the other (both shrink in proportion).

    Why: a correction blended while the foot is near the ground moves it faster there
    than in the source (a correction c smoothstepped over B frames adds up to 1.5 c / B
    per frame), a skate the lock made; held, the foot moves as the unlocked one while
    it is low and the correction changes in the air, where a fast foot is a swing."""
    low = np.asarray(low, dtype=bool)
    count = len(low)
    held = np.zeros(count, dtype=bool)
    if len(intervals) == 0:
        return held
    intervals = np.asarray(intervals, dtype=np.int64).reshape(-1, 2)
    before, after = _adjacent_runs(intervals, low & ~contacts_module.mask_of(intervals, count))
    limit = HOLD_BLENDS * max(blend, 1)
    before, after = np.minimum(before, limit), np.minimum(after, limit)
    starts, ends = intervals[:, 0], intervals[:, 1]
    if len(intervals) > 1:
        room = np.maximum(starts[1:] - ends[:-1] - 1 - blend, 0)
        total = after[:-1] + before[1:]
        factor = np.where(total > room, room / np.maximum(total, 1), 1.0)
        after[:-1] = np.floor(after[:-1] * factor)
        before[1:] = np.floor(before[1:] * factor)
    runs = np.concatenate(
        (np.stack((starts - before, starts - 1), 1), np.stack((ends + 1, ends + after), 1))
    )
    return contacts_module.mask_of(runs[runs[:, 1] >= runs[:, 0]], count)


def _frame_weights(
    intervals: np.ndarray, count: int, blend: int, hold_before=None, hold_after=None
) -> dict:
    """Contact and blend frames with their contacts and weights (vectorized over frames).

    A frame ``d`` frames after a contact ends gets ``smoothstep(1 - (d - h) / (blend +
    1))`` of that contact's end correction (``h``: its ``hold_after``, frames held
    whole), likewise before the next contact starts (``hold_before``); where both
    overlap the two weights are scaled to sum to at most 1.
    """
    frames = np.arange(count)
    starts, ends = intervals[:, 0], intervals[:, 1]
    zero = np.zeros(len(intervals), dtype=np.int64)
    hold_before = zero if hold_before is None else np.asarray(hold_before)
    hold_after = zero if hold_after is None else np.asarray(hold_after)
    last = np.searchsorted(starts, frames, side="right") - 1
    previous = np.maximum(last, 0)
    following = np.minimum(last + 1, len(intervals) - 1)
    inside = (last >= 0) & (frames <= ends[previous])
    weight_before = np.where(
        last >= 0,
        smoothstep(1.0 - (frames - ends[previous] - hold_after[previous]) / (blend + 1.0)),
        0.0,
    )
    weight_after = np.where(
        last + 1 < len(intervals),
        smoothstep(1.0 - (starts[following] - frames - hold_before[following]) / (blend + 1.0)),
        0.0,
    )
    scale = np.maximum(weight_before + weight_after, 1.0)
    weight_before = weight_before / scale
    weight_after = weight_after / scale
    blending = ~inside & (weight_before + weight_after > 0.0)
    contact_frames = np.flatnonzero(inside)
    blend_frames = np.flatnonzero(blending)
    return {
        "frames": np.concatenate((contact_frames, blend_frames)),
        "contact_count": len(contact_frames),
        "which": last[contact_frames],
        "before": previous[blend_frames],
        "after": following[blend_frames],
        "weight_before": weight_before[blend_frames],
        "weight_after": weight_after[blend_frames],
        "weight": np.concatenate(
            (np.ones(len(contact_frames)), weight_before[blend_frames] + weight_after[blend_frames])
        ),
    }


_CONTACT_RUNS: OrderedDict = OrderedDict()  # id(intervals) -> (intervals, {count: runs})
CONTACT_RUNS_KEPT = 8


def _contact_runs(intervals: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray,
                                                             np.ndarray]:
    """Of contact ``intervals`` (K, 2) over ``count`` frames: ``same`` (count - 1,) a
    step from a frame to the next within one contact, ``inside`` the contact frames and
    ``which`` (their contact). Kept per intervals array, by identity: a plan's contacts
    are kept across a drag's steps (``replanned``)."""
    kept = remembered_for(_CONTACT_RUNS, intervals, CONTACT_RUNS_KEPT, dict)
    if count not in kept:
        run = contacts_module.mask_of(intervals, count)
        label = np.cumsum(np.concatenate(([0], np.diff(run.astype(np.int8)) == 1)))
        inside = np.flatnonzero(run)
        kept[count] = (run[1:] & run[:-1] & (label[1:] == label[:-1]), inside,
                       np.searchsorted(intervals[:, 0], inside, side="right") - 1)
    return kept[count]


def _roll_offsets(ankle, toe, rotation, intervals, middle, leg_length) -> np.ndarray:
    """Horizontal ankle offsets (N, 2) from each contact's anchor that keep the planted
    point of the source foot (between ankle and toe) fixed while the foot rolls."""
    count = len(ankle)
    roll = np.zeros((count, 2))
    if toe is None or count < 2 or len(intervals) == 0:
        return roll
    toe_local = np.einsum("nji,nj->ni", rotation, toe - ankle)
    ankle_step = np.sum(np.diff(ankle[:, :2], axis=0) ** 2, axis=1)
    toe_step = np.sum(np.diff(toe[:, :2], axis=0) ** 2, axis=1)
    tiny = (1e-6 * leg_length) ** 2
    toe_share = ankle_step / (ankle_step + toe_step + tiny)
    pivot = toe_share[:, None] * toe_local[:-1]
    step = -np.einsum("nij,nj->ni", rotation[1:] - rotation[:-1], pivot)[:, :2]
    same, inside, which = _contact_runs(intervals, count)
    step = np.where(same[:, None], step, 0.0)
    total = np.concatenate((np.zeros((1, 2)), np.cumsum(step, axis=0)))
    roll[inside] = total[inside] - total[middle[which]]
    return roll


_WEIGHT_FIELDS = ("frames", "contact_count", "which", "before", "after", "weight_before",
                  "weight_after", "weight")


def _leg_weights(intervals: np.ndarray, count: int, blend: int, held) -> dict:
    """A leg's frames and weights (``_WEIGHT_FIELDS``, ``_frame_weights``) for its
    contact ``intervals`` (K, 2) and ``held`` frames (N,) (or None) of ``count``."""
    if len(intervals):
        holds = (None, None) if held is None else _adjacent_runs(intervals, held)
        return _frame_weights(intervals, count, blend, *holds)
    none = np.zeros(0, dtype=np.int64)
    return {
        "frames": none, "contact_count": 0, "which": none, "before": none,
        "after": none, "weight_before": np.zeros(0), "weight_after": np.zeros(0),
        "weight": np.zeros(0),
    }  # fmt: skip


def _leg_plan(leg: Leg, intervals: np.ndarray, source: LegSource, hinge, blend: int,
              weights: dict | None = None,
              path_middle: np.ndarray | None = None) -> LegPlan:
    """The plan of one leg for sorted, disjoint contact ``intervals`` (K, 2). ``weights``:
    its frames and weights (``_WEIGHT_FIELDS``) when already found for these intervals,
    the same held frames and frame count (they do not depend on the source's poses);
    ``path_middle``: its ``source_path_middle`` when already found for these intervals
    and source path frames."""
    count = len(source.ankle)
    middle = (intervals[:, 0] + intervals[:, 1]) // 2
    roll = _roll_offsets(
        source.ankle, source.toe, source.rotation, intervals, middle, leg.leg_length
    )
    if weights is None:
        weights = _leg_weights(intervals, count, blend, source.held)
    at = weights["frames"][: weights["contact_count"]]
    bounds = intervals.T  # (2, K): starts, ends
    ankle = source.ankle
    return LegPlan(
        leg=leg,
        intervals=intervals,
        middle=middle,
        **weights,
        contact_height=ankle[at, 2].copy(),
        contact_roll=roll[at],
        contact_rotation=source.rotation[at],
        middle_height=ankle[middle, 2].copy(),
        boundary_height=ankle[bounds, 2],
        boundary_roll=roll[bounds],
        boundary_rotation=source.rotation[bounds],
        source_path_middle=(np.swapaxes(quat_to_matrix(source.path[middle]), 1, 2)
                            if path_middle is None else path_middle),
        hinge=hinge,
        source=source,
    )


def _group_medians(values: np.ndarray, groups: np.ndarray, count: int) -> np.ndarray:
    """Per-column medians (count, C) of the rows of ``values`` (n, C) in each of
    ``count`` groups (``groups`` (n,) in 0..count-1; an empty group gets 0)."""
    medians = np.zeros((count, values.shape[1]))
    if len(values) == 0:
        return medians
    sizes = np.bincount(groups, minlength=count)
    starts = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    present = sizes > 0
    low = (starts + (sizes - 1) // 2)[present]
    high = (starts + sizes // 2)[present]
    for column in range(values.shape[1]):
        ordered = values[np.lexsort((values[:, column], groups)), column]
        medians[present, column] = 0.5 * (ordered[low] + ordered[high])
    return medians


def _split_at_jumps(plan: LegPlan, ankle: np.ndarray, step: float, blend: int) -> LegPlan:
    """``plan`` without the contact frames where the unlocked ankle (N, 3) jumps further
    than ``step`` from the frame before, beyond the contact's median step (its steady
    motion): the contacts split there, each part anchored
    on its own, and the jump is blended over instead of stretched toward a far anchor.
    Parts of a single frame are dropped. The same plan when nothing jumps."""
    inside = plan.frames[: plan.contact_count]
    later = inside[inside > 0]
    moved = ankle[later, :2] - ankle[later - 1, :2]
    largest = np.abs(moved).max(axis=0, initial=0.0)
    if 4.0 * float(largest @ largest) < 0.99 * step * step:
        # No jump: a step less the median step is at most twice the largest (per axis).
        return plan
    # A jump departs from the contact's steady motion (its median step): the unlocked
    # foot of a root that runs fast and evenly along the path (TIME on a longer path, a
    # run) moves far each frame without jumping, and its contact stays whole.
    which = plan.which[inside > 0]
    moved = moved - _group_medians(moved, which, len(plan.intervals))[which]
    jumps = later[np.einsum("ni,ni->n", moved, moved) > step * step]
    if len(jumps) == 0:
        return plan
    count = len(ankle)
    mask = contacts_module.mask_of(plan.intervals, count)
    mask[jumps] = False
    intervals = contacts_module.intervals_of(mask)
    intervals = intervals[intervals[:, 1] > intervals[:, 0]]
    return _leg_plan(plan.leg, intervals, plan.source, plan.hinge, blend)


def _edited_only(
    plan: LegPlan, ankle: np.ndarray, edited_path: np.ndarray, tolerance: float
) -> LegPlan:
    """``plan`` restricted to the contacts the edit moved: where the unlocked ankle (N, 3)
    and the path frames equal the source's on every frame of a contact, that contact
    keeps the source motion (and its blend frames lose its share)."""
    inside = plan.frames[: plan.contact_count]
    if len(inside) == 0:
        return plan
    moved = ankle[inside] - plan.source.ankle[inside]
    moved = np.einsum("ni,ni->n", moved, moved) > tolerance * tolerance
    turned = np.abs(np.einsum("ni,ni->n", edited_path[inside], plan.source.path[inside]))
    changed = moved | (turned < 1.0 - 1e-12)
    touched = np.zeros(len(plan.middle), dtype=bool)
    touched[plan.which[changed]] = True
    if touched.all():
        return plan
    keep_contact = touched[plan.which]
    w_before = plan.weight_before * touched[plan.before]
    w_after = plan.weight_after * touched[plan.after]
    keep_blend = (w_before + w_after) > 0.0
    keep = np.concatenate((keep_contact, keep_blend))
    fields = {
        "frames": plan.frames[keep],
        "contact_count": int(keep_contact.sum()),
        "which": plan.which[keep_contact],
        "before": plan.before[keep_blend],
        "after": plan.after[keep_blend],
        "weight_before": w_before[keep_blend],
        "weight_after": w_after[keep_blend],
        "weight": np.concatenate(
            (np.ones(int(keep_contact.sum())), (w_before + w_after)[keep_blend])
        ),
        "contact_height": plan.contact_height[keep_contact],
        "contact_roll": plan.contact_roll[keep_contact],
        "contact_rotation": plan.contact_rotation[keep_contact],
    }
    return replace(plan, **fields)


def leg_hinge(world: np.ndarray, leg: Leg) -> np.ndarray:
    """The knee's bend axis (3,) in the thigh's frame over a motion's world transforms
    (N, J, 4, 4) (``leg_ik.hinge_axis``)."""
    return hinge_axis(_unit_rotations(world[:, leg.hip]), world[:, leg.hip, :3, 3],
                      world[:, leg.knee, :3, 3], world[:, leg.ankle, :3, 3])


def plan_foot_lock(
    skeleton: Skeleton,
    legs,
    source_world: np.ndarray,
    source_path: np.ndarray,
    contacts,
    blend_frames: int | None = None,
    fps: float = 30.0,
    motion_joint: int | str | None = None,
    reach: float = REACH,
    max_root_offset: float = MAX_ROOT_OFFSET,
    split_step: float = SPLIT_STEP,
    release: tuple[float, float] = RELEASE,
    held: Sequence[np.ndarray] | None = None,
    hinges: Sequence[np.ndarray] | None = None,
) -> FootLockPlan:
    """Everything ``lock_feet`` needs from the source, computed once (at bind time).

    ``source_world`` (N, J, 4, 4): world transforms of the unedited source motion (only
    the legs' and the motion joint's entries are read). ``source_path`` (N, 4): the
    source path frames (``path_rotations(binding, original_curve)``). ``contacts``: per
    leg, a ``ContactResult`` or a list of inclusive (start, end) intervals.
    ``blend_frames`` defaults to ``BLEND_SECONDS`` at ``fps``. ``motion_joint``: the
    joint ``core.solve`` moves (default: the deepest common ancestor of the hips).
    ``reach``, ``max_root_offset`` (leg lengths): see the module docstring.
    ``split_step`` (leg lengths per frame): where the unlocked foot of a re-solve moves
    further than this in one frame within a contact (the re-solved root jumps or swings
    fast: a sharp bend, a wandering fit), those frames leave the contact, which splits
    into parts anchored on their own; the foot follows the jump, blended, instead of
    stretching the leg toward a far anchor. ``release`` (leg lengths): a contact whose
    targets lie more than ``release[0]`` beyond the leg's reach from the unlocked hip
    fades its lock out, completely at ``release[1]``.
    ``held`` (per leg, (N,) bool) and ``hinges`` (per leg, (3,)): the frames each leg's
    boundary corrections hold (``hold_mask``) and its knee's bend axis
    (``leg_ik.hinge_axis``), when they come from elsewhere than ``source_world`` (a
    timed motion takes them from its build: ``core.timed_lock``); by default computed
    from it.
    """
    source_world = np.asarray(source_world, dtype=float)
    count = len(source_world)
    if source_world.shape[1:] != (skeleton.joint_count, 4, 4):
        raise ValueError(
            f"source_world must be (N, {skeleton.joint_count}, 4, 4), got {source_world.shape}"
        )
    source_path = np.asarray(source_path, dtype=float)
    if source_path.shape != (count, 4):
        raise ValueError(f"source_path must be ({count}, 4) quaternions, got {source_path.shape}")
    legs = list(legs)
    contacts = list(contacts)
    if len(contacts) != len(legs):
        raise ValueError(f"{len(contacts)} contact lists for {len(legs)} legs")
    if motion_joint is None:
        common = None
        for leg in legs:
            path = ancestors(skeleton, leg.hip)[:-1]
            common = path if common is None else [j for j in common if j in path]
        if not common:
            raise ValueError("the legs share no ancestor: pass motion_joint")
        motion = common[-1]
    else:
        motion = skeleton.index(motion_joint)
    blend = default_blend_frames(fps) if blend_frames is None else max(0, int(blend_frames))
    leg_plans = []
    for index, (leg, contact) in enumerate(zip(legs, contacts)):
        if motion not in ancestors(skeleton, leg.hip):
            raise ValueError(f"leg {leg.side} is not below the motion joint")
        raw = contact.intervals if hasattr(contact, "intervals") else contact
        intervals = np.clip(np.asarray(raw, dtype=np.int64).reshape(-1, 2), 0, count - 1)
        # Sorted, disjoint runs (overlapping or touching intervals merge).
        intervals = contacts_module.intervals_of(contacts_module.mask_of(intervals, count))
        source = LegSource(
            ankle=source_world[:, leg.ankle, :3, 3].copy(),
            rotation=_unit_rotations(source_world[:, leg.ankle]),
            toe=None if leg.toe is None else source_world[:, leg.toe, :3, 3].copy(),
            path=source_path,
        )
        if held is None:
            low = near_ground(source.ankle, source.toe, leg.leg_length)
            source = replace(source, held=hold_mask(intervals, low, blend))
        else:
            source = replace(source, held=np.asarray(held[index], dtype=bool))
        hinge = leg_hinge(source_world, leg) if hinges is None else np.asarray(hinges[index])
        leg_plans.append(_leg_plan(leg, intervals, source, hinge, blend))
    parent = int(skeleton.parents[motion])
    joints = [motion] + ([parent] if parent >= 0 else [])
    for leg in legs:
        joints += [leg.hip, leg.knee, leg.ankle]
    return FootLockPlan(
        skeleton=skeleton,
        motion_joint=motion,
        legs=tuple(leg_plans),
        blend_frames=blend,
        frame_count=count,
        reach=float(reach),
        max_root_offset=float(max_root_offset),
        split_step=float(split_step),
        release=(float(release[0]), float(release[1])),
        joints=tuple(dict.fromkeys(joints)),
    )


def replanned(plan: FootLockPlan, world: dict, source_path: np.ndarray) -> FootLockPlan:
    """``plan`` on other poses of the same frames: ``plan_foot_lock`` of the same
    skeleton, legs, contacts, held frames and hinges on ``world`` (``{joint: (N, 4, 4)}``,
    at least every leg's ankle and toe) and ``source_path`` (N, 4), without finding the
    frames and weights again (they depend on the contacts and held frames alone), nor
    the path frames at the anchors when ``source_path`` equals the plan's (a drag step
    that stretches the travel keeps the path frames)."""
    source_path = np.asarray(source_path, dtype=float)
    if source_path.shape != (plan.frame_count, 4):
        raise ValueError(f"source_path must be ({plan.frame_count}, 4) quaternions, got "
                         f"{source_path.shape}")
    legs = []
    for leg_plan in plan.legs:
        leg = leg_plan.leg
        ankle = world[leg.ankle]
        if len(ankle) != plan.frame_count:
            raise ValueError(f"the plan has {plan.frame_count} frames: got {len(ankle)} poses")
        source = replace(
            leg_plan.source,
            ankle=ankle[:, :3, 3].copy(),
            rotation=_unit_rotations(ankle),
            toe=None if leg.toe is None else world[leg.toe][:, :3, 3].copy(),
            path=source_path,
        )
        weights = {name: getattr(leg_plan, name) for name in _WEIGHT_FIELDS}
        kept_path = np.array_equal(source_path, leg_plan.source.path)
        legs.append(_leg_plan(leg, leg_plan.intervals, source, leg_plan.hinge,
                              plan.blend_frames, weights,
                              leg_plan.source_path_middle if kept_path else None))
    return replace(plan, legs=tuple(legs))


def _rotation_vectors(matrices: np.ndarray) -> np.ndarray:
    """Rotation vectors (K, 3) (axis times angle) of rotation matrices (K, 3, 3).

    From the skew part and the trace; near half a turn (where that loses the axis)
    through the quaternion instead.
    """
    m = matrices
    skew = np.stack((m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]), 1)
    cosine = 0.5 * (m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2] - 1.0)
    double_sine = np.sqrt(np.einsum("ni,ni->n", skew, skew))
    angle = np.arctan2(0.5 * double_sine, cosine)
    factor = np.where(double_sine > 1e-12, angle / np.maximum(double_sine, 1e-300), 0.5)
    vectors = skew * factor[:, None]
    wide = cosine < -0.9
    if np.any(wide):
        q = quat_from_matrix(m[wide])
        sine = np.linalg.norm(q[:, 1:], axis=1)
        half = np.arctan2(sine, q[:, 0])
        vectors[wide] = q[:, 1:] * (2.0 * half / np.maximum(sine, 1e-300))[:, None]
    return vectors


def _rotation_matrices(vectors: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(vectors, axis=1)
    axis = vectors / np.maximum(angle, 1e-300)[:, None]
    axis[angle <= 1e-300] = (1.0, 0.0, 0.0)
    return axis_angle_matrix(axis, np.cos(angle), np.sin(angle))


@dataclass(frozen=True)
class _Legs:
    """Every locked leg's plan joined into one, what depends on their frames and weights
    alone (``_joined``): the contact frames of every leg, then their blend frames; the
    contacts of leg ``l`` numbered after those of the legs before it; ``track`` each
    row's row ``l N + f`` in the legs' stacked (L N, ...) world tracks. It holds no pose
    data: the plans' poses (their source arrays) are read from the plans themselves."""

    frames: np.ndarray  # (M,) frames of the rows
    leg: np.ndarray  # (M,) leg of each row (index into plans)
    track: np.ndarray  # (M,)
    contact_count: int
    which: np.ndarray  # (Mc,) contact of each contact row
    before: np.ndarray  # (Mb,)
    after: np.ndarray  # (Mb,)
    weight_before: np.ndarray  # (Mb,)
    weight_after: np.ndarray  # (Mb,)
    weight: np.ndarray  # (M,)
    middle: np.ndarray  # (K,) the anchors' rows in the tracks
    bounds: np.ndarray  # (2 K,) the contacts' first then last frames' rows in the tracks
    sides: np.ndarray  # (2 K,) the contact of each of those
    contact_leg: np.ndarray  # (K,)
    leg_length: np.ndarray  # (M,) of each row's leg
    first_rows: tuple[int, ...]  # each leg's first row (its scale is read there)


_JOINED: OrderedDict = OrderedDict()  # ids of the plans' arrays -> (the arrays, _Legs)
JOINED_KEPT = 8


def _joined(plans: Sequence[LegPlan], count: int) -> _Legs:
    """The ``_Legs`` of ``plans`` (each with frames) on ``count`` frames. Kept by the
    identity of the plans' legs, frames and weights (``replanned`` keeps them across a
    drag's steps; the store holds them, so their ids are not reused while kept)."""
    owners = tuple(part for plan in plans for part in (  # the middles follow the intervals
        plan.leg, plan.intervals, *(getattr(plan, name) for name in _WEIGHT_FIELDS
                                    if name != "contact_count")))
    key = (count, *(plan.contact_count for plan in plans), *map(id, owners))

    def make() -> tuple:
        contacts = np.cumsum([0] + [len(plan.middle) for plan in plans])
        inside = [slice(0, plan.contact_count) for plan in plans]
        blends = [slice(plan.contact_count, len(plan.frames)) for plan in plans]

        def rows(values) -> np.ndarray:  # contact rows of every leg, then blend rows
            return np.concatenate([values(index, parts[index]) for parts in (inside, blends)
                                   for index in range(len(plans))])

        frames = rows(lambda index, part: plans[index].frames[part])
        leg = rows(lambda index, part: np.full(part.stop - part.start, index))
        sizes = [plan.contact_count for plan in plans]
        first_rows = tuple(
            int(np.sum(sizes[:index])) if plan.contact_count
            else int(np.sum(sizes)) + int(np.sum([len(p.frames) - p.contact_count
                                                  for p in plans[:index]]))
            for index, plan in enumerate(plans))
        joined = _Legs(
            frames=frames,
            leg=leg,
            track=frames + leg * count,
            contact_count=int(np.sum(sizes)),
            which=np.concatenate([plan.which + contacts[index]
                                  for index, plan in enumerate(plans)]),
            before=np.concatenate([plan.before + contacts[index]
                                   for index, plan in enumerate(plans)]),
            after=np.concatenate([plan.after + contacts[index]
                                  for index, plan in enumerate(plans)]),
            weight_before=np.concatenate([plan.weight_before for plan in plans]),
            weight_after=np.concatenate([plan.weight_after for plan in plans]),
            weight=rows(lambda index, part: plans[index].weight[part]),
            middle=np.concatenate([plan.middle + index * count
                                   for index, plan in enumerate(plans)]),
            bounds=np.concatenate([plan.intervals.T + index * count
                                   for index, plan in enumerate(plans)], axis=1).ravel(),
            sides=np.tile(np.arange(contacts[-1]), 2),
            contact_leg=np.repeat(np.arange(len(plans)), np.diff(contacts)),
            leg_length=np.array([plan.leg.leg_length for plan in plans], dtype=float)[leg],
            first_rows=first_rows,
        )
        return owners, joined

    return remembered(_JOINED, key, JOINED_KEPT, make)[1]


@dataclass
class _LegsState:
    """Every locked leg's targets on its rows (``_Legs``' order; (M, ...) arrays)."""

    plans: tuple[LegPlan, ...]
    legs: _Legs
    frames: np.ndarray
    hip: np.ndarray
    knee: np.ndarray
    ankle: np.ndarray
    offset: np.ndarray  # target minus hip, before the root offset (M, 3)
    orientation: np.ndarray  # target world rotation of the foot (M, 3, 3), unit
    hip_rotation: np.ndarray  # (M, 3, 3) world rotations of the unlocked pose, scaled
    knee_rotation: np.ndarray  # (M, 3, 3) scaled (times the object's scale)
    ankle_rotation: np.ndarray  # (M, 3, 3) unit
    inverse_scale: np.ndarray  # (L,) per leg: 1 / the object's scale
    weight: np.ndarray
    reach: np.ndarray  # distance the leg may reach without moving the root (M,)
    released: np.ndarray  # (L,) contacts locked only partly or not at all (``release``)


ANCHOR_STEPS = (0.25, 0.5, 0.75, 1.0)  # shares of the way to the hip track's centre tried


def _reachable_anchors(which, first, away, limit, hip, anchor, largest, leg_length, root_reach):
    """Anchors (K, 3) moved toward the centre of their contact's hip track where a
    target lies beyond the leg's reach, and the contacts' new overreach (K,) (legs),
    or None when no move helps.

    ``away`` (Mc, 3): targets minus the unlocked hip on the contact frames; ``limit``
    (Mc,): the leg's reach there; ``first``: where each contact's run of frames starts.
    A contact whose foot stays within reach keeps its anchor (the edited ankle at the
    middle). One that does not (the root runs past a planted foot faster than the
    legs step: Time progress on a longer path) tries the shares ``ANCHOR_STEPS`` of
    the way from its anchor to the centre of its hip's horizontal track (the middle of
    its extent) and keeps the one that reaches furthest: the foot lands where the body
    passes over it, not where the unlocked foot was at the middle of the contact."""
    contacts = which[first]
    centre = 0.5 * (np.minimum.reduceat(hip[:, :2], first) + np.maximum.reduceat(hip[:, :2], first))
    toward = np.zeros((len(anchor), 2))
    toward[contacts] = centre - anchor[contacts, :2]
    toward[largest <= root_reach] = 0.0
    best, best_share = largest.copy(), np.zeros(len(anchor))
    for share in ANCHOR_STEPS:
        trial = away.copy()
        trial[:, :2] += share * toward[which]
        over = np.maximum(np.sqrt(np.einsum("ni,ni->n", trial, trial)) - limit, 0.0)
        worst = np.zeros(len(anchor))
        worst[contacts] = np.maximum.reduceat(over / leg_length, first)
        better = worst < best - 1e-12
        best = np.where(better, worst, best)
        best_share = np.where(better, share, best_share)
    if not np.any(best_share > 0.0):
        return None
    anchor = anchor.copy()
    anchor[:, :2] += best_share[:, None] * toward
    return anchor, best


_RUN_STARTS: OrderedDict = OrderedDict()  # id(which) -> (which, its run starts)
RUN_STARTS_KEPT = 8


def _run_starts(which: np.ndarray) -> np.ndarray:
    """Where each contact's run of frames starts (R,) in a plan's ``which`` (Mc,),
    non-decreasing (so ``which`` there is ``np.unique(which)``). Kept per array, by
    identity: a plan's frames and weights are kept across a drag's steps
    (``replanned``)."""
    return remembered_for(_RUN_STARTS, which, RUN_STARTS_KEPT,
                          lambda: np.flatnonzero(np.diff(which, prepend=-1)))


def _leg_targets(
    plans: Sequence[LegPlan], legs: _Legs, world: dict, path_middle: np.ndarray,
    reach: float, release, only: tuple[int, int] | None = None,
    root_reach: float = MAX_ROOT_OFFSET,
) -> _LegsState:
    """Lock targets of every leg on its frames (ankle position and foot orientation), all
    legs at once (row by row as one leg at a time: a leg's contacts are its own):
    ``plans`` the legs' plans, ``legs`` their frames and weights joined (``_joined``).

    ``path_middle`` (K, 3, 3): the edited path's rotations at the contacts' anchors
    (``legs.middle``). ``only``: the foot orientations are wanted on frames
    ``only[0]..only[1]`` alone (the state's ``orientation`` is left unset elsewhere;
    positions are found everywhere)."""
    frames = legs.frames
    ankle_track = np.concatenate([world[plan.leg.ankle] for plan in plans])
    ankle_all = ankle_track[:, :3, 3]
    hip_world = np.concatenate([world[plan.leg.hip] for plan in plans])[legs.track]
    knee_world = np.concatenate([world[plan.leg.knee] for plan in plans])[legs.track]
    foot_world = ankle_track[legs.track]
    hip = hip_world[:, :3, 3]
    ankle = foot_world[:, :3, 3]
    # One scale (the object's) for the whole leg and clip: bones carry no scale.
    inverse_scale = np.array([1.0 / float(np.linalg.norm(hip_world[row, :3, 0]))
                              for row in legs.first_rows])
    ankle_rotation = np.ascontiguousarray(foot_world[:, :3, :3])
    ankle_rotation *= inverse_scale[legs.leg][:, None, None]

    def joined(name: str) -> np.ndarray:
        return np.concatenate([getattr(plan, name) for plan in plans])

    contact_roll, contact_height = joined("contact_roll"), joined("contact_height")
    turn = path_middle @ joined("source_path_middle")
    anchor = ankle_all[legs.middle]
    lift = anchor[:, 2] - joined("middle_height")

    def targets(roll: np.ndarray, height: np.ndarray, which) -> np.ndarray:
        flat = turn[which, :2, :2]
        base = anchor[which]
        point = np.empty((len(roll), 3))
        point[:, 0] = base[:, 0] + flat[:, 0, 0] * roll[:, 0] + flat[:, 0, 1] * roll[:, 1]
        point[:, 1] = base[:, 1] + flat[:, 1, 0] * roll[:, 0] + flat[:, 1, 1] * roll[:, 1]
        point[:, 2] = height + lift[which]
        return point

    inside = legs.contact_count
    which = legs.which
    if only is None:
        contact_at, blend_at = slice(0, inside), slice(inside, len(frames))
    else:
        wanted = (frames >= only[0]) & (frames <= only[1])
        contact_at = np.flatnonzero(wanted[:inside])
        blend_at = inside + np.flatnonzero(wanted[inside:])
    target = np.empty((len(frames), 3))
    orientation = np.empty((len(frames), 3, 3))
    target[:inside] = targets(contact_roll, contact_height, which)
    orientation[contact_at] = turn[which[contact_at]] @ joined("contact_rotation")[contact_at]
    # Release: a contact whose targets lie release[0] leg lengths or more beyond the
    # leg's reach from the unlocked hip is locked only partly, not at all from
    # release[1] on (a broken re-solve: keep the unlocked motion rather than stretch and
    # pop). One factor per contact, so the release is smooth. Measured as overreach, not
    # as the correction's size: on a long contact while the path turns (a dancer
    # pivoting through a bend) the unlocked foot swings far with the path frame, yet the
    # planted target stays within the leg's reach.
    offset = ankle - hip
    natural_distance = np.sqrt(np.einsum("ni,ni->n", offset, offset))
    leg_length = legs.leg_length
    limit = np.maximum(reach * leg_length, natural_distance)
    shift = target[:inside] - ankle[:inside]
    away = target[:inside] - hip[:inside]
    size = np.maximum(
        np.sqrt(np.einsum("ni,ni->n", away, away)) - limit[:inside], 0.0
    ) / leg_length[:inside]
    largest = np.zeros(len(anchor))
    locked = np.zeros(0, dtype=np.int64)
    if inside:
        first = _run_starts(which)
        locked = which[first]
        largest[locked] = np.maximum.reduceat(size, first)
        if np.any(largest > root_reach):
            moved = _reachable_anchors(
                which, first, away, limit[:inside], hip[:inside], anchor, largest,
                leg_length[:inside], root_reach,
            )
            if moved is not None:
                anchor, largest = moved
                target[:inside] = targets(contact_roll, contact_height, which)
                shift = target[:inside] - ankle[:inside]
    keep = smoothstep((release[1] - largest) / (release[1] - release[0]))
    weight = legs.weight
    if np.any(keep < 1.0):
        weight = weight.copy()
        weight[:inside] = keep[which]
        partly = np.flatnonzero(keep[which] < 1.0)
        factor = keep[which[partly], None]
        target[partly] = ankle[partly] + factor * shift[partly]
        if only is not None:
            partly = np.intersect1d(partly, contact_at, assume_unique=True)
            factor = keep[which[partly], None]
        natural = ankle_rotation[partly]
        turn_back = _rotation_vectors(orientation[partly] @ np.swapaxes(natural, 1, 2))
        orientation[partly] = _rotation_matrices(factor * turn_back) @ natural
    if len(frames) > inside:
        # Both sides at once (rows 0..K-1 the starts, K..2K-1 the ends).
        bounds = legs.bounds
        sides = legs.sides
        shift = (keep[sides, None] * (
            targets(np.concatenate([plan.boundary_roll for plan in plans], axis=1).reshape(-1, 2),
                    np.concatenate([plan.boundary_height for plan in plans], axis=1).ravel(),
                    sides)
            - ankle_all[bounds])).reshape(2, -1, 3)
        w_before = legs.weight_before[:, None]
        w_after = legs.weight_after[:, None]
        target[inside:] = (
            ankle[inside:] + w_before * shift[1][legs.before] + w_after * shift[0][legs.after]
        )
        blend = np.arange(len(frames) - inside) if only is None else blend_at - inside
        if len(blend):
            # The boundary turns, on the boundaries the wanted blend frames read alone.
            used = np.zeros(len(bounds), dtype=bool)
            used[legs.after[blend]] = True  # the starts of the contacts after them
            used[len(anchor) + legs.before[blend]] = True  # the ends of those before
            at = np.flatnonzero(used)
            natural = _unit_rotations(ankle_track[bounds[at]])
            boundary_rotation = np.concatenate([plan.boundary_rotation for plan in plans], axis=1)
            turns = np.empty((len(bounds), 3))
            turns[at] = keep[sides[at], None] * _rotation_vectors(
                turn[sides[at]] @ boundary_rotation.reshape(-1, 3, 3)[at]
                @ np.swapaxes(natural, 1, 2))
            turns = turns.reshape(2, -1, 3)
            correction = _rotation_matrices(
                w_before[blend] * turns[1][legs.before[blend]]
                + w_after[blend] * turns[0][legs.after[blend]]
            )
            orientation[inside + blend] = correction @ ankle_rotation[inside + blend]
        if weight is not legs.weight:
            weight[inside:] = (
                legs.weight_before * keep[legs.before] + legs.weight_after * keep[legs.after]
            )
    released = np.bincount(legs.contact_leg[locked], keep[locked] < 1.0, len(plans))
    return _LegsState(
        plans=tuple(plans),
        legs=legs,
        frames=frames,
        hip=hip,
        knee=knee_world[:, :3, 3],
        ankle=ankle,
        offset=target - hip,
        orientation=orientation,
        hip_rotation=hip_world[:, :3, :3],
        knee_rotation=knee_world[:, :3, :3],
        ankle_rotation=ankle_rotation,
        inverse_scale=inverse_scale,
        weight=weight,
        reach=limit,
        released=released.astype(np.int64),
    )


def _project(offset, weight, reach, active, divisor, shift) -> np.ndarray:
    """Move ``shift`` (F, 3) so that ``|offset - weight * shift| <= reach`` (one leg)
    where ``active``: on each frame beyond, by ``(|e| - r) / (w |e|) e`` (``e = offset -
    w shift``: the target then lies on its reach ball; ``divisor`` the weight where
    active, 1 elsewhere). ``shift`` itself (not a copy) where no frame is beyond."""
    error = offset - weight[:, None] * shift
    length = np.sqrt(np.einsum("ni,ni->n", error, error))
    over = (length > reach) & active
    if not over.any():
        return shift
    step = (length - reach) / (divisor * np.maximum(length, 1e-300))
    return shift + np.where(over, step, 0.0)[:, None] * error


def _spread(extra: np.ndarray, needed: np.ndarray, radius: int) -> np.ndarray:
    """Offsets ``extra`` (N, 3), non-zero on the ``needed`` frames, spread smoothly over
    ``radius`` frames on each side: a normalized convolution with a unit-peak triangle,
    so each needed frame keeps (about) its own offset and the neighbours ease in."""
    if radius <= 0:
        return extra
    kernel = 1.0 - np.abs(np.arange(-radius, radius + 1)) / (radius + 1.0)
    indicator = np.zeros(len(extra))
    indicator[needed] = 1.0
    cover = np.maximum(np.convolve(indicator, kernel, mode="same"), 1.0)
    spread = np.stack([np.convolve(extra[:, axis], kernel, mode="same") for axis in range(3)],
                      axis=1)
    return spread / cover[:, None]


def _root_offsets(rows: pelvis_reach.TargetRows, radius: int, cap: float
                  ) -> np.ndarray | None:
    """Motion-joint offsets (N, 3) that bring every lock target within reach, or None.

    ``rows``: every leg's targets on the N frames (``pelvis_reach.target_rows``). On the
    frames that need it, alternating projections onto each leg's reach ball (four
    sweeps over the legs, or until one moves nothing) give the offset; it is then
    spread over ``radius`` frames on each side (so the root eases in and out) and
    capped at ``cap``. A second pass spreads what is still missing, a
    third adds the (small) remainder on the frames that need it.
    """
    need = pelvis_reach.needing(rows, None)
    if len(need) == 0:
        return None
    count = rows.weight.shape[1]
    shift = np.zeros((count, 3))
    for attempt in range(3):
        if attempt:
            need = pelvis_reach.needing(rows, shift)
            if len(need) == 0:
                break
        weight, active = rows.weight[:, need], rows.active[:, need]
        legs = list(zip(rows.offset[:, need], weight, rows.reach[:, need], active,
                        np.where(active, weight, 1.0)))
        base = shift[need]
        moved = base
        for _ in range(4 if len(legs) > 1 else 1):
            swept = moved
            for leg in legs:
                moved = _project(*leg, moved)
            if moved is swept:  # nothing moved: the further sweeps would not either
                break
        extra = np.zeros((count, 3))
        extra[need] = moved - base
        # Spread twice; the last pass adds the small remainder where it is needed.
        shift = shift + (_spread(extra, need, radius) if attempt < 2 else extra)
        length = np.sqrt(np.einsum("ni,ni->n", shift, shift))
        shift *= np.minimum(1.0, cap / np.maximum(length, 1e-300))[:, None]
    return shift


def _leg_rotations(state: _LegsState, rows, shift: np.ndarray | None) -> list[tuple]:
    """Per leg, on the state's ``rows`` (indices, or a slice): its frames (M,), the local
    rotations (M, 3, 3) of its hip, knee and ankle that take the foot to its target with
    the root moved by ``shift`` (N, 3) (or None), the largest miss (scene units) and the
    frames clamped by the soft reach.

    The target is ``hip + offset - w shift``; ``leg_ik.two_bone_ik`` solves every leg's
    frames at once (row by row: the same as one leg at a time). A world rotation about a
    joint is, in the joint's own frame, the same angle about the axis seen from that
    frame: ``R^T rot(a) R = rot(R^T a)``; the ankle's parent turns by the shin's delta
    ``D``, so its local rotation is ``A^T D^T O`` (``A`` its unlocked world rotation,
    ``O`` the target orientation).
    """
    plans = state.plans
    frames, leg = state.frames[rows], state.legs.leg[rows]
    hip, hip_rotation = state.hip[rows], state.hip_rotation[rows]
    target = hip + state.offset[rows]
    if shift is not None:
        target = target - state.weight[rows][:, None] * shift[frames]
    unscale = state.inverse_scale[leg][:, None]
    at = [np.flatnonzero(leg == index) for index in range(len(plans))]
    hinge = np.empty((len(frames), 3))
    for index, plan in enumerate(plans):
        hinge[at[index]] = hip_rotation[at[index]] @ (plan.hinge * state.inverse_scale[index])
    solution = two_bone_ik(hip, state.knee[rows], state.ankle[rows], target, None,
                           state.reach[rows], hinge=hinge)
    # The four rotations of every frame in one call: the thigh's and knee's in their
    # joints' frames, then in the world (the shin's delta is their product).
    count = len(frames)
    rotations = axis_angle_matrix(
        np.concatenate((
            np.einsum("nji,nj->ni", hip_rotation, solution.thigh_axis * unscale),
            np.einsum("nji,nj->ni", state.knee_rotation[rows], solution.knee_axis * unscale),
            solution.thigh_axis, solution.knee_axis)),
        np.concatenate((solution.thigh_cos, solution.knee_cos) * 2),
        np.concatenate((solution.thigh_sin, solution.knee_sin) * 2))
    thigh_local, knee_local = rotations[:count], rotations[count:2 * count]
    shin_delta = rotations[2 * count:3 * count] @ rotations[3 * count:]
    ankle_local = np.swapaxes(state.ankle_rotation[rows], 1, 2) @ (
        np.swapaxes(shin_delta, 1, 2) @ state.orientation[rows])
    miss = solution.ankle - target
    miss = np.einsum("ni,ni->n", miss, miss)
    return [(frames[part], (thigh_local[part], knee_local[part], ankle_local[part]),
             float(np.sqrt(miss[part].max(initial=0.0))), int(np.sum(solution.clamped[part])))
            for part in at]


@dataclass(frozen=True)
class LockWindow:
    """A part of a plan whose lock equals the whole plan's on frames ``first..last``
    (see ``lock_window``). ``plan`` covers the frames ``start .. start + plan.frame_count
    - 1`` of the whole plan, renumbered from 0."""

    plan: FootLockPlan
    start: int
    first: int
    last: int


def offset_reach(blend: int) -> int:
    """How far (frames) a leg's target moves the root and pelvis offsets: ``2B + R``,
    the root offsets spread twice over the blend B, the pelvis' eased over R
    (``pelvis_reach.ease_radius``)."""
    return 2 * blend + pelvis_reach.ease_radius(blend)


def contact_holds(intervals: np.ndarray, held: np.ndarray | None) -> tuple | None:
    """The held frames (``hold_mask``) just before and after each contact (K, 2): two
    (K,) run lengths, what ``_frame_weights`` holds each boundary correction over (None
    for no held frames: ``window_span`` then takes the longest hold)."""
    if held is None:
        return None
    return _adjacent_runs(np.asarray(intervals, dtype=np.int64).reshape(-1, 2),
                          np.asarray(held, dtype=bool))


def window_span(intervals: Sequence[np.ndarray], count: int, blend: int, first: int,
                last: int, holds: Sequence[tuple | None] | None = None,
                ) -> tuple[list[np.ndarray], int, int]:
    """Which contacts decide the lock on frames ``first..last`` of ``count`` (see
    ``lock_window``) and the frames they need: (per leg, the sorted, disjoint (K, 2)
    ``intervals`` kept; the span's first and last frame). ``holds``: per leg, the
    ``contact_holds`` of its intervals (or None: the longest hold, ``HOLD_BLENDS``
    blends).

    The lock on ``first..last`` reads every leg's targets, weights and reaches on
    ``low..high = first - 2B - R .. last + 2B + R`` (B the blend, R the pelvis' ease
    radius) and nothing else but the contacts weighted there. A contact ``s..e`` held
    ``h0`` frames before and ``h1`` after weighs on ``s - h0 - B .. e + h1 + B``; one that
    reaches ``low..high`` is kept whole with the frame before it (the jump test steps
    from it), and with its hold's frames where its blend reaches ``low..high`` on that
    side (the window finds the hold's length again from them)."""
    margin = offset_reach(blend)
    low, high = first - margin, last + margin
    kept = []
    start, stop = max(0, low), min(count - 1, high)
    for index, leg_intervals in enumerate(intervals):
        leg_intervals = np.asarray(leg_intervals, dtype=np.int64).reshape(-1, 2)
        held = None if holds is None else holds[index]
        if held is None:
            longest = np.full(len(leg_intervals), HOLD_BLENDS * max(blend, 1))
            held = (longest, longest)
        starts, ends = leg_intervals[:, 0], leg_intervals[:, 1]
        reach_before, reach_after = starts - held[0] - blend, ends + held[1] + blend
        near = (reach_before <= high) & (reach_after >= low)
        kept.append(leg_intervals[near])
        if not np.any(near):
            continue
        starts, ends = starts[near], ends[near]
        before = (reach_before[near] <= high) & (starts - 1 >= low)
        after = (ends + 1 <= high) & (reach_after[near] >= low)
        lows = np.where(before, starts - np.maximum(held[0][near], 1), starts - 1)
        highs = np.where(after, ends + held[1][near], ends)
        start = min(start, max(0, int(lows.min())))
        stop = max(stop, min(count - 1, int(highs.max())))
    return kept, start, stop


def lock_window(plan: FootLockPlan, first: int, last: int) -> LockWindow:
    """The part of ``plan`` that decides the lock on frames ``first..last`` (inclusive).

    A frame's lock depends on its own contact, whole (anchored at its middle, released
    and split at jumps as one), on the contacts it blends between (up to ``blend_frames``
    B away) and, through the root offsets (spread twice over B frames), on every leg's
    targets up to 2B away, and through the pelvis offset (``core.pelvis_reach``, eased
    over R frames) on the root offsets up to R away. So each leg keeps its contacts
    whose hold and blend frames come within ``first - 2B - R .. last + 2B + R``, and the
    window spans them with the holds that reach there (``window_span``).
    Outside ``first..last`` the window's lock may differ from the whole plan's.
    """
    count = plan.frame_count
    first, last = max(0, int(first)), min(count - 1, int(last))
    if last < first:
        raise ValueError(f"empty window {first}..{last} of {count} frames")
    blend = plan.blend_frames
    kept, start, stop = window_span(
        [leg.intervals for leg in plan.legs], count, blend, first, last,
        [contact_holds(leg.intervals, leg.source.held) for leg in plan.legs])
    span = slice(start, stop + 1)
    legs = []
    for leg_plan, intervals in zip(plan.legs, kept):
        whole = leg_plan.source
        source = LegSource(
            ankle=whole.ankle[span],
            rotation=whole.rotation[span],
            toe=None if whole.toe is None else whole.toe[span],
            path=whole.path[span],
            held=None if whole.held is None else whole.held[span],
        )
        legs.append(_leg_plan(leg_plan.leg, intervals - start, source, leg_plan.hinge, blend))
    part = replace(plan, legs=tuple(legs), frame_count=stop - start + 1)
    return LockWindow(part, start, first, last)


def lock_window_changes(
    window: LockWindow,
    basis: np.ndarray,
    edited_path: np.ndarray,
    object_matrix: np.ndarray | None = None,
    leg_local: dict[int, np.ndarray] | None = None,
) -> dict:
    """``lock_feet_changes`` of the whole plan, on the window's frames only:
    ``{joint: (frames, bases)}`` with frames (of the whole plan) in ``first..last``.

    ``basis`` (N, J, 4, 4) and ``leg_local`` are the whole plan's (only the window's
    frames are read); ``edited_path`` is too, or only its (S, 4) rows on the window's
    span. Equal to the whole lock there up to rounding, at the cost of the window's
    frames instead of the clip's.
    """
    count = window.plan.frame_count
    span = slice(window.start, window.start + count)
    local = leg_local
    if leg_local is not None and (window.start or any(len(m) != count for m in leg_local.values())):
        local = {j: m[span] for j, m in leg_local.items()}
    low, high = window.first - window.start, window.last - window.start
    path = edited_path if len(edited_path) == count else edited_path[span]
    changes, _report = lock_feet_changes(
        window.plan, basis[span], path, object_matrix, leg_local=local, only=(low, high),
    )
    return {joint: (frames + window.start, values)
            for joint, (frames, values) in changes.items() if len(frames)}


def lock_feet(
    plan: FootLockPlan,
    basis: np.ndarray,
    edited_path: np.ndarray,
    object_matrix: np.ndarray | None = None,
    edited_only: bool = False,
) -> tuple[np.ndarray, dict]:
    """Lock the planted feet of the re-solved motion ``basis`` (N, J, 4, 4).

    ``edited_path`` (N, 4): path frames on the edited curve (the re-solve's
    ``SolvedMotion.frame_rotations``). Returns a new basis (a copy: only the legs'
    hip, knee and ankle and the motion joint's translation differ) and a report.

    ``edited_only``: lock only the contacts the edit moved; a contact where the
    re-solved foot and path equal the source's on every frame (outside a dragged
    control point's reach, say) keeps the source motion, its own small slide
    included. Much cheaper while dragging; lock everything for the final result.
    """
    started = time.perf_counter()
    changes, report = lock_feet_changes(plan, basis, edited_path, object_matrix, edited_only)
    result = np.array(basis, dtype=float, copy=True)
    for joint, (frames, values) in changes.items():
        result[frames, joint] = values
    report["time_ms"] = (time.perf_counter() - started) * 1e3
    return result, report


def lock_feet_changes(
    plan: FootLockPlan,
    basis: np.ndarray,
    edited_path: np.ndarray,
    object_matrix: np.ndarray | None = None,
    edited_only: bool = False,
    leg_local: dict[int, np.ndarray] | None = None,
    only: tuple[int, int] | None = None,
) -> tuple[dict, dict]:
    """``lock_feet`` without the copy: ``{joint: (frames (M,), bases (M, 4, 4))}`` of the
    changed joints and the report (for callers that write only what changed).

    ``only``: return the changes on frames ``only[0]..only[1]`` alone (the targets are
    still found on every frame, the root and pelvis offsets from the targets up to
    ``offset_reach`` frames away, all that moves them there; the legs are solved on those
    frames only, and the report's misses, clamps and offsets count them alone).

    ``leg_local``: ``skeleton.local_transforms`` of the plan's joints below the motion
    joint, made from this ``basis`` (a caller re-locking after each root edit passes
    them once made: only the motion joint's basis changes between calls).

    Report: per leg (``legs``) the contacts (after splits at jumps; ``source_contacts``
    before), ``locked_contacts``, ``released_contacts`` (of those, locked only partly or
    not at all: a target lay ``release[0]`` leg lengths or more beyond the leg's reach
    from the re-solved hip), ``contact_frames``, ``locked_frames`` (with blends),
    ``max_miss`` / ``max_miss_pct`` (ankle short of its target, scene units / % leg),
    ``clamped_frames`` (soft reach limit used); ``root_offset_frames`` (frames the motion
    joint moves), ``max_root_offset`` / ``max_root_offset_pct`` (the offset toward the
    targets, capped at ``max_root_offset`` legs), ``pelvis_offset_frames``,
    ``max_pelvis_offset`` / ``max_pelvis_offset_pct`` (what ``core.pelvis_reach`` adds
    where that cap is not enough); ``time_ms``.
    """
    started = time.perf_counter()
    skeleton = plan.skeleton
    basis = np.asarray(basis, dtype=float)
    count = plan.frame_count
    if basis.shape != (count, skeleton.joint_count, 4, 4):
        raise ValueError(
            f"basis must be ({count}, {skeleton.joint_count}, 4, 4), got {basis.shape}"
        )
    edited_path = np.asarray(edited_path, dtype=float)
    if edited_path.shape != (count, 4):
        raise ValueError(f"edited_path must be ({count}, 4) quaternions, got {edited_path.shape}")
    world = world_transforms(skeleton, basis, object_matrix, plan.joints, leg_local)
    leg_plans = [
        _split_at_jumps(
            leg_plan,
            world[leg_plan.leg.ankle][:, :3, 3],
            plan.split_step * leg_plan.leg.leg_length,
            plan.blend_frames,
        )
        for leg_plan in plan.legs
    ]
    if edited_only:
        leg_plans = [
            _edited_only(
                leg_plan,
                world[leg_plan.leg.ankle][:, :3, 3],
                edited_path,
                1e-9 * leg_plan.leg.leg_length,
            )
            for leg_plan in leg_plans
        ]
    leg_plans = [leg_plan for leg_plan in leg_plans if len(leg_plan.frames)]
    state = None
    if leg_plans:
        legs = _joined(leg_plans, count)
        state = _leg_targets(leg_plans, legs, world,
                             quat_to_matrix(edited_path[legs.middle % count]),
                             plan.reach, plan.release, only, plan.max_root_offset)
    lengths = [leg.leg.leg_length for leg in plan.legs]
    mean_leg = float(sum(lengths) / len(lengths)) if lengths else 1.0
    low, high = 0, count - 1
    if only is not None:  # the offsets there read the targets up to 2B + R away alone
        margin = offset_reach(plan.blend_frames)
        low, high = only[0] - margin, only[1] + margin
    rows = None if state is None else pelvis_reach.target_rows(
        state.legs.leg, state.frames, state.offset, state.weight, state.reach,
        len(leg_plans), count, low, high)
    shift = (
        _root_offsets(rows, plan.blend_frames, plan.max_root_offset * mean_leg)
        if rows is not None
        else None
    )
    pelvis = (
        pelvis_reach.pelvis_offsets(
            rows, shift, pelvis_reach.ease_radius(plan.blend_frames),
            pelvis_reach.MAX_PELVIS_OFFSET * mean_leg,
        )
        if rows is not None
        else None
    )
    root = np.zeros(1) if shift is None else np.sqrt(np.einsum("ni,ni->n", shift, shift))
    if pelvis is not None:
        shift = pelvis if shift is None else shift + pelvis
    changes: dict = {}
    leg_reports = []
    moved = np.zeros(0, dtype=np.int64)
    if shift is not None:
        moved = np.flatnonzero(np.any(shift != 0.0, axis=1))
    chosen = slice(None)  # the rows solved and changed
    if only is not None:
        moved = moved[(moved >= only[0]) & (moved <= only[1])]
        if state is not None:
            chosen = np.flatnonzero((state.frames >= only[0]) & (state.frames <= only[1]))
    if len(moved):
        motion = plan.motion_joint
        parent = int(skeleton.parents[motion])
        if parent >= 0:
            frame = world[parent][moved] @ skeleton.rest_local[motion]
        else:
            top = np.eye(4) if object_matrix is None else np.asarray(object_matrix, dtype=float)
            frame = np.broadcast_to(top @ skeleton.rest_local[motion], (len(moved), 4, 4))
        linear = frame[:, :3, :3]
        scale_squared = np.sum(linear[:, :, 0] ** 2, axis=1)
        local_shift = np.einsum("nji,nj->ni", linear, shift[moved]) / scale_squared[:, None]
        values = basis[moved, motion]
        values[:, :3, 3] += local_shift
        changes[motion] = (moved, values)
    solved = [] if state is None else _leg_rotations(state, chosen, shift)
    for index, (frames, locals_, miss, clamped) in enumerate(solved):
        leg_plan = leg_plans[index]
        leg = leg_plan.leg
        for joint, local in zip((leg.hip, leg.knee, leg.ankle), locals_):
            values = basis[frames, joint]
            values[:, :3, :3] = values[:, :3, :3] @ local
            changes[joint] = (frames, values)
        leg_reports.append(
            {
                "side": leg.side,
                "contacts": int(len(leg_plan.intervals)),
                "locked_contacts": int(len(_run_starts(leg_plan.which))),
                "released_contacts": int(state.released[index]),
                "source_contacts": int(len(next(p for p in plan.legs if p.leg is leg).intervals)),
                "contact_frames": int(leg_plan.contact_count),
                "locked_frames": int(len(frames)),
                "max_miss": miss,
                "max_miss_pct": miss * 100.0 / leg.leg_length,
                "clamped_frames": clamped,
            }
        )
    reported = {entry["side"] for entry in leg_reports}
    for leg_plan in plan.legs:
        if leg_plan.leg.side not in reported:  # nothing to lock on this leg this time
            leg_reports.append(
                {
                    "side": leg_plan.leg.side,
                    "contacts": int(len(leg_plan.intervals)),
                    "locked_contacts": 0,
                    "released_contacts": 0,
                    "source_contacts": int(len(leg_plan.intervals)),
                    "contact_frames": 0,
                    "locked_frames": 0,
                    "max_miss": 0.0,
                    "max_miss_pct": 0.0,
                    "clamped_frames": 0,
                }
            )
    extra = np.zeros(1) if pelvis is None else np.sqrt(np.einsum("ni,ni->n", pelvis, pelvis))
    report = {
        "legs": leg_reports,
        "root_offset_frames": int(len(moved)),
        "max_root_offset": float(root.max(initial=0.0)),
        "max_root_offset_pct": float(root.max(initial=0.0)) * 100.0 / mean_leg,
        "pelvis_offset_frames": int(np.count_nonzero(extra)) if pelvis is not None else 0,
        "max_pelvis_offset": float(extra.max(initial=0.0)),
        "max_pelvis_offset_pct": float(extra.max(initial=0.0)) * 100.0 / mean_leg,
        "time_ms": (time.perf_counter() - started) * 1e3,
    }
    return changes, report


def foot_lock(
    skeleton: Skeleton,
    legs,
    basis: np.ndarray,
    source_world: np.ndarray,
    source_path: np.ndarray,
    edited_path: np.ndarray,
    contacts,
    blend_frames: int | None = None,
    object_matrix: np.ndarray | None = None,
    fps: float = 30.0,
    motion_joint: int | str | None = None,
) -> tuple[np.ndarray, dict]:
    """``plan_foot_lock`` then ``lock_feet`` in one call (see both)."""
    plan = plan_foot_lock(
        skeleton, legs, source_world, source_path, contacts, blend_frames, fps, motion_joint
    )
    return lock_feet(plan, basis, edited_path, object_matrix)
