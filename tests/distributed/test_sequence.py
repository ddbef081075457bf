"""Sequences and tiles on a LocalCluster (2 single-threaded worker processes) and in process."""
import numpy as np
import pytest

import vdsl
from vdsl.rendering.sequence import cache_info, render_sequence
from vdsl.formats.image import read_exr

from .conftest import SCENE
from .faults import Both, Count, FailOnce

# one worker runs the module: one Dask cluster (the session fixture) under xdist
pytestmark = pytest.mark.xdist_group("dask-cluster")


def _reference(frame, **params):
    return vdsl.render(vdsl.loads(SCENE, frame=frame, **params), threads=1).rgba


def _files(d):
    return sorted(p.name for p in d.iterdir())


def test_frame_param_is_predeclared(tmp_path):
    a = vdsl.loads(SCENE)
    assert a.params["frame"] == 0.0
    assert vdsl.loads(SCENE, frame=3).params["frame"] == 3.0
    from vdsl.cli import main
    out = tmp_path / "one.exr"
    assert main(["render", "-D", "frame=3", str(_write(tmp_path)), "-o", str(out), "--backend", "c"]) == 0
    assert np.array_equal(read_exr(out).rgba, _reference(3))


def _write(d):
    p = d / "s.vol"
    p.write_text(SCENE)
    return p


@pytest.mark.parametrize("tiles", ["3x2", "4", "17", "17x23"])
def test_tiled_frame_bit_for_bit_in_process(tmp_path, tiles):
    res = render_sequence(SCENE, [2], tmp_path / "t.exr", tiles=tiles, workers=1, progress=False)
    got = read_exr(res.outputs[2]).rgba
    ref = _reference(2)
    assert got.dtype == ref.dtype and got.shape == ref.shape
    assert np.array_equal(got.view(np.uint32), ref.view(np.uint32))   # bit for bit
    assert res.tiles == len(__import__("vdsl.rendering.sequence", fromlist=["x"]).tile_rects(
        23, 17, *[int(v) for v in (tiles.split("x") + ["1"])[:2]]))


def test_sequence_frames_carry_the_typed_attributes(tmp_path):
    """A frame written whole or from tiles has the camera matrices a single render writes."""
    import OpenEXR
    whole = vdsl.render(vdsl.loads(SCENE, frame=2), threads=1)
    for tiles in (None, "3x2"):
        res = render_sequence(SCENE, [2], tmp_path / f"a{tiles}.exr", tiles=tiles, workers=1, progress=False)
        keys = ("worldToCamera", "worldToNDC", "vdsl.camera.eye")
        with OpenEXR.File(str(res.outputs[2])) as f:     # the header lives as long as the file
            got = {k: np.array(f.header()[k], np.float32) for k in keys}
        for k in keys:
            np.testing.assert_array_equal(got[k], np.asarray(whole.attributes[k], np.float32))


def test_tiled_frame_bit_for_bit_on_cluster(client, tmp_path):
    res = render_sequence(SCENE, "1-2", tmp_path / "t.####.exr", tiles="3x2", client=client,
                          progress=False)
    assert res.tiles == 6 and res.workers == 2
    for f in (1, 2):
        got = read_exr(res.outputs[f]).rgba
        assert np.array_equal(got.view(np.uint32), _reference(f).view(np.uint32))
    # each worker process compiled each frame's program at most once for its 6 tiles + write
    infos = client.run(cache_info)
    assert sum(i["misses"] for i in infos.values()) <= 2 * 2
    assert sum(i["hits"] for i in infos.values()) >= 2 * 7 - 2 * 2


def test_sequence_each_frame_once_and_frames_differ(client, tmp_path):
    log = tmp_path / "log"
    out = tmp_path / "out"
    res = render_sequence(SCENE, "0-3", str(out / "m.%04d.exr"), params={"speed": 2.0},
                          client=client, progress=False, hook=Count(log))
    assert _files(out) == [f"m.{f:04d}.exr" for f in range(4)]     # nothing else (no temps)
    assert [r["frame"] for r in res.records] == [0, 1, 2, 3]
    assert all(r["written"] and not r["reused"] for r in res.records)
    renamed = [l.split()[2] for l in log.read_text().splitlines() if " renamed " in l]
    assert sorted(renamed) == ["0", "1", "2", "3"]                  # one rename per frame
    imgs = {f: read_exr(res.outputs[f]) for f in range(4)}
    for f, im in imgs.items():
        assert im.metadata["vdsl.frame"] == str(f)
        assert np.array_equal(im.rgba, _reference(f, speed=2.0))
    for f in range(3):
        assert not np.array_equal(imgs[f].rgba, imgs[f + 1].rgba)
    # the moving ball: the alpha-weighted centre moves to +x frame by frame
    cx = [float((im.alpha * np.arange(23)).sum() / im.alpha.sum()) for im in imgs.values()]
    assert all(b > a for a, b in zip(cx, cx[1:])), cx


