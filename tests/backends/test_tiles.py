"""Interval tiles (vdsl/backends/tiles.py, runtime_c/tape.c): the same image as brute force.

The reference for Prospero is an independent float32 evaluation of the same SSA in NumPy
(IEEE add/sub/mul/sqrt and fmin/fmax are exactly rounded, so it is bit-identical to the LLVM
and C backends); that equivalence itself is checked against the LLVM and C backends on the
smaller expressions below, and on Prospero against the LLVM backend (its compile takes about
3 s). The mask must be identical, pixel for pixel.
"""
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vdsl
from vdsl.backends import compile_fields, tiles
from vdsl.codegen.emit import FieldIR
from vdsl.codegen.ssa import linearise
from vdsl.ir import build as B
from vdsl.ir.evaluate import interval as ref_interval
from vdsl.ir.node import X, Y, Z
from vdsl.ir.simplify import simplify

from .._shared import PROSPERO, require
from ..ir.strategies import expressions

# one worker runs the module: the Prospero fixtures are built once under xdist
pytestmark = pytest.mark.xdist_group("tiles")

TAPE_OPS = {"neg", "sin", "cos", "abs", "exp", "sqrt", "log", "add", "sub", "mul", "min", "max", "div"}

_F32 = {"add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.divide,
        "min": np.fmin, "max": np.fmax, "neg": np.negative, "sqrt": np.sqrt, "abs": np.abs,
        "exp": np.exp, "log": np.log, "sin": np.sin, "cos": np.cos}


def ref32(root, pts):
    """float32 values of root's SSA at pts (N, 3), one NumPy op per instruction."""
    ssa = linearise([root])
    last = {}
    for i, ins in enumerate(ssa.instrs):
        for a in ins.node.args:
            last[id(a)] = i
    pts = np.asarray(pts, dtype=np.float32)
    cols = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    vals = {}

    def opnd(n):
        if n.op == "const":
            return np.float32(n.attr)
        if n.op == "var":
            return cols[n.attr]
        return vals[id(n)]

    with np.errstate(all="ignore"):
        for i, ins in enumerate(ssa.instrs):
            vals[id(ins.node)] = _F32[ins.op](*[opnd(a) for a in ins.node.args])
            for a in ins.node.args:  # free values after their last use (1024^2 x 6k ops)
                if last.get(id(a)) == i and a is not root:
                    vals.pop(id(a), None)
    out = opnd(root)
    return np.broadcast_to(out, (len(pts),)).astype(np.float32)


@pytest.fixture(scope="module")
def prospero():
    return vdsl.import_vm(require(PROSPERO))


@pytest.fixture(scope="module")
def prospero_renderer(prospero):
    return tiles.TileRenderer(prospero)


@pytest.mark.parametrize("n", [256, 1024])
def test_prospero_mask_equals_brute_force(prospero, prospero_renderer, n):
    root = prospero.ir("prospero").value[0]
    want = ref32(root, tiles.pixel_points(n)).reshape(n, n)
    mask, val = prospero_renderer.render(n, values=True, stats=True)
    assert mask.dtype == np.uint8 and mask.shape == (n, n)
    diff = np.argwhere(mask != (want > 0))
    assert len(diff) == 0, f"{len(diff)} pixels differ, e.g. {diff[:5].tolist()}"
    # pixels evaluated pointwise carry the brute-force value, bit for bit
    done = ~np.isnan(val)
    assert done.sum() == prospero_renderer.last_stats.leaf_pixels
    assert np.array_equal(val[done], want[done])
    if n == 1024:
        assert int(mask.sum()) == 132033
        assert prospero_renderer.last_stats.leaf_pixels < 0.4 * n * n  # intervals decide the rest


def test_prospero_threads_and_sizes_agree(prospero, prospero_renderer):
    base = prospero_renderer.render(256, threads=1)
    for threads in (2, 3):
        assert np.array_equal(prospero_renderer.render(256, threads=threads), base)
    for sizes in [(64, 16, 4), (256, 64, 16), (120, 30, 10, 5), (128, 64, 32, 16, 8, 4, 2, 1), (16,)]:
        r = tiles.TileRenderer(prospero, sizes=sizes)
        assert np.array_equal(r.render(256), base), sizes


