import os
import zlib
from pathlib import Path

import numpy as np
import pytest

import warpquat  # noqa: F401  (the package under test, importable from this checkout)

SHARED_DATA = Path(os.environ.get("WARPQUAT_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def shared_file(*parts) -> Path:
    """A file of ../shared/data; in CI its absence is a failure, elsewhere a skip."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"shared test data missing: {path}")
        pytest.skip(f"shared test data not found at {path} (set WARPQUAT_SHARED_DATA)")
    return path


def random_unit_quats(rng, shape, dtype=np.float64):
    q = rng.normal(size=tuple(shape) + (4,))
    return (q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(dtype)


@pytest.fixture
def rng(request):
    # a fixed seed per test, different between tests
    seed = zlib.crc32(request.node.name.encode())
    return np.random.default_rng(seed)
