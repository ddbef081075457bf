"""The LLVM backend's explicit vector batch entry (codegen/llvm.py) against its scalar point
function.

`<fn>_batch` spells every operation over <W x real> through the primitive table's llvm slot
(splat constants, vector intrinsics, libm and the LANEWISE operations lane by lane), runs the
last partial group through a zero-padded buffer, and with a guard (ir/guards.py) runs the
unguarded body for groups inside its cube and the exact point function per lane otherwise.
The point function `<fn>` is the same table's scalar IR, so every one of those choices must
give the point function's bits: on NaN, +-inf, +-0 (min/max ties included), subnormals,
random values, and every point count. Exactly rounded operations are also checked against
NumPy bit for bit, so a contraction or reassociation shared by both forms shows too.
"""
import ctypes

import numpy as np
import pytest

import vdsl
from vdsl.backends.llvm_jit import LLVMLibrary
from vdsl.codegen.emit import FieldIR
from vdsl.codegen.llvm import host_lanes
from vdsl.ir import build as B
from vdsl.ir.node import X, Y, Z, make

from vdsl.codegen.ssa import linearise

from tests.codegen.test_simd_c import DT, GRIDDED, OPS, op_field, same_bits, special_points

CT = {"float32": ctypes.c_float, "float64": ctypes.c_double}
ORDERED = ("min_ordered", "max_ordered")    # b is never NaN where they are used (ir/guards.py)
MINMAX = frozenset({"min", "max", *ORDERED})


def assert_bitwise(got, want, pts, precision, what, comps=()):
    """Equal bits (or both NaN). Where `comps` use min/max, +0 and -0 also count as equal: of
    the two, minnum/maxnum may return either, and LLVM commutes them as it likes."""
    same = same_bits(got, want, precision)
    if any(i.op in MINMAX for i in linearise(list(comps)).instrs):
        same |= (got == 0) & (want == 0)
    bad = np.argwhere(~same)
    assert len(bad) == 0, (what, [(pts[i].tolist(), j, got[i, j], want[i, j]) for i, j in bad[:5]])


def point_values(lib: LLVMLibrary, fn: str, pts: np.ndarray, k: int) -> np.ndarray:
    """The scalar point function <fn>(x, y, z, out) on each point."""
    ct = CT[lib.precision]
    f = ctypes.CFUNCTYPE(None, ct, ct, ct, ctypes.POINTER(ct))(lib.engine.get_function_address(fn))
    out = np.empty((len(pts), k), pts.dtype)
    buf = (ct * k)()
    for i, (x, y, z) in enumerate(pts.tolist()):
        f(x, y, z, buf)
        out[i] = buf[:]
    return out


def batch_raw(lib: LLVMLibrary, fn: str, pts: np.ndarray, k: int) -> np.ndarray:
    """<fn>_batch on exactly len(pts) points, into a poisoned buffer two rows longer."""
    ct = CT[lib.precision]
    out = np.full((len(pts) + 2, k), 7.0, pts.dtype)
    lib.fns[fn](pts.ctypes.data_as(ctypes.POINTER(ct)), out.ctypes.data_as(ctypes.POINTER(ct)), len(pts))
    return out


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("op", [op for op in OPS if op not in GRIDDED])
def test_vector_batch_equals_the_point_function_bit_for_bit(op, precision):
    fir = op_field(op)
    lib = LLVMLibrary([fir], precision, export_all=True, guard=None)
    assert f"<{lib.lanes} x" in lib.ir_text            # the batch really is vector IR
    pts = special_points(DT[precision])
    if op in ORDERED:
        pts = np.ascontiguousarray(pts[~np.isnan(pts).any(axis=1)])
    k = len(fir.value)
    assert_bitwise(lib.run("vdsl_f", pts), point_values(lib, "vdsl_f", pts, k), pts, precision, op, fir.value)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_every_point_count_gives_the_same_bits_and_writes_only_its_points(precision):
    """n = 0 .. 40: every tail of every lane width up to 16, and whole groups."""
    fir = FieldIR("f", "vector", (B.sqrt(B.add(B.mul(X, X), B.mul(Y, Y))), B.min_(X, Z),
                                  make("select", (make("gt", (X, Y)), make("tanh", (Z,)), B.div(Y, X)))), None)
    lib = LLVMLibrary([fir], precision, export_all=True, guard=None)
    allpts = special_points(DT[precision])
    want = point_values(lib, "vdsl_f", allpts, 3)
    whole = lib.run("vdsl_f", allpts)
    assert_bitwise(whole, want, allpts, precision, "whole", fir.value)
    for n in range(41):
        pts = np.ascontiguousarray(allpts[len(allpts) - n:] if n else allpts[:0])
        got = batch_raw(lib, "vdsl_f", pts, 3)
        assert np.all(got[n:] == 7.0), n          # nothing written past the last point
        assert_bitwise(got[:n], want[len(want) - n:] if n else want[:0], pts, precision, n, fir.value)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_exactly_rounded_operations_equal_numpy(precision):
    dt = DT[precision]
    fir = FieldIR("f", "vector", (B.add(B.mul(X, Y), Z), B.sub(B.mul(X, X), B.mul(Y, Z)),
                                  B.div(B.add(X, B.mul(Y, Z)), B.sub(Z, 0.1))), None)
    pts = special_points(dt)
    x, y, z = pts.T
    with np.errstate(all="ignore"):
        want = np.stack([x * y + z, x * x - y * z, (x + y * z) / (z - dt(0.1))], axis=1)
    lib = LLVMLibrary([fir], precision, guard=None)
    assert_bitwise(lib.run("vdsl_f", pts), want, pts, precision, "numpy")


