import logging
import textwrap

import cloudpickle
import pytest

from . import faults

cloudpickle.register_pickle_by_value(faults)

# A small scene with jitter on, a DSM shadow and a density that moves with `frame`.
SCENE = textwrap.dedent("""\
    param speed = 1.0
    sdf ball = sphere(radius = 0.8, center = (frame * speed * 0.1, 0, 0))
    scalar n = fractal(perlin(seed = 7), octaves = 2, roughness = 0.5, frequency = 2.0, fjump = 2.0)
    volume v { density = 3 * ramp(ball + 0.3 * n, 0, 0.1); color = rgb(0.9, 0.8, 0.7)
               emission = rgb(0.1, 0.1, 0.2); bounds = aabb((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5)) }
    light key { position = (3, 4, 3); color = rgb(1, 1, 1) * 6; shadow = dsm(voxel = 0.15) }
    camera c { eye = (0, 0, 4); look_at = (0, 0, 0); fov = 40 deg; near = 0.1; far = 10 }
    render { width = 23; height = 17; step = 0.03; kappa = 4; phase = hg(0.3); jitter = true }
    """)


@pytest.fixture(scope="session")
def scene_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("scene") / "moving.vol"
    p.write_text(SCENE)
    return p


@pytest.fixture(scope="session")
def client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()
