"""No NaN or Inf is ever written into a grid; extreme indices and coordinates are safe
(docs/stability.md §7)."""
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vdsl.runtime import grid as grid_runtime
from vdsl.runtime.grid import Grid

from ._util import FAST


def _replaced(g) -> int:
    return grid_runtime.nonfinite_replaced(g.double)


@pytest.mark.parametrize("kind", ["dense", "sparse1", "sparse2"])
@pytest.mark.parametrize("blend", ["replace", "add", "max", "min", "alpha"])
def test_stamp_never_writes_nan_or_inf(kind, blend):
    """Regression: vdsl_grid_stamp wrote whatever the field returned, NaN included (and data.min()
    of the stamped grid, the interval attribute of gridded fields, became NaN).  Now NaN reads as
    the background, +-Inf (and anything beyond 1e30) as +-1e30, and each replacement is counted."""
    g = Grid((16, 16, 16), kind, block=8, background=0.0, voxel_size=0.125, origin=(-1, -1, -1))

    def f(p):
        x = p[:, 0]
        with np.errstate(all="ignore"):
            return np.where(x < -0.5, np.nan, np.where(x > 0.5, np.inf, np.where(x > 0.25, -np.inf, 1.0)))

    before = _replaced(g)
    g.stamp(f, ((-1, -1, -1), (1, 1, 1)), blend=blend)
    g.stamp(f, ((-1, -1, -1), (1, 1, 1)), blend=blend)          # blending onto +-1e30
    assert np.isfinite(g.data).all()
    assert _replaced(g) > before
    pts = np.random.default_rng(0).uniform(-1, 1, (200, 3))
    assert np.isfinite(g.sample(pts)).all() and np.isfinite(g.gradient(pts)).all()


def test_set_and_background_refuse_non_finite():
    g = Grid((8, 8, 8), "sparse1", block=4)
    with pytest.raises(Exception):
        g.set(np.array([[1, 2, 3]]), np.array([np.nan]))
    assert np.isfinite(g.data).all()
    with pytest.raises(ValueError):
        Grid((8, 8, 8), "dense", background=np.inf)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@FAST
@given(x=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e30, -1e30, 4.3e9])),
       y=st.floats(-2, 2))
def test_far_and_non_finite_coordinates_read_background(x, y):
    g = Grid((16, 16, 16), "sparse2", block=4, background=-1.0)
    g[3, 3, 3] = 5.0
    v = g.sample(np.array([[x, y, 1.0]]))
    gr = g.gradient(np.array([[x, y, 1.0]]))
    assert np.isfinite(v).all() and np.isfinite(gr).all()


def test_very_large_grid_index():
    """One axis of 2^31 - 1 voxels (the int32 limit): the far end's offsets are int64."""
    n = 2 ** 31 - 1
    g = Grid((n, 4, 4), "sparse2", block=8, tile=32)
    ijk = np.array([[n - 1, 3, 3], [0, 0, 0], [n // 2 + 7, 1, 2]])
    g.set(ijk, np.array([1.0, 2.0, 3.0]))
    assert np.array_equal(g.get(ijk), [1.0, 2.0, 3.0])
    assert g.get(np.array([[n - 2, 3, 3]]))[0] == 0.0
    assert g.blocks_allocated == 3


@pytest.mark.parametrize("kind", ["dense", "sparse1", "sparse2"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_nonfinite_replaced_counts_each_replacement(kind, dtype):
    """vdsl.runtime.grid.nonfinite_replaced() (vdsl_grid_nonfinite_replaced, declared in grid.h)
    counts exactly the stamped values it replaced: NaN -> background, +-Inf -> +-1e30; set()
    refuses non-finite values and replaces (counts) nothing."""
    bg = -0.5
    g = Grid((8, 8, 8), kind, block=4, background=bg, dtype=dtype)
    ijk = np.array([[1, 1, 1], [2, 1, 1], [3, 1, 1], [6, 6, 6]])
    marks = {(1, 1, 1): np.nan, (2, 1, 1): np.inf, (3, 1, 1): -np.inf}

    def f(p):
        out = np.full(len(p), 2.0)
        for (i, j, k), v in marks.items():
            out[np.all(np.floor(p) == (i, j, k), axis=1)] = v
        return out

    before = grid_runtime.nonfinite_replaced(g.double)
    with np.errstate(invalid="ignore"):
        g.stamp(f, ((0, 0, 0), (8, 8, 8)), blend="replace")
    assert grid_runtime.nonfinite_replaced(g.double) - before == 3
    np.testing.assert_array_equal(g.get(ijk), np.array([bg, 1e30, -1e30, 2.0], dtype))
    # blends: a NaN field value becomes the background before blending (2 + bg = 1.5); a blend
    # result beyond the cap is capped (1e30 + 1e30 -> 1e30): one count each
    before = grid_runtime.nonfinite_replaced(g.double)
    at = lambda p, ijk: np.all(np.floor(p) == ijk, axis=1)
    g.stamp(lambda p: np.where(at(p, (6, 6, 6)), np.nan, np.where(at(p, (2, 1, 1)), 1e30, 0.0)),
            ((0, 0, 0), (8, 8, 8)), blend="add")
    assert grid_runtime.nonfinite_replaced(g.double) - before == 2
    np.testing.assert_array_equal(g.get([[6, 6, 6], [2, 1, 1]]), np.array([2.0 + bg, 1e30], dtype))
    # set() refuses and does not count
    before = grid_runtime.nonfinite_replaced(g.double)
    for bad in (np.nan, np.inf, -np.inf, 2e30):
        with pytest.raises(ValueError):
            g.set([[5, 5, 5]], bad)
    assert grid_runtime.nonfinite_replaced(g.double) == before
    assert g.get([[5, 5, 5]])[0] == 2.0                      # unchanged
    g.close()


def test_stamp_from_the_language_warns_with_the_count():
    """The stamper (vdsl/scene/stamping.py) reports replaced values: 1/(x - 1/16) is Inf on exactly one
    plane of samples (x = 1/16 = sample 8 of 16 at voxel 1/8), 16 x 16 of them."""
    import vdsl
    from vdsl.scene.stamping import GridWarning
    src = ("scalar p = 1 / (x.x - 0.0625)\nscalar g = stamp(p, grid = sparse(voxel = 0.125, "
           "block = 4), bounds = aabb((-1, -1, -1), (1, 1, 1)))\n")
    with pytest.warns(GridWarning, match=r"stamp\(\): 256 grid value"):
        f = vdsl.loads(src).field("g", backend="numpy")
    assert np.isfinite(f(np.array([[0.0625, 0.1, 0.2]]))).all()
