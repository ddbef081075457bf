"""The transformation laws of table 1.1 hold as identities, for every kind (reference evaluator)."""
import math

import numpy as np
import pytest

import vdsl
from vdsl.lowering.library import rotation_matrix

BASES = {  # one field per kind; each law is checked against the base evaluated by hand
    "scalar": "scalar f = sin(2 * x.x) * cos(x.y) + x.z * x.z",
    "sdf": "sdf f = sphere(radius = 0.8, center = (0.3, -0.2, 0.1))",
    "vector": "vector f = (sin(x.y), x.x * x.z, cos(x.x + x.y))",
    "color": "color f = rgb(x.x * x.x, sin(x.z), 0.5)",
    "matrix": "matrix f = outer((sin(x.y), x.x, 1), (x.z, cos(x.x), x.y * x.x))",
}
FACTOR = {"scalar": 0, "color": 0, "sdf": 1, "vector": 1, "matrix": 2}  # power of t (table 1.1)
PTS = np.random.default_rng(3).uniform(-1.5, 1.5, size=(200, 3))


def ev(src, name, pts=PTS, grad=False):
    f = vdsl.loads(src).field(name, backend="numpy")
    return f.grad(pts) if grad else f(pts)


@pytest.mark.parametrize("kind", BASES)
def test_translate(kind):
    src = BASES[kind] + f"\n{kind} g = translate(f, (0.4, -1, 2))"
    d = np.array([0.4, -1, 2])
    assert np.allclose(ev(src, "g"), ev(src, "f", PTS - d), atol=1e-12)


@pytest.mark.parametrize("kind", BASES)
@pytest.mark.parametrize("t", [2.5, 0.5])
def test_uniform_scale(kind, t):
    c = np.array([0.2, 0.1, -0.3])
    src = BASES[kind] + f"\n{kind} g = scale(f, {t}, about = (0.2, 0.1, -0.3))"
    want = t ** FACTOR[kind] * ev(src, "f", (PTS - c) / t + c)
    assert np.allclose(ev(src, "g"), want, atol=1e-12)


@pytest.mark.parametrize("kind", BASES)
def test_rotate(kind):
    axis, angle = np.array([1.0, 2.0, -0.5]), math.radians(37)
    c = np.array([0.5, 0.0, 0.25])
    R = rotation_matrix(axis, angle)
    src = BASES[kind] + f"\n{kind} g = rotate(f, axis = (1, 2, -0.5), angle = 37 deg, about = (0.5, 0, 0.25))"
    base = ev(src, "f", (PTS - c) @ R + c)        # R^-1 (x - c) + c, row-vector form
    if kind == "vector":
        base = base @ R.T                          # R v
    if kind == "matrix":
        base = R @ base @ R.T                      # R m R^T
    assert np.allclose(ev(src, "g"), base, atol=1e-12)


def test_rotation_follows_the_right_hand_rule_not_eq_1_48():
    """+90° about +z takes +x to +y (CONTRACT.md); eq. 1.48 as printed takes it to -y."""
    R = rotation_matrix((0, 0, 1), math.pi / 2)
    assert np.allclose(R @ [1, 0, 0], [0, 1, 0])
    # eq. 1.48: I cos a + aa^T (1 - cos a) + sum_k tau_k a_k sin a, (tau_k)_ij = eps_ijk
    eps = np.zeros((3, 3, 3))
    for i, j, k in [(0, 1, 2), (1, 2, 0), (2, 0, 1)]:
        eps[i, j, k], eps[j, i, k] = 1, -1
    a = np.array([0, 0, 1.0])
    R148 = np.eye(3) * 0 + np.outer(a, a) + np.einsum("ijk,k->ij", eps, a)
    assert np.allclose(R148 @ [1, 0, 0], [0, -1, 0])
    src = "sdf b = sphere(radius = 0.3, center = (1, 0, 0))\nsdf r = rotate(b, axis = (0, 0, 1), angle = 90 deg)"
    vals = ev(src, "r", np.array([[0, 1, 0], [0, -1, 0.0]]))
    assert vals[0] == pytest.approx(0.3) and vals[1] < 0


def test_gradient_of_a_scaled_scalar_is_eq_1_19_not_the_vector_rule():
    """∇[f(x/t)] = (1/t)(∇f)(x/t) (eq. 1.19); the vector rule of table 1.1 would give t(∇f)(x/t).

    vdsl differentiates scale(f, t) by the chain rule, so eq. 1.19 holds; the vector rule is
    for vector fields that transform like positions (the CPT, eq. 10.4), shown next.
    """
    t = 2.0
    src = BASES["scalar"] + f"\nscalar g = scale(f, {t})\nvector gf = grad(f)\nvector sg = scale(gf, {t})"
    lhs = ev(src, "g", grad=True)
    assert np.allclose(lhs, ev(src, "gf", PTS / t) / t, atol=1e-12)
    assert np.allclose(ev(src, "sg"), t * ev(src, "gf", PTS / t), atol=1e-12)


def test_cpt_of_a_scaled_sdf_is_the_scaled_cpt():
    """eq. 10.4: X_cpt of t d(x/t) is t X_cpt(x/t), the vector rule of table 1.1."""
    t = 1.7
    src = ("sdf d = sphere(radius = 0.8, center = (0.3, 0, 0))\nsdf s = scale(d, 1.7)\n"
           "vector a = cpt(s)\nvector b = scale(cpt(d), 1.7)")
    assert np.allclose(ev(src, "a"), ev(src, "b"), atol=1e-12)


def test_non_uniform_scale_scales_vectors_per_axis():
    src = BASES["vector"] + "\nvector g = scale(f, (2, 3, 0.5))"
    t = np.array([2, 3, 0.5])
    assert np.allclose(ev(src, "g"), t * ev(src, "f", PTS / t), atol=1e-12)
