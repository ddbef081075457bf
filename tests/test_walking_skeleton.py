"""The walking skeleton (issue 2): examples/sphere.vol through every layer, against closed forms."""
import math
from pathlib import Path

import numpy as np
import pytest

import vdsl
from vdsl.formats.image import read_exr

ROOT = Path(__file__).resolve().parents[1]
SPHERE = ROOT / "examples" / "sphere.vol"


@pytest.mark.parametrize("backend", ["c", "llvm", "opencl", "numpy"])
def test_ball_value_and_gradient_on_every_backend(backend):
    f = vdsl.load(SPHERE).field("ball", backend=backend)
    p = np.random.default_rng(2).uniform(-2, 2, size=(500, 3))
    r = np.linalg.norm(p, axis=1)
    assert np.allclose(f(p), 1 - r, rtol=0, atol=2e-6)
    assert np.allclose(f.grad(p), -p / r[:, None], rtol=0, atol=2e-6)


def centre_optical_depth():
    """∫ ρ ds along the axis: ρ = ramp(1 - |s|, 0, 0.1) = clamp(10 (1 - |s|), 0, 1) for |s| <= 1.

    Each half: the ramp from |s| = 1 to 0.9 contributes 0.05, the flat part 0.9: 2 × 0.95 = 1.9.
    """
    return 2 * (0.9 + 0.1 / 2)


@pytest.mark.parametrize("backend", ["c", "opencl"])
def test_centre_pixel_alpha_is_the_closed_form(backend, tmp_path):
    prog = vdsl.load(SPHERE)
    img = vdsl.render(prog, backend=backend, width=129, height=129)   # odd: a pixel on the axis
    kappa = prog.checked.render.kappa
    want = 1 - math.exp(-kappa * centre_optical_depth())
    r, g, b, a = img.rgba[64, 64]
    assert a == pytest.approx(want, abs=1e-3)
    assert r == pytest.approx(a, abs=1e-5) and g == pytest.approx(a, abs=1e-5) and b == pytest.approx(a, abs=1e-5)
    assert np.all(np.isfinite(img.rgba))
    assert img.rgba[0, 0, 3] == 0.0          # the corner ray misses the ball
    out = tmp_path / "sphere.exr"
    img.write(out)
    back = read_exr(out)
    assert np.array_equal(back.rgba, img.rgba)


def test_vdslc_render_writes_exr_and_preview(tmp_path):
    from vdsl.cli import main
    exr, png = tmp_path / "s.exr", tmp_path / "s.png"
    assert main(["render", str(SPHERE), "-o", str(exr), "--preview", str(png), "--width", "32",
                 "--height", "32"]) == 0
    img = read_exr(exr)
    assert img.rgba.shape == (32, 32, 4) and img.rgba[16, 16, 3] > 0.5
    assert png.stat().st_size > 0


def test_llvm_render_matches_c_render():
    prog = vdsl.load(SPHERE)
    a = vdsl.render(prog, backend="c", width=33, height=33).rgba
    b = vdsl.render(prog, backend="llvm", width=33, height=33).rgba
    assert np.allclose(a, b, atol=1e-5)


def test_progress_bar_only_when_asked_or_on_a_terminal(capsys):
    prog = vdsl.load(SPHERE)
    vdsl.render(prog, width=16, height=16)              # stderr is not a terminal here
    assert capsys.readouterr().err == ""
    a = vdsl.render(prog, width=16, height=16, progress=True).rgba
    err = capsys.readouterr().err
    assert "march" in err and "row" in err
    assert np.array_equal(a, vdsl.render(prog, width=16, height=16).rgba)
