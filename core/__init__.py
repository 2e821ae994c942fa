"""The pure core of Mocap Path: path fitting, B-splines, arc length, the solve, contacts,
leg IK and Lock Feet, and the BVH format, on numpy arrays.

No ``bpy`` or ``mathutils`` module use: everything here runs in a plain Python with numpy
(``tests/core/test_core_is_pure.py`` imports every module with both made unimportable).
Modules import each other relatively and one way only (no import cycles). The Blender
side (``blender/``) and the batch call in; nothing here calls out.
"""
