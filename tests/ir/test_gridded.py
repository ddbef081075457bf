"""Gridded fields from the language: stamp(...) lowered onto the grid runtime (seed 4.5-4.8)."""
import numpy as np
import pytest

import vdsl
from vdsl.ir.evaluate import interval
from vdsl.ir.node import topo_order

BOX = "bounds = aabb((-1, -1, -1), (1, 1, 1))"
RNG = np.random.default_rng(4)
INSIDE = RNG.uniform(-0.6, 0.6, size=(300, 3))     # well inside: no boundary taps


def prog(expr, **kw):
    opts = ", ".join(f"{k} = {v}" for k, v in kw.items())
    return vdsl.loads(f"scalar p = {expr}\nscalar g = stamp(p, grid = sparse(voxel = 0.05, block = 8), "
                      f"{BOX}{', ' + opts if opts else ''})\nvector dg = grad(g)\nmatrix hg = grad(grad(g))")


@pytest.mark.parametrize("interp,degree", [(1, 1), (2, 3), (3, 5)])
def test_interpolation_of_order_n_is_exact_on_degree_2n_minus_1(interp, degree):
    expr = "0.3 * x.x + 0.2 * x.y - 0.1 * x.z" if degree == 1 else \
        f"x.x^{degree} + 0.5 * x.y^{degree - 1} * x.z - x.z^2"
    pr = prog(expr, interp=interp)
    g, p = pr.field("g", backend="numpy"), pr.field("p", backend="numpy")
    assert np.allclose(g(INSIDE), p(INSIDE), atol=2e-5)   # float32 payload


@pytest.mark.parametrize("order", [1, 2, 4])
def test_fd_gradient_of_order_n_is_exact_on_degree_2n(order):
    deg = 2 * order
    pr = prog(f"x.x^{deg} + x.y * x.z", interp=min(order + 1, 4), fd_order=order)
    dg = pr.field("dg", backend="numpy")(INSIDE)
    x, y, z = INSIDE.T
    want = np.stack([deg * x ** (deg - 1), z, y], axis=1)
    assert np.allclose(dg, want, atol=5e-3)


def test_backends_read_the_same_grid_bit_for_bit():
    pr = prog("sin(3 * x.x) * cos(2 * x.y) + x.z")
    pts = RNG.uniform(-1.2, 1.2, size=(500, 3)).astype(np.float32).astype(np.float64)
    ref = pr.field("g", backend="numpy")
    for backend in ("c", "llvm"):
        f = pr.field("g", backend=backend)
        assert np.array_equal(f(pts).astype(np.float32), ref(pts).astype(np.float32))
        assert np.array_equal(f.grad(pts).astype(np.float32), ref.grad(pts).astype(np.float32))


def test_hessian_of_a_gridded_quadratic():
    pr = prog("x.x * x.y + 0.5 * x.z^2", interp=2, fd_order=2)
    h = pr.field("hg", backend="numpy")(INSIDE)
    want = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1.0]])
    assert np.allclose(h, want, atol=2e-2)


def test_interval_of_a_gridded_field_contains_its_values():
    pr = prog("sin(3 * x.x) * x.y")
    g = pr.field("g", backend="numpy")
    (root,) = g.ir.value
    (lo, hi), = interval([root], [[-2, -2, -2]], [[2, 2, 2]])
    v = g(RNG.uniform(-2, 2, size=(2000, 3)))
    assert lo[0] <= v.min() and v.max() <= hi[0]


def test_outside_its_bounds_a_gridded_field_is_the_background():
    g = prog("1 + 0 * x.x").field("g", backend="c")
    assert np.all(g(np.array([[3.0, 0, 0], [0, -5.0, 0]])) == 0)