def test_prospero_equals_llvm_backend(prospero, prospero_renderer):
    n = 256
    f = prospero.field("prospero", backend="llvm")
    want = f(tiles.pixel_points(n)).reshape(n, n)
    assert np.array_equal(prospero_renderer.render(n), (want > 0).astype(np.uint8))


CSG = """
sdf a = sphere(radius = 0.5, center = (0.2, 0.1, 0))
sdf b = sphere(radius = 0.4, center = (-0.3, -0.2, 0))
scalar c = box(radius = 0.45, q = 4)
scalar u = union(a, b)
scalar g = intersect(a, c)
scalar f = cutout(union(u, translate(c, (0.4, -0.4, 0))), sphere(radius = 0.2, center = (0.5, -0.5, 0)))
"""


@pytest.fixture(scope="module")
def csg():
    return vdsl.loads(CSG)


@pytest.mark.parametrize("name", ["u", "g", "f"])
@pytest.mark.parametrize("n,extent,z", [(256, 1.0, 0.0), (250, 0.8, 0.1), (97, 1.3, -0.2)])
def test_csg_mask_equals_llvm_and_c(csg, name, n, extent, z):
    pts = tiles.pixel_points(n, extent, z)
    got = tiles.render_mask(csg, n, extent, field=name, z=z)
    for backend in ("llvm", "c"):
        want = csg.field(name, backend=backend)(pts).reshape(n, n)
        assert np.array_equal(got, (want > 0).astype(np.uint8)), backend
    # the NumPy float32 reference used for Prospero agrees with the backends bit for bit
    root = csg.ir(name).value[0]
    assert np.array_equal(ref32(root, pts), csg.field(name, backend="llvm")(pts))


def test_render_mask_api(csg):
    m = tiles.render_mask(csg, 64, field="u")
    assert m.dtype == np.uint8 and m.shape == (64, 64) and set(np.unique(m)) <= {0, 1}
    # rows top to bottom, y up: sphere a is centred at (0.2, 0.1), above and right of centre
    assert m[20, 40] == 1 and m[63, 0] == 0
    assert np.array_equal(tiles.render_mask(csg.ir("u"), 64), m)
    assert np.array_equal(tiles.render_mask(csg.ir("u").value[0], 64), m)
    with pytest.raises(ValueError, match="field"):
        tiles.render_mask(csg, 64)  # several scalar fields: name one
    with pytest.raises(ValueError, match="tile sizes"):
        tiles.TileRenderer(csg, field="u", sizes=(64, 8))
    t = tiles.time_render(csg, 64, field="u", repeats=3)
    assert np.array_equal(t["mask"], m)   # the timed render is the same render (its times: benchmarks)


def test_trivial_roots():
    for root, want in [(X, lambda p: p[:, 0] > 0), (B.neg(Y), lambda p: -p[:, 1] > 0),
                       (B._n(1.0), lambda p: np.ones(len(p), bool)),
                       (B.sub(Z, 0.5), lambda p: np.zeros(len(p), bool))]:
        got = tiles.render_mask(root, 33, z=0.25)
        assert np.array_equal(got.ravel(), want(tiles.pixel_points(33, 1.0, 0.25))), root


def test_unsupported_operation_falls_back():
    prog = vdsl.load(Path(__file__).resolve().parents[2] / "examples" / "pyro.vol")
    with pytest.raises(tiles.TapeUnsupported, match="the tape VM has no"):
        tiles.render_mask(prog, 32, field="pyro", fallback=False)
    got = tiles.render_mask(prog, 32, extent=1.5, field="pyro")
    want = prog.field("pyro", backend="llvm")(tiles.pixel_points(32, 1.5)).reshape(32, 32)
    assert np.array_equal(got, (want > 0).astype(np.uint8))


def _fir(expr):
    return FieldIR("f", "scalar", (simplify([expr])[0],), None)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(expr=expressions(max_ops=10, ops=TAPE_OPS), seed=st.integers(0, 10_000))
