"""Build C sources into a shared library once, cached on disk by a content hash.

Used by the C backend (generated fields), the grid runtime and the marcher. The cache lives
under $VDSL_CACHE_DIR, else $XDG_CACHE_HOME/vdsl, else ~/.cache/vdsl. A library is written to a
temporary name and renamed into place, so concurrent builds never see a half-written file.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

from vdsl.core.errors import InternalError

# -ffp-contract=off: no fused multiply-add, so C gives the bits of LLVM, NumPy and its own scalar
# form (gcc's default in ISO C mode already; clang's is "on", within a statement)
CFLAGS = ["-std=c99", "-fPIC", "-shared", "-fno-math-errno", "-ffp-contract=off", "-march=native",
          "-fopenmp-simd", "-DVDSL_USE_OMP_SIMD"]
if platform.machine() in ("x86_64", "AMD64"):
    # gcc keeps to 256-bit vectors on AVX-512 machines unless asked; fields are pure
    # arithmetic, so the wide registers win (Prospero: 1.3x)
    CFLAGS.append("-mprefer-vector-width=512")
# Generated fields are explicitly SIMD and long bodies come split into functions of ~1,000
# operations (codegen/cstyle.py), so -O2 buys nothing over -O1 there (Prospero 1024^2: the same
# 222 ms) while costing twice the build. Sources above this size build at -O1, without the loop
# vectoriser (nothing left for it; the scalar `omp simd` form would have it if-convert the whole
# body only to leave the loop scalar) and without dead-store elimination: the stores between
# the parts of a split body are all live, and walking them was a third of the build of
# Prospero's gradient (9.1 s -> 6.9 s user here).
LARGE_SOURCE = 400_000
LARGE_FLAGS = ["-O1", "-fno-tree-loop-vectorize", "-fno-tree-dse", "-fno-dse"]
_loaded: dict[str, ctypes.CDLL] = {}


def cache_dir() -> Path:
    base = os.environ.get("VDSL_CACHE_DIR")
    if base:
        root = Path(base)
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "vdsl"
    root.mkdir(parents=True, exist_ok=True)
    return root


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise InternalError("no C compiler found: set CC or install cc")
    return cc


def _key(sources: dict[str, str], flags: list[str], include_dirs: list[Path]) -> str:
    h = hashlib.sha256()
    for name in sorted(sources):
        h.update(name.encode() + b"\0" + sources[name].encode() + b"\0")
    h.update(" ".join(flags).encode())
    for d in include_dirs:  # headers the sources include count too
        for p in sorted(Path(d).glob("*.[ch]")):
            h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()[:24]


def build_library(sources: dict[str, str], *, name: str = "lib", include_dirs: list[Path] = (),
                  extra_flags: list[str] = ()) -> Path:
    """Compile {filename: text} into one shared library and return its path (cached)."""
    include_dirs = [Path(d) for d in include_dirs]
    size = sum(len(t) for t in sources.values())
    opt = LARGE_FLAGS if size > LARGE_SOURCE else ["-O2"]
    flags = CFLAGS + opt + list(extra_flags) + [f"-I{d}" for d in include_dirs]
    key = _key(sources, flags, include_dirs)
    out = cache_dir() / f"{name}-{key}.so"
    if out.exists():
        return out
    work = Path(tempfile.mkdtemp(prefix=f"{name}-", dir=cache_dir()))
    paths = []
    for fname, text in sources.items():
        p = work / fname
        p.write_text(text)
        if fname.endswith(".c"):
            paths.append(str(p))
    tmp = work / "out.so"
    cmd = [compiler(), *flags, "-o", str(tmp), *paths, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise InternalError(
            f"generated C failed to compile; the source is kept in {work}\n"
            f"command: {' '.join(cmd)}\n{proc.stderr[-4000:]}")
    os.replace(tmp, out)
    shutil.rmtree(work, ignore_errors=True)
    return out


def load_library(sources: dict[str, str], **kw) -> ctypes.CDLL:
    path = str(build_library(sources, **kw))
    lib = _loaded.get(path)
    if lib is None:
        lib = _loaded[path] = ctypes.CDLL(path)
    return lib
