"""A NaN density during a render is counted, read as 0 and reported once with its first
location: vdsl.render (Image.nan_report) and `vdslc render` (one warning line on stderr)."""
import subprocess
import sys

import numpy as np

import vdsl
from vdsl.rendering.frame import render

SRC = """
volume v { density = log(x.x) + 1; emission = rgb(1, 1, 1); bounds = aabb((-1, -1, -1), (1, 1, 1)) }
camera c { eye = (0, 0, 4); look_at = (0, 0, 0); fov = 40 deg; near = 0.1; far = 10 }
render { width = 12; height = 8; step = 0.05; kappa = 0.5 }
"""


def test_render_reports_nan_once_with_location():
    img = render(vdsl.loads(SRC), backend="c")
    assert np.isfinite(img.rgba).all()
    assert img.stats.nan_count > 0 and img.nan_report
    x, y, z = img.stats.first_nan
    assert x < 0 and -1 <= y <= 1 and -1 <= z <= 1        # log of a negative number
    assert str(img.stats.nan_count) in img.nan_report
    assert img.rgba[..., 3].max() > 0                      # the x > 0 half still renders


def test_vdslc_render_warns_on_stderr(tmp_path):
    f = tmp_path / "nan.vol"
    f.write_text(SRC)
    r = subprocess.run([sys.executable, "-m", "vdsl.cli", "render", str(f), "-o", str(tmp_path / "o.exr")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lines = [l for l in r.stderr.splitlines() if "NaN" in l]
    assert len(lines) == 1 and lines[0].startswith("vdslc: warning:")


def test_zero_area_is_a_clear_error(tmp_path):
    from vdsl.core.errors import VolError
    import pytest
    with pytest.raises(VolError, match="width"):
        vdsl.loads(SRC.replace("width = 12", "width = 0"))
    f = tmp_path / "z.vol"
    f.write_text(SRC)
    r = subprocess.run([sys.executable, "-m", "vdsl.cli", "render", str(f), "-o", str(tmp_path / "o.exr"),
                        "--width", "-3"], capture_output=True, text=True)
    assert r.returncode == 1 and "positive size" in r.stderr
    # 0 is a size, not "not given" (it once fell back to the script's width)
    with pytest.raises(VolError, match="positive size"):
        render(vdsl.loads(SRC), width=0)
