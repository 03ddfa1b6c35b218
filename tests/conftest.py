"""Test configuration: float64 and strict promotion, as the library's users should be able to choose."""

import os
import pathlib

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
# The CLI turns on JAX's persistent compilation cache in ~/.cache/fitkit/jax for the rest of the
# process; the suite must not write into (or read executables from) the user's cache: a CI run
# segfaulted once inside XLA's deserialize_executable on an entry read back from it.
os.environ.setdefault("FITKIT_NO_CACHE", "1")

SHARED_DATA = pathlib.Path(
    os.environ.get("FITKIT_SHARED_DATA", pathlib.Path(__file__).resolve().parents[2] / "shared" / "data")
)
CORNELL = SHARED_DATA / "cornell"


@pytest.fixture
def cornell_dir():
    """The Cornell measurements in ../shared/data/cornell; skip with a reason when absent."""
    if not (CORNELL / "cayman.brdf").is_file():
        pytest.skip(f"Cornell data not found at {CORNELL} (set FITKIT_SHARED_DATA to the shared/data folder)")
    return CORNELL
