"""Parts of the batch CLI (``batch.py``) that need no Blender: the BVH-to-BVH route on the
core alone, the console (quiet Blender, one line per clip, a progress counter) and the
farm shards. ``batch.py`` imports them as ``mocap_path.cli``; nothing here imports bpy.
"""
