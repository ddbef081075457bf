"""assert_sdf on every builtin sdf form (and not on a stretched sphere); the embedded-C path:
examples/embed_c built by its Makefile, its field.c loaded as a shared library by the ABI of
docs/embedding.md and checked through vdsl.testing against examples/pyro.vol."""
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vdsl
import vdsl.testing as vt
from vdsl.lang.signatures import FORMS
from vdsl.testing import embedded

ROOT = Path(__file__).resolve().parents[2]
BOX = ((-1.4, -1.4, -1.4), (1.4, 1.4, 1.4))

# One use of each builtin form whose result is sdf (FORMS is the language's table: a new sdf
# form fails test_every_sdf_form_is_covered until it has a line here), and the transforms
# that keep an sdf an sdf.
SDF_FORMS = {
    "sphere": "sphere(radius = 0.8, center = (0.1, 0, -0.2))",
    "plane": "plane(point = (0, 0.2, 0), normal = (1, 2, 0.5))",
    "cylinder": "cylinder(radius = 0.6, axis = (1, 1, 0))",
    # NPT iterations converge to the closest point of a sphere's implicit function; a point
    # freezes once |f| < threshold, and |grad| is off by about that much to the power 1/2
    # (1.1e-2 at the default 1e-4, 7e-7 at 1e-8: measured), so the threshold is tight here
    "redistance": "redistance(0.64 - x.x * x.x - x.y * x.y - x.z * x.z, threshold = 1e-12)",
    "as_sdf": "as_sdf(0.5 - length(x - (0.2, 0.1, 0)))",
}
TRANSFORMED = {
    "translate": "translate(sphere(radius = 0.7), (0.3, -0.2, 0.1))",
    "rotate": "rotate(cylinder(radius = 0.5), axis = (0, 1, 0), angle = 30 deg)",
    "uniform scale": "scale(sphere(radius = 0.5), 1.5)",
}


def test_every_sdf_form_is_covered():
    assert {n for n, f in FORMS.items() if f.result == "sdf"} == set(SDF_FORMS)


@pytest.mark.parametrize("expr", list(SDF_FORMS.values()) + list(TRANSFORMED.values()),
                         ids=list(SDF_FORMS) + list(TRANSFORMED))
def test_builtin_sdfs_have_unit_gradient(expr):
    prog = vdsl.loads(f"sdf f = {expr}")
    pts = vt.uniform_points(BOX, 300, seed=4)
    if "redistance" in expr:   # exact where the iteration converged: near the surface
        r = np.linalg.norm(pts, axis=1)
        pts = pts[(r > 0.4) & (r < 1.2)]
    res = vt.assert_sdf(prog.field("f", backend="c", precision="float64"), pts)
    # redistance: a converged point sits next to its freeze switch |f(p_k)| = threshold, a
    # real (if tiny) kink, so many points are skipped
    assert res.tried - res.skipped > (0.15 if "redistance" in expr else 0.9) * len(pts)


def test_a_non_uniformly_scaled_sphere_is_not_an_sdf():
    prog = vdsl.loads("scalar egg = scale(sphere(), (1, 2, 1))")   # the checker refuses `sdf`
    f = prog.field("egg", backend="c", precision="float64")
    pts = vt.uniform_points(BOX, 100, seed=4)
    res = vt.check_sdf(f, pts)
    # |grad| of sqrt(x^2 + (y/2)^2 + z^2) ranges over [1/2, 1]: the worst point is near the y axis
    assert not res.ok and 0.3 < res.deviation <= 0.5
    with pytest.raises(AssertionError, match="sdf 'egg'"):
        vt.assert_sdf(f, pts)


@pytest.fixture(scope="module")
def embed_lib(tmp_path_factory):
    work = tmp_path_factory.mktemp("embed") / "examples"
    shutil.copytree(ROOT / "examples" / "embed_c", work / "embed_c")
    shutil.copy(ROOT / "examples" / "pyro.vol", work / "pyro.vol")
    vdslc = f"{sys.executable} -m vdsl.cli"
    subprocess.run(["make", "-s", f"VDSLC={vdslc}", "field.c"], cwd=work / "embed_c", check=True,
                   capture_output=True, text=True)
    so = work / "embed_c" / "libfield.so"
    subprocess.run(["cc", "-O2", "-std=c99", "-shared", "-fPIC", "-o", str(so), "field.c", "-lm"],
                   cwd=work / "embed_c", check=True, capture_output=True, text=True)
    return so


def test_embedded_c_agrees_with_its_vol_source_and_its_gradient_holds(embed_lib):
    fields = embedded.load(embed_lib, ROOT / "examples" / "pyro.vol", precision="float32")
    assert set(fields) == {"pyro"}                 # the Makefile emits --field pyro
    f = fields["pyro"]
    pts = vt.uniform_points(((-1.2, -1.2, -1.2), (1.2, 1.2, 1.2)), 200, seed=9)
    agree = embedded.assert_embedded_agrees(f, pts)
    # float32: 1e-3 from a kink (pyro reads noise lattices up to 47 cells per unit)
    assert agree.ratios["embedded"] <= 1 and agree.tried - agree.skipped > 100
    vt.assert_gradient(f, pts)                     # float32 library vs float64 differences


def test_a_library_that_disagrees_with_its_source_is_caught(embed_lib, tmp_path):
    """The same library checked against a different script (the noise's seed changed) fails:
    the check compares with the .vol source, not with itself."""
    src = (ROOT / "examples" / "pyro.vol").read_text().replace("perlin(seed = 7)", "perlin(seed = 8)")
    assert src != (ROOT / "examples" / "pyro.vol").read_text()
    other = tmp_path / "pyro.vol"
    other.write_text(src)
    f = embedded.load(embed_lib, other, precision="float32")["pyro"]
    pts = vt.uniform_points(((-1.2, -1.2, -1.2), (1.2, 1.2, 1.2)), 100, seed=9)
    with pytest.raises(AssertionError, match="embedded"):
        embedded.assert_embedded_agrees(f, pts)
