"""The explicitly SIMD C dialect (codegen/cstyle.py C_SIMD) against the scalar C it replaces.

The same fields built twice from one source, by default (VDSL_LANES from the target: vector
extensions) and with -DVDSL_LANES=1 (the scalar form), must give the same bits on every point:
NaN, +-inf, +-0, subnormals, random values, and every point count (the last partial group is
padded). The two forms share no code path but the generated text, so a wrong vector spelling,
blend, broadcast, lane loop or tail shows here. Results are also checked against the truth:
exactly rounded operations against NumPy bit for bit (float32 operations in float32: this also
catches contraction into fused multiply-adds), the lattice hash against hashgrad_numpy.
"""
import shutil
import subprocess

import numpy as np
import pytest

import vdsl
from vdsl.backends.c import CExecutable
from vdsl.codegen import cstyle
from vdsl.codegen.cstyle import C_SIMD, OPENCL_SIMD, spell, vectorisable
from vdsl.codegen.emit import FieldIR, emit_source
from vdsl.codegen.ssa import linearise
from vdsl.ir import build as B
from vdsl.ir.hashgrad import hashgrad_numpy
from vdsl.ir.node import X, Y, Z, const, make
from vdsl.ir.primitives import C_HELPERS, PRIMITIVES

CC = shutil.which("cc") or shutil.which("gcc") or "cc"   # the C backend needs one: no skip

OPS = sorted(op for op in PRIMITIVES if op not in ("const", "var"))
GRIDDED = ("gridsample", "gridgrad")
SCALAR = ["-DVDSL_LANES=1"]
BITS = {"float32": np.uint32, "float64": np.uint64}
DT = {"float32": np.float32, "float64": np.float64}


def special_points(dt) -> np.ndarray:
    """Every pair of special values in (x, y), z cycling through them, plus random points; the
    count is odd so the last group is partial at every lane width."""
    fi = np.finfo(dt)
    sp = np.array([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0, 0.5, -2.5, 3.0,
                   fi.tiny, -fi.tiny, fi.tiny / 8, -fi.smallest_subnormal, fi.max, -fi.max,
                   1e-30, 7.25, -0.75], dtype=dt)
    gx, gy = np.meshgrid(sp, sp)
    gz = np.resize(sp[::-1], gx.size)
    grid = np.stack([gx.ravel(), gy.ravel(), gz], axis=1)
    rng = np.random.default_rng(7)
    rnd = np.concatenate([rng.normal(0, 2, (301, 3)), rng.uniform(-40, 40, (200, 3))]).astype(dt)
    return np.ascontiguousarray(np.concatenate([grid, rnd]).astype(dt))


def same_bits(a, b, precision) -> np.ndarray:
    """Equal bits, or both NaN: which NaN (sign, payload) an operation on two NaNs returns IEEE
    leaves open, and gcc commutes x + y freely (x86 returns the first operand's NaN)."""
    return (a.view(BITS[precision]) == b.view(BITS[precision])) | (np.isnan(a) & np.isnan(b))


def assert_bitwise(got, want, pts, precision, what):
    same = same_bits(got, want, precision)
    bad = np.argwhere(~same)
    assert len(bad) == 0, (what, [(pts[i].tolist(), j, got[i, j], want[i, j]) for i, j in bad[:5]])


