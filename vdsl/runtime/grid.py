"""ctypes bindings for the C grid runtime (runtime_c/grid.{h,c}); see docs/grids.md.

    g = Grid((512, 512, 512), kind="sparse2", block=8, voxel_size=2/512, origin=(-1, -1, -1))
    g.stamp(field, box=((-.5,) * 3, (.5,) * 3), blend="max", interval=bounds)
    g.sample(points, interp=2)          # Lagrange order 2 (4 taps per axis)
    g.gradient(points, fd_order=4)
    g.data, g.index                     # zero-copy NumPy views of the C arrays

Memory is owned by C and freed by close() / __del__. NumPy views alias C memory: they are
valid until the next call that may allocate (set, stamp, shrink_to_fit) or close(); take fresh
ones afterwards.

dtype=np.float64 selects a float64 build of the same C source (-DVDSL_GRID_DOUBLE), used by
the exactness tests; float32 is the production layout shared with OpenCL.
"""
from __future__ import annotations

import ctypes as C
from typing import Callable, Sequence

import numpy as np

from vdsl.toolchain.cbuild import load_library
from vdsl.core.resources import runtime_dir

KINDS = {"dense": 0, "sparse1": 1, "one": 1, "one-level": 1, "sparse2": 2, "two": 2,
         "two-level": 2}
KIND_NAMES = {0: "dense", 1: "sparse1", 2: "sparse2"}
BLENDS = {"add": 0, "replace": 1, "max": 2, "min": 3, "alpha": 4}
BOUNDARIES = {"background": 0, "clamp": 1}

_libs: dict[bool, C.CDLL] = {}


def _real(double: bool):
    return C.c_double if double else C.c_float


def header_struct(double: bool):
    R = _real(double)

    class Header(C.Structure):
        _fields_ = [("nvoxels", C.c_int64), ("ntop", C.c_int64), ("index_len", C.c_int64),
                    ("data_len", C.c_int64), ("kind", C.c_int32), ("channels", C.c_int32),
                    ("log2_block", C.c_int32), ("log2_tile", C.c_int32),
                    ("nx", C.c_int32), ("ny", C.c_int32), ("nz", C.c_int32),
                    ("bx", C.c_int32), ("by", C.c_int32), ("bz", C.c_int32),
                    ("tx", C.c_int32), ("ty", C.c_int32), ("tz", C.c_int32),
                    ("nblocks", C.c_int32), ("ntiles", C.c_int32), ("pad0", C.c_int32),
                    ("background", R * 4), ("origin", R * 3), ("voxel_size", R * 3),
                    ("inv_voxel_size", R * 3), ("pad1", R * 3)]
    return Header


def frustum_struct(double: bool):
    R = _real(double)

    class Frustum(C.Structure):
        _fields_ = [("eye", R * 3), ("n", R * 3), ("u", R * 3), ("v", R * 3),
                    ("tan_half_fov", R), ("inv_tan_half_fov", R), ("aspect", R), ("dnear", R),
                    ("dfar", R), ("inv_depth", R), ("pad0", R), ("pad1", R),
                    ("res", R * 3), ("pad2", R)]
    return Frustum


def particle_stamp_struct(double: bool):
    R = _real(double)

    class ParticleStamp(C.Structure):
        _fields_ = [("n", C.c_int64), ("pos", C.POINTER(R)), ("rot", C.POINTER(R)),
                    ("scale", C.POINTER(R)), ("weight", C.POINTER(R)),
                    ("support_lo", R * 3), ("support_hi", R * 3), ("pad", R),
                    ("value_power", R), ("band", R), ("alpha", R), ("value_scale", R),
                    ("blend", C.c_int32), ("splat", C.c_int32), ("threads", C.c_int32),
                    ("pad0", C.c_int32), ("mask_lo", C.POINTER(R)), ("mask_hi", C.POINTER(R)),
                    ("mask_box_lo", R * 3), ("mask_box_hi", R * 3), ("mask_n", C.c_int32 * 3),
                    ("pad1", C.c_int32)]
    return ParticleStamp


