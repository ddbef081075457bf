"""The pieces `vdslc bench` builds its figures from: the plain-gcc Prospero peer's .vm -> C
translation, the compile benchmark's phase accounting, the --stats parser, the machine line."""
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import _machine, compile_bench  # noqa: E402
from benchmarks._render_runs import parse_stats  # noqa: E402
from benchmarks.prospero_bench import gcc_peer, vm_to_c  # noqa: E402

# a .vm program using every opcode of prospero.vm: max(|(x, y)| - 0.5, -(min(x, y) + 0.9) ...)
VM = """# test
_0 var-x
_1 var-y
_2 square _0
_3 square _1
_4 add _2 _3
_5 sqrt _4
_6 const 0.5
_7 sub _5 _6
_8 min _0 _1
_9 const 0.9
_a add _8 _9
_b neg _a
_c const 2
_d mul _7 _c
_e max _d _b
"""


def _reference(n):
    lin = np.linspace(-1, 1, n)
    X, Y = np.meshgrid(lin, -lin)
    X, Y = X.astype(np.float32), Y.astype(np.float32)
    return np.maximum((np.sqrt(X * X + Y * Y) - np.float32(0.5)) * 2, -(np.minimum(X, Y) + np.float32(0.9)))


def test_vm_to_c_is_one_statement_per_instruction(tmp_path):
    p = tmp_path / "t.vm"
    p.write_text(VM)
    src, count = vm_to_c(p)
    assert count == 15
    assert sum(line.strip().startswith("const float v") for line in src.splitlines()) == 15
    assert "out[(long)row * n + col] = ve;" in src


def test_gcc_peer_computes_the_vm_image(tmp_path):
    p = tmp_path / "t.vm"
    p.write_text(VM)
    r = gcc_peer(17, repeats=1, path=p, workdir=tmp_path)
    assert r["instructions"] == 15   # (its times are the benchmark's business, not asserted)
    # rows top to bottom, x, y over [-1, 1] as tiles.pixel_points; -ffast-math may reassociate
    np.testing.assert_allclose(r["image"], _reference(17), rtol=0, atol=2e-6)
    # loading the peer left the process's float environment alone (no crtfastmath: flush-to-
    # zero would read this subnormal as 0 from here on, in the benchmark and in this process)
    tiny = np.array([1e-40], np.float32)
    assert (tiny * np.float32(1.0))[0] != 0


def test_probes_count_exclusive_time(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(compile_bench.time, "perf_counter", lambda: clock[0])
    p = compile_bench.Probes()

    def leaf(dt):
        clock[0] += dt

    inner = p.wrap("ssa", leaf)

    def outer():
        clock[0] += 1.0
        inner(0.25)
        clock[0] += 0.5
    p.wrap("emit", outer)()
    whole = p.wrap("stamp", lambda: (clock.__setitem__(0, clock[0] + 2.0), inner(3.0)), inclusive=True)
    whole()
    assert dict(p.excl) == {"ssa": 0.25, "emit": 1.5, "stamp": 5.0}


def test_probes_patch_from_imports_too():
    import importlib
    p = compile_bench.Probes()
    mod = importlib.import_module("vdsl.codegen.ssa")
    orig = mod.linearise
    users = [m for m in list(sys.modules.values()) if m is not None and getattr(m, "__name__", "").startswith("vdsl")
             and vars(m).get("linearise") is orig]
    try:
        assert p.patch_function("ssa", "vdsl.codegen.ssa", "linearise")
        assert all(getattr(m, "linearise").__vdsl_probe__ for m in users)
        assert not p.patch_function("x", "vdsl.codegen.ssa", "no_such_function")
    finally:
        for m in users:
            m.linearise = orig


def test_parse_stats_reads_the_report_vdslc_prints():
    from vdsl.rendering.frame import Timings
    t = Timings()
    for k, v in (("compile", 1.25), ("stamp", 0.0), ("dsm", 0.5), ("march", 2.0), ("write", 0.01)):
        t.add(k, v)
    phases, line = parse_stats("backend  llvm (default: fastest available)\n" + t.report())
    assert phases == pytest.approx({"compile": 1.25, "stamp": 0.0, "dsm": 0.5, "march": 2.0, "write": 0.01,
                                    "total": 3.76})
    assert line == "llvm (default: fastest available)"


def test_machine_line_names_cpu_isa_cores_and_compilers():
    line = _machine.machine_line()
    info = _machine.machine_info()
    assert line.startswith(f"Machine: {info['model']}, {info['isa']}, {info['cores']} cores; ")
    assert info["cc"] in line and info["llvm"] in line
    assert _machine.isa({"avx512f", "avx2"}) == "AVX-512" and _machine.simd_lanes({"avx512f"}) == 16
    assert _machine.isa({"avx2", "fma", "avx"}) == "AVX2+FMA" and _machine.simd_lanes({"avx2"}) == 8
    assert _machine.isa({"sse2"}) == "SSE" and _machine.simd_lanes({"sse2"}) == 4
