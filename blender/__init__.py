"""The Blender side: everything that reads or writes Blender data, around the pure core.

Registered with the add-on: ``properties`` (the binding stored on each armature) and
``handlers`` (the live re-solve, and the timers that finish a drag's deferred lock).
Called by the operators, the handlers and the batch: ``bind`` (Fit Path), ``solver``
(the re-solve; the one cache of numpy arrays), ``lifecycle`` (Reset, Bake, Remove),
``binding`` (lookups on the stored binding), ``renames`` (renamed bones followed),
``feet`` (Lock Feet) and ``io`` (channelbags, rest matrices, curves). Files, for the
import operator and the batch: ``bvh_import``, ``bvh_export``, ``report``, ``preview``.
"""
