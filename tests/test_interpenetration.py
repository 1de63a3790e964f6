"""Interpenetration potentials: inside-outside kernel, pair selection, zero when apart, derivatives."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.body_model import BodyModel
from tracker.interpenetration import (H_CAP, H_FAR, InterpenetrationTerm, interpenetration_pairs, potential,
                                      signed_f_grad_point)
from tracker.optimizer import minimize
from tracker.skeleton import SKELETONS
from tracker.superquadric import Superquadric, signed_f, signed_f_grad

# arm8: the right hand pushed into the torso (found by sampling joint angles within the limits).
HAND_IN_TORSO = np.array([0.37, 0.15, 2.1, 1.28, 0.51, 2.45, -0.14, 0.26])


@pytest.fixture(scope="module")
def arm():
    model = BodyModel(SKELETONS["arm8"])
    return model, InterpenetrationTerm(model)


@pytest.mark.parametrize("sq", [
    Superquadric(0.05, 0.03, 0.12),
    Superquadric(0.05, 0.04, 0.12, 0.7, 1.3),
    Superquadric(0.05, 0.04, 0.12, 1.2, 0.8, 0.3, -0.2),
    Superquadric(0.05, 0.04, 0.12, 0.9, 1.1, 0.3, -0.2, 2.5, 0.7),
])
def test_point_kernel_matches_superquadric_module(sq):
    pts = np.random.default_rng(0).normal(size=(300, 3)) * 0.08
    f, g = signed_f_grad(sq, pts)
    out = np.array([signed_f_grad_point(sq.vector(), *p) for p in pts])
    ok = out[:, 4].astype(bool)
    assert ok.mean() > 0.95
    np.testing.assert_allclose(out[ok, 0], f[ok], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out[ok, 1:4], g[ok], rtol=1e-9, atol=1e-9)


def test_potential_derivatives_and_steep_growth():
    for h in (-4.0, -3.5, -2.0, -0.3, 0.4, 1.5, 3.0):
        P, P1, P2 = potential(h, 2.0)
        e = 1e-6
        assert P1 == pytest.approx((potential(h + e, 2.0)[0] - potential(h - e, 2.0)[0]) / (2 * e), rel=1e-6)
        assert P2 == pytest.approx((potential(h + e, 2.0)[1] - potential(h - e, 2.0)[1]) / (2 * e), rel=1e-5)
    assert potential(0.0, 2.0)[0] == 1.0
    assert potential(3.0, 2.0)[0] < 2e-4 < 50 < potential(-2.0, 2.0)[0]
    # Past the cap the continuation stays finite, convex and increasing with depth.
    deep = [potential(-H_CAP - t, 2.0) for t in (0.0, 1.0, 5.0)]
    assert deep[0][0] < deep[1][0] < deep[2][0] < 1e7 and all(d[2] > 0 for d in deep)


@pytest.mark.parametrize("name", ["body34", "body30", "arm8"])
def test_pairs_exclude_parent_child_and_adjacent(name):
    spec = SKELETONS[name]
    names = [b.name for b in spec.bodies]
    pairs = {frozenset((names[i], names[j])) for i, j in interpenetration_pairs(spec)}
    for b in spec.bodies:
        if b.parent:
            assert frozenset((b.name, b.parent)) not in pairs
    for a, b in spec.adjacent:
        assert frozenset((a, b)) not in pairs
    n = len(names)
    excluded = {frozenset((b.name, b.parent)) for b in spec.bodies if b.parent} | set(map(frozenset, spec.adjacent))
    assert len(pairs) == n * (n - 1) // 2 - len(excluded)


def test_rest_pose_is_nearly_free_and_raised_arm_exactly_zero(arm):
    body = BodyModel(SKELETONS["body34"])
    q = np.zeros(body.ndof)
    q[2] = 0.93
    assert InterpenetrationTerm(body).cost(q) < 1e-3       # arms hang 2-3 cm from the hips
    model, term = arm
    q = np.zeros(model.ndof)
    q[model.dof_names.index("r_shoulder_abd")] = 1.4
    f, g, H = term.evaluate(q)
    assert f == 0.0 and not g.any() and not H.any()


def _fd_grad(fun, x, h=1e-6):
    return np.array([(fun(x + h * e) - fun(x - h * e)) / (2 * h) for e in np.eye(x.size)])


@pytest.mark.parametrize("at_bound", [False, True])
def test_intersecting_parts_gradient_and_gauss_newton_hessian(arm, at_bound):
    model, term = arm
    q = HAND_IN_TORSO.copy()
    if at_bound:  # elbow on its upper limit: an active bound in the optimiser
        q[model.dof_names.index("r_elbow")] = model.upper[model.dof_names.index("r_elbow")]
    f, g, H = term.evaluate(q)
    assert f > 0 and term.depths(q)[:, 2].min() < 0
    np.testing.assert_allclose(g, _fd_grad(term.cost, q), rtol=1e-5, atol=1e-9)
    # Gauss-Newton Hessian: sum over couples of max(P'', 0) dh/dq dh/dq^T, dh/dq by finite differences.
    def depth_map(x):
        return {(int(a), int(n)): h for a, n, h in term.depths(x)}

    base = depth_map(q)
    eps = 1e-6
    plus = [depth_map(q + eps * e) for e in np.eye(q.size)]
    minus = [depth_map(q - eps * e) for e in np.eye(q.size)]
    H_ref = np.zeros_like(H)
    for key, h in base.items():
        if not all(key in p for p in plus + minus):
            continue  # a couple at the cutoff edge contributes < exp(-16)
        jh = np.array([(p[key] - m[key]) / (2 * eps) for p, m in zip(plus, minus)])
        H_ref += max(potential(h, term.power)[2], 0.0) * np.outer(jh, jh)
    H_ref *= term.weight / model.nnodes
    np.testing.assert_allclose(H, H_ref, rtol=1e-4, atol=1e-6 * np.abs(H).max())
    assert np.all(np.linalg.eigvalsh(H) > -1e-9 * np.abs(H).max())


def test_cost_decreases_along_negative_gradient_and_optimiser_pushes_parts_apart(arm):
    model, term = arm
    q = HAND_IN_TORSO
    f0, g, _ = term.evaluate(q)
    for t in (1e-4, 1e-3):
        step = t / np.abs(g).max()
        assert term.cost(q - step * g) < f0

    class Objective:
        dim, lower, upper = model.ndof, model.lower, model.upper
        cost, cost_grad_hess = staticmethod(term.cost), staticmethod(term.evaluate)

    res = minimize(Objective(), q, max_iter=100)
    assert res.cost < 1e-3 * f0
    assert term.depths(res.x)[:, 2].min() > 0   # no node of either part left inside the other
    assert np.all(res.x >= model.lower) and np.all(res.x <= model.upper)


def test_term_embeds_in_a_longer_vector(arm):
    model, _ = arm
    term = InterpenetrationTerm(model, dim=model.ndof + 5, offset=2)
    x = np.zeros(model.ndof + 5)
    x[2:2 + model.ndof] = HAND_IN_TORSO
    f, g, H = term.evaluate(x)
    f_ref, g_ref, H_ref = InterpenetrationTerm(model).evaluate(HAND_IN_TORSO)
    assert f == pytest.approx(f_ref)
    np.testing.assert_array_equal(g[2:2 + model.ndof], g_ref)
    assert not g[:2].any() and not g[2 + model.ndof:].any()
    np.testing.assert_array_equal(H[2:2 + model.ndof, 2:2 + model.ndof], H_ref)


@pytest.mark.parametrize("name", ["body34", "arm8"])
def test_culling_keeps_every_couple_within_the_cutoff(name):
    """The kernel's culling (balls per part pair and per node chunk, then per node the sphere, the
    box and the ellipsoid) against a brute-force sum over every (part, node) couple with the
    superquadric module: the same total on random poses within the joint limits."""
    model = BodyModel(SKELETONS[name])
    term = InterpenetrationTerm(model)
    rng = np.random.default_rng(3)
    lo = np.where(np.isfinite(model.lower), model.lower, -0.2)
    hi = np.where(np.isfinite(model.upper), model.upper, 0.2)
    couples = 0
    for _ in range(12):
        q = rng.uniform(lo, hi)
        pose = model.forward(q)
        nodes = model.nodes_world(pose)[0]
        R, c = term._frames(pose)
        total = 0.0
        for pair in term.pairs:
            for a, b in (pair, pair[::-1]):
                local = (nodes[model.node_body == b] - c[a]) @ R[a]
                h = signed_f(model.shape.part(a), local) * term._depth_scale[a]
                near = h[np.isfinite(h) & (h <= H_FAR)]
                couples += near.size
                total += sum(potential(v, term.power)[0] for v in near)
        assert term.cost(q) == pytest.approx(term.norm * total, rel=1e-9, abs=1e-14)
    assert couples > 100  # the poses do bring parts within each other's cutoff