def op_field(op: str) -> FieldIR:
    """Components applying `op` to the coordinates in several argument orders (attributes
    where the op has some)."""
    p = PRIMITIVES[op]
    if op == "hashgrad":
        lat = (B.floor(B.mul(3.0, X)), B.floor(B.mul(3.0, Y)), B.floor(B.mul(3.0, Z)))
        comps = tuple(make(op, lat, (seed, k)) for seed in (0, 12345) for k in range(3))
        comps += (make(op, (X, Y, Z), (9, 1)),)     # raw values: NaN, inf, huge lattice coordinates
    elif op == "assume":
        comps = (make(op, (X,), (-1.0, 1.0)), make(op, (B.mul(X, Y),), (-np.inf, np.inf)))
    elif p.arity == 1:
        comps = (make(op, (X,)), make(op, (Y,)), make(op, (B.mul(Z, 0.3),)))
    elif p.arity == 2:
        comps = (make(op, (X, Y)), make(op, (Y, X)), make(op, (X, const(1.5))), make(op, (const(-0.0), Z)),
                 make(op, (Z, Z)))
    else:
        comps = (make(op, (X, Y, Z)), make(op, (Z, X, Y)), make(op, (make("gt", (X, Y)), Y, const(2.0))))
    return FieldIR("f", "vector" if len(comps) == 3 else "matrix" if len(comps) == 9 else "vector",
                   comps, None)


def build_both(fir: FieldIR, precision: str):
    return CExecutable([fir], precision), CExecutable([fir], precision, SCALAR)


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("op", [op for op in OPS if op not in GRIDDED])
def test_vector_and_scalar_c_agree_bit_for_bit(op, precision):
    fir = op_field(op)
    src = emit_source([fir], "c", precision)
    assert "_veval" in src and "#if VDSL_LANES > 1" in src   # every op has a C vector form
    vec, sca = build_both(fir, precision)
    pts = special_points(DT[precision])
    assert_bitwise(vec.run("vdsl_f", pts), sca.run("vdsl_f", pts), pts, precision, op)


def _run_raw(exe, pts, k):
    """The batch entry on exactly len(pts) points, into a poisoned buffer two rows longer."""
    import ctypes
    out = np.full((len(pts) + 2, k), 7.0, pts.dtype)
    ct = ctypes.c_float if pts.dtype == np.float32 else ctypes.c_double
    fn = exe.fns["vdsl_f"]
    fn(len(pts), pts.ctypes.data_as(ctypes.POINTER(ct)), out.ctypes.data_as(ctypes.POINTER(ct)))
    return out


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_every_point_count_gives_the_same_bits_and_writes_only_its_points(precision):
    """Tails: n = 0, 1, W-1, W, W+1, 3W+5 ... for every lane width the target may pick."""
    fir = FieldIR("f", "vector", (B.sqrt(B.add(B.mul(X, X), B.mul(Y, Y))), B.min_(X, Z),
                                  make("select", (make("gt", (X, Y)), B.sin(Z), B.div(Y, X)))), None)
    vec, sca = build_both(fir, precision)
    allpts = special_points(DT[precision])
    counts = sorted({0, 1, 2, 3, 5, 7, 9, 15, 17, 31, 33, 3 * 4 + 5, 3 * 8 + 5, 3 * 16 + 5, 3 * 2 + 5, 100})
    for n in counts:
        pts = np.ascontiguousarray(allpts[len(allpts) - n:] if n else allpts[:0])
        a, b = _run_raw(vec, pts, 3), _run_raw(sca, pts, 3)
        assert np.all(a[n:] == 7.0), n          # nothing written past the last point
        assert_bitwise(a[:n], b[:n], pts, precision, n)
        assert_bitwise(a[:n], vec.run("vdsl_f", allpts)[len(allpts) - n:] if n else a[:0], pts,
                       precision, ("as part of a longer batch", n))


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_exactly_rounded_operations_equal_numpy(precision):
    """x*y + z and friends in the working precision, rounded after each operation: no fused
    multiply-add in either form (cbuild: -ffp-contract=off), no reassociation."""
    dt = DT[precision]
    fir = FieldIR("f", "vector", (B.add(B.mul(X, Y), Z), B.sub(B.mul(X, X), B.mul(Y, Z)),
                                  B.div(B.add(X, B.mul(Y, Z)), B.sub(Z, 0.1))), None)
    pts = special_points(dt)
    x, y, z = pts.T
    with np.errstate(all="ignore"):
        want = np.stack([x * y + z, x * x - y * z, (x + y * z) / (z - dt(0.1))], axis=1)
    for exe in build_both(fir, precision):
        got = exe.run("vdsl_f", pts)
        ok = same_bits(got, want, precision)
        assert ok.all(), np.argwhere(~ok)[:5]


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_lattice_hash_equals_the_numpy_reference(precision):
    dt = DT[precision]
    rng = np.random.default_rng(11)
    lat = np.concatenate([rng.integers(-70000, 70000, (900, 3)), rng.integers(-3, 4, (99, 3)),
                          [[2**31 - 1024, -2**31, 0]]]).astype(dt)
    comps = tuple(B.hashgrad(X, Y, Z, seed, k) for seed in (0, 7, 2**31 - 1) for k in range(3))
    fir = FieldIR("f", "matrix", comps, None)
    for exe in build_both(fir, precision):
        got = exe.run("vdsl_f", lat)
        for j, (seed, k) in enumerate((s, k) for s in (0, 7, 2**31 - 1) for k in range(3)):
            np.testing.assert_array_equal(got[:, j], hashgrad_numpy(lat[:, 0], lat[:, 1], lat[:, 2], seed, k))


