"""Easing between 0 and 1, shared by the blends of the hold, the foot lock and the clip."""

from __future__ import annotations

import numpy as np


def smoothstep(t: np.ndarray) -> np.ndarray:
    """``3 t^2 - 2 t^3`` of ``t`` clipped to [0, 1]: 0 to 1 with zero slope at both ends."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)
