"""A top-view picture of a retargeted clip, rendered headless with Cycles on the CPU.

Like the figures of Gleicher's paper, seen straight down: the source (blue) and the result
(orange) overlaid, each with its path, root track and the character as a stick figure at
a few evenly spaced frames, numbered. Where a foot is planted (the binding's contacts) a
footprint is drawn from ankle to toe at the contact's first frame, and the ankle's track
through the contact beside it: a foot that slides leaves a trail. A legend names the
colours and a scale bar gives metres. Only the motion bone and the bones below it are
drawn: a static root above it (Bandai's ``joint_Root`` at the origin) does not walk.
Cycles needs no GPU or EGL.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from . import io

SOURCE = (0.2, 0.4, 0.8, 1.0)
RESULT = (0.95, 0.45, 0.1, 1.0)
SOURCE_PATH = (0.55, 0.65, 0.85, 1.0)
RESULT_PATH = (0.85, 0.25, 0.1, 1.0)
SOURCE_FEET = (0.05, 0.15, 0.45, 1.0)
RESULT_FEET = (0.55, 0.15, 0.0, 1.0)
INK = (0.08, 0.08, 0.08, 1.0)
BACKGROUND = (0.97, 0.97, 0.95, 1.0)
NICE_LENGTHS = (0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 2.5, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0)
# drawing order, bottom to top (a camera straight down sees the highest first)
LAYERS = {"path": 0.0, "track": 1.0, "feet": 2.0, "figures": 3.0, "text": 4.0}


@dataclass
class Drawing:
    """What ``draw`` made: objects by role (``legend``, ``scale_bar``, ``frame_labels``,
    ``footprints``, ``figures`` ...), the bones the figures are made of, the camera."""

    collection: bpy.types.Collection
    camera: bpy.types.Object
    objects: dict[str, list[bpy.types.Object]] = field(default_factory=dict)
    figure_bones: list[str] = field(default_factory=list)
    materials: list[bpy.types.Material] = field(default_factory=list)

    def add(self, role: str, ob: bpy.types.Object) -> bpy.types.Object:
        self.objects.setdefault(role, []).append(ob)
        return ob

    def remove(self) -> None:
        """Delete every object, its data, the materials and the collection."""
        for child in list(self.collection.objects):
            data = child.data
            bpy.data.objects.remove(child)
            if isinstance(data, bpy.types.Curve):
                bpy.data.curves.remove(data)
            elif isinstance(data, bpy.types.Camera):
                bpy.data.cameras.remove(data)
        bpy.data.collections.remove(self.collection)
        for material in self.materials:
            bpy.data.materials.remove(material)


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


def _text(name: str, body: str, location, size: float, material, collection):
    data = bpy.data.curves.new(name, "FONT")
    data.body = body
    data.size = size
    data.materials.append(material)
    ob = bpy.data.objects.new(name, data)
    ob.location = location
    collection.objects.link(ob)
    return ob


def moving_bones(ob, motion_bone: str) -> list[str]:
    """The motion bone and every bone below it: the part of the skeleton that walks."""
    top = ob.data.bones[motion_bone]
    return [top.name, *(bone.name for bone in top.children_recursive)]


def _skeleton_lines(ob, poses: dict[str, np.ndarray], frame_index: int,
                    bones: list[str]) -> list[np.ndarray]:
    matrix = np.array(ob.matrix_world)
    lines = []
    for name in bones:
        bone = ob.data.bones[name]
        pose = matrix @ poses[name][frame_index]
        head = pose[:3, 3]
        tail = (pose @ np.array([0.0, bone.length, 0.0, 1.0]))[:3]
        if np.linalg.norm(tail - head) > 1e-6:
            lines.append(np.vstack((head, tail)))
    return lines


def _feet(ob, bag) -> list[tuple[str, str | None, list[tuple[int, int]]]]:
    """Per leg: its ankle bone, toe bone (or None) and contact intervals (key frame
    indices); none for a skeleton without legs."""
    from . import report

    try:
        frames, skeleton, _world, legs = report.bound_legs(ob, bag)
    except ValueError:  # no legs: nothing planted to show
        return []
    result = []
    for leg in legs:
        ankle = skeleton.names[leg.ankle]
        toe = None if leg.toe is None else skeleton.names[leg.toe]
        result.append((ankle, toe, report.contact_intervals(ob.mocap_path, ankle, frames)))
    return result


def _footprints(ob, poses, feet) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Footprints (ankle to toe at each contact's first frame) and the ankle's trail
    through each contact, in world space."""
    matrix = np.array(ob.matrix_world)
    prints, trails = [], []
    for ankle_name, toe_name, intervals in feet:
        ankle = (matrix @ poses[ankle_name])[:, :3, 3]
        toe = None if toe_name is None else (matrix @ poses[toe_name])[:, :3, 3]
        for first, last in intervals:
            if last < first:
                continue
            end = toe[first] if toe is not None else ankle[first] + [1e-3, 0.0, 0.0]
            prints.append(np.vstack((ankle[first], end)))
            if last > first:
                trails.append(ankle[first:last + 1])
    return prints, trails


