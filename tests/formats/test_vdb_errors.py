"""Bad VDB files give a VdbFileError naming the file, never a crash, a hang or a traceback
from deep inside: truncation at every structural boundary, hypothesis-mutated bytes,
unsupported types and transforms, a missing grid name."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vdsl.formats import vdb as V

from ._openvdb import WRITE, needs_openvdb, run


def _small_file(tmp_path_factory, compression):
    """A small two-grid file (a fog grid with partial leaves and a level set with tiles,
    selection masks and -background values) written by vdsl."""
    rng = np.random.default_rng(3)
    n = 6
    origins = (rng.integers(-3, 3, (n, 3)) * 8).astype(np.int32)
    origins = np.unique(origins, axis=0)
    n = len(origins)
    active = rng.random((n, 512)) < 0.4
    values = np.where(active, rng.random((n, 512)), 0).astype(np.float32)
    fog = V.VdbGrid("density", origins, values, active, background=0.0)
    bg = float(np.float32(0.3))     # exactly representable in the file's float32
    ls_vals = np.where(active, rng.uniform(-bg, bg, (n, 512)),
                       np.where(rng.random((n, 512)) < 0.5, bg, -bg)).astype(np.float32)
    ls = V.VdbGrid("sphere", origins, ls_vals, active, background=bg, grid_class=V.LEVEL_SET,
                   voxel_size=(0.1, 0.1, 0.1), translation=(1.0, 2.0, 3.0),
                   tiles=[((200, 200, 200), 3, -bg, False), ((128, 0, 0), 7, -bg, False)])
    p = tmp_path_factory.mktemp("bad") / f"small_{compression}.vdb"
    V.write_vdb(p, [fog, ls], compression=compression)
    return p, fog, ls


@pytest.fixture(scope="module", params=["raw", "none", "zip", "blosc"])
def small(request, tmp_path_factory):
    return _small_file(tmp_path_factory, request.param)


def test_small_file_round_trips(small):
    p, fog, ls = small
    a, b = V.read_vdb(p)
    for ours, want in ((a, fog), (b, ls)):
        o1, o2 = np.lexsort(ours.origins.T[::-1]), np.lexsort(want.origins.T[::-1])
        assert np.array_equal(ours.origins[o1], want.origins[o2])
        assert np.array_equal(ours.active[o1], want.active[o2])
        assert np.array_equal(ours.values[o1], want.values[o2])
    assert sorted(b.tiles) == sorted(ls.tiles)
    assert b.translation == (1.0, 2.0, 3.0) and b.grid_class == V.LEVEL_SET


def test_truncated_everywhere(small, tmp_path):
    p = small[0]
    data = p.read_bytes()
    cuts = sorted(set(np.linspace(0, len(data) - 1, 120).astype(int).tolist()))
    bad = tmp_path / "cut.vdb"
    for k in cuts:
        bad.write_bytes(data[:k])
        with pytest.raises(V.VdbFileError) as e:
            V.read_vdb(bad)
        msg = e.value.format()       # the one diagnostic formatter: "FILE: error: ..."
        assert msg.startswith(f"{bad}: error: ") and "Traceback" not in msg


@settings(max_examples=150, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_bytes_never_crash(small, tmp_path, data):
    p = small[0]
    raw = bytearray(p.read_bytes())
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i:i + data.draw(st.integers(1, 64))] = b""
    bad = tmp_path / "mut.vdb"
    bad.write_bytes(bytes(raw))
    try:
        V.read_vdb_header(bad)         # the checker's path (mapped, offsets followed)
    except V.VdbFileError as e:
        assert str(bad) in str(e)
    try:
        grids = V.read_vdb(bad)
    except V.VdbFileError as e:
        assert str(bad) in str(e)
        return
    for g in grids:          # what reads must be well formed
        assert g.values.shape[:2] == g.active.shape == (len(g.origins), 512)


def test_not_a_vdb_and_missing_file(tmp_path):
    p = tmp_path / "x.vdb"
    p.write_bytes(b"hello world, not a volume")
    with pytest.raises(V.VdbFileError, match="not a VDB file"):
        V.read_vdb(p)
    with pytest.raises(V.VdbFileError, match="cannot read"):
        V.read_vdb(tmp_path / "absent.vdb")


def test_missing_grid_lists_names(small):
    with pytest.raises(V.VdbFileError, match=r"no grid named 'smoke' \(the file's grids: "
                                             r"'density', 'sphere'\)"):
        V.read_vdb(small[0], grid="smoke")


@needs_openvdb
def test_unsupported_types_and_transforms(tmp_path):
    run(WRITE, tmp_path)
    with pytest.raises(V.VdbFileError, match="unsupported grid value type 'bool'"):
        V.read_vdb(tmp_path / "bool.vdb")
    with pytest.raises(V.VdbFileError, match="unsupported transform 'NonlinearFrustumMap'"):
        V.read_vdb(tmp_path / "frustum.vdb")
    with pytest.raises(V.VdbFileError, match="AffineMap with rotation"):
        V.read_vdb(tmp_path / "rotated.vdb")
    g = V.read_vdb(tmp_path / "scaled.vdb", grid="scaled")      # per-axis scale + offset
    assert g.voxel_size == (0.5, 0.25, 2.0) and g.translation == (1.0, 2.0, 3.0)
    assert tuple(g.index_to_world((1, 2, 3))) == (1.5, 2.5, 9.0)   # OpenVDB's indexToWorld
    # the header alone still lists them (the checker's view)
    assert V.grid_names(tmp_path / "bool.vdb") == ["mask"]


def test_writer_refuses_bad_grids(tmp_path):
    g = V.VdbGrid("x", np.array([[3, 0, 0]], np.int32), np.zeros((1, 512), np.float32),
                  np.zeros((1, 512), bool))
    with pytest.raises(V.VdbFileError, match="multiples of 8"):
        V.write_vdb(tmp_path / "x.vdb", [g])
    g = V.VdbGrid("x", np.array([[0, 0, 0]], np.int32), np.full((1, 512), np.nan, np.float32),
                  np.ones((1, 512), bool))
    with pytest.raises(V.VdbFileError, match="finite"):
        V.write_vdb(tmp_path / "x.vdb", [g])
    assert not (tmp_path / "x.vdb").exists()
