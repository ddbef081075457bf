"""The marcher's ABI in one place: runtime_c/march_codes.h is generated from vdsl/runtime/abi.py
(and the C compiler sees the same values), the shipped libraries carry no test hooks, and
`vdsl_real` means one thing, so the grid lookups and the marcher share a translation unit."""
from __future__ import annotations

import ctypes
import shutil
import subprocess

import pytest

from vdsl.core.resources import runtime_dir
from vdsl.runtime import abi
from vdsl.runtime import march as M
from vdsl.toolchain.cbuild import compiler, load_library

from . import _march_helpers as H
from ._march_helpers import prelude


def test_committed_codes_header_is_current():
    assert (runtime_dir() / "march_codes.h").read_text() == abi.generate_codes_header()


def _c_values():
    """Every shared code as the C compiler evaluates it through march.h, with its Python value."""
    pairs = [("VDSL_MAX_LIGHTS", abi.MAX_LIGHTS), ("VDSL_MAX_VOLUMES", abi.MAX_VOLUMES),
             ("(int32_t)VDSL_PARAMS_MAGIC", ctypes.c_int32(abi.PARAMS_MAGIC).value),
             ("VDSL_DSM_B", abi.DSM_BLOCK), ("VDSL_CL_STATS_WORDS", abi.CL_STATS_WORDS)]
    for prefix, table in (("VDSL_SHADOW_", abi.SHADOW), ("VDSL_PHASE_", abi.PHASE),
                          ("VDSL_TRANSMITTANCE_", abi.TRANSMITTANCE), ("VDSL_CL_STAT_", abi.CL_STATS)):
        pairs += [(prefix + name.upper(), code) for name, code in table.items()]
    src = ('#include "march.h"\nint32_t vdsl_code(int32_t i) {\n  const int32_t v[] = {'
           + ", ".join(c for c, _ in pairs) + "};\n  return v[i];\n}\n")
    lib = load_library({"codes.c": src}, name="vdsl_codes_check", include_dirs=[runtime_dir()])
    lib.vdsl_code.restype = ctypes.c_int32
    return [(c, lib.vdsl_code(i), py) for i, (c, py) in enumerate(pairs)]


def test_the_compiler_sees_the_python_codes():
    bad = [(c, got, want) for c, got, want in _c_values() if got != want]
    assert not bad, bad


def test_prelude_codes_reach_the_compiled_marcher():
    """The scene prelude's switches, written as the generated names, are the codes the compiled
    marcher reports (vdsl_compiled_config)."""
    text = prelude("return 1.0f;", lights=1, phase="VDSL_PHASE_FF",
                   transmittance="VDSL_TRANSMITTANCE_SAMPLED")
    cfg = M.compile_scene(text, "c").config
    assert cfg["phase"] == abi.PHASE["ff"] and cfg["transmittance"] == abi.TRANSMITTANCE["sampled"]


def _exports(path) -> set[str]:
    out = subprocess.run(["nm", "-D", "--defined-only", str(path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return {line.split()[-1] for line in out.stdout.splitlines() if line.strip()}


def test_shipped_libraries_have_no_test_hooks():
    scene = M.compile_scene(prelude("return 1.0f;", lights=1, emission="out[0] = 1;"), "c")
    hooks = ("vdsl_test_ray_box", "vdsl_test_segments", "vdsl_test_phase", "vdsl_test_camera_ray",
             "vdsl_test_dsm_lookup", "vdsl_test_shadow_integral")
    for lib in (abi.host_library(), scene.lib):
        assert not any(hasattr(lib, h) for h in hooks)
        assert hasattr(lib, "vdsl_render_rows_ex") and hasattr(lib, "vdsl_dsm_build_face")
        if shutil.which("nm"):
            names = _exports(lib._name)
            assert "vdsl_render_rows_ex" in names
            assert not [n for n in names if n.startswith("vdsl_test_")]
    assert all(hasattr(H.hooks(), h) for h in hooks)     # where the tests build them


@pytest.mark.parametrize("real", ["float", "double"])
def test_grid_lookups_and_marcher_share_a_translation_unit(tmp_path, real):
    """grid_lookup.h's payload is vdsl_grid_real and the marcher's arithmetic vdsl_real: both in
    one unit, at either precision, with the warnings an error (a second meaning of vdsl_real
    would be a conflicting typedef). The density is a grid sample, as in an OpenCL scene."""
    src = tmp_path / "unit.c"
    src.write_text(
        f"#define VDSL_REAL {real}\n#define VDSL_NUM_LIGHTS 1\n#include \"march.h\"\n"
        "#include \"grid_lookup.h\"\n"
        "static vdsl_grid_header g_h; static int32_t g_i[1]; static vdsl_grid_real g_d[8];\n"
        "VDSL_INLINE VDSL_REAL vdsl_scene_density(VDSL_SCENE_DATA_T s, int v, VDSL_REAL x,\n"
        "                                         VDSL_REAL y, VDSL_REAL z) {\n"
        "  (void)s; (void)v; vdsl_grid_real out[VDSL_MAX_CHANNELS];\n"
        "  vdsl_grid_sample(&g_h, g_i, g_d, (vdsl_grid_real)x, (vdsl_grid_real)y,\n"
        "                   (vdsl_grid_real)z, 1, 0, out);\n"
        "  return (vdsl_real)out[0];\n}\n"
        "VDSL_INLINE void vdsl_scene_color(VDSL_SCENE_DATA_T s, int v, VDSL_REAL x, VDSL_REAL y,\n"
        "                                  VDSL_REAL z, VDSL_REAL out[3]) {\n"
        "  (void)s; (void)v; (void)x; (void)y; (void)z; out[0] = out[1] = out[2] = 1;\n}\n"
        "#include \"march.c\"\n")
    cmd = [compiler(), "-std=c99", "-Wall", "-Wextra", "-Werror", "-fsyntax-only",
           f"-I{runtime_dir()}", str(src)]
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
