"""Test configuration: float64 and strict promotion, as the library's users should be able to choose."""

import os
import pathlib

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
# The CLI turns on JAX's persistent compilation cache in ~/.cache/fitkit/jax for the rest of the
# process; the suite must not write into (or read executables from) the user's cache.
os.environ.setdefault("FITKIT_NO_CACHE", "1")


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop every compiled program after each test module.

    XLA's CPU executables keep their code in memory mappings (≈ 3 per small program, many more
    per fit); the whole suite in one process passed Linux's default vm.max_map_count (65 530)
    and XLA segfaulted in the next compile or cache read (measured: 29 239 mappings after
    test_fit … test_report alone). Later modules rarely reuse an earlier module's programs.
    """
    yield
    jax.clear_caches()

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
