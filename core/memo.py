"""Small caches the core keeps across calls: a least-recently-used store, a digest of
arrays to key it by their values (a drag asks for the same results again and again), and
a store keyed by an object's identity (what is derived from arrays a cache serves again
as they are)."""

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


def remembered_for(store: OrderedDict, owner, size: int, make: Callable[[], object]):
    """``make()`` once per object ``owner``, by identity (the store holds ``owner``, so its
    id is not reused while kept); the least recently used of more than ``size`` dropped.
    For values derived from arrays that are never written once made (a cache's results,
    served again as they are): the same object then holds the same values."""
    kept = recalled_for(store, owner)
    if kept is not None:
        store.move_to_end(id(owner))
        return kept
    value = make()
    store[id(owner)] = (owner, value)
    store.move_to_end(id(owner))
    if len(store) > size:
        store.popitem(last=False)
    return value


def recalled_for(store: OrderedDict, owner):
    """What ``remembered_for`` keeps for ``owner`` (by identity), or None."""
    kept = store.get(id(owner))
    return kept[1] if kept is not None and kept[0] is owner else None