def batch_fn_type(double: bool = False):
    """ctypes type of vdsl_batch_fn: void (*)(int64_t n, const float *xyz, float *out)."""
    R = _real(double)
    return C.CFUNCTYPE(None, C.c_int64, C.POINTER(R), C.POINTER(R))


def interval_fn_type(double: bool = False):
    """ctypes type of vdsl_interval_fn: void (*)(const float lo[3], const float hi[3], float *out)."""
    R = _real(double)
    return C.CFUNCTYPE(None, C.POINTER(R), C.POINTER(R), C.POINTER(R))


def library(double: bool = False) -> C.CDLL:
    """The compiled grid runtime (cached by content hash)."""
    lib = _libs.get(double)
    if lib is not None:
        return lib
    rt = runtime_dir()
    lib = load_library({"grid.c": (rt / "grid.c").read_text(),
                        "particles.c": (rt / "particles.c").read_text()},
                       name="vdsl_grid64" if double else "vdsl_grid", include_dirs=[rt],
                       extra_flags=["-DVDSL_GRID_DOUBLE"] if double else [])
    R = _real(double)
    P, RP, I64, I32, VP = C.POINTER, C.POINTER(R), C.c_int64, C.c_int32, C.c_void_p
    sigs = {
        "vdsl_grid_create": (VP, [C.c_int, I32, I32, I32, C.c_int, C.c_int, C.c_int, RP, RP, RP]),
        "vdsl_grid_destroy": (None, [VP]),
        "vdsl_grid_set": (C.c_int, [VP, I64, I64, I64, RP]),
        "vdsl_grid_get": (C.c_int, [VP, I64, I64, I64, RP]),
        "vdsl_grid_set_many": (I64, [VP, I64, P(I64), RP]),
        "vdsl_grid_get_many": (None, [VP, I64, P(I64), RP]),
        "vdsl_grid_sample_many": (C.c_int, [VP, VP, I64, RP, C.c_int, C.c_int, RP]),
        "vdsl_grid_gradient_many": (C.c_int, [VP, I64, RP, C.c_int, C.c_int, C.c_int, RP]),
        "vdsl_frustum_gradient_many": (C.c_int, [VP, VP, I64, RP, C.c_int, C.c_int, C.c_int, RP]),
        "vdsl_grid_nonfinite_replaced": (I64, []),
        "vdsl_grid_stamp": (C.c_int, [VP, VP, VP, VP, RP, RP, C.c_int, R]),
        "vdsl_frustum_init": (None, [VP, RP, RP, RP, R, R, R, R, I32, I32, I32]),
        "vdsl_frustum_world_to_cell_many": (None, [VP, I64, RP, RP]),
        "vdsl_frustum_cell_to_world_many": (None, [VP, I64, RP, RP]),
        "vdsl_grid_bytes": (I64, [VP]),
        "vdsl_grid_capacity_bytes": (I64, [VP]),
        "vdsl_grid_shrink_to_fit": (C.c_int, [VP]),
        "vdsl_grid_fraction_allocated": (C.c_double, [VP]),
        "vdsl_grid_header_size": (I64, []),
        "vdsl_grid_frustum_size": (I64, []),
        "vdsl_grid_real_size": (C.c_int, []),
        "vdsl_grid_header_ptr": (VP, [VP]),
        "vdsl_grid_index_ptr": (P(I32), [VP]),
        "vdsl_grid_data_ptr": (RP, [VP]),
        "vdsl_grid_block_coords_ptr": (P(I32), [VP]),
        "vdsl_particles_stamp": (C.c_int, [VP, VP, VP, VP, P(I64)]),
        "vdsl_particle_stamp_size": (I64, []),
    }
    for name, (res, args) in sigs.items():
        f = getattr(lib, name)
        f.restype = res
        f.argtypes = args
    assert lib.vdsl_grid_header_size() == C.sizeof(header_struct(double)), "header layout"
    assert lib.vdsl_grid_frustum_size() == C.sizeof(frustum_struct(double)), "frustum layout"
    assert lib.vdsl_particle_stamp_size() == C.sizeof(particle_stamp_struct(double)), "stamp layout"
    _libs[double] = lib
    return lib