def test_gridded_fields_and_noise_equal_the_point_function():
    """The LANEWISE operations (grid reads, the lattice hash) lane by lane through their slot."""
    prog = vdsl.loads("scalar p = sin(3 * x.x) * cos(2 * x.y) + x.z\n"
                      "scalar g = stamp(p, grid = sparse(voxel = 0.05, block = 8), "
                      "bounds = aabb((-1, -1, -1), (1, 1, 1)))\n"
                      "scalar n = fractal(perlin(seed = 3), octaves = 2)")
    pts = np.concatenate([np.random.default_rng(3).uniform(-1.3, 1.3, (301, 3)),
                          [[np.nan, 0, 0], [np.inf, 0, 0], [0.0, -0.0, 0.0]]]).astype(np.float32)
    for name in ("g", "n"):
        fir = prog.ir(name)
        lib = LLVMLibrary([fir], "float32", export_all=True, guard=None)
        for fn, comps in ((f"vdsl_{name}", fir.value), (f"vdsl_{name}_grad", fir.grad)):
            assert_bitwise(lib.run(fn, pts), point_values(lib, fn, pts, len(comps)), pts, "float32", fn, comps)


def test_a_guards_fast_body_runs_exactly_for_groups_inside_its_cube():
    """A stand-in guard whose 'fast' body is the field + 1 (valid |x|, |y|, |z| <= 2): a group
    of W points all inside gets f + 1, a group with a lane outside or NaN gets f on every lane
    (the point function per lane), and the padded last group is judged by its real points."""
    fir = FieldIR("f", "scalar", (B.add(B.mul(X, Y), Z),), None)

    def guard(roots):
        return [B.add(r, 1.0) for r in roots], 2.0
    lib = LLVMLibrary([fir], "float64", guard=guard)
    W = lib.lanes
    rng = np.random.default_rng(5)
    groups = [rng.uniform(-2, 2, (W, 3)) for _ in range(4)]
    groups[1][W // 2, 1] = 2.5                 # one lane outside
    groups[2][0, 2] = np.nan                   # one NaN lane
    groups[3][W - 1, 0] = -2.0                 # on the boundary: inside
    tail = rng.uniform(-2, 2, (W // 2 + 1, 3))
    pts = np.concatenate(groups + [tail])
    x, y, z = pts.T
    f = x * y + z
    inside = np.repeat([True, False, False, True], W).tolist() + [True] * len(tail)
    want = np.where(inside, f + 1.0, f)
    got = batch_raw(lib, "vdsl_f", pts, 1)      # one call: groups start at point 0
    assert np.all(got[len(pts):] == 7.0)
    assert np.array_equal(got[:len(pts), 0], want, equal_nan=True)


@pytest.mark.parametrize("x86", [True, False])
def test_the_real_guard_gives_the_exact_fields_bits(x86, monkeypatch):
    """min/max chains that ir/guards.py unguards: the fast vector body (the bare minps/maxps:
    x86's intrinsic, or the generic compare-and-select elsewhere) equals the exact field bit for
    bit (but the sign of a +-0 tie), NaN/inf points included, inside the cube and outside it."""
    import vdsl.backends.llvm_jit as J
    from vdsl.codegen.llvm import host_x86
    if x86 and not host_x86():
        pytest.skip("x86's intrinsics need an x86 host")
    monkeypatch.setattr(J, "host_x86", lambda: x86)
    v = B.sub(B.mul(X, X), 0.25)
    for j in range(12):
        c = B.add(B.mul(Y, float(j) / 7.0), B.mul(Z, 0.5 - j / 11.0))
        v = B.min_(v, c) if j % 2 else B.max_(B.neg(c), v)
        v = B.min_(B.mul(Y, 0.0), v) if j == 5 else v      # -0/+0 ties with y = 0
    fir = FieldIR("f", "scalar", (v,), None)
    for precision in ("float32", "float64"):
        fast = LLVMLibrary([fir], precision)
        exact = LLVMLibrary([fir], precision, export_all=True, guard=None)
        # every min/max unguarded, in the spelling asked for
        assert f"minnum.v{fast.lanes}" not in fast.ir_text and f"maxnum.v{fast.lanes}" not in fast.ir_text
        assert ("llvm.x86." in fast.ir_text) == x86
        assert (f"fcmp olt <{fast.lanes} x" in fast.ir_text) != x86
        pts = special_points(DT[precision])
        pts = np.ascontiguousarray(np.concatenate([pts, pts[:, ::-1] * 0.5]))
        a = batch_raw(fast, "vdsl_f", pts, 1)[:len(pts)]    # before the exact fallback is loaded
        assert_bitwise(a, exact.run("vdsl_f", pts), pts, precision, "guard", fir.value)
        assert_bitwise(a, point_values(exact, "vdsl_f", pts, 1), pts, precision, "point", fir.value)
        fast.wait_exact()
        assert_bitwise(fast.run("vdsl_f", pts), a, pts, precision, "run", fir.value)


def test_lanes_follow_the_host():
    import llvmlite.binding as llvm
    feats = llvm.get_host_cpu_features()
    width = 64 if feats.get("avx512f") else 32 if feats.get("avx") else 16
    assert host_lanes("float32") == width // 4 and host_lanes("float64") == width // 8