def test_stamp_without_finite_bounds_asks_for_them():
    with pytest.raises(vdsl.VolError, match="bounds = aabb"):
        vdsl.loads("scalar g = stamp(x.x)").field("g", backend="numpy")


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_opencl_samples_the_grid_as_c_does(precision):
    """Grids reach OpenCL kernels as buffers and the same lookups (grid_lookup.h): the same
    float32 samples as C bit for bit, values, FD gradients and Hessians;
    and within the agreement bound of the reference's own grid reads."""
    pr = prog("sin(3 * x.x) * cos(2 * x.y) + x.z", interp=2, fd_order=2)
    pts = RNG.uniform(-1.2, 1.2, size=(301, 3)).astype(np.float32).astype(np.float64)
    assert any(n.op == "gridsample" for n in topo_order(list(pr.ir("g").value)))
    ref = pr.field("g", backend="numpy")
    for name in ("g", "dg", "hg"):
        got = pr.field(name, backend="opencl", precision=precision)(pts)
        want = pr.field(name, backend="c", precision=precision)(pts)
        assert np.array_equal(got.astype(np.float32), want.astype(np.float32)), name
    f = pr.field("g", backend="opencl", precision=precision)
    rtol = 2e-4 if precision == "float32" else 1e-11
    assert np.allclose(f(pts), ref(pts), rtol=0, atol=rtol * 4)
    assert np.allclose(f.grad(pts), ref.grad(pts), rtol=0, atol=rtol * 4 * 40)  # 1/voxel scale
    # outside the bounds: the background
    assert np.all(f(np.array([[3.0, 0, 0], [0, -5.0, 0]])) == ref(np.array([[3.0, 0, 0], [0, -5.0, 0]])))


def test_a_field_of_two_grids_gets_both_as_kernel_arguments():
    src = (f"scalar a = stamp(x.x * x.y, grid = dense(voxel = 0.1), {BOX})\n"
           f"scalar b = stamp(x.z, grid = sparse(voxel = 0.08, block = 4), {BOX}, interp = 3)\n"
           "scalar f = a * b + a")
    pr = vdsl.loads(src)
    plan = pr.field("f", backend="opencl")._compiled("value").plans["vdsl_f"]
    assert len(plan.grids) == 2 and plan.lanes == 0   # grid reads have no vector form
    pts = RNG.uniform(-1.1, 1.1, size=(200, 3))
    for which in ("__call__", "grad"):
        got = getattr(pr.field("f", backend="opencl"), which)(pts)
        want = getattr(pr.field("f", backend="c"), which)(pts)
        # the grid reads agree bit for bit; OpenCL C may contract a * b + a into an fma
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7, err_msg=which)


def test_stamping_a_small_sphere_into_a_huge_grid_costs_the_spheres_blocks():
    """4000³ voxels of bounds; interval bounds of the IR decide which blocks are evaluated.
    (Its wall time is measured by benchmarks/grid_bench.py, stamp_cost.)"""
    from vdsl.ir import gridref
    src = ("sdf b = sphere(radius = 0.05, center = (0.5, 0.1, -0.3))\n"
           "scalar g = stamp(ramp(b, 0, 0.01), grid = sparse(voxel = 0.002, block = 8),"
           " bounds = aabb((-4, -4, -4), (4, 4, 4)))")
    f = vdsl.loads(src).field("g", backend="c")
    assert f(np.array([[0.5, 0.1, -0.3]]))[0] == 1.0
    grid = gridref.grid(len(gridref._grids) - 1)
    assert grid.shape == (4000, 4000, 4000)
    # the ball spans 50 voxels: at most (100/8 + 2)^3 blocks of 8^3 can touch it
    assert 0 < grid.blocks_allocated <= (100 // 8 + 2) ** 3



def test_the_stamp_cache_keeps_the_templates_it_is_keyed_by_alive():
    """Stamp caches are keyed by the template nodes themselves, which the keys keep alive:
    nodes are hash-consed weakly, so a key holding a freed template's id could match a new,
    different node that got the same id, and hand it the old grid (test_hessian_of_a_gridded_
    quadratic failed so after another test's stamp, in whichever order the workers ran them)."""
    import gc
    import weakref
    from vdsl.ir.node import topo_order
    pr = prog("0.37 * x.x + 0.61 * x.y * x.z")
    pr.field("g", backend="numpy")(INSIDE[:4])
    refs = [weakref.ref(n) for n in topo_order(list(pr.ir("p").value)) if n.op not in ("var", "const")]
    del pr
    gc.collect()
    assert any(r() is not None for r in refs)
