"""The curve the motion follows is the curve Blender draws: the core's NURBS (every
Endpoint / Bezier / Cyclic combination, rational, orders 2-5), Bezier and Poly splines,
open and cyclic, against Blender's own sampling of them (the evaluated mesh)."""

from __future__ import annotations

import importlib
import itertools

import bpy
import numpy as np
import pytest

IO = "bl_ext.mocap_dev.mocap_path.blender.io"


def sampled(curve_object) -> np.ndarray:
    """Blender's vertices (M, 3) of the curve: uniform in u, the last = the end when open."""
    evaluated = curve_object.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    flat = np.empty(3 * len(mesh.vertices))
    mesh.vertices.foreach_get("co", flat)
    evaluated.to_mesh_clear()
    return flat.reshape(-1, 3)


def compare(curve_object, cyclic: bool) -> float:
    curve = importlib.import_module(IO).read_curve(curve_object)
    blender = sampled(curve_object)
    u = np.linspace(0.0, 1.0, len(blender) + int(cyclic))[:len(blender)]
    return float(np.abs(curve.evaluate(u, 0)[0] - blender).max())


def new_spline(kind: str, resolution: int = 7):
    data = bpy.data.curves.new("c", "CURVE")
    data.dimensions = "3D"
    data.resolution_u = resolution
    curve_object = bpy.data.objects.new("c", data)
    bpy.context.scene.collection.objects.link(curve_object)
    return curve_object, data.splines.new(kind)


def test_nurbs_of_every_flag_is_sampled_as_blender_does(clean_scene):
    rng = np.random.default_rng(7)
    io = importlib.import_module(IO)
    checked = refused = 0
    for order, count, endpoint, bezier, cyclic in itertools.product(
            (2, 3, 4, 5), (4, 5, 6, 7, 8, 9), (False, True), (False, True), (False, True)):
        if count < order:
            continue
        curve_object, spline = new_spline("NURBS")
        spline.points.add(count - 1)
        points = rng.normal(size=(count, 3))
        weights = rng.uniform(0.5, 2.0, size=count)
        for point, co, weight in zip(spline.points, points, weights, strict=True):
            point.co = (*co, weight)
        spline.order_u, spline.use_endpoint_u = order, endpoint
        spline.use_bezier_u, spline.use_cyclic_u = bezier, cyclic
        try:
            error = compare(curve_object, cyclic)
        except io.MotionError as problem:  # Blender draws only the control polygon
            assert len(sampled(curve_object)) == count, problem
            refused += 1
        else:
            assert error < 2e-5, (order, count, endpoint, bezier, cyclic, error)
            checked += 1
        bpy.data.objects.remove(curve_object)
    assert checked == 160 and refused == 24  # of 184


@pytest.mark.parametrize("cyclic", [False, True])
@pytest.mark.parametrize("kind", ["BEZIER", "POLY"])
def test_bezier_and_poly_splines_are_sampled_as_blender_does(clean_scene, kind, cyclic):
    rng = np.random.default_rng(3)
    curve_object, spline = new_spline(kind, resolution=12)
    points = rng.normal(size=(6, 3))
    if kind == "BEZIER":
        spline.bezier_points.add(5)
        for point, co in zip(spline.bezier_points, points, strict=True):
            point.handle_left_type = point.handle_right_type = "FREE"
            point.co = co
            point.handle_left = co + rng.normal(size=3) * 0.3
            point.handle_right = co + rng.normal(size=3) * 0.3
    else:
        spline.points.add(5)
        for point, co in zip(spline.points, points, strict=True):
            point.co = (*co, 1.0)
    spline.use_cyclic_u = cyclic
    if kind == "POLY":  # Blender's mesh of a Poly is its points
        curve = importlib.import_module(IO).read_curve(curve_object)
        u = np.linspace(0.0, 1.0, 6 + int(cyclic))[:6]
        np.testing.assert_allclose(curve.evaluate(u, 0)[0], sampled(curve_object), atol=1e-6)
    else:
        assert compare(curve_object, cyclic) < 2e-6
