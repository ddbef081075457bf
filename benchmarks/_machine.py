"""What every benchmark page shares: the machine line it starts with, and writing it as its
own section of docs/performance.md.

`machine_info()` gathers what decides a benchmark's figures on another machine (CPU model, ISA,
cores, C compiler, LLVM, PoCL); `machine_line()` is the one line every benchmark prints and
puts above its tables, so that figures from different machines are never compared bare.
"""
from __future__ import annotations

import functools
import os
import platform
import re
import subprocess
from pathlib import Path


def _lscpu() -> str:
    try:
        return subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return ""


def cpu_model() -> str:
    m = re.search(r"^Model name:\s*(.+)$", _lscpu(), re.M)
    if m:
        return m.group(1).strip()
    try:
        m = re.search(r"^model name\s*:\s*(.+)$", Path("/proc/cpuinfo").read_text(), re.M)
        if m:
            return m.group(1).strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def cpu_flags() -> set[str]:
    """The CPU's feature flags: /proc/cpuinfo, else llvmlite's host features (macOS, BSD)."""
    try:
        m = re.search(r"^(?:flags|Features)\s*:\s*(.+)$", Path("/proc/cpuinfo").read_text(), re.M)
        if m:
            return set(m.group(1).split())
    except OSError:
        pass
    try:
        import llvmlite.binding as llvm
        llvm.initialize_native_target()
        feats = llvm.get_host_cpu_features()
        return {k.replace(".", "_") for k, on in feats.items() if on}   # sse4.2 -> sse4_2 as in cpuinfo
    except Exception:   # no llvmlite, or no host-feature query on this platform
        return set()


def isa(flags: set[str] | None = None) -> str:
    """The widest float SIMD the CPU has, as a benchmark reader compares it."""
    flags = cpu_flags() if flags is None else flags
    if "avx512f" in flags:
        return "AVX-512"
    if "avx2" in flags:
        return "AVX2" + ("+FMA" if "fma" in flags else "")
    if "avx" in flags:
        return "AVX"
    if "sse4_2" in flags or "sse2" in flags:
        return "SSE"
    if "asimd" in flags or platform.machine() in ("aarch64", "arm64"):
        return "NEON"
    return platform.machine() or "unknown ISA"


def simd_lanes(flags: set[str] | None = None) -> int:
    """float32 lanes of the widest vector register (16 AVX-512, 8 AVX/AVX2, 4 SSE/NEON)."""
    name = isa(flags)
    return {"AVX-512": 16, "AVX": 8, "SSE": 4, "NEON": 4}.get(name, 8 if name.startswith("AVX2") else 1)


def compiler_version() -> str:
    cc = os.environ.get("CC") or "cc"
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
        return out.splitlines()[0].strip() if out else f"{cc}: no version"
    except (OSError, subprocess.SubprocessError):
        return f"{cc}: not found"


def llvm_version() -> str:
    try:
        import llvmlite
        import llvmlite.binding as llvm
        return f"llvmlite {llvmlite.__version__} (LLVM {'.'.join(map(str, llvm.llvm_version_info))})"
    except Exception:
        return "llvmlite: not installed"


def pocl_version() -> str | None:
    """The PoCL platform's version string, or None when there is no PoCL (or no pyopencl)."""
    try:
        import pyopencl as cl
        for p in cl.get_platforms():
            if "pocl" in p.name.lower() or "pocl" in p.version.lower():
                m = re.search(r"PoCL\s+(\S+)", p.version, re.I)
                llvm = re.search(r"LLVM\s+([\d.]+)", p.version)
                return f"PoCL {m.group(1) if m else p.version}" + (f" (LLVM {llvm.group(1)})" if llvm else "")
    except Exception:
        pass
    return None


@functools.lru_cache(maxsize=None)
def machine_info() -> dict:
    """Everything machine_line prints, as a dict (plus the clock and memory fields_bench uses)."""
    flags = cpu_flags()
    out = _lscpu()
    mhz = None
    m = re.search(r"CPU max MHz:\s*([\d.]+)", out) or re.search(r"CPU MHz:\s*([\d.]+)", out)
    if m:
        mhz = float(m.group(1))
    else:
        try:
            m = re.search(r"cpu MHz\s*:\s*([\d.]+)", Path("/proc/cpuinfo").read_text())
            mhz = float(m.group(1)) if m else None
        except OSError:
            pass
    model = cpu_model()
    if mhz is None:   # "@ 2.60GHz" in the model name
        m = re.search(r"@\s*([\d.]+)GHz", model)
        mhz = float(m.group(1)) * 1e3 if m else None
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30
    except (ValueError, OSError, AttributeError):
        mem = None
    return {"model": model, "isa": isa(flags), "flags": frozenset(flags), "lanes": simd_lanes(flags),
            "cores": os.cpu_count() or 1, "mhz": mhz, "mem_gib": mem, "cc": compiler_version(),
            "llvm": llvm_version(), "pocl": pocl_version(), "arch": platform.machine()}


def machine_line() -> str:
    """`Machine: AMD EPYC, AVX2+FMA, 2 cores; cc (Debian 12.2.0-14) 12.2.0; llvmlite 0.44.0
    (LLVM 15.0.7); PoCL 3.0 (LLVM 14.0.6)` -- the line each benchmark prints first."""
    i = machine_info()
    parts = [f"{i['model']}, {i['isa']}, {i['cores']} cores", i["cc"], i["llvm"]]
    if i["pocl"]:
        parts.append(i["pocl"])
    return "Machine: " + "; ".join(parts)


def load_line() -> str:
    """The load average when the figures were taken (the machine may be shared)."""
    try:
        one, five, _ = os.getloadavg()
        return f"load average {one:.2f} (1 min), {five:.2f} (5 min)"
    except OSError:
        return "load average unknown"


def describe() -> str:
    """The machine line without its "Machine: " prefix (older callers)."""
    return machine_line()[len("Machine: "):]


def write_section(path: Path, text: str) -> None:
    """Replace the section of path that text's first line ("## Name") heads, up to the next
    "## " heading; append it if absent (create the file if missing)."""
    heading = text.splitlines()[0]
    doc = path.read_text() if path.exists() else "# Performance\n\n"
    m = re.search(rf"^{re.escape(heading)}\n.*?(?=^## |\Z)", doc, re.M | re.S)
    if m:
        doc = doc[:m.start()] + text + "\n" + doc[m.end():]
    else:
        doc = doc.rstrip("\n") + "\n\n" + text + "\n"
    path.write_text(doc)
