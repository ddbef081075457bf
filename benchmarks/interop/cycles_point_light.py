"""Measures Cycles' point-light convention (not a test; run by blender_compare.py in bpy's Python).

    <bpy venv>/bin/python benchmarks/interop/cycles_point_light.py

A thin homogeneous slab (scattering coefficient sigma, thickness t, isotropic phase 1/(4 pi),
albedo 1) seen head-on by an orthographic camera, under a point light of power P at distance d
on the slab's axis. Single scattering gives, for sigma t << 1,
    L = sigma t I / d^2 / (4 pi)        (I: the light's radiant intensity, W/sr)
so the measured L gives I / P. Prints one JSON line {"intensity_per_watt": I/P, "times_4pi": ...}:
times_4pi = 1 means I = P / (4 pi), which blender_scene.py assumes.
"""
import json
import math
import os
import sys
import tempfile

import bpy
import numpy as np

SIGMA, THICKNESS, DISTANCE, POWER = 0.5, 0.02, 5.0, 1000.0


def main() -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 256
    scene.cycles.volume_bounces = 0
    scene.cycles.max_bounces = 0
    scene.cycles.use_denoising = False
    scene.render.resolution_x = scene.render.resolution_y = 16
    scene.view_settings.view_transform = "Standard"
    scene.world = bpy.data.worlds.new("black")
    scene.world.use_nodes = True
    scene.world.node_tree.nodes["Background"].inputs[1].default_value = 0.0
    bpy.ops.mesh.primitive_cube_add(size=2)
    slab = bpy.context.object
    slab.scale = (1, 1, THICKNESS / 2)
    mat = bpy.data.materials.new("slab")
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    scatter = nodes.new("ShaderNodeVolumeScatter")
    scatter.inputs["Density"].default_value = SIGMA
    scatter.inputs["Color"].default_value = (1, 1, 1, 1)
    mat.node_tree.links.new(scatter.outputs[0], out.inputs["Volume"])
    slab.data.materials.append(mat)
    light = bpy.data.lights.new("light", "POINT")
    light.energy = POWER
    light.shadow_soft_size = 0.0
    lo = bpy.data.objects.new("light", light)
    lo.location = (0, 0, DISTANCE)
    scene.collection.objects.link(lo)
    cam = bpy.data.cameras.new("camera")
    cam.type = "ORTHO"
    cam.ortho_scale = 0.2            # the slab's centre, where the light is at distance d
    co = bpy.data.objects.new("camera", cam)
    co.location = (0, 0, 3)
    scene.collection.objects.link(co)
    scene.camera = co
    path = os.path.join(tempfile.mkdtemp(), "slab.exr")
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    px = np.array(bpy.data.images.load(path).pixels[:]).reshape(-1, 4)
    radiance = float(px[:, 0].mean())
    k = radiance / (SIGMA * THICKNESS / DISTANCE ** 2 / (4 * math.pi) * POWER)
    # the light enters and the scattered light leaves through about half the slab each:
    # exp(-sigma t) ~ 0.99 of the optically thin closed form
    print(json.dumps({"intensity_per_watt": k, "times_4pi": k * 4 * math.pi,
                      "thin_slab_attenuation": math.exp(-SIGMA * THICKNESS)}))


if __name__ == "__main__":
    main()
    sys.stdout.flush()