def test_noise_equals_the_numpy_reference_and_its_scalar_form():
    prog = vdsl.loads("scalar n = fractal(perlin(seed = 3), octaves = 3)")
    fir = prog.ir("n")
    pts = np.random.default_rng(2).uniform(-5, 5, (1003, 3)).astype(np.float32)
    ref = prog.field("n", backend="numpy")(pts.astype(np.float64))
    for which, comps in (("value", fir.value), ("grad", fir.grad)):
        f = FieldIR("f", "vector" if len(comps) == 3 else "scalar", comps, None)
        vec, sca = build_both(f, "float32")
        a, b = vec.run("vdsl_f", pts), sca.run("vdsl_f", pts)
        assert_bitwise(a, b, pts, "float32", which)
        if which == "value":
            np.testing.assert_allclose(a[:, 0], ref, rtol=0, atol=2e-5)
        else:
            np.testing.assert_allclose(a, prog.field("n", backend="numpy").grad(pts.astype(np.float64)),
                                       rtol=0, atol=2e-3)


def test_gridded_fields_agree_bit_for_bit():
    prog = vdsl.loads("scalar p = sin(3 * x.x) * cos(2 * x.y) + x.z\n"
                      "scalar g = stamp(p, grid = sparse(voxel = 0.05, block = 8), "
                      "bounds = aabb((-1, -1, -1), (1, 1, 1)))")
    fir = prog.ir("g")
    assert "gridsample" in {i.op for i in linearise(list(fir.value)).instrs}
    assert "gridgrad" in {i.op for i in linearise(list(fir.grad)).instrs}
    pts = np.concatenate([np.random.default_rng(3).uniform(-1.3, 1.3, (501, 3)),
                          [[np.nan, 0, 0], [np.inf, 0, 0], [0.0, -0.0, 0.0]]]).astype(np.float32)
    for comps in (fir.value, fir.grad):
        f = FieldIR("f", "vector" if len(comps) == 3 else "scalar", comps, None)
        vec, sca = build_both(f, "float32")
        assert_bitwise(vec.run("vdsl_f", pts), sca.run("vdsl_f", pts), pts, "float32", comps)
    ref = prog.field("g", backend="numpy")
    np.testing.assert_array_equal(vec.run("vdsl_f", pts[:501]).astype(np.float32),
                                  ref.grad(pts[:501].astype(np.float64)).astype(np.float32))


