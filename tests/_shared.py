"""The shared data for tests (vdsl.core.resources.shared_data_dir: <checkout>/../shared/data, or
$VDSL_SHARED_DATA), and the skip for when a file of it is absent."""
from __future__ import annotations

import pytest

from vdsl.core.resources import SHARED_DATA_ENV, shared_data

PROSPERO = shared_data("prospero", "prospero.vm")


def _absent(path) -> str:
    return (f"{path} is absent (the shared data is looked for at <checkout>/../shared/data, "
            f"or where ${SHARED_DATA_ENV} says)")


def needs(path):
    """A skip marker for tests that read `path`."""
    return pytest.mark.skipif(not path.is_file(), reason=_absent(path))


def require(path):
    """`path`, or skip the calling test (or fixture) if it is absent."""
    if not path.is_file():
        pytest.skip(_absent(path))
    return path
