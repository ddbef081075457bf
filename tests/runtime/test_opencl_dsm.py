"""The OpenCL marcher's own math and its batched DSM build (issue 16, the OpenCL path).

- The inline spellings of floor, ceil, fabs, sqrt, isnan, isfinite (kernels/march.cl's macros
  over march.c and dsm.c) and of floor, fabs, sqrt, fmin, fmax (the OpenCL dialect's prelude,
  vdsl/codegen/cstyle.py _CL_OWN) give the library's bits: on random bit patterns of every
  class and on every pair of special values, float and double.
- vdsl_cl_pow (float32 fields) is within 1 ulp of numpy's float64 pow rounded to float32, equal
  to it on all but a few inputs, and follows C99 F.9.4.4 on every pair of special values
  (numpy's float32 pow, glibc's powf, as the peer).
- The batched DSM build (list, density and sum kernels) writes the store of the scalar advance
  kernel bit for bit, with the same NaN count: two overlapping volumes (the in-volume masks), a
  NaN region (the sanitiser), the light inside the boxes (six faces), and a list cap of one piece
  (every plane takes as many list/density/sum rounds as its rays have pieces).
"""
from __future__ import annotations

import numpy as np
import pytest

from vdsl.model.values import Shadow
from vdsl.runtime import march as M

from ._march_helpers import prelude

import pyopencl as cl   # a runtime dependency (pyproject): no skip

CAM = M.Camera(eye=(0, 0, 4), look_at=(0, 0, 0))
N = 1 << 18


def _ctx():
    ctx = M.get_cl_context()
    return ctx, cl.CommandQueue(ctx)


def _run(prog, ctx, q, name, dtype, *arrays, width=1):
    mf = cl.mem_flags
    bufs = [cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a) for a in arrays]
    out = np.empty(width * arrays[0].size, dtype)
    d_out = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
    cl.Kernel(prog, name)(q, (arrays[0].size,), None, *bufs, d_out)
    cl.enqueue_copy(q, out, d_out)
    return out.reshape(arrays[0].size, width) if width > 1 else out