def test_random_expressions_exact(expr, seed):
    fir = _fir(expr)
    root = fir.value[0]
    n = 48
    got, val = tiles.TileRenderer(root, sizes=(16, 4)).render(n, 1.5, 0.3, values=True)
    want = compile_fields([fir], "llvm", "float32").run("vdsl_f", tiles.pixel_points(n, 1.5, 0.3))[:, 0]
    want = want.reshape(n, n)
    assert np.array_equal(got, (want > 0).astype(np.uint8))
    done = ~np.isnan(val)
    assert np.array_equal(val[done], want[done])


def _random_box(rng, scale=1.5):
    a, b = rng.uniform(-scale, scale, (2, 3))
    w = rng.choice([1e-3, 0.05, 0.5, 2.0])
    lo = np.minimum(a, a + w * (b - a)).astype(np.float32)
    hi = np.maximum(a, a + w * (b - a)).astype(np.float32)
    return lo, hi


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(expr=expressions(max_ops=10, ops=TAPE_OPS), seed=st.integers(0, 10_000))
def test_interval_sound(expr, seed):
    """The C intervals contain every float32 value in the box, and meet the reference's."""
    root = simplify([expr])[0]
    tape = tiles.Tape(root)
    rng = np.random.default_rng(seed)
    for _ in range(4):
        lo, hi = _random_box(rng)
        clo, chi, maybe_nan, _ = tape.interval(lo, hi)
        pts = rng.uniform(lo, hi, (256, 3)).astype(np.float32)
        pts = np.clip(pts, lo, hi)
        pts[:8] = [[(lo, hi)[(c >> d) & 1][d] for d in range(3)] for c in range(8)]  # corners
        v = tape.eval(pts)
        ok = ~np.isnan(v)
        assert np.all((v[ok] >= clo) & (v[ok] <= chi)), (clo, chi, v[ok].min(), v[ok].max())
        if not ok.all():
            assert maybe_nan
        rlo, rhi = ref_interval([root], lo.astype(np.float64), hi.astype(np.float64))[0]
        tol = 1e-4 * (1 + abs(float(rlo[0])) + abs(float(rhi[0])))
        assert clo <= rhi[0] + tol and rlo[0] - tol <= chi  # both contain the true range


def test_shortened_tapes_equal_inside_their_tile(prospero):
    tape = tiles.Tape(prospero.ir("prospero").value[0])
    rng = np.random.default_rng(7)
    shorter = 0
    for size in (0.25, 0.06, 0.015):
        for _ in range(6):
            c = rng.uniform(-1, 1 - size, 2)
            lo = np.array([c[0], c[1], 0.0], np.float32)
            hi = np.array([c[0] + size, c[1] + size, 0.0], np.float32)
            short = tape.shorten(lo, hi)
            assert len(short) <= len(tape)
            shorter += len(short) < len(tape)
            pts = np.clip(rng.uniform(lo, hi, (512, 3)).astype(np.float32), lo, hi)
            assert np.array_equal(short.eval(pts), tape.eval(pts))
            # and its interval over the box is no wider than the full tape's
            flo, fhi, _, _ = tape.interval(lo, hi)
            slo, shi, _, _ = short.interval(lo, hi)
            assert flo <= slo and shi <= fhi
    assert shorter >= 15


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(expr=expressions(max_ops=12, ops=TAPE_OPS), seed=st.integers(0, 10_000))
def test_shortened_random_tapes_equal_inside(expr, seed):
    tape = tiles.Tape(simplify([expr])[0])
    rng = np.random.default_rng(seed)
    lo, hi = _random_box(rng)
    pts = np.clip(rng.uniform(lo, hi, (256, 3)).astype(np.float32), lo, hi)
    a, b = tape.eval(pts), tape.shorten(lo, hi).eval(pts)
    assert np.array_equal(a, b, equal_nan=True)


def test_tape_opcodes_and_errors():
    x2 = B.mul(X, X)
    t = tiles.Tape(B.add(B.sub(2.0, x2), B.div(Y, 3.0)))
    ops = t.opcode_counts()
    assert ops == {"square": 1, "rsubi": 1, "divi": 1, "add": 1}
    with pytest.raises(tiles.TapeUnsupported, match="floor"):
        tiles.Tape(B.floor(X))