@pytest.mark.parametrize("op", [op for op in OPS if PRIMITIVES[op].cvec is not None])
def test_every_vector_spelling_renders_in_both_simd_dialects(op):
    """The cvec slot is dialect-neutral: each SIMD dialect spells it from its own prelude. The
    grid reads are C's only (OpenCL passes grids as buffers the vector kernel does not take)."""
    p = PRIMITIVES[op]
    args = ["a", "b", "c"][:p.arity]
    attr = (3, 1, 0, 2, 0.0, 1.0, 0.05, 1) if op in GRIDDED else (5, 1) if op == "hashgrad" else (-1.0, 1.0)
    for d in (C_SIMD, OPENCL_SIMD):
        text = spell(op, args, attr, d, "float32")
        assert all(a in text for a in args) and "{" not in text, (op, d.name, text)
        assert "select(" not in text or d is OPENCL_SIMD or "vdsl_vselect(" in text
        ssa = linearise([make(op, (X, Y, Z)[:p.arity], attr if op in GRIDDED + ("hashgrad", "assume") else None)])
        assert vectorisable(ssa, d) == (d is C_SIMD or op not in GRIDDED), (op, d.name)
        assert op not in C_HELPERS or d.name in C_HELPERS[op] or op in GRIDDED


def test_a_long_body_is_split_and_keeps_its_bits():
    """Bodies over the split size become parts passing values through slots; the result is that
    of the scalar form bit for bit, and the value of the unsplit LLVM build."""
    rng = np.random.default_rng(5)
    vals = [X, Y, Z]
    for i in range(int(cstyle.SPLIT_OPS * 2.5)):
        # a chain (each value reaches the outputs) with random earlier operands: long live ranges
        a, b = vals[-1], vals[rng.integers(len(vals))]
        op = ("add", "sub", "mul", "min", "max")[i % 5]
        vals.append(make(op, (a, B.mul(b, 0.999)) if op == "mul" else (a, b)))
    comps = (vals[-1], vals[-7], vals[len(vals) // 3])
    fir = FieldIR("f", "vector", comps, None)
    src = emit_source([fir], "c", "float32")
    # the vector body split too: the guarded one, or the unguarded one (ir/guards.py)
    assert ("vdsl_f_veval_p2(" in src or "vdsl_f_vfast_p2(" in src) and "vdsl_f_eval_p2(" in src
    pts = np.random.default_rng(6).uniform(-1, 1, (333, 3)).astype(np.float32)
    vec, sca = build_both(fir, "float32")
    a = vec.run("vdsl_f", pts)
    assert_bitwise(a, sca.run("vdsl_f", pts), pts, "float32", "split")
    from vdsl.backends import compile_fields
    # equal values (LLVM's minnum leaves the sign of a zero tie open, so +-0 compare equal)
    np.testing.assert_array_equal(a, compile_fields([fir], "llvm", "float32").run("vdsl_f", pts))


# The lane choice of the emitted prelude, read by the preprocessor alone under each target's
# predefined macros (-undef: none of this host's), so every target is checked on any host.
@pytest.mark.parametrize("macros,lanes", [
    (["-D__GNUC__=12", "-D__SSE2__"], (4, 2)), (["-D__GNUC__=12", "-D__SSE2__", "-D__AVX__"], (8, 4)),
    (["-D__GNUC__=12", "-D__AVX__", "-D__AVX512F__"], (16, 8)), (["-D__GNUC__=12", "-D__aarch64__"], (4, 2)),
    (["-D__clang__", "-D__ARM_NEON"], (4, 2)), (["-D__GNUC__=8", "-D__AVX__"], (1, 1)),
    (["-D__GNUC__=12"], (1, 1)), (["-D__GNUC__=12", "-D__AVX__", "-DVDSL_LANES=1"], (1, 1))])
def test_lane_width_follows_the_target(macros, lanes):
    for precision, want in zip(("float32", "float64"), lanes):
        src = emit_source([FieldIR("f", "scalar", (B.add(X, 1.0),), None)], "c", precision)
        block = src[src.index("#ifndef VDSL_LANES"):src.index("#error")]
        block = block[:block.rindex("#if ")] + "vdsl_lanes = VDSL_LANES\n"
        out = subprocess.run([CC, "-undef", *macros, "-E", "-P", "-x", "c", "-"], input=block,
                             capture_output=True, text=True, check=True).stdout
        assert out.split() == ["vdsl_lanes", "=", str(want)], (macros, precision, out)
