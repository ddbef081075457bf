"""Deep EXR (issue 19 §2, docs/deep.md): the marcher's deep samples, their merge rule, their
depths, and the file that OpenImageIO reads. Truth: the flat image of the same march (and
OpenImageIO's own ImageBufAlgo.flatten, an independent compositor), the box's entry depth by
the slab method in float64, and the equal-opacity bin rule stated in runtime_c/march.c."""
from __future__ import annotations

import math

import numpy as np
import pytest

import OpenImageIO as oiio  # the dev extra (pyproject)

from tests.runtime import _march_helpers as H  # noqa: E402
from vdsl.formats.deep import DeepImage, read_deep  # noqa: E402
from vdsl.formats.image import read_exr  # noqa: E402
from vdsl.model.scene import Camera, Light, RenderSettings  # noqa: E402
from vdsl.model.values import AABB, Shadow  # noqa: E402
from vdsl.runtime.march import compile_scene  # noqa: E402

CAM = Camera(eye=(0.4, 0.5, 4.0), look_at=(0.0, 0.0, 0.0), fov=math.radians(40.0))
W, HT = 20, 14
BALL = "return (x*x + y*y + z*z < 1) ? 1.5*(1.05 - x*x - y*y - z*z) + 0.4*sin(9*x) : 0;"
KAPPA, STEP = 3.0, 0.04


@pytest.fixture(scope="module")
def lit():
    """A lit, emissive ball: scatter and emission both reach the deep colour."""
    pre = H.prelude(BALL, lights=1, emission="out[0] = 0.3f; out[1] = 0.1f; out[2] = 0.05f;")
    return compile_scene(pre, "c", threads=2)


def _render(scene, n, vols=(AABB((-1, -1, -1), (1, 1, 1)),), lights=None, **kw):
    lights = [Light((3, 3, 3), (4, 4, 4), shadow=Shadow("march"))] if lights is None else lights
    st = RenderSettings(width=W, height=HT, step=STEP, kappa=KAPPA, deep_samples=n, **kw)
    return scene.render(CAM, list(vols), lights, st, deep=True), \
        scene.render(CAM, list(vols), lights, st)


@pytest.mark.parametrize("n", [1, 3, 16])
def test_flattened_deep_equals_flat(lit, n):
    img, flat = _render(lit, n)
    assert np.array_equal(img.rgba.view(np.uint32), flat.rgba.view(np.uint32))  # same march
    deep = img.deep
    assert deep.counts.max() <= n
    assert deep.counts.max() == min(n, 3) if n < 16 else deep.counts.max() > 3   # bins are used
    # a pixel has samples exactly where the flat pixel saw density
    assert np.array_equal(deep.counts > 0, flat.alpha > 0)
    got = deep.flatten()
    assert flat.alpha.max() > 0.9
    np.testing.assert_allclose(got, flat.rgba, rtol=2e-5, atol=2e-6)


def test_samples_are_ordered_segments_in_bins(lit):
    n = 6
    img, flat = _render(lit, n)
    deep = img.deep
    piece_alpha = 1 - math.exp(-KAPPA * 3.0 * STEP)        # density <= 1.5 * 1.05 + 0.4 < 3
    for y in range(HT):
        for x in range(W):
            s = deep.pixel(x, y).astype(np.float64)
            if not len(s):
                continue
            assert np.all(s[:, 0] <= s[:, 1])                         # Z <= ZBack
            assert np.all(s[1:, 0] >= s[:-1, 1] - 1e-6)               # no overlap, front to back
            a = s[:, 5]
            front = 1 - np.concatenate([[1.0], np.cumprod(1 - a)])[:-1]   # alpha before each
            bins = np.minimum(np.floor(n * front + 1e-6), n - 1)
            # the ball is one segment along each ray: every new sample starts a higher bin
            assert np.all(np.diff(bins) >= 1)
            # a sample closes with the first piece whose front alpha passes its bin's upper
            # edge: the pixel's alpha there is past the edge by less than one piece's
            edge = (bins[:-1] + 1) / n
            assert np.all(front[1:] >= edge - 1e-6)
            assert np.all(front[1:] < edge + piece_alpha)


def test_depth_is_camera_space_z_of_the_box_entry():
    """A homogeneous box: each pixel's first sample starts where its ray enters the box; Z is
    that distance times the cosine to the view axis (OpenEXR's camera-space z)."""
    scene = compile_scene(H.prelude("return 0.8;", lights=0,
                                    emission="out[0] = out[1] = out[2] = 1;"), "c", threads=1)
    box = AABB((-0.7, -0.6, -0.5), (0.6, 0.5, 0.8))
    img, _ = _render(scene, 4, vols=[box], lights=[])
    eye, dirs = H.pixel_rays(CAM, W, HT)
    lo, hi = np.array(box.lo), np.array(box.hi)
    with np.errstate(divide="ignore"):
        t1, t2 = (lo - eye) / dirs, (hi - eye) / dirs
    t_in = np.minimum(t1, t2).max(axis=-1)
    t_out = np.maximum(t1, t2).min(axis=-1)
    n = -eye / np.linalg.norm(eye)
    cos = dirs @ n
    hit = t_out > t_in
    assert hit.sum() > 20 and (~hit).sum() > 0
    deep = img.deep
    for y, x in zip(*np.nonzero(hit)):
        s = deep.pixel(x, y)
        assert s[0, 0] == pytest.approx(t_in[y, x] * cos[y, x], rel=2e-6)
        assert s[-1, 1] == pytest.approx(t_out[y, x] * cos[y, x], rel=2e-6)
    assert np.all(deep.counts[~hit] == 0)


