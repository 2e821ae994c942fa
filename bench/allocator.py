"""Keep the C heap steady while Blender is timed (glibc's malloc in the bpy module).

The bpy wheel allocates with glibc's malloc (it carries no jemalloc). After any key
change Blender copies the changed action for evaluation: at 10,000 frames and 96
F-curves that is about 70 MB of arrays of under 1 MB each. glibc's dynamic mmap and trim
thresholds hand some of that memory back to the system and fault it in again on the next
copy; in some runs, not others, every drag then takes about 10,000 more minor page faults
and 13 ms longer (measured: 0 against ~10,000 faults a drag, Blender's re-evaluation
10-12 ms against 23-26 ms). Fixed thresholds keep freed memory in the process, so runs
measure the add-on and Blender rather than the allocator's state.
"""

from __future__ import annotations

import ctypes
import resource

M_TRIM_THRESHOLD = -1  # mallopt parameters, <malloc.h>
M_MMAP_THRESHOLD = -3
THRESHOLD = 1 << 30  # bytes: no request here is that large, and no heap top is trimmed


def steady_malloc() -> bool:
    """Fixed glibc mmap and trim thresholds for this process; False where there is no
    glibc (the figures are then the allocator's default ones)."""
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    return bool(libc.mallopt(M_MMAP_THRESHOLD, THRESHOLD)
                and libc.mallopt(M_TRIM_THRESHOLD, THRESHOLD))


def minor_faults() -> int:
    """Minor page faults of this process so far."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
