"""The explicitly SIMD OpenCL kernel (W points per work-item, vector types) against the scalar
one: chosen exactly when every operation has a vector spelling, and the same semantics,
special values included (fmin/fmax NaN rule, comparisons and select on NaN, infinities)."""
import numpy as np
import pytest

import vdsl
from vdsl.backends import compile_fields
from vdsl.codegen.emit import FieldIR, emit_source, entry_plans
from vdsl.ir import build as B
from vdsl.ir.node import X, Y, Z, make

cl = pytest.importorskip("pyopencl")


def _kernel_out(exe, name, pts, items, k):
    mf = cl.mem_flags
    d_in = cl.Buffer(exe.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pts)
    out = np.full((len(pts), k), 7.0, pts.dtype)  # poison: a slot left unwritten shows
    d_out = cl.Buffer(exe.ctx, mf.WRITE_ONLY | mf.COPY_HOST_PTR, hostbuf=out)
    cl.Kernel(exe.program, name)(exe.queue, (items,), None, d_in, d_out, np.int64(len(pts)))
    cl.enqueue_copy(exe.queue, out, d_out)
    exe.queue.finish()
    return out


def _both(fir, precision, pts):
    exe = compile_fields([fir], "opencl", precision)
    plan = exe.plans["vdsl_f"]
    assert plan.lanes == {"float32": 16, "float64": 8}[precision]
    pts = np.ascontiguousarray(pts, dtype=pts.dtype)
    simd = _kernel_out(exe, "vdsl_f_batch_simd", pts, -(-len(pts) // plan.lanes), plan.ncomp)
    scalar = _kernel_out(exe, "vdsl_f_batch", pts, len(pts), plan.ncomp)
    return simd, scalar


SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0, -3.0, 1e-30, 1e30]


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_special_values_equal_the_scalar_kernel_bit_for_bit(precision):
    # exactly rounded IEEE operations only, so both kernels must agree bit for bit
    comps = (B.min_(X, Y), B.max_(X, Y), B.min_(Y, X), B.max_(Y, X),
             make("gt", (X, Y)), make("ge", (X, Y)),
             make("select", (X, Y, Z)),                      # a NaN condition picks the first
             make("select", (make("gt", (X, Y)), Y, Z)),
             B.add(X, Y), B.sub(X, 1.5), B.mul(X, Y), B.div(Y, X), B.neg(X), B.abs_(X),
             B.sqrt(X), B.floor(Y), B.mul(B.add(X, Y), B.sub(Z, X)))
    fir = FieldIR("f", "vector", comps, None)
    rng = np.random.default_rng(3)
    dt = np.float32 if precision == "float32" else np.float64
    grid = np.array(np.meshgrid(SPECIAL, SPECIAL, [np.nan, 0.25]), dtype=dt).reshape(3, -1).T
    pts = np.concatenate([grid, rng.normal(size=(37, 3)).astype(dt)])   # n % W != 0: the tail runs
    simd, scalar = _both(fir, precision, pts)
    same = (simd.view(np.uint32 if dt == np.float32 else np.uint64)
            == scalar.view(np.uint32 if dt == np.float32 else np.uint64)) | (np.isnan(simd) & np.isnan(scalar))
    bad = np.argwhere(~same)
    assert len(bad) == 0, [(pts[i].tolist(), j, simd[i, j], scalar[i, j]) for i, j in bad[:5]]
    # and the NaN rule itself (C's fmin/fmax): a NaN argument yields the other one
    row = np.where(np.isnan(pts[:, 0]) & (pts[:, 1] == 2.0))[0][0]
    assert simd[row, 0] == 2.0 and simd[row, 1] == 2.0


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_transcendentals_agree_with_the_scalar_kernel(precision):
    comps = (B.sin(X), B.cos(Y), B.exp(B.mul(0.5, Z)), B.log(B.add(2.0, X)), B.tan(B.mul(0.3, Y)),
             B.pow_(B.add(1.5, X), B.mul(0.5, Y)))
    fir = FieldIR("f", "vector", comps, None)
    dt = np.float32 if precision == "float32" else np.float64
    pts = np.random.default_rng(5).uniform(-1.2, 1.2, size=(1000, 3)).astype(dt)
    simd, scalar = _both(fir, precision, pts)
    tol = 4 * np.finfo(dt).eps
    np.testing.assert_allclose(simd, scalar, rtol=tol, atol=tol)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_the_lattice_hash_equals_the_scalar_kernel_and_the_reference(precision):
    """hashgrad's vector form (integer lanes) gives the scalar form's gradients bit for bit."""
    comps = tuple(make("hashgrad", (B.floor(B.mul(3.0, X)), B.floor(B.mul(3.0, Y)), B.floor(B.mul(3.0, Z))),
                       (seed, k)) for seed in (0, 7) for k in range(3))
    fir = FieldIR("f", "vector", comps, None)
    dt = np.float32 if precision == "float32" else np.float64
    pts = np.random.default_rng(2).uniform(-40, 40, size=(4099, 3)).astype(dt)
    simd, scalar = _both(fir, precision, pts)
    assert np.array_equal(simd, scalar)
    want = compile_fields([fir], "numpy").run("vdsl_f", pts.astype(np.float64))
    assert np.array_equal(simd, want)
    assert set(np.unique(simd)) == {-1.0, 0.0, 1.0}


def test_an_op_without_a_vector_form_keeps_the_scalar_kernel(monkeypatch):
    import dataclasses

    from vdsl.ir.primitives import PRIMITIVES
    fir = FieldIR("f", "scalar", (B.add(B.sin(X), B.mul(Y, Z)),), None)
    assert entry_plans([fir], "opencl")["vdsl_f"].lanes == 16
    assert entry_plans([fir], "opencl", "float64")["vdsl_f"].lanes == 8
    assert entry_plans([fir], "c")["vdsl_f"].lanes == 0
    assert "vdsl_f_batch_simd" in emit_source([fir], "opencl")
    monkeypatch.setitem(PRIMITIVES, "sin", dataclasses.replace(PRIMITIVES["sin"], cvec=None))
    assert entry_plans([fir], "opencl")["vdsl_f"].lanes == 0
    src = emit_source([fir], "opencl")
    assert "_batch_simd" not in src and "vdsl_vreal" not in src
    pts = np.random.default_rng(1).uniform(-2, 2, size=(100, 3))
    got = compile_fields([fir], "opencl", "float64").run("vdsl_f", pts)
    want = compile_fields([fir], "numpy").run("vdsl_f", pts)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n", [1, 15, 16, 17, 33, 250])
def test_every_point_count_is_evaluated(n):
    """Whole vectors and the scalar tail both write their points (and nothing else)."""
    prog = vdsl.loads("vector f = (sin(x.x) * x.y, x.z + 1, max(x.x, x.y))")
    pts = np.random.default_rng(n).uniform(-1, 1, size=(n, 3))
    got = prog.field("f", "opencl")(pts)
    want = prog.field("f", "numpy")(pts)
    assert got.shape == (n, 3)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_the_device_policy_can_be_overridden(monkeypatch):
    """VDSL_OPENCL_SIMD=0 runs the scalar kernel (the default on GPUs), =1 the SIMD one."""
    fir = FieldIR("f", "scalar", (B.mul(B.sin(X), B.max_(Y, Z)),), None)
    pts = np.random.default_rng(4).uniform(-1, 1, size=(77, 3))
    outs = {}
    for flag in ("0", "1"):
        monkeypatch.setenv("VDSL_OPENCL_SIMD", flag)
        exe = compile_fields([fir], "opencl", "float64")
        assert exe.plans["vdsl_f"].lanes == (8 if flag == "1" else 0)
        outs[flag] = exe.run("vdsl_f", pts)
    np.testing.assert_allclose(outs["0"], outs["1"], rtol=1e-14, atol=1e-15)
