"""How well a fitted path stands for the motion, in a leg's terms, and what to try if not.

The numbers an animator can judge a path by, each in scene units and in % of a leg:

* ``rms``, ``max``: distance from the root to the path's locally closest point (the
  one near the frame's time, ``fit_error``): horizontal on the ground plane, 3D with
  ``follow_height``;
* ``start_gap``, ``end_gap``: from the path's ends ``C(0)``, ``C(1)`` to the root's
  first and last positions (a leading frame that jumps, e.g. a T-pose frame of some
  conversions, is not the start: ``RootTrack.motion_start``).

A fit *hugs* the motion when ``rms <= 3%``, ``max <= 10%`` and both gaps ``<= 5%`` of a
leg (``BOUNDS``). The leg is thigh + shin from the skeleton (``mean_leg_length``) when
the caller knows it, else the root's median height above the floor (the hip height).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .progress import project_onto_curve
from .skeleton import find_feet
from .track import RootTrack


@dataclass(frozen=True)
class Bounds:
    """What hugging the motion means, in fractions of a leg."""

    rms: float = 0.03
    max: float = 0.10
    end_gap: float = 0.05


BOUNDS = Bounds()
IN_PLACE_TRAVEL = 1.0  # legs of travel below which the path says little about the motion


def mean_leg_length(
    skeleton, motion_joint, rest_world: np.ndarray | None = None, poses: np.ndarray | None = None
) -> float:
    """Mean thigh + shin of the legs below ``motion_joint`` (scene units of ``rest_world``).

    ``core.skeleton.find_feet`` finds the legs (``poses``: a few frames of the motion, as
    it takes them); raises its ``ValueError`` without legs.
    """
    legs = find_feet(skeleton, motion_joint, rest_world, poses=poses)
    return float(np.mean([leg.leg_length for leg in legs]))


def estimated_leg_length(track: RootTrack, floor_height: float = 0.0) -> float:
    """The root's median height above the floor (about the hip height), scene units."""
    height = float(np.median(track.positions[:, 2])) - floor_height
    if not height > 0.0:
        raise ValueError(
            f"the root is not above the floor (median height {height:.3g}): give the leg "
            "length to measure the fit by"
        )
    return height


