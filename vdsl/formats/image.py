"""Rendered images: float32 RGBA, premultiplied, alpha = 1 - T, stored top row first.

    img = Image(rgba, {"vdsl.step": "0.01"})
    img.write("out.exr")          # float32 R, G, B, A channels; metadata as string attributes
    img.write_png("out.png")      # tone-mapped 8-bit preview (exposure, clamp, sRGB)
    back = read_exr("out.exr")    # Image with the metadata read back

Every write goes to a temporary file in the destination folder, then os.replace: a reader never
sees a half-written file, and a failed write leaves any previous file untouched.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vdsl.core.fileio import atomic_writer

_STANDARD = {"channels", "compression", "dataWindow", "displayWindow", "lineOrder",
             "pixelAspectRatio", "screenWindowCenter", "screenWindowWidth", "type"}


class Image:
    """rgba: (H, W, 4) float32 premultiplied; metadata: {str: str} (values are str()-ed)."""

    def __init__(self, rgba, metadata: dict | None = None):
        a = np.asarray(rgba, dtype=np.float32)
        if a.ndim != 3 or a.shape[2] != 4:
            raise ValueError(f"rgba must have shape (H, W, 4), got {a.shape}")
        self.rgba = np.ascontiguousarray(a)
        self.metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self.stats = None

    @property
    def height(self) -> int:
        return self.rgba.shape[0]

    @property
    def width(self) -> int:
        return self.rgba.shape[1]

    @property
    def alpha(self) -> np.ndarray:
        return self.rgba[..., 3]

    def __repr__(self):
        return f"Image({self.width}x{self.height})"

    # -- EXR -----------------------------------------------------------------------------
    def write(self, path) -> Path:
        """Write an OpenEXR file (float32 RGBA, ZIP compression, metadata as string
        attributes).  A path ending in .png writes the preview instead."""
        path = Path(path)
        if path.suffix.lower() == ".png":
            return self.write_png(path)
        import OpenEXR
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        for k, v in self.metadata.items():
            if k in _STANDARD:
                k = "vdsl." + k
            header[k] = v
        channels = {"R": self.rgba[..., 0].copy(), "G": self.rgba[..., 1].copy(),
                    "B": self.rgba[..., 2].copy(), "A": self.rgba[..., 3].copy()}

        def writer(tmp):
            with OpenEXR.File(header, channels) as f:
                f.write(str(tmp))
        atomic_writer(path, writer)
        return path

    # -- PNG preview ---------------------------------------------------------------------
    def tonemapped(self, exposure: float = 0.0, background=(0.0, 0.0, 0.0)) -> np.ndarray:
        """8-bit RGB: composite the premultiplied colour over `background`, scale by
        2**exposure, clamp to [0, 1], encode with the sRGB transfer curve."""
        rgb = self.rgba[..., :3].astype(np.float64)
        a = self.rgba[..., 3:4].astype(np.float64)
        rgb = rgb + (1.0 - a) * np.asarray(background, dtype=np.float64)
        rgb = np.nan_to_num(rgb * (2.0 ** exposure), nan=0.0, posinf=1.0, neginf=0.0)
        rgb = np.clip(rgb, 0.0, 1.0)
        srgb = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * np.power(rgb, 1 / 2.4) - 0.055)
        return np.clip(np.round(srgb * 255.0), 0, 255).astype(np.uint8)

    def write_png(self, path, exposure: float = 0.0, background=(0.0, 0.0, 0.0)) -> Path:
        from PIL import Image as PILImage
        from PIL import PngImagePlugin
        path = Path(path)
        im = PILImage.fromarray(self.tonemapped(exposure, background), mode="RGB")
        info = PngImagePlugin.PngInfo()
        for k, v in self.metadata.items():
            info.add_text(k, v)
        atomic_writer(path, lambda tmp: im.save(str(tmp), format="PNG", pnginfo=info))
        return path


def read_exr(path) -> Image:
    """Read an EXR written by Image.write (or any with R, G, B[, A] float channels)."""
    import OpenEXR
    with OpenEXR.File(str(path)) as f:
        header = dict(f.header())     # the File's dict is emptied when it closes
        ch = f.channels()
        if "RGBA" in ch:
            rgba = np.asarray(ch["RGBA"].pixels, dtype=np.float32)
        elif "RGB" in ch:
            rgb = np.asarray(ch["RGB"].pixels, dtype=np.float32)
            rgba = np.concatenate([rgb, np.ones(rgb.shape[:2] + (1,), np.float32)], axis=2)
        else:
            planes = [np.asarray(ch[c].pixels, dtype=np.float32) if c in ch else None
                      for c in "RGBA"]
            if any(p is None for p in planes[:3]):
                raise ValueError(f"{path}: no R, G, B channels")
            if planes[3] is None:
                planes[3] = np.ones_like(planes[0])
            rgba = np.stack(planes, axis=2)
        rgba = np.array(rgba, dtype=np.float32, copy=True)
    meta = {k: v for k, v in header.items() if isinstance(v, str) and k not in _STANDARD}
    return Image(rgba, meta)
