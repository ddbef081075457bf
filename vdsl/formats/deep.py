"""Deep images: per-pixel lists of volume samples, written as OpenEXR deep scanline files.

    deep = img.deep                     # from a render with deep=True (vdslc render --deep)
    deep.counts                         # (H, W) uint32 samples per pixel, <= deep_samples
    deep.samples                        # (N, 6) float32 [Z, ZBack, R, G, B, A], pixel after
                                        # pixel (row 0 = top), front to back in each
    deep.flatten()                      # (H, W, 4) float32: the samples composited with over
    deep.write("out.deep.exr")          # channels R, G, B, A, Z, ZBack (all FLOAT)
    back = read_deep("out.deep.exr")

Each sample is a volume sample in the sense of OpenEXR's "Interpreting OpenEXR Deep Pixels":
a segment [Z, ZBack] of the pixel's ray, with alpha A and premultiplied colour R, G, B as if
the segment were alone, so that compositing the samples front to back with over gives the
pixel. Z and ZBack are camera-space depths (the z of OpenEXR's worldToCamera, written in the
same header), not distances along the ray. How the marcher makes them: runtime_c/march.c
(vdsl_deep_add) and docs/deep.md. Writes are atomic (core/fileio.py).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vdsl.core.fileio import atomic_writer
from vdsl.formats.image import exr_header

CHANNELS = ("Z", "ZBack", "R", "G", "B", "A")   # the columns of DeepImage.samples


class DeepImage:
    def __init__(self, counts, samples, metadata: dict | None = None,
                 attributes: dict | None = None):
        self.counts = np.ascontiguousarray(counts, dtype=np.uint32)
        self.samples = np.ascontiguousarray(samples, dtype=np.float32).reshape(-1, 6)
        if self.counts.ndim != 2 or int(self.counts.sum()) != len(self.samples):
            raise ValueError(f"{int(self.counts.sum())} samples counted, {len(self.samples)} given")
        self.metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self.attributes = dict(attributes or {})

    @classmethod
    def from_padded(cls, counts, padded, metadata=None, attributes=None) -> "DeepImage":
        """From the marcher's buffers: counts (H, W), padded (H, W, cap, 6) whose first
        counts[y, x] samples of each pixel are used."""
        counts = np.asarray(counts)
        cap = padded.shape[2]
        keep = np.arange(cap)[None, None, :] < counts[..., None]
        return cls(counts, padded[keep], metadata, attributes)

    @property
    def height(self) -> int:
        return self.counts.shape[0]

    @property
    def width(self) -> int:
        return self.counts.shape[1]

    def __repr__(self):
        return f"DeepImage({self.width}x{self.height}, {len(self.samples)} samples)"

    def pixel(self, x: int, y: int) -> np.ndarray:
        """The samples of pixel (x, y) as (n, 6) [Z, ZBack, R, G, B, A]."""
        off = self._offsets()
        i = y * self.width + x
        return self.samples[off[i]:off[i + 1]]

    def _offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.counts.ravel(), dtype=np.int64)])

    def flatten(self) -> np.ndarray:
        """(H, W, 4) float32: each pixel's samples sorted by Z and composited front to back,
        C = sum_i C_i prod_{j<i} (1 - A_j), A = 1 - prod_i (1 - A_i), in float64."""
        H, W = self.counts.shape
        n = self.counts.ravel().astype(np.int64)
        off = self._offsets()
        out = np.zeros((H * W, 4))
        T = np.ones(H * W)
        pix = np.repeat(np.arange(H * W), n)
        rank = np.arange(len(self.samples)) - off[:-1][pix]
        # sort by Z inside each pixel (ties keep their order); pixels keep their blocks, so
        # `rank` is again each sorted sample's position in its pixel
        order = np.lexsort((rank, self.samples[:, 0].astype(np.float64), pix))
        s = self.samples[order].astype(np.float64)
        for k in range(int(n.max()) if n.size else 0):
            m = rank == k
            p = pix[m]
            out[p, :3] += T[p, None] * s[m, 2:5]
            T[p] *= 1.0 - s[m, 5]
        out[:, 3] = 1.0 - T
        return out.reshape(H, W, 4).astype(np.float32)

    def write(self, path) -> Path:
        """An OpenEXR deep scanline file (ZIPS compression): channels R, G, B, A, Z, ZBack,
        all FLOAT, and the metadata and typed attributes of formats.image.exr_header."""
        import OpenEXR
        path = Path(path)
        header = {"compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.deepscanline}
        header.update(exr_header(self.metadata, self.attributes, path))
        H, W = self.counts.shape
        off = self._offsets().tolist()
        channels = {}
        for j, name in enumerate(CHANNELS):
            col = np.ascontiguousarray(self.samples[:, j])
            per = np.empty(H * W, dtype=object)
            # one view per pixel, element by element: a slice assignment of a list of equal-
            # length arrays would be read by numpy as a 2-D array
            for i in range(H * W):
                per[i] = col[off[i]:off[i + 1]]
            channels[name] = per.reshape(H, W)

        def writer(tmp):
            with OpenEXR.File(header, channels) as f:
                f.write(str(tmp))
        atomic_writer(path, writer)
        return path


def read_deep(path) -> DeepImage:
    """A deep scanline EXR with Z, ZBack (or Z only: ZBack = Z), R, G, B, A channels."""
    import OpenEXR
    with OpenEXR.File(str(path), separate_channels=True) as f:
        header = dict(f.header())
        ch = {name: c.pixels for name, c in f.channels().items()}
    if "Z" not in ch or "A" not in ch:
        raise ValueError(f"{path}: a deep image needs Z and A channels")
    any_ch = ch["Z"]
    H, W = any_ch.shape
    counts = np.array([[0 if p is None else len(p) for p in row] for row in any_ch], np.uint32)
    cols = []
    for name in CHANNELS:
        src = ch.get(name, ch["Z"] if name == "ZBack" else None)
        if src is None:
            cols.append(np.zeros(int(counts.sum()), np.float32))
            continue
        parts = [np.asarray(p, np.float32) for p in src.ravel() if p is not None and len(p)]
        cols.append(np.concatenate(parts) if parts else np.zeros(0, np.float32))
    meta = {k: v for k, v in header.items() if isinstance(v, str)}
    attrs = {k: v for k, v in header.items() if isinstance(v, (int, float, np.ndarray))}
    return DeepImage(counts, np.stack(cols, axis=1), meta, attrs)