def test_param_function_per_frame(tmp_path):
    res = render_sequence(SCENE, [0, 1], tmp_path / "p.####.exr", workers=1, progress=False,
                          params=lambda f: {"speed": 0.0 if f == 0 else 5.0})
    assert np.array_equal(read_exr(res.outputs[1]).rgba, _reference(1, speed=5.0))


def test_worker_killed_between_write_and_rename(client, tmp_path):
    """Frame 1's first attempt dies (os._exit) after writing its temporary file: the task is
    rerun on a fresh worker, the orphaned temp file is removed, every frame exists once."""
    res = render_sequence(SCENE, "0-3", tmp_path / "k.####.exr", client=client, progress=False,
                          hook=FailOnce(tmp_path, frame=1, stage="tmp-written"))
    assert (tmp_path / "failed-1-tmp-written").exists()
    names = [n for n in _files(tmp_path) if n.endswith(".exr")]
    assert names == [f"k.{f:04d}.exr" for f in range(4)]
    assert len(res.orphans_removed) == 1 and ".k.0001.exr.vdsl-" in res.orphans_removed[0]
    assert not [n for n in _files(tmp_path) if ".vdsl-" in n]
    assert np.array_equal(read_exr(res.outputs[1]).rgba, _reference(1))


def test_worker_killed_after_rename_is_not_written_twice(client, tmp_path):
    log = tmp_path / "log"
    hook_fail = FailOnce(tmp_path, frame=2, stage="renamed")
    counter = Count(log)
    res = render_sequence(SCENE, "0-3", tmp_path / "r.####.exr", client=client, progress=False,
                          hook=Both(hook_fail, counter))
    assert [n for n in _files(tmp_path) if n.endswith(".exr")] == \
        [f"r.{f:04d}.exr" for f in range(4)]
    assert res.reused == [2]                     # the rerun found this run's file and kept it
    renamed = [l.split()[2] for l in log.read_text().splitlines() if " renamed " in l]
    assert sorted(renamed) == ["0", "1", "2", "3"]


def test_exception_is_retried(client, tmp_path):
    res = render_sequence(SCENE, "0-1", tmp_path / "e.####.exr", client=client, progress=False,
                          retries=2, hook=FailOnce(tmp_path, frame=0, stage="start", how="raise"))
    assert (tmp_path / "failed-0-start").exists()
    assert sorted(res.outputs) == [0, 1] and all(p.is_file() for p in res.outputs.values())


def test_failure_after_retries_is_reported(client, tmp_path):
    from vdsl.rendering.sequence import SequenceError
    with pytest.raises(SequenceError, match="1 of 2 frames failed"):
        render_sequence(SCENE, "0-1", tmp_path / "x.####.exr", client=client, progress=False,
                        retries=0, hook=FailOnce(tmp_path, frame=1, stage="start", how="raise"))



def test_unreachable_scheduler(tmp_path):
    from vdsl.rendering.sequence import SchedulerUnreachable
    with pytest.raises(SchedulerUnreachable, match="cannot reach the Dask scheduler"):
        render_sequence(SCENE, "0-1", tmp_path / "u.####.exr", scheduler="tcp://127.0.0.1:9",
                        connect_timeout=1, progress=False)
    assert not list(tmp_path.iterdir())


def test_param_function_on_cluster(client, tmp_path):
    res = render_sequence(SCENE, [0, 1, 2], tmp_path / "q.####.exr", client=client,
                          progress=False, params=lambda f: {"speed": float(f)})
    for f in (0, 1, 2):
        assert np.array_equal(read_exr(res.outputs[f]).rgba, _reference(f, speed=float(f)))
