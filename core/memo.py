"""Small caches the core keeps across calls: a least-recently-used store and a digest of
arrays to key it by their values (a drag asks for the same results again and again)."""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable

import numpy as np


def array_digest(*arrays, dtype=None) -> bytes:
    """SHA-1 of the arrays' shapes and bytes, in order (``dtype``: each converted first;
    the shapes keep two splits of the same bytes apart)."""
    digest = hashlib.sha1()
    for values in arrays:
        values = np.ascontiguousarray(values, dtype=dtype)
        digest.update(repr(values.shape).encode())
        digest.update(values.tobytes())
    return digest.digest()


def remembered(store: OrderedDict, key, size: int, make: Callable[[], object]):
    """``store[key]``, made by ``make()`` when missing; the least recently used of more
    than ``size`` dropped."""
    if key in store:
        store.move_to_end(key)
        return store[key]
    value = store[key] = make()
    if len(store) > size:
        store.popitem(last=False)
    return value
