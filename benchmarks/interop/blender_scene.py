"""Renders a vdsl-exported volume with Blender's Cycles (not a test; `make interop` runs it).

    <bpy venv>/bin/python benchmarks/interop/blender_scene.py SCENE.json

Runs inside the Python that has the `bpy` package (Blender as a module), never vdsl's: it
imports nothing from vdsl. SCENE.json (written by blender_compare.py) holds the VDB file, the
grid name and the scene as vdsl has it:
    camera {eye, look_at, up, fov (horizontal, radians)}, width, height,
    lights [{position, color}] with inverse-square fall-off, kappa, albedo (rgb), hg_g,
    samples, out (EXR path).
It prints one JSON line: {"render_s": ..., "out": ...}.

How the two renderers' quantities meet (docs/interop.md):
  * extinction: vdsl's kappa * density is the Principled Volume's density (density attribute
    scaled by `Density`), and with `Absorption Color` black its extinction is exactly that
    density while its scattering is density * Color = vdsl's kappa * density * c^S;
  * phase: both Henyey-Greenstein with the same g, normalised to 1/(4 pi) over the sphere;
  * a point light: Cycles' radiant intensity is Power / (4 pi) W/sr (measured: a thin
    homogeneous slab under a 1000 W point light gives 0.99 of the closed form with that
    factor), so vdsl's intensity I (falloff = inverse_square) is Power = 4 pi I;
  * single scattering: no volume bounces, so only the direct light's in-scattering remains,
    which is what vdsl's marcher computes.
"""
import json
import math
import sys
import time

import bpy
from mathutils import Matrix, Vector


def _look_at(eye, target, up) -> Matrix:
    """The camera's world matrix: Blender cameras look down their local -Z with +Y up."""
    eye, target, up = Vector(eye), Vector(target), Vector(up)
    forward = (target - eye).normalized()
    right = forward.cross(up).normalized()
    true_up = right.cross(forward)
    rot = Matrix((right, true_up, -forward)).transposed()
    m = rot.to_4x4()
    m.translation = eye
    return m


def main(path: str) -> None:
    cfg = json.loads(open(path).read())
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(cfg["samples"])
    scene.cycles.use_denoising = False
    scene.cycles.volume_bounces = 0          # single scattering
    scene.cycles.max_bounces = 0
    scene.cycles.transparent_max_bounces = 0
    scene.render.film_transparent = True     # premultiplied RGBA like vdsl's images
    scene.render.resolution_x, scene.render.resolution_y = cfg["width"], cfg["height"]
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.world = bpy.data.worlds.new("black")
    scene.world.use_nodes = True
    scene.world.node_tree.nodes["Background"].inputs[1].default_value = 0.0

    bpy.ops.object.volume_import(filepath=cfg["vdb"], align="WORLD", location=(0, 0, 0))
    vol = bpy.context.object
    mat = bpy.data.materials.new("vdsl")
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    pv = nodes.new("ShaderNodeVolumePrincipled")
    pv.inputs["Density"].default_value = float(cfg["kappa"])
    pv.inputs["Density Attribute"].default_value = cfg["grid"]
    pv.inputs["Color"].default_value = (*cfg["albedo"], 1.0)
    pv.inputs["Absorption Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    pv.inputs["Anisotropy"].default_value = float(cfg["hg_g"])
    mat.node_tree.links.new(pv.outputs["Volume"], out.inputs["Volume"])
    vol.data.materials.append(mat)

    for i, L in enumerate(cfg["lights"]):
        peak = max(L["color"])
        light = bpy.data.lights.new(f"light{i}", "POINT")
        light.energy = 4.0 * math.pi * peak
        light.color = [c / peak for c in L["color"]] if peak > 0 else (0, 0, 0)
        light.shadow_soft_size = 0.0
        obj = bpy.data.objects.new(f"light{i}", light)
        obj.location = L["position"]
        scene.collection.objects.link(obj)

    cam = cfg["camera"]
    data = bpy.data.cameras.new("camera")
    data.sensor_fit = "HORIZONTAL"
    data.angle = float(cam["fov"])
    data.clip_start, data.clip_end = 1e-3, 1e4
    obj = bpy.data.objects.new("camera", data)
    obj.matrix_world = _look_at(cam["eye"], cam["look_at"], cam["up"])
    scene.collection.objects.link(obj)
    scene.camera = obj

    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = cfg["out"]
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    print(json.dumps({"render_s": time.perf_counter() - t0, "out": cfg["out"]}))


if __name__ == "__main__":
    main(sys.argv[-1])
