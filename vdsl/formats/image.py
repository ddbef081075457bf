"""Rendered images: float32 RGBA, premultiplied, alpha = 1 - T, stored top row first.

    img = Image(rgba, {"vdsl.step": "0.01"}, {"vdsl.camera.fov_degrees": 40.0})
    img.write("out.exr")          # float32 R, G, B, A channels; metadata as string attributes,
                                  # `attributes` typed (float, int, V3f, M44f, string)
    img.write_png("out.png")      # tone-mapped 8-bit preview (exposure, clamp, sRGB)
    back = read_exr("out.exr")    # Image with the metadata (and typed attributes) read back

Typed attributes (`Image.attributes`): a Python float is an EXR float, an int an int, a str a
string, 3 numbers a V3f, a 4x4 array an M44f, a pathlib.PurePath a string holding the path
relative to the folder the EXR is written to (so a script and its render can move together).
`render_attributes` builds the standard ones compositors read (OpenEXR's worldToCamera,
worldToNDC, software, comments, capDate, utcOffset) and vdsl's camera, lights and settings.

Every write goes to a temporary file in the destination folder, then os.replace: a reader never
sees a half-written file, and a failed write leaves any previous file untouched.
"""
from __future__ import annotations

import math
import os
import time
from pathlib import Path, PurePath

import numpy as np

from vdsl.core.fileio import atomic_writer
from vdsl.model.scene import camera_frame

_STANDARD = {"channels", "compression", "dataWindow", "displayWindow", "lineOrder",
             "pixelAspectRatio", "screenWindowCenter", "screenWindowWidth", "type"}


class Image:
    """rgba: (H, W, 4) float32 premultiplied; metadata: {str: str} (values are str()-ed);
    attributes: {str: typed value} written as typed EXR attributes (module docstring)."""

    def __init__(self, rgba, metadata: dict | None = None, attributes: dict | None = None):
        a = np.asarray(rgba, dtype=np.float32)
        if a.ndim != 3 or a.shape[2] != 4:
            raise ValueError(f"rgba must have shape (H, W, 4), got {a.shape}")
        self.rgba = np.ascontiguousarray(a)
        self.metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self.attributes = dict(attributes or {})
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
        header.update(exr_header(self.metadata, self.attributes, path))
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


def _typed(value, folder: Path):
    """A typed attribute value as the OpenEXR module writes it (module docstring)."""
    if isinstance(value, PurePath):
        return Path(os.path.relpath(os.path.abspath(value), os.path.abspath(folder))).as_posix()
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, str):
        return value
    a = np.asarray(value, dtype=np.float32)
    if a.shape in ((3,), (4, 4)):
        return np.ascontiguousarray(a)
    raise ValueError(f"cannot write {value!r} as an EXR attribute")


def exr_header(metadata: dict, attributes: dict, path) -> dict:
    """The header entries of an EXR at `path`: metadata as strings (a name the format reserves
    is prefixed with vdsl.), then the typed attributes (which win over a string of the same
    name)."""
    folder = Path(path).parent
    header = {}
    for k, v in metadata.items():
        header["vdsl." + k if k in _STANDARD else k] = v
    for k, v in attributes.items():
        header["vdsl." + k if k in _STANDARD else k] = _typed(v, folder)
    return header


# ------------------------------------------------------------------------------------------
# the attributes compositors read
# ------------------------------------------------------------------------------------------
def world_to_camera(camera, width: int, height: int) -> np.ndarray:
    """OpenEXR's worldToCamera (M44f, row vectors: p_cam = [x y z 1] M) for the marcher's
    camera. OpenEXR's camera space (RenderMan's) is left-handed: origin at the eye, +x right
    and +y up in the image, +z the viewing direction, so objects in front have z > 0: the rows
    of the rotation are the marcher's u, v, n (model.scene.camera_frame)."""
    eye, n, u, v, _, _ = camera_frame(camera, width, height)
    m = np.zeros((4, 4))
    m[:3, 0], m[:3, 1], m[:3, 2] = u, v, n
    m[3, :3] = [-np.dot(eye, u), -np.dot(eye, v), -np.dot(eye, n)]
    m[3, 3] = 1.0
    return m


def camera_to_ndc(camera, width: int, height: int) -> np.ndarray:
    """Camera space to OpenEXR's NDC (row vectors; divide by w): x right and y DOWN, (0, 0)
    the top-left and (1, 1) the bottom-right corner of the display window, matching the
    marcher's ray through pixel (px, py): ndc = ((px + 1/2)/W, (py + 1/2)/H). z/w is 0 at the
    camera's near distance and 1 at its far one (along the view axis); with far <= near (an
    empty range the checker refuses but the Python API renders as an empty image) z/w is 0."""
    _, _, _, _, tu, tv = camera_frame(camera, width, height)
    nr, fr = float(camera.near), float(camera.far)
    p = np.zeros((4, 4))
    p[0, 0] = 0.5 / tu
    p[1, 1] = -0.5 / tv
    p[2, 0] = p[2, 1] = 0.5
    if fr > nr:
        p[2, 2] = fr / (fr - nr)
        p[3, 2] = -fr * nr / (fr - nr)
    p[2, 3] = 1.0
    return p