def nonfinite_replaced(double: bool = False) -> int:
    """How many stamped values (field values or blend results) the grid runtime has replaced
    because they were NaN (-> background) or beyond +-1e30 (Inf included; -> +-1e30), since the
    process started (docs/stability.md). One counter per build: double=True reads the float64
    runtime's. Grid.set never replaces: it refuses non-finite values."""
    return int(library(double).vdsl_grid_nonfinite_replaced())


def _read_only(a: np.ndarray) -> np.ndarray:
    """Zero-copy views are read-only: writes go through set/stamp, which keep the invariants
    (finite values, the two-level grid's shared background block and tile never written,
    voxels past the edge of partial blocks left at the background)."""
    a.flags.writeable = False
    return a


def _ptr(a: np.ndarray, ctype):
    return a.ctypes.data_as(C.POINTER(ctype))


def _fnptr(f, ftype, wrap: Callable):
    """(c_void_p for C, object to keep alive) from int address / ctypes function / Python."""
    if f is None:
        return None, None
    if isinstance(f, int):
        return C.c_void_p(f), None
    if isinstance(f, C._CFuncPtr):
        return C.cast(f, C.c_void_p), f
    cf = ftype(wrap(f))
    return C.cast(cf, C.c_void_p), cf


class Frustum:
    """Camera mapping of a frustum grid (seed section 3.4 / 4.3, eqs. 4.3-4.6).

    eye: camera position; view: view direction n_C; up: v_C (made orthogonal to view);
    fov_deg: horizontal field of view; aspect: width/height; near/far: depth range (distance
    from the eye); res: grid resolution (Nx, Ny, Nz)."""

    def __init__(self, eye, view, up, fov_deg, aspect, near, far, res, *, dtype=np.float32):
        self.dtype = np.dtype(dtype)
        double = self.dtype == np.float64
        self._lib = library(double)
        self.struct = frustum_struct(double)()
        R = self.dtype
        e, v, u = (np.ascontiguousarray(a, dtype=R) for a in (eye, view, up))
        self._lib.vdsl_frustum_init(C.byref(self.struct), _ptr(e, _real(double)),
                                    _ptr(v, _real(double)), _ptr(u, _real(double)),
                                    fov_deg, aspect, near, far, *map(int, res))
        self.res = tuple(int(r) for r in res)
        self.params = dict(eye=tuple(eye), view=tuple(view), up=tuple(up), fov_deg=fov_deg,
                           aspect=aspect, near=near, far=far)

    def _map(self, fn, pts):
        p = np.ascontiguousarray(np.asarray(pts, dtype=self.dtype).reshape(-1, 3))
        out = np.empty_like(p)
        R = _real(self.dtype == np.float64)
        fn(C.byref(self.struct), len(p), _ptr(p, R), _ptr(out, R))
        return out.reshape(np.shape(pts))

    def world_to_cell(self, points) -> np.ndarray:
        """World points (n,3) -> continuous cell coordinates (eq. 4.5; sample i at i + 1/2)."""
        return self._map(self._lib.vdsl_frustum_world_to_cell_many, points)

    def cell_to_world(self, cells) -> np.ndarray:
        """Cell coordinates (n,3) -> world points (eq. 4.6)."""
        return self._map(self._lib.vdsl_frustum_cell_to_world_many, cells)


