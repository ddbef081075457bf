"""`vdslc render` without --backend: the fastest available backend (rendering/backend_choice.py),
named with its reason by --stats; an unavailable backend is never picked."""
import sys
from pathlib import Path

import numpy as np
import pytest

import vdsl
from vdsl.cli import main
from vdsl.formats.image import read_exr
from vdsl.rendering import backend_choice as bc

ROOT = Path(__file__).resolve().parents[2]
SPHERE = ROOT / "examples" / "sphere.vol"
SIZE = ["--width", "12", "--height", "10"]


def _render(tmp_path, capsys, *extra):
    out = tmp_path / "o.exr"
    assert main(["render", str(SPHERE), "-o", str(out), *SIZE, "--stats", *extra]) == 0
    err = capsys.readouterr().err
    line = next(l for l in err.splitlines() if l.startswith("backend "))
    return read_exr(out), line


def _only(monkeypatch, **missing):
    """Make the named backends unavailable for the given reasons, the others available."""
    for be in bc.REQUIREMENTS:
        why = missing.get(be)
        monkeypatch.setitem(bc.REQUIREMENTS, be, (lambda why=why: why,))


def test_default_is_the_first_available_of_the_order(monkeypatch):
    _only(monkeypatch)
    assert bc.default_backend() == (bc.RENDER_ORDER[0], "default: fastest available")
    _only(monkeypatch, **{bc.RENDER_ORDER[0]: "gone"})
    be, why = bc.default_backend()
    assert be == bc.RENDER_ORDER[1]
    assert why == f"default: fastest available; {bc.RENDER_ORDER[0]} unavailable (gone)"
    _only(monkeypatch, llvm="a", c="b", opencl="c")
    why = {"llvm": "a", "c": "b", "opencl": "c"}
    with pytest.raises(RuntimeError, match="; ".join(f"{be}: {why[be]}" for be in bc.RENDER_ORDER)):
        bc.default_backend()


@pytest.mark.parametrize("order", [("c", "llvm", "opencl"), ("llvm", "c", "opencl")])
def test_cli_uses_the_default_when_backend_is_absent(tmp_path, capsys, monkeypatch, order):
    _only(monkeypatch)
    monkeypatch.setattr(bc, "RENDER_ORDER", order)
    img, line = _render(tmp_path, capsys)
    assert img.metadata["vdsl.backend"] == order[0]
    assert line.split() == ["backend", order[0], "(default:", "fastest", "available)"]
    # the pixels are those of that backend, bit for bit
    ref = vdsl.render(vdsl.load(SPHERE), backend=order[0], width=12, height=10).rgba
    assert np.array_equal(img.rgba, ref)


def test_cli_never_picks_an_unavailable_backend(tmp_path, capsys, monkeypatch):
    _only(monkeypatch, llvm="llvmlite is not importable (ImportError)")
    monkeypatch.setattr(bc, "RENDER_ORDER", ("llvm", "c", "opencl"))
    img, line = _render(tmp_path, capsys)
    assert img.metadata["vdsl.backend"] == "c"
    assert line == ("backend  c (default: fastest available; llvm unavailable "
                    "(llvmlite is not importable (ImportError)))")


def test_cli_backend_given_is_used_and_said(tmp_path, capsys, monkeypatch):
    _only(monkeypatch, c="should not be asked")       # an explicit choice is not checked here
    monkeypatch.setattr(bc, "RENDER_ORDER", ("llvm", "c", "opencl"))
    img, line = _render(tmp_path, capsys, "--backend", "c")
    assert img.metadata["vdsl.backend"] == "c"
    assert line == "backend  c (given with --backend)"


def test_cli_no_backend_available_is_a_clear_error(tmp_path, capsys, monkeypatch):
    _only(monkeypatch, llvm="x", c="no C compiler (cc, gcc or clang) on PATH", opencl="y")
    rc = main(["render", str(SPHERE), "-o", str(tmp_path / "o.exr"), *SIZE])
    err = capsys.readouterr().err
    assert rc == 2 and "no render backend is available" in err and "Traceback" not in err
    assert not (tmp_path / "o.exr").exists()


def test_sequence_renders_with_the_resolved_default(tmp_path, capsys, monkeypatch):
    _only(monkeypatch, llvm="gone")
    monkeypatch.setattr(bc, "RENDER_ORDER", ("llvm", "c", "opencl"))
    pattern = tmp_path / "f.####.exr"
    assert main(["render", str(SPHERE), "--frames", "1", "--workers", "1", "-o", str(pattern),
                 *SIZE, "--stats", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "backend  c (default: fastest available; llvm unavailable (gone))" in err.splitlines()
    assert read_exr(tmp_path / "f.0001.exr").metadata["vdsl.backend"] == "c"


# ---- the availability checks themselves -------------------------------------------------------

def test_cc_check_follows_CC_and_PATH(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    assert "not found" in bc._cc_missing()
    assert "not found" in bc.unavailable("c") and "not found" in bc.unavailable("llvm")
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path))             # an empty directory: no compiler
    assert bc._cc_missing() == "no C compiler (cc, gcc or clang) on PATH"
    fake = tmp_path / "cc"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    assert bc._cc_missing() is None


def test_llvmlite_check_sees_a_missing_module(monkeypatch):
    assert bc._llvmlite_missing() is None                  # the venv has it
    monkeypatch.setitem(sys.modules, "llvmlite.binding", None)   # import now raises ImportError
    assert bc._llvmlite_missing() == "llvmlite is not importable (ModuleNotFoundError)"
    assert bc.unavailable("llvm") == bc._llvmlite_missing()


def test_opencl_check_reports_a_device_that_is_not_there(monkeypatch):
    monkeypatch.setenv("VDSL_OPENCL_DEVICE", "no-such-platform-xyz")
    why = bc._opencl_missing()
    assert why is not None and why.startswith("no OpenCL device")
