"""OpenVDB files: the format's constants, its error and VdbGrid, the grid as the file holds it
(vdsl/formats/vdb/__init__.py describes the format)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vdsl.core.errors import NOWHERE, VolError

MAGIC = 0x56444220
FILE_VERSION = 224            # what OpenVDB 10 writes
MIN_VERSION = 222             # node-mask compression: the layout read here
LIBRARY_VERSION = (10, 0)
COMPRESS_NONE, COMPRESS_ZIP, COMPRESS_ACTIVE_MASK, COMPRESS_BLOSC = 0, 1, 2, 4
COMPRESSIONS = {"none": COMPRESS_ACTIVE_MASK, "zip": COMPRESS_ZIP | COMPRESS_ACTIVE_MASK,
                "blosc": COMPRESS_BLOSC | COMPRESS_ACTIVE_MASK, "raw": COMPRESS_NONE}
FOG, LEVEL_SET = "fog volume", "level set"
HALF_SUFFIX = "_HalfFloat"
SEP = "\x1e"                  # OpenVDB's separator of a unique name's instance suffix

# value type name -> (NumPy scalar dtype, components)
VALUE_TYPES = {"float": ("<f4", 1), "double": ("<f8", 1), "vec3s": ("<f4", 3),
                "vec3d": ("<f8", 3)}
# node log2 dims of tree 5-4-3: total log2 extent of each level
LOG2 = {"leaf": 3, "int1": 4, "int2": 5}
TOTAL_LOG2 = {"leaf": 3, "int1": 7, "int2": 12}
# metadata value types of fixed size -> struct format (the file's little-endian layout)
META_SCALARS = {"bool": "<?", "int32": "<i", "int64": "<q", "float": "<f", "double": "<d",
                 "vec2i": "<2i", "vec2s": "<2f", "vec2d": "<2d", "vec3i": "<3i", "vec3s": "<3f",
                 "vec3d": "<3d", "vec4i": "<4i", "vec4s": "<4f", "vec4d": "<4d",
                 "mat4s": "<16f", "mat4d": "<16d"}


class VdbFileError(VolError):
    """A .vdb file that cannot be read (truncated, corrupt, or using an unsupported feature),
    or grids that cannot be written. The message names the file."""

    def __init__(self, message: str, filename: str = "<vdb>"):
        super().__init__(message, NOWHERE, filename, None)

    def format(self) -> str:
        # a binary file has no lines: "FILE: error: what", the message naming the file
        head = f"{self.filename}: "
        what = self.message[len(head):] if self.message.startswith(head) else self.message
        return f"{self.filename}: error: {what}"


@dataclass
class VdbGrid:
    """One grid of a VDB file, leaves as arrays.

    origins: (n,3) int32 index-space origins of the 8^3 leaves (multiples of 8);
    values: (n,512) float32 (or (n,512,3)) voxel values, voxel (i,j,k) of a leaf at
    i*64 + j*8 + k (OpenVDB's order: x slowest); active: (n,512) bool;
    tiles: (m,) records of constant regions above the leaves: origin (3 int), log2 size
    (3, 7 or 12), value, active — kept when active or different from the background;
    world = index * voxel_size + translation (voxel centres at integer indices)."""
    name: str
    origins: np.ndarray
    values: np.ndarray
    active: np.ndarray
    background: object = 0.0
    grid_class: str = FOG
    voxel_size: tuple = (1.0, 1.0, 1.0)
    translation: tuple = (0.0, 0.0, 0.0)
    metadata: dict = field(default_factory=dict)
    tiles: list = field(default_factory=list)
    value_type: str = "float"
    half: bool = False
    map_type: str = "UniformScaleMap"
    compression: int = COMPRESS_BLOSC | COMPRESS_ACTIVE_MASK

    @property
    def channels(self) -> int:
        return 1 if self.values.ndim == 2 else int(self.values.shape[2])

    @property
    def active_voxel_count(self) -> int:
        n = int(self.active.sum())
        for t in self.tiles:
            if t[3]:
                n += 1 << (3 * t[1])
        return n

    def active_bbox(self):
        """(lo, hi) inclusive index bounds of the active voxels (and active tiles); None if empty."""
        lo, hi = [], []
        if len(self.origins):
            o = np.asarray(self.origins, np.int64)
            full = self.active.all(axis=1)          # a full leaf's box is the leaf's
            if full.any():
                lo.append(o[full].min(axis=0))
                hi.append(o[full].max(axis=0) + 7)
            li = np.nonzero(~full & self.active.any(axis=1))[0]
            if len(li):
                a = self.active[li].reshape(-1, 8, 8, 8)
                for_axis = [a.any(axis=(2, 3)), a.any(axis=(1, 3)), a.any(axis=(1, 2))]
                first = np.stack([np.argmax(x, axis=1) for x in for_axis], 1)
                last = 7 - np.stack([np.argmax(x[:, ::-1], axis=1) for x in for_axis], 1)
                lo.append((o[li] + first).min(axis=0))
                hi.append((o[li] + last).max(axis=0))
        for (o, l2, _v, act) in self.tiles:
            if act:
                lo.append(np.asarray(o))
                hi.append(np.asarray(o) + (1 << l2) - 1)
        if not lo:
            return None
        return (tuple(int(v) for v in np.min(lo, axis=0)),
                tuple(int(v) for v in np.max(hi, axis=0)))

    def index_to_world(self, ijk):
        return np.asarray(ijk, float) * np.asarray(self.voxel_size) + np.asarray(self.translation)

