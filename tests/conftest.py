import os

import numpy as np
import pytest


@pytest.fixture(autouse=True, scope="session")
def _isolated_cache(tmp_path_factory):
    """Keep every cache (converted datasets, synthetic materials) out of the user's home."""
    old = os.environ.get("TTBTF_CACHE_DIR")
    os.environ["TTBTF_CACHE_DIR"] = str(tmp_path_factory.mktemp("ttbtf-cache"))
    yield
    if old is None:
        os.environ.pop("TTBTF_CACHE_DIR", None)
    else:
        os.environ["TTBTF_CACHE_DIR"] = old


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