class Grid:
    """A dense, one-level (sparse1) or two-level (sparse2) block grid of float or float4."""

    def __init__(self, shape: Sequence[int], kind: str = "sparse1", *, channels: int = 1,
                 block: int = 8, tile: int | None = None, background=0.0, voxel_size=1.0,
                 origin=(0.0, 0.0, 0.0), frustum: Frustum | None = None, dtype=np.float32):
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise ValueError("dtype must be float32 or float64")
        self.double = self.dtype == np.float64
        self._R = _real(self.double)
        self._lib = library(self.double)
        self.kind = KIND_NAMES[KINDS[kind]] if kind in KINDS else None
        if self.kind is None:
            raise ValueError(f"kind must be one of {sorted(KINDS)}")
        self.channels = int(channels)
        bg = np.broadcast_to(np.asarray(background, dtype=self.dtype), (self.channels,)).copy()
        vs = np.broadcast_to(np.asarray(voxel_size, dtype=self.dtype), (3,)).copy()
        org = np.broadcast_to(np.asarray(origin, dtype=self.dtype), (3,)).copy()
        nx, ny, nz = (int(s) for s in shape)
        self._g = self._lib.vdsl_grid_create(KINDS[kind], nx, ny, nz, self.channels, int(block),
                                             int(tile or 0), _ptr(bg, self._R), _ptr(org, self._R),
                                             _ptr(vs, self._R))
        if not self._g:
            raise ValueError(f"vdsl_grid_create failed (bad arguments or out of memory): "
                             f"shape={tuple(shape)} kind={kind} channels={channels} block={block}")
        self.shape = (nx, ny, nz)
        self.block = int(block)
        if frustum is not None and frustum.dtype != self.dtype:
            frustum = Frustum(**frustum.params, res=frustum.res, dtype=self.dtype)
        if frustum is not None and tuple(frustum.res) != self.shape:
            raise ValueError("frustum resolution must equal the grid shape")
        self.frustum = frustum

    # -- lifetime ------------------------------------------------------------------------------
    def close(self):
        if getattr(self, "_g", None):
            self._lib.vdsl_grid_destroy(self._g)
            self._g = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _live(self):
        if not self._g:
            raise ValueError("grid is closed")
        return self._g

    @property
    def address(self) -> int:
        """Address of the C vdsl_grid (for other C code)."""
        return int(self._live())

    # -- raw arrays ----------------------------------------------------------------------------
    @property
    def header(self):
        """The C header struct (a ctypes view aliasing C memory)."""
        return header_struct(self.double).from_address(self._lib.vdsl_grid_header_ptr(self._live()))

    def header_bytes(self) -> bytes:
        h = self.header
        return C.string_at(C.addressof(h), C.sizeof(h))

    @property
    def index(self) -> np.ndarray:
        """int32 index array (zero-copy view; empty for dense)."""
        n = self.header.index_len
        if n == 0:
            return np.zeros(0, np.int32)
        return _read_only(np.ctypeslib.as_array(self._lib.vdsl_grid_index_ptr(self._live()), shape=(n,)))

    @property
    def data(self) -> np.ndarray:
        """Payload (zero-copy view), shape (data_len,) for float, (data_len/4, 4) for float4.
        Two-level grids start with the shared background block (data block 0, B^3 voxels of
        background, never written); the allocated blocks follow."""
        n = self.header.data_len
        if n == 0:
            return np.zeros((0,) if self.channels == 1 else (0, 4), self.dtype)
        a = _read_only(np.ctypeslib.as_array(self._lib.vdsl_grid_data_ptr(self._live()), shape=(n,)))
        return a if self.channels == 1 else a.reshape(-1, self.channels)

    @property
    def block_coords(self) -> np.ndarray:
        """(nblocks, 3) int32 block coordinates of allocated blocks, in allocation order."""
        n = self.header.nblocks
        if n == 0:
            return np.zeros((0, 3), np.int32)
        return _read_only(np.ctypeslib.as_array(self._lib.vdsl_grid_block_coords_ptr(self._live()),
                                                shape=(3 * n,))).reshape(n, 3)

    # -- statistics ----------------------------------------------------------------------------
    @property
    def nbytes(self) -> int:
        """Bytes used: header + index + data + block list."""
        return int(self._lib.vdsl_grid_bytes(self._live()))

    @property
    def capacity_bytes(self) -> int:
        """Bytes allocated (arrays grow geometrically; see shrink_to_fit)."""
        return int(self._lib.vdsl_grid_capacity_bytes(self._live()))

    def shrink_to_fit(self):
        if self._lib.vdsl_grid_shrink_to_fit(self._live()) != 0:
            raise MemoryError("shrink_to_fit")

    @property
    def blocks_allocated(self) -> int:
        return int(self.header.nblocks)

    @property
    def tiles_allocated(self) -> int:
        return int(self.header.ntiles)

    @property
    def fraction_allocated(self) -> float:
        """Fraction of the grid's voxels that lie in allocated blocks (1 for dense)."""
        return float(self._lib.vdsl_grid_fraction_allocated(self._live()))

    def stats(self) -> dict:
        return dict(kind=self.kind, shape=self.shape, block=self.block, bytes=self.nbytes,
                    capacity_bytes=self.capacity_bytes, blocks=self.blocks_allocated,
                    tiles=self.tiles_allocated, fraction_allocated=self.fraction_allocated)

    # -- voxels --------------------------------------------------------------------------------
    def _ijk(self, ijk):
        a = np.ascontiguousarray(np.asarray(ijk, dtype=np.int64).reshape(-1, 3))
        return a

    def _vals_out(self, n):
        return np.empty((n,) if self.channels == 1 else (n, self.channels), self.dtype)

    def set(self, ijk, values):
        """Set voxels: ijk (n,3) ints, values (n,) or (n,channels). Raises on out-of-range."""
        a = self._ijk(ijk)
        v = np.ascontiguousarray(np.broadcast_to(np.asarray(values, dtype=self.dtype),
                                                 (len(a),) if self.channels == 1 else
                                                 (len(a), self.channels)))
        failed = self._lib.vdsl_grid_set_many(self._live(), len(a), _ptr(a, C.c_int64),
                                              _ptr(v, self._R))
        if failed:
            if not np.isfinite(v).all() or (np.abs(v) > 1e30).any():
                raise ValueError("grids store no NaN/Inf or |value| > 1e30 (docs/stability.md); "
                                 f"{failed} voxel(s) not set")
            raise IndexError(f"{failed} voxel(s) outside the grid {self.shape} (or out of memory)")

    def get(self, ijk) -> np.ndarray:
        """Voxel values at ijk (n,3); background outside or in unallocated blocks."""
        a = self._ijk(ijk)
        out = self._vals_out(len(a))
        self._lib.vdsl_grid_get_many(self._live(), len(a), _ptr(a, C.c_int64), _ptr(out, self._R))
        return out

    def __setitem__(self, ijk, value):
        self.set([ijk], [value] if self.channels == 1 else [value])

    def __getitem__(self, ijk):
        return self.get([ijk])[0]

    # -- fields --------------------------------------------------------------------------------
    def sample(self, points, interp: int = 1, boundary: str = "background") -> np.ndarray:
        """Gridded field (eq. 4.7) at world points (n,3): interp=1 trilinear, N>=2 Lagrange of
        order N (2N taps per axis). Frustum grids map points by eqs. 3.31-4.5 first."""
        p = np.ascontiguousarray(np.asarray(points, dtype=self.dtype).reshape(-1, 3))
        out = self._vals_out(len(p))
        fr = C.byref(self.frustum.struct) if self.frustum is not None else None
        r = self._lib.vdsl_grid_sample_many(self._live(), C.cast(fr, C.c_void_p) if fr else None,
                                            len(p), _ptr(p, self._R), int(interp),
                                            BOUNDARIES[boundary], _ptr(out, self._R))
        if r != 0:
            raise ValueError(f"interp order must be 1..8, got {interp}")
        return out

    def gradient(self, points, fd_order: int = 1, interp: int = 1,
                 boundary: str = "background") -> np.ndarray:
        """World-space gradient by central differences of order fd_order (eq. 4.28) of the
        interp-order gridded field: (n,3) for float grids, (n,3,channels) for float4. Frustum
        grids difference in cell coordinates and apply the chain rule through eq. 4.5's mapping
        (exact Jacobian); zero behind the camera."""
        p = np.ascontiguousarray(np.asarray(points, dtype=self.dtype).reshape(-1, 3))
        out = np.empty((len(p), 3, self.channels), self.dtype)
        if self.frustum is not None:
            r = self._lib.vdsl_frustum_gradient_many(
                self._live(), C.cast(C.byref(self.frustum.struct), C.c_void_p), len(p),
                _ptr(p, self._R), int(fd_order), int(interp), BOUNDARIES[boundary],
                _ptr(out, self._R))
        else:
            r = self._lib.vdsl_grid_gradient_many(self._live(), len(p), _ptr(p, self._R),
                                                  int(fd_order), int(interp),
                                                  BOUNDARIES[boundary], _ptr(out, self._R))
        if r != 0:
            raise ValueError("fd_order must be 1..8 and interp 1..8")
        return out[:, :, 0] if self.channels == 1 else out

    def stamp(self, field, box, blend: str = "replace", alpha: float = 0.5, interval=None):
        """Stamp a field into the grid (seed section 4.6): g = blend(g, f) at every sample whose
        position lies in box = (lo, hi).

        field: a Python callable f(xyz (n,3)) -> (n,) or (n,channels); a ctypes function of
        batch_fn_type(); or a raw C function address (int) of
        `void f(int64_t n, const float *xyz, float *out)`.
        interval: None (unknown), a Python callable (lo (3,), hi (3,)) -> (lower, upper) each
        (channels,) (or scalars), a ctypes function of interval_fn_type(), or an address of
        `void iv(const float lo[3], const float hi[3], float out[2*channels])`.
        blend: add, replace, max, min or alpha (g*alpha + f*(1-alpha))."""
        ch, R, dt = self.channels, self._R, self.dtype

        def wrap_field(f):
            def cb(n, xyz, out):
                pts = np.ctypeslib.as_array(xyz, shape=(n * 3,)).reshape(n, 3)
                res = np.asarray(f(pts), dtype=dt).reshape(n * ch)
                np.ctypeslib.as_array(out, shape=(n * ch,))[:] = res
            return cb

        def wrap_interval(f):
            def cb(lo, hi, out):
                l = np.ctypeslib.as_array(lo, shape=(3,)).copy()
                h = np.ctypeslib.as_array(hi, shape=(3,)).copy()
                a, b = f(l, h)
                o = np.ctypeslib.as_array(out, shape=(2 * ch,))
                o[0::2] = np.broadcast_to(np.asarray(a, dt), (ch,))
                o[1::2] = np.broadcast_to(np.asarray(b, dt), (ch,))
            return cb

        fp, keep1 = _fnptr(field, batch_fn_type(self.double), wrap_field)
        ip, keep2 = _fnptr(interval, interval_fn_type(self.double), wrap_interval)
        lo = np.ascontiguousarray(np.broadcast_to(np.asarray(box[0], dt), (3,)))
        hi = np.ascontiguousarray(np.broadcast_to(np.asarray(box[1], dt), (3,)))
        fr = C.cast(C.byref(self.frustum.struct), C.c_void_p) if self.frustum is not None else None
        r = self._lib.vdsl_grid_stamp(self._live(), fr, fp, ip, _ptr(lo, R), _ptr(hi, R),
                                      BLENDS[blend], float(alpha))
        del keep1, keep2
        if r == -2:
            raise MemoryError("stamp: out of memory")
        if r != 0:
            raise ValueError(f"stamp failed ({r})")

    def stamp_particles(self, template, positions, *, scale=None, rotation=None, weight=None,
                        support=((-1.0,) * 3, (1.0,) * 3), pad: float = 0.0, sdf: bool = False,
                        band: float = 0.0, blend: str = "add", alpha: float = 0.5,
                        splat: bool = False, amount: float = 1.0, threads: int | None = None,
                        mask=None) -> dict:
        """Stamp one template per particle (seed 4.6; runtime_c/particles.h): at every sample x
        in particle i's bound, g = blend(g, w_i s_i^(1 if sdf) T(R_i^T (x - p_i) / s_i)),
        particles in index order. template: as for stamp() (address, ctypes or Python);
        positions (n,3); scale (n,) or None; rotation (n,3,3) local->world or None; weight
        (n,) or None; support: the local box outside which T leaves the grid unchanged; pad: a
        world distance added around each bound; band > 0: write only |v| < band. splat: spread
        w_i * amount over the 8 samples around p_i (trilinear weights) instead. The same grid,
        bit for bit, for any thread count. mask: None or (box_lo, box_hi, lo, hi), lo/hi
        (nz, ny, nx) proven bounds of T over the cells of the local box (particles.h; built by
        scene/stamping.template_mask): samples it proves unchanged are not evaluated. Returns
        the runtime's counts."""
        if self.channels != 1:
            raise ValueError("stamp_particles: float grids only (stamp colour per channel)")
        dt, R = self.dtype, self._R
        pos = np.ascontiguousarray(np.asarray(positions, dtype=dt).reshape(-1, 3))
        n = len(pos)
        keep = [pos]

        def arr(a, shape):
            if a is None:
                return None
            v = np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=dt), shape))
            keep.append(v)
            return _ptr(v, R)
        ps = particle_stamp_struct(self.double)()
        ps.n = n
        ps.pos = _ptr(pos, R)
        ps.rot = arr(rotation, (n, 3, 3))
        ps.scale = arr(scale, (n,))
        ps.weight = arr(weight, (n,))
        ps.support_lo[:] = [float(v) for v in support[0]]
        ps.support_hi[:] = [float(v) for v in support[1]]
        ps.pad, ps.value_power, ps.band = float(pad), 1.0 if sdf else 0.0, float(band)
        ps.alpha, ps.value_scale = float(alpha), float(amount)
        ps.blend, ps.splat = BLENDS[blend], int(bool(splat))
        if mask is not None:
            mlo, mhi = (np.ascontiguousarray(np.asarray(a, dtype=dt)) for a in mask[2:])
            keep += [mlo, mhi]
            ps.mask_lo, ps.mask_hi = _ptr(mlo, R), _ptr(mhi, R)
            ps.mask_box_lo[:] = [float(v) for v in mask[0]]
            ps.mask_box_hi[:] = [float(v) for v in mask[1]]
            ps.mask_n[:] = [mlo.shape[2], mlo.shape[1], mlo.shape[0]]
        import os
        ps.threads = int(threads or os.cpu_count() or 1)
        fp, keep1 = (None, None) if splat else _fnptr(template, batch_fn_type(self.double), self._wrap_field)
        fr = C.cast(C.byref(self.frustum.struct), C.c_void_p) if self.frustum is not None else None
        stats = (C.c_int64 * 4)()
        r = self._lib.vdsl_particles_stamp(self._live(), fr, fp, C.byref(ps), stats)
        del keep, keep1
        if r == -2:
            raise MemoryError("stamp_particles: out of memory")
        if r != 0:
            raise ValueError(f"stamp_particles failed ({r})")
        return dict(evaluated=stats[0], changed=stats[1], particles=stats[2], regions=stats[3])

    def _wrap_field(self, f):
        dt = self.dtype

        def cb(n, xyz, out):
            pts = np.ctypeslib.as_array(xyz, shape=(n * 3,)).reshape(n, 3)
            np.ctypeslib.as_array(out, shape=(n,))[:] = np.asarray(f(pts), dtype=dt).reshape(n)
        return cb

    # -- conversions ---------------------------------------------------------------------------
    def sample_positions(self, i, j, k) -> np.ndarray:
        """World positions of samples (voxel centres) for index arrays i, j, k."""
        h = self.header
        idx = np.stack(np.broadcast_arrays(i, j, k), axis=-1).astype(self.dtype)
        org = np.array(h.origin[:], self.dtype)
        vs = np.array(h.voxel_size[:], self.dtype)
        return org + (idx + self.dtype.type(0.5)) * vs

    def to_dense(self) -> np.ndarray:
        """The whole grid as a NumPy array indexed [i, j, k(, c)] (small grids only)."""
        nx, ny, nz = self.shape
        ii, jj, kk = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
        v = self.get(np.stack([ii.ravel(), jj.ravel(), kk.ravel()], axis=1))
        return v.reshape((nx, ny, nz) + (() if self.channels == 1 else (self.channels,)))

    def __repr__(self):
        s = self.stats() if self._g else {}
        return f"Grid({s})"
