"""vdsl.formats.image: EXR round trip with metadata, PNG preview, atomic writes."""
from __future__ import annotations

import os

import numpy as np
import pytest

from vdsl.formats.image import Image, read_exr


def _img():
    rng = np.random.default_rng(1)
    a = rng.random((5, 7, 1)).astype(np.float32)
    rgb = rng.random((5, 7, 3)).astype(np.float32) * a * 3.0      # premultiplied, HDR
    return Image(np.concatenate([rgb, a], axis=2), {"vdsl.step": 0.01, "vdsl.note": "héllo"})


def test_exr_round_trip(tmp_path):
    img = _img()
    p = img.write(tmp_path / "out.exr")
    back = read_exr(p)
    assert back.rgba.dtype == np.float32 and back.rgba.shape == (5, 7, 4)
    assert np.array_equal(back.rgba, img.rgba)                    # float32 lossless
    assert back.metadata["vdsl.step"] == "0.01"
    assert back.metadata["vdsl.note"] == "héllo"
    assert back.rgba[0, 0, 0] == img.rgba[0, 0, 0]                 # top row first


def test_exr_write_is_atomic(tmp_path, monkeypatch):
    img = _img()
    p = tmp_path / "out.exr"
    img.write(p)
    before = p.read_bytes()
    import OpenEXR

    class Boom(Exception):
        pass

    def broken(*a, **k):
        raise Boom()
    monkeypatch.setattr(OpenEXR, "File", broken)
    with pytest.raises(Boom):
        Image(np.zeros((2, 2, 4), np.float32)).write(p)
    assert p.read_bytes() == before                                 # old file untouched
    assert sorted(os.listdir(tmp_path)) == ["out.exr"]              # no temp left behind


def test_png_preview(tmp_path):
    from PIL import Image as PILImage
    rgba = np.zeros((2, 3, 4), np.float32)
    rgba[0, 0] = (0.5, 0.5, 0.5, 1.0)        # mid grey -> sRGB 188
    rgba[0, 1] = (4.0, 0.0, 0.0, 1.0)        # HDR clamps to 255
    rgba[1, 2] = (np.nan, 0.0, 0.0, 1.0)     # never crashes
    img = Image(rgba, {"vdsl.kappa": "8"})
    p = img.write_png(tmp_path / "prev.png")
    px = np.asarray(PILImage.open(p))
    assert px.shape == (2, 3, 3)
    assert tuple(px[0, 0]) == (188, 188, 188)
    assert tuple(px[0, 1]) == (255, 0, 0)
    assert tuple(px[1, 2]) == (0, 0, 0)
    assert PILImage.open(p).text["vdsl.kappa"] == "8"
    # write() with a .png suffix writes the preview
    img.write(tmp_path / "also.png")
    assert (tmp_path / "also.png").exists()


def test_shape_checked():
    with pytest.raises(ValueError):
        Image(np.zeros((4, 4, 3), np.float32))


def test_written_files_honour_the_umask(tmp_path):
    import os
    import numpy as np
    from vdsl.formats.image import Image
    old = os.umask(0o022)
    try:
        p = Image(np.zeros((2, 2, 4), np.float32)).write(tmp_path / "a.exr")
    finally:
        os.umask(old)
    assert (p.stat().st_mode & 0o777) == 0o644
