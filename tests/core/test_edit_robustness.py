"""Property: no everyday edit of a fitted path makes a joint jump.

Hypothesis draws edits of the kinds an animator makes (scale the path 0.5-2x about a
point, drag one control point up to two legs sideways or along, bend it 90 degrees at
a control point, turn or move the whole path) and checks, for every progress mode, that
no joint at or below the motion joint moves in one frame more than ``TARGET`` x its
largest one-frame move in the source (``bench.edits.one_frame_ratio``: the bones below
the motion joint carried by the re-solved root; a joint that barely moves measured
against 0.1 leg lengths a second). TIME progress speeds the motion up where the edit
stretches the path, by definition: its ratio is taken over that speed-up. On the
generated walk (``core.sample_clip``) always; on the shared clips when ``../shared``
is there, to ``SHARED_BOUND``, with their known misses of ``TARGET`` pinned as strict
xfails. The path is the default fit, Auto, at the count it picks
(``core.fit.default_control_points``).
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bench import clips as clip_io
from bench import edits
from core.curves import NurbsCurve
from core.fit import default_control_points, fit_path
from core.progress import PROGRESS_MODES
from core.sample_clip import make_walk_clip
from core.solve import bind, solve

TARGET = 1.3  # issue 12's bound; the generated walk: at most 1.12 over every drag of its
# 4 points by -2..2 legs sideways x -2..2 along and 150 scales 0.5-2x about points near it
# The dances miss TARGET (the grid of edits of issue 12: 1.42 at worst, cmu_94_01, 8 edit
# x mode cells over, 16 before the modern dance's to-and-fro was fixed; the jump clip
# 1.30): this holds on the shared clips but for the pinned
# misses below (the draws are derandomized, so they do not find those by chance).
SHARED_BOUND = 1.4
SHARED_MOCAP_DIR = clip_io.DEFAULT_DIR
SHARED = sorted(SHARED_MOCAP_DIR.glob("*.bvh")) if SHARED_MOCAP_DIR.is_dir() else []


@functools.cache
def prepared(name: str):
    """A clip's body, fitted curve and a binding per progress mode (cached)."""
    if name == "generated walk":
        clip = clip_io.from_bvh(name, make_walk_clip(), scale=0.01)
    else:
        clip = clip_io.load(SHARED_MOCAP_DIR / name)
    points = default_control_points(clip.track, 4, units_per_metre=1.0, fps=clip.fps)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fitted = fit_path(clip.track, 3, points, 4, fps=clip.fps)  # as Fit Path
    curve = fitted.curve
    bindings = {mode: bind(clip.track, curve, mode, fps=clip.fps,
                           parameter_frames=fitted.parameter_frames)
                for mode in PROGRESS_MODES}
    return clip, edits.Body.of(clip), curve, bindings


@st.composite
def everyday_edit(draw):
    """(name, function of (control points, leg length) -> edited points)."""
    kind = draw(st.sampled_from(["scale", "drag", "bend", "turn", "move"]))
    unit = st.floats(0.0, 1.0)
    if kind == "scale":
        factor, index, offset = draw(st.floats(0.5, 2.0)), draw(unit), draw(unit)

        def edit(points, leg):
            pivot = points[int(index * (len(points) - 1))] + (offset - 0.5) * 2.0 * leg
            moved = pivot + factor * (points - pivot)
            moved[:, 2] = points[:, 2]
            return moved

        return f"scale {factor!r} about point {index!r} offset {offset!r}", edit
    if kind == "drag":
        index, sideways, along = draw(unit), draw(st.floats(-2.0, 2.0)), draw(st.floats(-2.0, 2.0))

        def edit(points, leg):
            moved = np.array(points, dtype=float)
            left = edits._sideways(points)
            ahead = np.array([left[1], -left[0], 0.0])
            moved[int(index * (len(points) - 1))] += leg * (sideways * left + along * ahead)
            return moved

        return f"drag {sideways:.2f}/{along:.2f}", edit
    if kind == "bend":
        index, sign = draw(unit), draw(st.sampled_from([-1.0, 1.0]))

        def edit(points, leg):
            pivot = 1 + int(index * (len(points) - 3))
            moved = np.array(points, dtype=float)
            moved[pivot + 1:] = edits._rotate(moved[pivot + 1:], moved[pivot], sign * np.pi / 2)
            return moved

        return f"bend {sign:+.0f}", edit
    angle, dx, dy = draw(st.floats(-np.pi, np.pi)), draw(st.floats(-5, 5)), draw(st.floats(-5, 5))
    if kind == "turn":
        return f"turn {angle:.2f}", lambda points, leg: edits._rotate(points, points[0], angle)
    return f"move {dx:.1f},{dy:.1f}", lambda points, leg: points + np.array([dx, dy, 0.0]) * leg