def _operands(dtype, rng):
    """Random bit patterns (every class: normal, subnormal, zero, inf, NaN), values near the
    integers (floor/ceil's edges), and every pair of special values."""
    it = np.uint32 if dtype == np.float32 else np.uint64
    a = rng.integers(0, np.iinfo(it).max, N, dtype=it, endpoint=True).view(dtype)
    a[N // 2:N // 2 + N // 4] = (rng.integers(-2 ** 20, 2 ** 20, N // 4)
                                 + rng.choice([0.0, 0.5, 1e-7, -1e-7], N // 4)).astype(dtype)
    b = a.copy()
    rng.shuffle(b)
    big = 2.0 ** (23 if dtype == np.float32 else 52)
    tiny = np.finfo(dtype).smallest_subnormal
    spec = np.array([0.0, -0.0, 1.0, -1.0, 0.5, -0.5, 1.5, -1.5, big, -big, big + 1, tiny, -tiny,
                     np.inf, -np.inf, np.nan, -np.nan], dtype)
    x, y = np.meshgrid(spec, spec)
    a[:x.size], b[:x.size] = x.ravel(), y.ravel()
    return a, b


_LIB = r"""
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
__kernel void lib_@T@(__global const @T@ *a, __global const @T@ *b, __global @T@ *o) {
  size_t i = get_global_id(0); @T@ x = a[i], y = b[i];
  o[8*i] = floor(x); o[8*i+1] = ceil(x); o[8*i+2] = fabs(x); o[8*i+3] = sqrt(x);
  o[8*i+4] = fmin(x, y); o[8*i+5] = fmax(x, y); o[8*i+6] = isnan(x); o[8*i+7] = isfinite(x);
}
"""
# after march.cl's macros (floor ... isfinite) and the dialect prelude's vdsl_cl_* (float)
_OWN = r"""
__kernel void own_@T@(__global const @T@ *a, __global const @T@ *b, __global @T@ *o) {
  size_t i = get_global_id(0); @T@ x = a[i], y = b[i];
  o[8*i] = floor(x); o[8*i+1] = ceil(x); o[8*i+2] = fabs(x); o[8*i+3] = sqrt(x);
  o[8*i+4] = fmin(x, y); o[8*i+5] = fmax(x, y); o[8*i+6] = isnan(x); o[8*i+7] = isfinite(x);
}
__kernel void dialect(__global const float *a, __global const float *b, __global float *o) {
  size_t i = get_global_id(0); float x = a[i], y = b[i];
  o[8*i] = vdsl_cl_floor(x); o[8*i+1] = vdsl_cl_floor(-x); o[8*i+2] = vdsl_cl_fabs(x);
  o[8*i+3] = vdsl_cl_sqrt(x); o[8*i+4] = vdsl_cl_fmin(x, y); o[8*i+5] = vdsl_cl_fmax(x, y);
  o[8*i+6] = vdsl_cl_pow(x, y); o[8*i+7] = 0.0f;
}
"""
_programs: dict = {}


def _math_programs():
    """(library program, marcher program with the test kernels appended)."""
    if not _programs:
        from vdsl.codegen.cstyle import DIALECTS
        ctx, q = _ctx()
        lib = cl.Program(ctx, _LIB.replace("@T@", "float") + _LIB.split("\n", 2)[2]
                         .replace("@T@", "double")).build()
        text = prelude("return 0.0f;") + DIALECTS["opencl"].prelude("float32")
        src = M.opencl_source(text) + _OWN.replace("@T@", "float") + _OWN.split(
            "__kernel void dialect(")[0].replace("@T@", "double")
        own = cl.Program(ctx, src).build()
        _programs.update(ctx=ctx, q=q, lib=lib, own=own)
    return _programs


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["float", "double"])
def test_inline_math_gives_the_library_bits(dtype):
    P = _math_programs()
    a, b = _operands(dtype, np.random.default_rng(7))
    t = "float" if dtype == np.float32 else "double"
    it = np.uint32 if dtype == np.float32 else np.uint64
    ref = _run(P["lib"], P["ctx"], P["q"], f"lib_{t}", dtype, a, b, width=8).view(it)
    got = _run(P["own"], P["ctx"], P["q"], f"own_{t}", dtype, a, b, width=8).view(it)
    bad = (ref != got).sum(axis=0)
    assert not bad.any(), dict(zip("floor ceil fabs sqrt fmin fmax isnan isfinite".split(), bad))
    # the test saw the cases that matter: NaNs, fmin/fmax ties of signed zeros, non-integers
    assert np.isnan(a).sum() > 100 and (ref[:, 0] != a.view(it)).sum() > N // 8


def test_dialect_math_gives_the_library_bits():
    """vdsl_cl_floor/fabs/sqrt/fmin/fmax (the OpenCL field dialect) against the library, through
    march.cl's macro-free names (vdsl_m_* are the builtins) and the library kernel."""
    P = _math_programs()
    a, b = _operands(np.float32, np.random.default_rng(8))
    lib = _run(P["lib"], P["ctx"], P["q"], "lib_float", np.float32, a, b, width=8).view(np.uint32)
    lib_neg = _run(P["lib"], P["ctx"], P["q"], "lib_float", np.float32, -a, b,
                   width=8).view(np.uint32)
    got = _run(P["own"], P["ctx"], P["q"], "dialect", np.float32, a, b, width=8).view(np.uint32)
    for col, ref in ((0, lib[:, 0]), (1, lib_neg[:, 0]), (2, lib[:, 2]), (3, lib[:, 3]),
                     (4, lib[:, 4]), (5, lib[:, 5])):
        assert np.array_equal(got[:, col], ref), col


def _ulps(a, b):
    ia = a.view(np.int32).astype(np.int64)
    ib = b.view(np.int32).astype(np.int64)
    ia = np.where(ia < 0, -(ia & 0x7FFFFFFF), ia)
    ib = np.where(ib < 0, -(ib & 0x7FFFFFFF), ib)
    return np.abs(ia - ib)


def test_pow_is_within_an_ulp_of_the_float64_reference_and_c99_on_special_values():
    P = _math_programs()
    rng = np.random.default_rng(9)
    n4 = N // 4
    # positive x over the whole range, near 1 (log2 x small), in (0, 1) with gamma-like
    # exponents (the default example's |n|^0.7), and negative x with integer exponents
    x = np.concatenate([rng.integers(1, 0x7F800000, n4, dtype=np.uint32).view(np.float32),
                        (1 + rng.standard_normal(n4) * 1e-3).astype(np.float32),
                        rng.random(n4).astype(np.float32),
                        -rng.random(n4).astype(np.float32) * 4])
    y = np.concatenate([(rng.standard_normal(n4) * 2).astype(np.float32),
                        (rng.standard_normal(n4) * 3000).astype(np.float32),
                        rng.uniform(0.1, 3, n4).astype(np.float32),
                        rng.integers(-40, 40, n4).astype(np.float32)])
    got = _run(P["own"], P["ctx"], P["q"], "dialect", np.float32, x, y, width=8)[:, 6]
    with np.errstate(all="ignore"):
        ref = np.power(x.astype(np.float64), y.astype(np.float64)).astype(np.float32)
    assert np.array_equal(np.isnan(got), np.isnan(ref)) and not np.isnan(ref).any()
    u = _ulps(got, ref)
    assert u.max() <= 1 and (u != 0).mean() < 1e-4, (u.max(), (u != 0).mean())
    assert np.isfinite(ref).mean() > 0.5 and (ref == 0).any() and np.isinf(ref).any()
    # every pair of special values: C99 F.9.4.4, as numpy's float32 pow (glibc powf)
    spec = np.array([0.0, -0.0, 1.0, -1.0, 0.5, -0.5, 2.0, -2.0, 3.0, -3.0, 0.7, 1.5, -1.5,
                     16777216.0, 16777218.0, 2.0 ** 30, -7.0, 1e-45, -1e-45, np.inf, -np.inf,
                     np.nan], np.float32)
    a, b = (v.ravel() for v in np.meshgrid(spec, spec))
    got = _run(P["own"], P["ctx"], P["q"], "dialect", np.float32, a, b, width=8)[:, 6]
    with np.errstate(all="ignore"):
        ref = np.power(a, b)
    nan = np.isnan(ref)
    assert np.array_equal(np.isnan(got), nan)
    assert np.array_equal(got[~nan].view(np.uint32), ref[~nan].view(np.uint32)), [
        (a[i], b[i], got[i], ref[i]) for i in np.nonzero(got != ref)[0][:5]]


# --- the batched DSM build ------------------------------------------------------------------
_DENS = ("float r2 = x*x + y*y + z*z;"
         " if (x > 0.55f && y > 0.55f && z > 0.3f) return NAN;"
         " return r2 < 1.0f ? (v == 0 ? 3.0f : 2.0f + x) * (1.0f - r2) : 0.0f;")
_scenes: dict = {}


def _scene(batched: bool):
    if batched not in _scenes:
        _scenes[batched] = M.compile_scene(prelude(_DENS, volumes=2, lights=1), backend="opencl",
                                           dsm_batched=batched)
        _scenes[batched].keep_dsm = True
    return _scenes[batched]


@pytest.mark.parametrize("cap", [None, 1], ids=["cap", "overflow"])
def test_batched_dsm_build_is_the_scalar_build_bit_for_bit(cap):
    light = M.Light((0.3, 0.4, -0.2), (10, 10, 10), Shadow("dsm", 0.1))     # inside: six faces
    vols = [M.AABB((-1.2, -1, -1), (1, 1.1, 1)), M.AABB((-0.5, -0.6, -1.1), (0.9, 0.8, 0.7))]
    s = M.RenderSettings(width=6, height=5, step=0.02, kappa=2.0)
    ref = _scene(False)
    a = ref.render(CAM, vols, [light], s, report=False)
    want = ref.last_dsm.copy()
    sc = _scene(True)
    old = sc.DSM_CAP
    try:
        if cap is not None:
            sc.DSM_CAP = cap
        p, _ = M.make_params(CAM, vols, [light], s)
        faces = M.dsm_faces(p, 0)
        assert len(faces) == 6
        caps = [sc._dsm_face_cap(p, f)[0] for f in faces]
        assert caps == [1] * 6 if cap else min(caps) > 4
        b = sc.render(CAM, vols, [light], s, report=False)
    finally:
        sc.DSM_CAP = old
    got = sc.last_dsm
    planes = sum(f.nplanes for f in faces)
    assert sc.dsm_rounds > 3 * planes if cap else sc.dsm_rounds == planes
    M.dsm_store(p)
    i0 = int(p.dsm_data[0])
    assert want[i0:].max() > 1.0 and np.isfinite(want).all()
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
    assert a.stats.nan_count == b.stats.nan_count > 0
    assert np.array_equal(a.rgba.view(np.uint32), b.rgba.view(np.uint32))


def test_batched_dsm_build_in_double_keeps_the_unrounded_sums_between_rounds():
    """float64 scenes: the sum of a plane that takes several rounds (cap 1) stays in double
    between them (part[]), as in the advance kernel's one loop, so the stores agree bit for bit
    (a float round trip would not: the sums here are not floats)."""
    dens = "double r2 = x*x + y*y + z*z; return r2 < 1.0 ? 3.0 * (1.0 - r2) + 0.1 * x : 0.0;"
    light = M.Light((2.5, 1.5, -1.0), (10, 10, 10), Shadow("dsm", 0.15))
    vols = [M.AABB((-1, -1, -1), (1, 1, 1))]
    s = M.RenderSettings(width=4, height=3, step=0.03, kappa=1.0)
    stores = []
    for batched, cap in ((False, None), (True, 1)):
        sc = M.compile_scene(prelude(dens, lights=1, real="double"), backend="opencl",
                             dsm_batched=batched)
        sc.keep_dsm = True
        if cap:
            sc.DSM_CAP = cap
        sc.render(CAM, vols, [light], s, report=False)
        stores.append(sc.last_dsm)
    assert stores[0].max() > 1.0
    assert np.array_equal(stores[0].view(np.uint32), stores[1].view(np.uint32))


def test_density_kernel_on_no_sample_reads_and_writes_nothing():
    """The scene compile launches the density kernel once to have PoCL build it, on dummy
    buffers: with n = 0 it must evaluate no density (a gridded density would read the dummy as
    its scene data: meepzoid_torus.vol segfaulted there) and write no slot; with n = 2 it
    writes every item's slot, the items past n repeating sample n - 1."""
    sc = _scene(True)
    n = sc.DENSITY_LOCAL
    mf = cl.mem_flags
    dt = np.float32
    xyz = np.zeros(3 * n, dt)
    xyz[:6] = [0.1, 0.2, 0.3, -0.4, 0.1, 0.2]
    mask = np.full(n, 3, np.int32)
    for count in (0, 2):
        raw = np.full(2 * n, 7.0, dt)
        d_xyz = cl.Buffer(sc.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=xyz)
        d_mask = cl.Buffer(sc.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=mask)
        d_raw = cl.Buffer(sc.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=raw)
        sc._density_k(sc.queue, (n,), (n,), d_xyz, np.int32(count), np.int32(n), d_xyz, d_mask, d_raw)
        cl.enqueue_copy(sc.queue, raw, d_raw)
        sc.queue.finish()
        if count == 0:
            assert np.all(raw == 7.0)
        else:
            r2 = np.array([0.14, 0.21], dt)
            want0 = 3.0 * (1 - r2)                        # volume 0 of _DENS
            assert np.allclose(raw[:2], want0, rtol=1e-6) and np.all(raw[2:n] == raw[1])
            assert np.allclose(raw[n:n + 2], (2.0 + np.array([0.1, -0.4], dt)) * (1 - r2), rtol=1e-6)
