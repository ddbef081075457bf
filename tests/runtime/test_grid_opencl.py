"""OpenCL lookups (kernels/grid.cl over runtime_c/grid_lookup.h) equal the C ones bit for bit."""
import numpy as np
import pytest

from vdsl.resources import kernels_dir, runtime_dir
from vdsl.runtime.grid import Grid

cl = pytest.importorskip("pyopencl")


@pytest.fixture(scope="module")
def program():
    from vdsl.runtime.opencl_device import get_context, get_queue
    ctx = get_context()
    src = (kernels_dir() / "grid.cl").read_text()
    prg = cl.Program(ctx, src).build(options=["-I", str(runtime_dir())])
    kernels = {n: cl.Kernel(prg, n) for n in ("vdsl_grid_lookup_kernel", "vdsl_grid_sample_kernel",
                                              "vdsl_grid_gradient_kernel")}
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
    prg["vdsl_grid_lookup_kernel"](q, (len(ijk),), None, h, idx, data, ib, ob)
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
