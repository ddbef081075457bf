"""The LLVM scene path (scene/llvm_scene.py) with a guarded density: the C marcher calls the
vector batch whose exact fallback (llvm_jit.LAZY_EXACT) is compiled after the library is
returned. The frame must equal the C backend's, whose fields are compiled by the C compiler."""
import numpy as np

import vdsl
from vdsl.codegen.emit import FieldIR
from vdsl.codegen.llvm import default_guard, entries
from vdsl.rendering.frame import render
from vdsl.scene.frame import frame_volumes

BEADS = "\n".join(
    [f"sdf s{i} = sphere(radius = 0.3, center = ({-1.0 + 0.18 * i:.2f}, {0.2 * (-1) ** i:.2f}, 0))"
     for i in range(12)]
    + ["scalar shape = " + "union(" * 11 + "s0, " + "), ".join(f"s{i}" for i in range(1, 12)) + ")",
       """volume beads {
  density = ramp(shape, 0, 0.06)
  color   = rgb(0.9, 0.75, 0.55)
  bounds  = aabb((-1.4, -0.6, -0.4), (1.4, 0.6, 0.4))
}
light key { position = (3, 5, 5); color = rgb(1, 1, 1) * 14; shadow = march }
camera main { eye = (0.5, 0.8, 3.8); look_at = (0, 0, 0); fov = 40 deg; near = 0.1; far = 10 }
render { width = 48; height = 32; step = 0.02; kappa = 8; phase = hg(0.2); transmittance = linear }"""])


def test_a_guarded_density_renders_as_the_c_backend_does():
    prog = vdsl.loads(BEADS)
    vols, _ = frame_volumes(prog)
    guard = default_guard()
    if guard is not None:         # the density's 11 unions are unguarded: the fast body is used
        (e,) = entries([FieldIR("d", "scalar", vols[0][0].comps, None)], guard)
        assert e.fast is not None
    llvm_img, c_img = render(prog, backend="llvm", progress=False), render(prog, backend="c", progress=False)
    assert llvm_img.rgba[..., 3].max() > 0.5             # the beads are in the frame
    np.testing.assert_allclose(llvm_img.rgba, c_img.rgba, rtol=0, atol=2e-6)
