"""No NaN or Inf is ever written into a grid; extreme indices and coordinates are safe
(docs/stability.md §7)."""
import ctypes

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vdsl.runtime.grid import Grid

from ._util import FAST


def _replaced(g) -> int:
    fn = g._lib.vdsl_grid_nonfinite_replaced
    fn.restype = ctypes.c_int64
    return int(fn())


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