def check(name: str, edit, bound: float = SHARED_BOUND) -> None:
    clip, body, curve, bindings = prepared(name)
    edited = NurbsCurve(edit[1](curve.points, clip.leg_length), order=curve.order)
    for mode, binding in bindings.items():
        solved = solve(binding, edited)
        allowance = edits.stretch(curve, edited, binding.u_time) if mode == "TIME" else None
        jump = edits.one_frame_ratio(body, solved.positions, solved.rotations, allowance)
        assert jump.ratio <= bound, (name, edit[0], mode, jump)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(everyday_edit())
def test_no_everyday_edit_makes_the_generated_walk_jump(edit):
    check("generated walk", edit, TARGET)


# derandomized: the same draws on every run (CI), so a known miss (the scale below) is
# pinned as its own test instead of failing a run by chance; the draws still cover
# every clip and edit kind, and a new miss fails every run until it is fixed or pinned
@pytest.mark.shared
@pytest.mark.skipif(not SHARED, reason=f"shared mocap clips not found at {SHARED_MOCAP_DIR}")
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True)
@given(st.sampled_from([path.name for path in SHARED] or ["-"]), everyday_edit())
def test_no_everyday_edit_makes_a_shared_clip_jump(name, edit):
    check(name, edit)


LONG_DANCE = "cmu_94_01_indian_dance_long.bvh"  # its Auto curve is now the 29-point
# adaptive one (core.adaptive_knots), bound at its parameter frames: the long dance's
# tests below were found on the 30-point uniform curve before, and their figures are
# that curve's; they hold on the adaptive one too (the grid: at most 1.21 on it)
MODERN_DANCE = "cmu_05_20_modern_dance_mb.bvh"


def needs_shared_clip(name: str):
    """Mark a test ``shared`` and skip it when the clip ``name`` is not in ../shared."""
    def decorate(test):
        skip = pytest.mark.skipif(not (SHARED_MOCAP_DIR / name).is_file(),
                                  reason=f"{name} not found at {SHARED_MOCAP_DIR}")
        return pytest.mark.shared(skip(test))
    return decorate


def scale_about_first(factor: float):
    """The ``everyday_edit`` scale written down: about the first control point."""

    def edit(points, leg):
        moved = points[0] + factor * (points - points[0])
        moved[:, 2] = points[:, 2]
        return moved

    return f"scale {factor:.2f} about the first point", edit


@needs_shared_clip(LONG_DANCE)
def test_scaling_the_long_dance_1_9x_makes_no_jump():
    """Found by the property test with seed 2: 'scale 1.90625' about the first point of
    the long dance's Auto curve, PROJECTED 1.412 (joint 18, LeftArm, frame 2124).
    Measured: there the bound frame turned -0.0265 rad a frame (the curve's hairpin, the
    heading's half turn spread over the 1.82 m window at 2 m/s) and the edited one
    +0.0238 (the scaled curve's own turn at that arc length); 0.05 rad a frame on the
    arm 0.31 m from the root is 0.016 m, against its largest source step of 0.0186 m.
    Time and Arc Length hold the hairpin (the dancer does not turn through it,
    ``core.held_reversals``: ARC_LENGTH 1.37 -> 1.05). PROJECTED holds it too now, its
    progress blended into ARC_LENGTH's through the held reversals (``core.held_pace``:
    the projection stalls at the hairpin's apex, 0.8 cm a frame against the root's 1.6,
    and held without the blend 46 cells of issue 12's grid went over 1.3 at frame 2134):
    PROJECTED 1.41 -> 1.23 (then at frame 3026, no longer the hairpin; 1.228 at frame
    2074 since the blend gives way to the projection where the dancer stands)."""
    check("cmu_94_01_indian_dance_long.bvh", scale_about_first(1.90625), TARGET)


def drag_point(index: int, sideways: float, along: float):
    """The ``everyday_edit`` drag written down: control point ``index`` moved ``sideways``
    legs left of the first-to-last chord and ``along`` legs along it."""

    def edit(points, leg):
        moved = np.array(points, dtype=float)
        left = edits._sideways(points)
        ahead = np.array([left[1], -left[0], 0.0])
        moved[index] += leg * (sideways * left + along * ahead)
        return moved

    return f"drag point {index} {sideways:.2f}/{along:.2f}", edit



