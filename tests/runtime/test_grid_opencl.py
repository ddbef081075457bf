"""OpenCL lookups (kernels/grid.cl over runtime_c/grid_lookup.h) equal the C ones bit for bit."""
import numpy as np
import pytest

from vdsl.core.resources import kernels_dir, runtime_dir
import ctypes

from vdsl.runtime.grid import Frustum, Grid

cl = pytest.importorskip("pyopencl")


@pytest.fixture(scope="module")
def program():
    from vdsl.toolchain.opencl_device import get_context, get_queue
    ctx = get_context()
    src = (kernels_dir() / "grid.cl").read_text()
    prg = cl.Program(ctx, src).build(options=["-I", str(runtime_dir())])
    kernels = {n: cl.Kernel(prg, n) for n in ("vdsl_grid_lookup_kernel", "vdsl_grid_lookup_kind_kernel",
                                              "vdsl_grid_sample_kernel",
                                              "vdsl_grid_gradient_kernel",
                                              "vdsl_frustum_sample_kernel",
                                              "vdsl_frustum_gradient_kernel")}
    return ctx, get_queue(), kernels


def _buffers(ctx, g):
    mf = cl.mem_flags
    hdr = np.frombuffer(g.header_bytes(), np.uint8)
    idx = g.index if len(g.index) else np.full(1, -1, np.int32)
    data = g.data.ravel()
    return [cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))
            for a in (hdr, idx, data)]


def _grid(kind, channels, block):
    rng = np.random.default_rng(11)
    g = Grid((40, 33, 27), kind, channels=channels, block=block, background=0.125,
             voxel_size=(0.05, 0.06, 0.07), origin=(-1.0, -1.1, -0.9))
    ijk = rng.integers(0, [40, 33, 27], size=(3000, 3))
    ijk = ijk[ijk[:, 0] < 30]                       # leave some blocks empty
    g.set(ijk, rng.normal(size=(len(ijk),) + (() if channels == 1 else (channels,))))
    return g, rng


def _points(rng, n=4000):
    p = rng.uniform([-1.2, -1.3, -1.1], [1.2, 1.2, 1.1], size=(n, 3)).astype(np.float32)
    p[:50] = np.float32([-1.0, -1.1, -0.9]) + rng.integers(-2, 42, size=(50, 3)) * np.float32(0.05)
    return p


@pytest.mark.parametrize("kind", ["dense", "sparse1", "sparse2"])
@pytest.mark.parametrize("channels", [1, 4])
@pytest.mark.parametrize("block", [4, 8])
def test_opencl_equals_c_bitwise(program, kind, channels, block):
    ctx, q, prg = program
    g, rng = _grid(kind, channels, block)
    h, idx, data = _buffers(ctx, g)
    mf = cl.mem_flags
    # voxel lookups, including outside indices
    ijk = np.ascontiguousarray(rng.integers(-3, 45, size=(5000, 3)).astype(np.int64))
    out = np.empty(len(ijk) * channels, np.float32)
    ob = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
    ib = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=ijk)
    for name in ("vdsl_grid_lookup_kernel", "vdsl_grid_lookup_kind_kernel"):
        out[:] = np.nan
        prg[name](q, (len(ijk),), None, h, idx, data, ib, ob)
        cl.enqueue_copy(q, out, ob)
        np.testing.assert_array_equal(out.view(np.uint32), g.get(ijk).ravel().view(np.uint32))
    # interpolation of orders 1..3 and FD gradients, both boundary rules
    pts = _points(rng)
    pb = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pts)
    for boundary, bcode in (("background", 0), ("clamp", 1)):
        for order in (1, 2, 3):
            out = np.empty(len(pts) * channels, np.float32)
            ob = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
            prg["vdsl_grid_sample_kernel"](q, (len(pts),), None, h, idx, data, pb, np.int32(order),
                                        np.int32(bcode), ob)
            cl.enqueue_copy(q, out, ob)
            ref = g.sample(pts, interp=order, boundary=boundary).ravel()
            np.testing.assert_array_equal(out.view(np.uint32), ref.view(np.uint32))
        for fd in (1, 4):
            out = np.empty(len(pts) * 3 * channels, np.float32)
            ob = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
            prg["vdsl_grid_gradient_kernel"](q, (len(pts),), None, h, idx, data, pb, np.int32(fd),
                                          np.int32(2), np.int32(bcode), ob)
            cl.enqueue_copy(q, out, ob)
            ref = g.gradient(pts, fd_order=fd, interp=2, boundary=boundary)
            ref = (ref if channels > 1 else ref[:, :, None]).ravel()
            np.testing.assert_array_equal(out.view(np.uint32), ref.view(np.uint32))
    g.close()


@pytest.mark.parametrize("kind", ["sparse1", "sparse2"])
def test_opencl_frustum_sample_and_gradient_match_c(program, kind):
    """The frustum mapping divides and takes square roots (not promised bit-exact): OpenCL
    agrees with C to float rounding, for samples and world-space gradients."""
    ctx, q, prg = program
    mf = cl.mem_flags
    fr = Frustum(eye=(0.3, -0.2, 4.0), view=(0.1, 0.05, -1.0), up=(0, 1, 0), fov_deg=50,
                 aspect=1.25, near=1.0, far=7.0, res=(20, 16, 24))
    g = Grid((20, 16, 24), kind, block=4, frustum=fr, background=0.25)
    g.stamp(lambda p: np.where(p[:, 0] > 0.5, 0.25, p[:, 0] ** 2 - p[:, 1] * p[:, 2]),
            ((-100,) * 3, (100,) * 3))
    h, idx, data = _buffers(ctx, g)
    fb = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,
                   hostbuf=np.frombuffer(ctypes.string_at(ctypes.addressof(fr.struct),
                                                          ctypes.sizeof(fr.struct)), np.uint8))
    rng = np.random.default_rng(2)
    pts = np.ascontiguousarray(fr.cell_to_world(rng.uniform(-1, [21, 17, 25], size=(2000, 3)))
                               .astype(np.float32))
    pb = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pts)
    out = np.empty(len(pts), np.float32)
    ob = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
    prg["vdsl_frustum_sample_kernel"](q, (len(pts),), None, fb, h, idx, data, pb, np.int32(2),
                                      np.int32(0), ob)
    cl.enqueue_copy(q, out, ob)
    ref = g.sample(pts, interp=2)
    np.testing.assert_allclose(out, ref, rtol=0, atol=2e-3 * np.abs(ref).max())
    out = np.empty(len(pts) * 3, np.float32)
    ob = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
    prg["vdsl_frustum_gradient_kernel"](q, (len(pts),), None, fb, h, idx, data, pb, np.int32(2),
                                        np.int32(1), np.int32(1), ob)
    cl.enqueue_copy(q, out, ob)
    ref = g.gradient(pts, fd_order=2, interp=1, boundary="clamp")
    assert np.abs(ref).max() > 0.1
    # the mapping's rounding moves the stencil by ~1e-6 cells; the differenced trilinear field is
    # continuous, so values agree to rounding (0 of 2000 differ on PoCL; allow 2 for other
    # drivers' sqrt/division)
    bad = np.abs(out.reshape(-1, 3) - ref).max(axis=1) > 2e-3 * np.abs(ref).max()
    assert bad.sum() <= 2, bad.sum()
    g.close()
