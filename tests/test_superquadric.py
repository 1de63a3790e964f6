"""Superquadric flesh (tracker.superquadric) and the BodyModel's nodes and shape parameters."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.body_model import BodyModel
from tracker.kinematics import PROPORTION_NAMES
from tracker.skeleton import Proportions, skeleton
from tracker.superquadric import (
    NPARAM, PARAM_NAMES, Superquadric, angular_grid, bend, deform, ellipsoid_area, grid_shape, inside_outside,
    inside_outside_grad, signed_f, signed_f_grad, surface, surface_shape_jacobian, taper, undeform,
)


def random_part(rng: np.random.Generator, *, deformed: bool = True) -> Superquadric:
    a = rng.uniform(0.02, 0.15, 3)
    e = rng.uniform(0.4, 1.6, 2)
    if not deformed:
        return Superquadric(*a, *e)
    tx, ty = rng.uniform(-0.5, 0.5, 2)
    k = rng.uniform(-0.5, 0.5) / (max(a[0] * (1 + abs(tx)), a[1] * (1 + abs(ty))))
    return Superquadric(*a, *e, tx, ty, k, rng.uniform(-np.pi, np.pi))


PARTS = [random_part(np.random.default_rng(s)) for s in range(4)] + [random_part(np.random.default_rng(9), deformed=False)]


def grid(n=300):
    eta, omega, _ = angular_grid(*grid_shape(n))
    return eta, omega


def fd_gradient(fun, p, h=1e-6):
    return np.stack([(fun(p + h * e) - fun(p - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)


@pytest.mark.parametrize("sq", PARTS)
def test_surface_points_satisfy_f_equals_one_and_normals_are_the_gradient(sq):
    assert sq.invalid_reason() is None
    pts, nrm = surface(sq, *grid())
    np.testing.assert_allclose(inside_outside(sq, pts), 1.0, atol=1e-10)
    g = fd_gradient(lambda p: inside_outside(sq, p), pts)
    np.testing.assert_allclose(nrm, g / np.linalg.norm(g, axis=-1, keepdims=True), atol=1e-6)
    F, ga = inside_outside_grad(sq, pts)
    np.testing.assert_allclose(ga, g, rtol=1e-5, atol=1e-5 * np.abs(g).max())
    # Inside / outside along the normal.
    assert np.all(inside_outside(sq, pts - 1e-3 * nrm) < 1) and np.all(inside_outside(sq, pts + 1e-3 * nrm) > 1)


@pytest.mark.parametrize("sq", PARTS)
def test_shape_derivatives_match_finite_differences(sq):
    eta, omega = grid(120)
    jac = surface_shape_jacobian(sq, eta, omega)
    assert jac.shape == (len(eta), 3, NPARAM)
    x = sq.vector()
    for c, name in enumerate(PARAM_NAMES):
        h = 1e-6 * max(1.0, abs(x[c]))
        e = np.zeros(NPARAM)
        e[c] = h
        fd = (surface(Superquadric.from_vector(x + e), eta, omega)[0]
              - surface(Superquadric.from_vector(x - e), eta, omega)[0]) / (2 * h)
        np.testing.assert_allclose(jac[:, :, c], fd, atol=1e-8, err_msg=name)


def test_undeformed_exponent_one_is_the_ellipsoid():
    sq = Superquadric(0.05, 0.08, 0.2)
    pts, nrm = surface(sq, *grid())
    a = np.array([sq.a1, sq.a2, sq.a3])
    np.testing.assert_allclose(np.sum((pts / a) ** 2, axis=1), 1.0, atol=1e-12)
    expected = pts / a**2
    np.testing.assert_allclose(nrm, expected / np.linalg.norm(expected, axis=1, keepdims=True), atol=1e-12)
    # Scaled points: f is the relative radial distance.
    for lam in (0.5, 1.0, 1.7):
        np.testing.assert_allclose(signed_f(sq, lam * pts), lam - 1.0, atol=1e-12)


@pytest.mark.parametrize("sq", PARTS[:2])
def test_signed_f_sign_and_gradient(sq):
    pts, nrm = surface(sq, *grid(100))
    step = 0.1 * min(sq.a1, sq.a2, sq.a3)
    inner, outer = pts - step * nrm, pts + step * nrm
    assert np.all(signed_f(sq, inner) < 0) and np.all(signed_f(sq, outer) > 0)
    f, g = signed_f_grad(sq, outer)
    np.testing.assert_allclose(g, fd_gradient(lambda p: signed_f(sq, p), outer), atol=1e-6)


def test_taper_and_bend_identities():
    rng = np.random.default_rng(3)
    sq = Superquadric(0.04, 0.05, 0.2, 1.0, 1.0, 0.4, -0.3, 4.0, 0.7)
    p = rng.uniform(-0.05, 0.05, (200, 3))
    np.testing.assert_allclose(undeform(sq, deform(sq, p)), p, atol=1e-14)
    # Taper: identity at z = 0, cross-section scaled by (1 + k) at z = a3.
    flat = p * [1, 1, 0]
    np.testing.assert_allclose(taper(sq, flat), flat, atol=1e-15)
    top = flat + [0, 0, sq.a3]
    np.testing.assert_allclose(taper(sq, top)[:, :2], flat[:, :2] * [1 + sq.taper_x, 1 + sq.taper_y], atol=1e-15)
    # Bend: the z axis becomes an arc of radius 1/k about (cos a, sin a, 0)/k, keeping arc length.
    z = np.linspace(-0.2, 0.2, 41)
    axis = bend(sq, np.stack([0 * z, 0 * z, z], axis=1))
    centre = np.array([np.cos(sq.bend_angle), np.sin(sq.bend_angle), 0.0]) / sq.bend_curvature
    np.testing.assert_allclose(np.linalg.norm(axis - centre, axis=1), 1 / sq.bend_curvature, atol=1e-14)
    ends = (axis[[0, -1]] - centre) * sq.bend_curvature
    assert abs(np.arccos(ends[0] @ ends[1]) - 0.4 * sq.bend_curvature) < 1e-12
    # The bend is continuous at zero curvature (the small-angle series).
    tiny = Superquadric(0.04, 0.05, 0.2, 1.0, 1.0, 0.0, 0.0, 1e-9, 0.7)
    np.testing.assert_allclose(bend(tiny, p), p, atol=1e-10)


def test_grid_neighbours_and_shapes():
    for count in (8, 30, 100, 500):
        n_eta, n_omega = grid_shape(count)
        assert n_eta % 2 == 0 and n_omega % 4 == 0 and 0.5 * count <= n_eta * n_omega <= 2 * count
    eta, omega, nb = angular_grid(6, 12)
    for m in range(len(eta)):
        for k, back in ((0, 1), (1, 0), (2, 3), (3, 2)):
            if nb[m, k] >= 0:
                assert nb[nb[m, k], back] == m
    assert np.sum(nb[:, :2] < 0) == 2 * 12  # one missing neighbour per pole-row node
    assert abs(ellipsoid_area(1, 1, 1) - 4 * np.pi) < 0.01


def test_body_model_nodes_by_area_and_outward():
    model = BodyModel(skeleton("body34"), nodes_total=1000)
    assert 800 <= model.nnodes <= 1200
    counts = np.bincount(model.node_body)
    areas = np.array([ellipsoid_area(*row[:3]) for row in model.shape.values])
    big = areas > np.median(areas)
    share = counts / counts.sum()
    np.testing.assert_allclose(share[big], (areas / areas.sum())[big], rtol=0.35)
    centre = model.part_offset[model.node_body]
    assert np.all(np.sum((model.node_local - centre) * model.node_local_normal, axis=1) > 0)
    P = model.part_rotation[model.node_body]
    np.testing.assert_allclose(np.einsum("nij,nj->ni", P, model.node_part_local) + centre, model.node_local, atol=1e-15)
    for b in range(len(model.body_names)):
        sel = model.node_body == b
        np.testing.assert_allclose(inside_outside(model.shape.part(b), model.node_part_local[sel]), 1.0, atol=1e-12)


def deformed_shape_vector(model: BodyModel, rng: np.random.Generator) -> np.ndarray:
    x = model.param_vector()
    for key in model.shape_keys:
        i = model.param_names.index(f"{key}.taper_x")
        x[i: i + 2] = rng.uniform(-0.3, 0.3, 2)
        a_max = x[i - 5: i - 3].max()
        x[i + 2] = rng.uniform(-0.3, 0.3) / a_max
        x[i + 3] = rng.uniform(-np.pi, np.pi)
        x[i - 2: i] = rng.uniform(0.7, 1.3, 2)
    return x


def test_mirrored_parts_are_mirror_images():
    model = BodyModel(skeleton("body34"))
    x = deformed_shape_vector(model, np.random.default_rng(5))
    m = model.with_param_vector(x)
    np.testing.assert_allclose(m.param_vector(), x, atol=1e-15)
    mirror = np.array([1.0, -1.0, 1.0])
    for b, name in enumerate(m.body_names):
        if not name.startswith("l_"):
            continue
        r = m.body_names.index("r_" + name[2:])
        left, right = m.node_local[m.node_body == b], m.node_local[m.node_body == r]
        d = np.linalg.norm((left * mirror)[:, None, :] - right[None, :, :], axis=2)
        assert d.min(axis=1).max() < 1e-12, name


def test_node_parameter_jacobian_matches_finite_differences():
    spec = skeleton("body34")
    model = BodyModel(spec, Proportions(1.7, {"thigh": 1.05}), nodes_total=300)
    x = deformed_shape_vector(model, np.random.default_rng(6))
    model = model.with_param_vector(x)
    rng = np.random.default_rng(7)
    lo, hi = spec.bounds()
    q = rng.uniform(np.where(np.isfinite(lo), lo, -1), np.where(np.isfinite(hi), hi, 1))
    pose = model.forward(q)
    jac = model.node_param_jacobian(pose)
    assert jac.shape == (model.nnodes, 3, len(model.param_names))
    checked = list(range(len(PROPORTION_NAMES))) + [model.param_names.index(n) for n in (
        "upper_arm.a3", "thigh.e1", "forearm.taper_x", "shin.bend_curvature", "foot.bend_angle", "clavicle.taper_y",
        "torso.a2", "pelvis.bend_angle")]
    for c in checked:
        h = 1e-6
        e = np.zeros_like(x)
        e[c] = h
        plus = model.with_param_vector(x + e)
        minus = model.with_param_vector(x - e)
        fd = (plus.nodes_world(plus.forward(q))[0] - minus.nodes_world(minus.forward(q))[0]) / (2 * h)
        np.testing.assert_allclose(jac[:, :, c], fd, atol=1e-7, err_msg=model.param_names[c])
        assert np.abs(fd).max() > 1e-4, model.param_names[c]
