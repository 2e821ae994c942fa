"""A top-view picture of a retargeted clip, rendered headless with Cycles on the CPU.

Like the figures of Gleicher's paper: the original path and root track (grey-blue) and
the new path and root track (orange), with the character drawn as a stick figure at a
few evenly spaced frames along each. Cycles needs no GPU or EGL.
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np

from . import io

ORIGINAL = (0.25, 0.45, 0.75, 1.0)
EDITED = (0.95, 0.45, 0.1, 1.0)
PATH_ORIGINAL = (0.55, 0.62, 0.75, 1.0)
PATH_EDITED = (0.8, 0.2, 0.1, 1.0)
BACKGROUND = (0.97, 0.97, 0.95, 1.0)


def _emission(name: str, color) -> bpy.types.Material:
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    nodes = material.node_tree.nodes
    nodes.clear()
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Color"].default_value = color
    output = nodes.new("ShaderNodeOutputMaterial")
    material.node_tree.links.new(emission.outputs[0], output.inputs[0])
    return material


def _polylines(name: str, lines: list[np.ndarray], radius: float, material, collection):
    data = bpy.data.curves.new(name, "CURVE")
    data.dimensions = "3D"
    data.bevel_depth = radius
    data.bevel_resolution = 2
    for line in lines:
        spline = data.splines.new("POLY")
        spline.points.add(len(line) - 1)
        homogeneous = np.hstack((line, np.ones((len(line), 1))))
        spline.points.foreach_set("co", homogeneous.astype(np.float32).ravel())
    data.materials.append(material)
    ob = bpy.data.objects.new(name, data)
    collection.objects.link(ob)
    return ob


def _skeleton_lines(ob, poses: dict[str, np.ndarray], frame_index: int) -> list[np.ndarray]:
    matrix = np.array(ob.matrix_world)
    lines = []
    for bone in ob.data.bones:
        pose = matrix @ poses[bone.name][frame_index]
        head = pose[:3, 3]
        tail = (pose @ np.array([0.0, bone.length, 0.0, 1.0]))[:3]
        if np.linalg.norm(tail - head) > 1e-6:
            lines.append(np.vstack((head, tail)))
    return lines


def render_preview(target: Path, scene, ob, source_bag, output_bag, figures: int = 6,
                   resolution=(1280, 800)) -> None:
    """Render the picture to ``target`` (PNG), written atomically; the scene is restored."""
    if not target.parent.is_dir():
        raise FileNotFoundError(f"{target.parent}: output folder does not exist")
    settings = ob.mocap_path
    frames = io.bone_key_frames(source_bag, settings.fitted_bone)
    before = io.all_pose_matrices(ob, source_bag, frames)
    after = io.all_pose_matrices(ob, output_bag, frames)
    matrix = np.array(ob.matrix_world)
    leg = max(ob.dimensions) or 1.0
    collection = bpy.data.collections.new("MocapPathPreview")
    scene.collection.children.link(collection)
    made_materials = [
        _emission("preview_original", ORIGINAL), _emission("preview_edited", EDITED),
        _emission("preview_path_original", PATH_ORIGINAL),
        _emission("preview_path_edited", PATH_EDITED),
    ]
    picks = np.linspace(0, len(frames) - 1, figures).round().astype(int)
    radius = 0.004 * leg
    try:
        groups = []
        for poses, curve in ((before, io.read_curve(settings.ghost)),
                             (after, io.read_curve(settings.curve))):
            track = (matrix @ poses[settings.fitted_bone])[:, :3, 3]
            path = curve.evaluate(np.linspace(0, 1, 400), 0)[0]
            figures_lines = [line for index in picks for line in
                             _skeleton_lines(ob, poses, index)]
            groups.append([path, track, *figures_lines])
        # the original beside the edited one, to its left
        original_right = np.vstack(groups[0])[:, 0].max()
        edited_left = np.vstack(groups[1])[:, 0].min()
        shift = np.array([edited_left - original_right - 0.6 * leg, 0.0, 0.0])
        groups[0] = [line + shift for line in groups[0]]
        styles = ((made_materials[0], made_materials[2]), (made_materials[1], made_materials[3]))
        for (path, track, *figures_lines), (material, path_material) in zip(groups, styles,
                                                                             strict=True):
            _polylines("path", [path], 2.5 * radius, path_material, collection)
            _polylines("track", [track], radius, material, collection)
            _polylines("figures", figures_lines, 1.5 * radius, material, collection)
        everything = [line for group in groups for line in group]
        points = np.vstack(everything)
        low, high = points.min(axis=0), points.max(axis=0)
        camera_data = bpy.data.cameras.new("preview_camera")
        camera_data.type = "ORTHO"
        width, height = resolution
        tilt = np.radians(35.0)  # from straight down, so the figures show their height
        depth = (high[1] - low[1]) * np.cos(tilt) + (high[2] - low[2]) * np.sin(tilt)
        extent = max(high[0] - low[0], depth * width / height)
        camera_data.ortho_scale = 1.1 * extent + 0.2 * leg
        distance = 2.0 * (extent + high[2] - low[2]) + 1.0
        camera_data.clip_end = 4.0 * distance
        camera = bpy.data.objects.new("preview_camera", camera_data)
        collection.objects.link(camera)
        center = (low + high) / 2
        camera.rotation_euler = (tilt, 0.0, 0.0)
        camera.location = (center[0], center[1] - distance * np.sin(tilt),
                           center[2] + distance * np.cos(tilt))
        _render(scene, camera, target, resolution)
    finally:
        for child in list(collection.objects):
            data = child.data
            bpy.data.objects.remove(child)
            if isinstance(data, bpy.types.Curve):
                bpy.data.curves.remove(data)
            elif isinstance(data, bpy.types.Camera):
                bpy.data.cameras.remove(data)
        bpy.data.collections.remove(collection)
        for material in made_materials:
            bpy.data.materials.remove(material)


def _render(scene, camera, target: Path, resolution) -> None:
    saved_camera = scene.camera
    render = scene.render
    saved = (render.engine, render.filepath, render.resolution_x, render.resolution_y,
             render.resolution_percentage, render.image_settings.file_format)
    world = scene.world or bpy.data.worlds.new("preview_world")
    made_world = scene.world is None
    scene.world = world
    world.use_nodes = True
    background = world.node_tree.nodes.get("Background")
    if background is not None:
        background.inputs["Color"].default_value = BACKGROUND
        background.inputs["Strength"].default_value = 1.0
    scene.camera = camera
    render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 8
    scene.cycles.use_denoising = False
    render.resolution_x, render.resolution_y = resolution
    render.resolution_percentage = 100
    render.image_settings.file_format = "PNG"
    scene.view_settings.view_transform = "Standard"
    temporary = target.with_name(f".{target.stem}.rendering.png")
    render.filepath = str(temporary.absolute())  # Blender needs a folder part to save
    try:
        bpy.ops.render.render(write_still=True)
        os.replace(temporary, target)
    finally:
        if temporary.exists():
            temporary.unlink()
        scene.camera = saved_camera
        (render.engine, render.filepath, render.resolution_x, render.resolution_y,
         render.resolution_percentage, render.image_settings.file_format) = saved
        if made_world:
            scene.world = None
            bpy.data.worlds.remove(world)