def test_empty_space_between_volumes_splits_samples():
    """Two slabs across the view with a gap: no sample spans the gap while slots remain."""
    scene = compile_scene(H.prelude("return 0.3;", volumes=2, lights=0,
                                    emission="out[0] = out[1] = out[2] = 1;"), "c", threads=1)
    near = AABB((-3, -3, 0.8), (3, 3, 1.2))
    far = AABB((-3, -3, -1.2), (3, 3, -0.8))
    img, flat = _render(scene, 8, vols=[near, far], lights=[])
    eye, dirs = H.pixel_rays(CAM, W, HT)
    n = -eye / np.linalg.norm(eye)
    cos = dirs @ n
    # along each ray (eye at z = 4, looking down): the near slab ends at z = 0.8, the far one
    # starts at z = -0.8
    t_gap0 = (0.8 - eye[2]) / dirs[..., 2] * cos
    t_gap1 = (-0.8 - eye[2]) / dirs[..., 2] * cos
    for y in range(HT):
        for x in range(W):
            s = img.deep.pixel(x, y).astype(np.float64)
            assert len(s) >= 2
            eps = 1e-5 * t_gap1[y, x]
            straddle = (s[:, 0] < t_gap1[y, x] - eps) & (s[:, 1] > t_gap0[y, x] + eps)
            assert not straddle.any()
    np.testing.assert_allclose(img.deep.flatten(), flat.rgba, rtol=2e-5, atol=2e-6)


def test_openimageio_reads_the_deep_file(lit, tmp_path):
    img, flat = _render(lit, 5)
    path = img.deep.write(tmp_path / "d.exr")
    inp = oiio.ImageInput.open(str(path))
    spec = inp.spec()
    assert spec.deep
    assert set(spec.channelnames) == {"R", "G", "B", "A", "Z", "ZBack"}
    fmts = spec.channelformats or [spec.format] * spec.nchannels
    assert all(str(f) == "float" for f in fmts)                # Z and ZBack float32 too
    assert spec.z_channel == spec.channelnames.index("Z")
    assert spec.alpha_channel == spec.channelnames.index("A")
    dd = inp.read_native_deep_image()
    inp.close()
    names = spec.channelnames
    for (x, y) in [(W // 2, HT // 2), (3, 4), (W - 2, HT - 3)]:
        ours = img.deep.pixel(x, y)
        i = y * W + x
        assert dd.samples(i) == len(ours)
        for k in range(len(ours)):
            for c, name in enumerate(("Z", "ZBack", "R", "G", "B", "A")):
                assert dd.deep_value(i, names.index(name), k) == ours[k, c]
    # OpenImageIO's own flatten (an independent compositor) gives the flat image
    buf = oiio.ImageBuf(str(path))
    fl = oiio.ImageBufAlgo.flatten(buf)
    order = [fl.spec().channelnames.index(c) for c in "RGBA"]
    np.testing.assert_allclose(fl.get_pixels(oiio.FLOAT)[..., order], flat.rgba,
                               rtol=2e-5, atol=2e-6)
    # and our reader gives the samples back bit for bit, with the header's typed attributes
    back = read_deep(path)
    assert np.array_equal(back.counts, img.deep.counts)
    assert np.array_equal(back.samples.view(np.uint32), img.deep.samples.view(np.uint32))
    assert back.attributes["worldToCamera"].shape == (4, 4)


def test_deep_needs_the_c_marcher():
    cl = compile_scene(H.prelude(BALL, lights=0, emission="out[0] = out[1] = out[2] = 1;"),
                       "opencl")
    with pytest.raises(ValueError, match="c and llvm"):
        cl.render(CAM, [AABB((-1, -1, -1), (1, 1, 1))], [],
                  RenderSettings(width=4, height=4), deep=True)


def test_script_render_with_deep_llvm_and_cli(tmp_path):
    import vdsl
    from vdsl.cli.main import main
    src = tmp_path / "s.vol"
    src.write_text("sdf ball = sphere(radius = 1.0)\n"
                   "volume v { density = ramp(ball, 0, 0.2); emission = rgb(1, 0.5, 0.2) }\n"
                   "camera c { eye = (0, 0, 4); look_at = (0, 0, 0) }\n"
                   "render { width = 12; height = 10; step = 0.03; kappa = 2; deep_samples = 3 }\n")
    prog = vdsl.load(str(src))
    img = vdsl.render(prog, backend="llvm", deep=True)     # the LLVM scene marches with march.c
    assert img.deep.counts.max() == 3
    np.testing.assert_allclose(img.deep.flatten(), img.rgba, rtol=2e-5, atol=2e-6)
    out, deep = tmp_path / "f.exr", tmp_path / "d.exr"
    assert main(["render", str(src), "-o", str(out), "--deep", str(deep), "--backend", "c"]) == 0
    back = read_deep(deep)
    assert back.metadata["vdsl.source"] == "s.vol"          # relative to the EXR's folder
    np.testing.assert_allclose(back.flatten(), read_exr(out).rgba, rtol=2e-5, atol=2e-6)
    assert main(["render", str(src), "-o", str(out), "--deep", str(deep),
                 "--backend", "opencl"]) == 2


def test_uniform_counts_round_trip(tmp_path):
    """Every pixel with the same number of samples (numpy must not read them as a 2-D block)."""
    rng = np.random.default_rng(3)
    for k in (1, 2):
        counts = np.full((3, 4), k)
        s = rng.random((12 * k, 6)).astype(np.float32)
        s[:, 1] = s[:, 0] + 1
        back = read_deep(DeepImage(counts, s).write(tmp_path / f"u{k}.exr"))
        assert np.array_equal(back.counts, counts) and np.array_equal(back.samples, s)


def test_deep_image_checks_its_counts():
    with pytest.raises(ValueError):
        DeepImage(np.ones((2, 2)), np.zeros((3, 6)))