def cap_date(seconds: float | None = None) -> tuple[str, float]:
    """OpenEXR's capDate ("YYYY:MM:DD HH:MM:SS", local time) and utcOffset (seconds,
    UTC = local time + utcOffset) of the moment `seconds` (default now)."""
    t = time.time() if seconds is None else seconds
    lt = time.localtime(t)
    return time.strftime("%Y:%m:%d %H:%M:%S", lt), float(-lt.tm_gmtoff)


def _version() -> str:
    """vdsl's version, from the installed distribution (not `vdsl.__version__`: the package's
    __init__ imports the api layer, above this one)."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("vdsl")
    except PackageNotFoundError:
        return "unknown"


def _v3(p):
    return tuple(float(c) for c in p)


def render_attributes(camera, volumes, lights, settings, stats=None,
                      when: float | None = None) -> dict:
    """The typed attributes of a render: OpenEXR's standard ones (worldToCamera, worldToNDC,
    software, comments, capDate, utcOffset) and vdsl's camera (vdsl.camera.*), settings
    (vdsl.render.*), lights (vdsl.light.I.*) and volume boxes (vdsl.volume.I.*), all in world
    coordinates, angles in degrees. (The backend is string metadata, vdsl.backend: the
    rendering layer knows it better than the marcher, which runs LLVM scenes as C ones.)"""
    W, H = int(settings.width), int(settings.height)
    w2c = world_to_camera(camera, W, H)
    date, offset = cap_date(when)
    cam_name = getattr(camera, "name", "") or ""
    a = {
        "software": f"vdsl {_version()}",
        "comments": (f"vdsl volume render: {len(volumes)} volume(s), {len(lights)} light(s), "
                     f"{W}x{H}"),
        "capDate": date,
        "utcOffset": offset,
        "worldToCamera": w2c,
        "worldToNDC": w2c @ camera_to_ndc(camera, W, H),
        "vdsl.camera.name": cam_name,
        "vdsl.camera.eye": _v3(camera.eye),
        "vdsl.camera.up": _v3(camera.up),
        "vdsl.camera.fov_degrees": math.degrees(camera.fov),
        "vdsl.camera.aspect": float(camera.aspect if camera.aspect else W / H),
        "vdsl.camera.near": float(camera.near),
        "vdsl.camera.far": float(camera.far),
    }
    if camera.look_at is not None and camera.direction is None:
        a["vdsl.camera.look_at"] = _v3(camera.look_at)
    else:
        a["vdsl.camera.direction"] = _v3(camera_frame(camera, W, H)[1])
    s = settings
    a.update({
        "vdsl.render.width": W, "vdsl.render.height": H,
        "vdsl.render.step": float(s.step), "vdsl.render.kappa": float(s.kappa),
        "vdsl.render.threshold": float(s.threshold),
        "vdsl.render.shadow_step": float(s.shadow_step if s.shadow_step else s.step),
        "vdsl.render.phase": s.phase.kind,
        "vdsl.render.transmittance": s.transmittance.kind,
        "vdsl.render.jitter": int(bool(s.jitter)),
        "vdsl.render.seed": int(s.seed), "vdsl.render.frame": int(s.frame),
        "vdsl.render.origin": _v3(s.origin),
        "vdsl.render.deep_samples": int(s.deep_samples),
    })
    if s.precision:
        a["vdsl.render.precision"] = s.precision
    for k in ("g", "mu", "n"):
        if getattr(s.phase, k) is not None:
            a[f"vdsl.render.phase_{k}"] = float(getattr(s.phase, k))
    if s.transmittance.samples is not None:
        a["vdsl.render.transmittance_samples"] = int(s.transmittance.samples)
    for i, l in enumerate(lights):
        pre = f"vdsl.light.{i}."
        a[pre + "name"] = getattr(l, "name", "") or ""
        a[pre + "position"] = _v3(l.position)
        a[pre + "color"] = _v3(l.color)
        a[pre + "shadow"] = l.shadow.kind
        if l.shadow.voxel is not None:
            a[pre + "shadow_voxel"] = float(l.shadow.voxel)
        a[pre + "falloff"] = int(getattr(l, "falloff", 0))     # exponent p: c^L / D^p
    for i, v in enumerate(volumes):
        a[f"vdsl.volume.{i}.lo"] = _v3(v.lo)
        a[f"vdsl.volume.{i}.hi"] = _v3(v.hi)
    if stats is not None:
        a["vdsl.render_seconds"] = float(stats.render_seconds)
        a["vdsl.dsm_seconds"] = float(stats.dsm_seconds)
    return a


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
    attrs = {k: v for k, v in header.items()
             if k not in _STANDARD and isinstance(v, (int, float, np.ndarray))}
    return Image(rgba, meta, attrs)