def fit_error(
    track: RootTrack, curve, follow_height: bool = False, sample_limit: int = 4096
) -> tuple[float, float]:
    """RMS and max distance from the root to the path, scene units.

    The distance is to the closest point of the path near the frame's time (the same
    local projection as ``PROJECTED`` progress), so a path that is geometrically right
    but lags in time through a pause is not counted as wrong. Clips longer than
    ``sample_limit`` frames are measured on that many evenly spaced frames (at 120 fps
    and walking speed, neighbouring frames lie millimetres apart).
    """
    step = max(1, -(-len(track) // sample_limit))
    u_time = track.time_parameter[::step]
    positions = track.positions[::step]
    window = 2.0 / max(len(curve.breakpoints()) - 1, 1)
    u = project_onto_curve(curve, positions, u_time, window)
    points = curve.evaluate(u, derivatives=0)[0]
    offset = positions - points
    if not follow_height:
        offset = offset[:, :2]
    distance = np.linalg.norm(offset, axis=1)
    return float(np.sqrt(np.mean(distance**2))), float(distance.max())


def end_gaps(
    track: RootTrack, curve, follow_height: bool = False, start: int | None = None
) -> tuple[float, float]:
    """Distances (scene units) from ``C(0)`` and ``C(1)`` to the root's start and end
    (``start``: the index of the first frame, default ``track.motion_start()``)."""
    ends = curve.evaluate(np.array([0.0, 1.0]), derivatives=0)[0]
    first = track.motion_start() if start is None else start
    offsets = ends - track.positions[[first, -1]]
    if not follow_height:
        offsets = offsets[:, :2]
    start, end = np.linalg.norm(offsets, axis=1)
    return float(start), float(end)


@dataclass(frozen=True)
class FitQuality:
    """A fit's error, scene units, with the leg it is judged by (see the module doc)."""

    method: str
    control_points: int
    rms: float
    max: float
    start_gap: float
    end_gap: float
    leg_length: float
    travel: float  # the root's summed horizontal frame-to-frame travel
    leg_estimated: bool = False  # leg_length is the root's height, not the skeleton's
    point_cap: int = 0  # Auto: the most points it may pick (0: not Auto)
    points_needed: int = 0  # Auto at or above its cap, missing: a count that hugs (0: none)

    def percent(self, value: float) -> float:
        """``value`` (scene units) in % of the leg."""
        return 100.0 * value / self.leg_length

    @property
    def hugs(self) -> bool:
        """Within ``BOUNDS``: the path follows the root closely and ends on it."""
        leg = self.leg_length
        return (self.rms <= BOUNDS.rms * leg and self.max <= BOUNDS.max * leg
                and max(self.start_gap, self.end_gap) <= BOUNDS.end_gap * leg)

    @property
    def in_place(self) -> bool:
        return self.travel < IN_PLACE_TRAVEL * self.leg_length

    @property
    def good(self) -> bool:
        """The path is a fair abstraction of the motion: it hugs and the root travels."""
        return self.hugs and not self.in_place

    @property
    def figures(self) -> str:
        """``RMS 1.2%, max 3.4%, ends 0.0% / 0.0% of a leg``."""
        p = self.percent
        return (f"RMS {p(self.rms):.1f}%, max {p(self.max):.1f}%, ends "
                f"{p(self.start_gap):.1f}% / {p(self.end_gap):.1f}% of a leg")

    @property
    def verdict(self) -> str:
        """One or two plain sentences: is the path a fair abstraction, and if not what to try."""
        p = self.percent
        if self.in_place:
            return (f"The root travels only {p(self.travel):.0f}% of a leg: a path says little "
                    "about this motion. Move or turn the armature instead of editing the path.")
        if self.hugs:
            return (f"Good fit: the path stays within {p(self.rms):.1f}% of a leg of the root "
                    f"on average ({p(self.max):.1f}% at most) and starts and ends on it.")
        problems = []
        if self.rms > BOUNDS.rms * self.leg_length or self.max > BOUNDS.max * self.leg_length:
            problems.append(f"the root strays {p(self.rms):.1f}% of a leg from the path on "
                            f"average and {p(self.max):.1f}% at most")
        gap = BOUNDS.end_gap * self.leg_length
        if self.start_gap > gap or self.end_gap > gap:
            problems.append(f"the path starts {p(self.start_gap):.0f}% and ends "
                            f"{p(self.end_gap):.0f}% of a leg away from where the actor starts "
                            "and stops")
        return f"Poor abstraction of the motion: {'; '.join(problems)}. {self._advice()}"

    def _advice(self) -> str:
        if self.method != "AUTO":
            return ("Try the Auto fit: the fewest control points that follow the root, "
                    "through where the actor starts and stops.")
        if not (self.point_cap and self.control_points >= self.point_cap):
            return "Let Auto pick the count (Control Points 0), or fit a shorter frame range."
        advice = (f"The motion wanders more than the {self.point_cap} control points Auto "
                  "may use here (one per leg of travel plus 6) can follow. ")
        if self.points_needed:
            advice += f"Set Control Points to {self.points_needed} to follow it, or f"
        else:
            advice += "F"
        return (advice + "it a shorter frame range (one walk or phrase at a time); a bent "
                "path moves a motion like this only roughly.")

    def as_dict(self) -> dict:
        """Plain numbers for a JSON file: scene units, % of a leg, the verdict."""
        data = asdict(self)
        data.update({f"{name}_pct_leg": round(self.percent(getattr(self, name)), 3)
                     for name in ("rms", "max", "start_gap", "end_gap")})
        data.update(hugs=self.hugs, good=self.good, verdict=self.verdict)
        return data


def measure(
    track: RootTrack,
    curve,
    method: str,
    control_points: int,
    leg_length: float | None = None,
    follow_height: bool = False,
    floor_height: float = 0.0,
) -> FitQuality:
    """The quality of ``curve`` as a path for ``track`` (``leg_length`` None: estimated)."""
    estimated = leg_length is None
    if estimated:
        leg_length = estimated_leg_length(track, floor_height)
    elif not leg_length > 0.0:
        raise ValueError(f"the leg length must be positive, got {leg_length}")
    first = track.motion_start()
    moving = track.slice(first, len(track)) if first else track
    rms, worst = fit_error(moving, curve, follow_height)
    start, end = end_gaps(track, curve, follow_height, first)
    return FitQuality(method, int(control_points), rms, worst, start, end, float(leg_length),
                      moving.travel(), estimated)