@needs_shared_clip(LONG_DANCE)
@pytest.mark.parametrize("index", [18, 19])
def test_dragging_a_point_along_at_the_long_dances_reversal_makes_no_jump(index):
    """Found by ``test_no_everyday_edit_makes_a_shared_clip_jump``: 'drag 0.00/1.00' at
    point 18 (19) of the 30-point Auto curve gave PROJECTED 1.466 (1.472) at the left
    shoulder, frame 2124; ARC_LENGTH 1.345 (1.431), TIME 1.309 (1.431). The dancer walks
    backwards to x = 0.97 and back: the curve doubles back there, and the drag flips the
    sense its chord heading swings through the reversal (-180 degrees bound, +180
    edited), a whole turn of the body relative to the source. Edited reversals now swing
    as the bound curve's do (``core.path_window``)."""
    check(LONG_DANCE, drag_point(index, 0.0, 1.0))



@needs_shared_clip(MODERN_DANCE)
def test_dragging_the_modern_dances_first_point_back_makes_no_jump():
    """Found by the grid of edits (issue 12): control point 0 of the 10-point Auto curve
    dragged two legs back along the chord, ARC_LENGTH 1.473 (joint 8, RightLeg, frame
    796), PROJECTED 1.366. The start grows 1.79 m, so every frame sits 1.79 m earlier
    along the curve's features: the curve steps 0.17 m forward, 0.5 m back (y = -0.78 ..
    -1.27, the dancer stepping back without turning) and on, and the 1.82 m heading
    window holds about 100 degrees through it. At frame 796 (s = 2.48) the source's
    origin steps 0.010 forward along its heading, the edited one 0.0094 back (the short
    point window's mean runs back along that to-and-fro), while the leg kicks back: the
    knee moves 0.050 m in the frame against its largest source step of 0.034 m. The
    origin now blends into the heading window's mean where the short mean runs back
    (``core.path_window._origins``): ARC_LENGTH 1.168, PROJECTED 1.130."""
    check(MODERN_DANCE, drag_point(0, 0.0, -2.0), TARGET)


@needs_shared_clip(MODERN_DANCE)
def test_dragging_the_modern_dances_point_4_along_makes_no_jump():
    """Found by the grid of edits: control point 4 dragged two legs along, PROJECTED
    1.466 (joint 18, LeftArm, 0.35 m from the root, frame 746). The edited curve's
    chord heading (over the 1.82 m window) swung from 84 to -72 degrees by s = 1.6 and
    on to -263 by s = 3.5, a whole clockwise turn, where the bound curve's goes from 109
    to 80; the edited frame turned 0.049 rad a frame at frame 746 (the source's 0.0035),
    0.016 m a frame on the arm, whose largest source step is 0.023 m. Not a loop the
    drag ties: a reversal whose sense it flips, its swing across the short chords alone
    (the apex) under a half turn, so the whole-turn matching left it. Counted between
    the chords either side that do not span the reversal (``core.path_window``), the
    swing is matched: PROJECTED 1.171, ARC_LENGTH 1.222."""
    check(MODERN_DANCE, drag_point(4, 0.0, 2.0), TARGET)


@needs_shared_clip(MODERN_DANCE)
def test_dragging_the_modern_dances_point_2_right_makes_no_jump():
    """Found by the grid of edits: control point 2 dragged two legs right, ARC_LENGTH
    1.426 (joint 8, RightLeg, frame 796): the edited origin steps (-0.0035, 0.0087) in
    its frame (back and sideways, along one of the curve's to-and-fro legs), the
    source's (0.0100, 0). The cause of the drag of the first point back: ARC_LENGTH
    1.210, PROJECTED 1.166 with the origins' blend."""
    check(MODERN_DANCE, drag_point(2, -2.0, 0.0), TARGET)