def _sides(track: np.ndarray, picks: np.ndarray, size: float) -> np.ndarray:
    """Unit vectors (P, 2) square to the root's travel around the picked frames (over a
    30th of the clip each way), turning left and right in turn: labels beside the track,
    not on it. +x where the root travels less than 5% of ``size`` there (standing)."""
    reach = max(2, len(track) // 30)
    ahead = (track[np.minimum(picks + reach, len(track) - 1)]
             - track[np.maximum(picks - reach, 0)])
    normal = np.column_stack((-ahead[:, 1], ahead[:, 0]))
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(length > 0.05 * size, normal / np.maximum(length, 1e-12), [1.0, 0.0])
    return normal * np.where(np.arange(len(picks)) % 2 == 0, 1.0, -1.0)[:, None]


def _nice_length(span: float) -> float:
    """The longest of ``NICE_LENGTHS`` (m) at most a quarter of ``span``."""
    fitting = [length for length in NICE_LENGTHS if length <= 0.25 * span]
    return fitting[-1] if fitting else NICE_LENGTHS[0]


def draw(scene, ob, source_bag, output_bag, figures: int = 6, resolution=(1280, 800)) -> Drawing:
    """Build the picture's objects and a camera straight down (``Drawing.remove`` deletes
    them). Lengths in scene units (metres from the batch)."""
    settings = ob.mocap_path
    frames = io.bone_key_frames(source_bag, settings.fitted_bone)
    bones = moving_bones(ob, settings.fitted_bone)
    feet = _feet(ob, source_bag)
    wanted = {*bones, *(name for a, t, _ in feet for name in (a, t) if name)}
    matrix = np.array(ob.matrix_world)
    size = max(ob.dimensions) or 1.0
    picks = np.linspace(0, len(frames) - 1, figures).round().astype(int)
    groups = []
    for bag, curve in ((source_bag, io.read_curve(settings.ghost)),
                       (output_bag, io.read_curve(settings.curve))):
        poses = io.all_pose_matrices(ob, bag, frames)
        poses = {name: value for name, value in poses.items() if name in wanted}
        prints, trails = _footprints(ob, poses, feet)
        groups.append({
            "path": [curve.evaluate(np.linspace(0, 1, 400), 0)[0]],
            "track": [(matrix @ poses[settings.fitted_bone])[:, :3, 3]],
            "figures": [line for index in picks for line in _skeleton_lines(ob, poses, index,
                                                                                bones)],
            "footprints": prints, "trails": trails,
            "roots": (matrix @ poses[settings.fitted_bone][picks])[:, :3, 3],
            "sides": _sides((matrix @ poses[settings.fitted_bone])[:, :2, 3], picks, size),
        })
    points = np.vstack([line for group in groups for role in ("path", "track", "figures")
                        for line in group[role]])[:, :2]
    # room for the frame numbers beside the figures (0.3 size out, plus the text)
    low, high = points.min(axis=0) - 0.45 * size, points.max(axis=0) + 0.45 * size
    width, height = resolution
    aspect = width / height
    span = max(high[0] - low[0], (high[1] - low[1]) * aspect, size)
    text = 0.022 * span  # text height
    lift = 0.05 * span  # z between layers: the camera looks straight down
    radius = 0.0012 * span

    collection = bpy.data.collections.new("MocapPathPreview")
    scene.collection.children.link(collection)
    ink = _emission("preview_ink", INK)
    camera_data = bpy.data.cameras.new("preview_camera")
    camera = bpy.data.objects.new("preview_camera", camera_data)
    collection.objects.link(camera)
    drawing = Drawing(collection, camera, figure_bones=bones, materials=[ink])
    try:
        styles = ((SOURCE, SOURCE_PATH, SOURCE_FEET), (RESULT, RESULT_PATH, RESULT_FEET))
        for number, (group, colours) in enumerate(zip(groups, styles, strict=True)):
            body, path_colour, feet_colour = (_emission(f"preview_{number}_{i}", colour)
                                              for i, colour in enumerate(colours))
            drawing.materials += [body, path_colour, feet_colour]

            def flat(lines, layer, number=number):
                z = (LAYERS[layer] + 0.5 * number) * lift
                return [np.column_stack((line[:, :2], np.full(len(line), z))) for line in lines]

            drawing.add("path", _polylines("path", flat(group["path"], "path"), 2.5 * radius,
                                           path_colour, collection))
            drawing.add("track", _polylines("track", flat(group["track"], "track"), radius,
                                            body, collection))
            if group["footprints"]:
                drawing.add("footprints", _polylines(
                    "footprints", flat(group["footprints"], "feet"), 0.035 * size,
                    feet_colour, collection))
            if group["trails"]:
                drawing.add("trails", _polylines("trails", flat(group["trails"], "feet"),
                                                 radius, feet_colour, collection))
            drawing.add("figures", _polylines("figures", flat(group["figures"], "figures"),
                                              2.0 * radius, body, collection))
        _frame_labels(drawing, groups, frames[picks], text, size, lift)
        left = low[0]
        legend_rows = (
            (SOURCE, "source: path (pale), root track and figures, footprints (dark)"),
            (RESULT, "result: the same on the edited path"),
            (INK, "numbers: frames; a footprint's thin trail: its ankle's slide while planted"),
        )
        top = high[1] + 1.5 * text + len(legend_rows) * 1.7 * text
        for row, (colour, label) in enumerate(legend_rows):
            y = top - row * 1.7 * text
            material = _emission(f"preview_legend_{row}", colour)
            drawing.materials.append(material)
            z = LAYERS["text"] * lift
            sample = np.array([[left, y + 0.35 * text, z], [left + 2.5 * text, y + 0.35 * text, z]])
            drawing.add("legend", _polylines("legend_sample", [sample], 2.0 * radius, material,
                                             collection))
            drawing.add("legend", _text("legend", label, (left + 3.2 * text, y, z), text, ink,
                                        collection))
        bar = _nice_length(span)
        y, z = low[1] - 2.5 * text, LAYERS["text"] * lift
        ticks = [np.array([[x, y - 0.4 * text, z], [x, y + 0.4 * text, z]])
                 for x in (left, left + bar)]
        drawing.add("scale_bar", _polylines(
            "scale_bar", [np.array([[left, y, z], [left + bar, y, z]]), *ticks], 1.5 * radius,
            ink, collection))
        label = f"{bar:g} m"
        drawing.add("scale_bar", _text("scale_label", label,
                                       (left + bar + 0.6 * text, y - 0.35 * text, z), text,
                                       ink, collection))
        # frame everything: the legend's longest line is about 0.55 text heights a letter
        longest = max(len(label) for _, label in legend_rows)
        right = max(high[0], left + (3.2 + 0.6 * longest) * text)
        box_low = np.array([low[0], y - text])
        box_high = np.array([right, top + 1.2 * text])
        camera_data.type = "ORTHO"
        camera_data.ortho_scale = 1.06 * max(box_high[0] - box_low[0],
                                             (box_high[1] - box_low[1]) * aspect)
        camera_data.clip_start = 0.01 * lift
        camera_data.clip_end = 20.0 * lift
        center = (box_low + box_high) / 2
        camera.rotation_euler = (0.0, 0.0, 0.0)  # straight down
        camera.location = (center[0], center[1], 10.0 * lift)
    except BaseException:
        drawing.remove()
        raise
    return drawing


def _frame_labels(drawing: Drawing, groups, numbers, text: float, size: float, lift: float):
    """The frame number beside each figure: once, in ink, where source and result stand
    together; in each one's colour where they are apart."""
    collection = drawing.collection
    z = LAYERS["text"] * lift
    source_ink, result_ink = (_emission(f"preview_label_{i}", colour)
                              for i, colour in enumerate((SOURCE_FEET, RESULT_FEET)))
    ink = drawing.materials[0]
    drawing.materials += [source_ink, result_ink]
    for index, (frame, source, result) in enumerate(zip(numbers, groups[0]["roots"],
                                                         groups[1]["roots"])):
        label = f"{int(round(frame))}"
        if np.linalg.norm(source[:2] - result[:2]) < 0.3 * size:
            places = ((source[:2], groups[0]["sides"][index], ink),)
        else:
            places = ((source[:2], groups[0]["sides"][index], source_ink),
                      (result[:2], groups[1]["sides"][index], result_ink))
        for root, side, material in places:
            x, y = root + 0.3 * size * side
            ob = _text("frame_label", label, (x, y, z), text, material, collection)
            ob.data.align_x = "LEFT" if side[0] >= -0.3 else "RIGHT"
            ob.data.align_y = "CENTER"
            drawing.add("frame_labels", ob)


def render_preview(target: Path, scene, ob, source_bag, output_bag, figures: int = 6,
                   resolution=(1280, 800)) -> None:
    """Render the picture to ``target`` (PNG), written atomically; the scene is restored."""
    if not target.parent.is_dir():
        raise FileNotFoundError(f"{target.parent}: output folder does not exist")
    drawing = draw(scene, ob, source_bag, output_bag, figures, resolution)
    try:
        _render(scene, drawing.camera, target, resolution)
    finally:
        drawing.remove()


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