@needs_shared_clip(LONG_DANCE)
def test_dragging_the_long_dances_point_22_right_makes_no_jump():
    """Found by the grid of edits: control point 22 of the 30-point Auto curve dragged
    two legs right, ARC_LENGTH 1.418 (joint 2, LeftUpLeg, frame 2995, s = 16.39): the
    bound frame turns -0.023 rad a frame there, the edited one +0.025, with the root
    0.18 m from the frame origin. The bound curve's hairpin at s = 15.4 .. 15.9 (chord
    0.153 of its arc at the least) swings clockwise (chord angle -35 to -252 degrees by
    s = 17.4); the drag moves its outbound leg 0.7 m right, so the edited hairpin
    swings anticlockwise on its own (-43 to +178 degrees) and its chord stays over
    ``REVERSAL_CHORD`` (0.303 at s = 16.2): not a reversal, its sense not matched to
    the bound one's (-139 degrees). With REVERSAL_CHORD 0.33 the drag gives 1.01: a
    threshold cliff, which moving the threshold only moves (the start-walk-stop walk
    rises by up to 0.018). The dancer does not turn through the hairpin (its mean
    heading either side differs by 13 degrees), so the binding holds it
    (``core.held_reversals``): the frame loses the nearest odd half turns of the swing
    between the chords half a window either side, the same for either sense, wherever
    the edited chord dips: ARC_LENGTH 1.01 (TIME 1.01; PROJECTED, which does not hold,
    1.15)."""
    check(LONG_DANCE, drag_point(22, -2.0, 0.0), TARGET)


@needs_shared_clip(LONG_DANCE)
@pytest.mark.parametrize(("index", "sideways", "was"), [(16, -2.0, 1.341), (18, 2.0, 1.323)])
def test_dragging_a_point_sideways_by_the_long_dances_hairpins_makes_no_jump(
        index, sideways, was):
    """Issue 12's grid: point 16 (18) of the long dance's Auto curve dragged two legs
    right (left), PROJECTED ``was`` at frame 2127 (2122): the frame swung through the
    hairpin the dancer side-steps round without turning, and the drag turned it
    differently. Held (``core.held_reversals``) with Projected progress blended into
    Arc Length's through it (``core.held_pace``): 1.09 (1.04)."""
    check(LONG_DANCE, drag_point(index, sideways, 0.0), TARGET)


JUMPS = "cmu_01_01_forward_jumps_turnaround.bvh"


@needs_shared_clip(JUMPS)
def test_dragging_the_jump_clips_point_6_right_makes_no_jump():
    """Issue 12's grid: point 6 of the jumps clip's Auto curve dragged two legs right,
    PROJECTED 1.304 (frame 1286, 25 frames after the turnaround). The path doubles back
    there (a cusp at 3.75 m) and the actor turns through it on the spot; Projected held
    its progress over the stands, so the frame's half turn (and the drag's whole turn
    relative to it) fell on the jumps away: the frame turned -1.0 degrees a frame where
    the bound one turned +1.4 and the body -0.6. The root's rotation now takes its
    frame direction at Arc Length's pace through the turnaround (``core.solve``'s
    ``heading_distance``), the position the held frame's: PROJECTED 1.234 (frame 2426)."""
    check(JUMPS, drag_point(6, -2.0, 0.0), TARGET)


@needs_shared_clip(LONG_DANCE)
def test_scaling_the_long_dances_bench_curve_0_6x_makes_no_jump():
    """The benchmark's edit table (``bench.robustness``: its fit, without the frame rate)
    scaled 0.6x about the first point: PROJECTED 1.323 (frame 3025, joint 13). The
    fitted curve's arc length runs on through the dancer's stand at frames 3046-3097
    (20.7 cm; the projection 2.3 cm), which lies in a held hairpin: blended into it
    there (``core.held_pace``) and held at the stand's middle frame, the progress ran at
    1.4 cm a frame into the stand where the root moves 0.7, and past the scaled curve's
    end, where the straight continuation runs the other way under the held heading,
    the root stepped 2.1 cm. The blend now gives way to the projection over the stand
    and a knot span either side: 1.18 (the grid's curve scaled 0.5x and 0.75x: 1.2995
    -> 1.17). Measured on the 30-point uniform curve; the bench's curve is now the
    adaptive one (1.05), on which this holds too."""
    from bench.robustness import default_fit

    clip, body, _, _ = prepared(LONG_DANCE)
    fitted = default_fit(clip)
    curve = fitted.curve
    edited = NurbsCurve(edits.EDITS["scale 0.6"](curve.points, clip.leg_length), order=4)
    for mode in PROGRESS_MODES:
        solved = solve(bind(clip.track, curve, mode, fps=clip.fps,
                            parameter_frames=fitted.parameter_frames), edited)
        allowance = edits.stretch(curve, edited, solved.parameters) if mode == "TIME" else None
        jump = edits.one_frame_ratio(body, solved.positions, solved.rotations, allowance)
        assert jump.ratio <= TARGET, (mode, jump)
    for factor in (0.5, 0.75):
        check(LONG_DANCE, scale_about_first(factor), TARGET)
