"""Test configuration: float64 and strict promotion, as the library's users should be able to choose."""

import atexit
import os
import pathlib
import shutil
import tempfile

from fitkit._xla import use_fast_compile

# the XLA option the command line runs with (fitkit/_xla.py: XLA compilation about a third shorter, the same
# run time), set before JAX's first computation; the suite's child processes inherit it
use_fast_compile()

import jax  # noqa: E402
import pytest  # noqa: E402

from fitkit import enable_compilation_cache  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
# JAX's persistent compilation cache in a folder of this run's own (the CLI would otherwise turn on
# the user's ~/.cache/fitkit/jax for the rest of the process): a program compiled by one module is
# read back from disk by the next, after _release_compiled_programs dropped it from memory.
# Under pytest-xdist (pyproject's addopts) the workers share the folder the controller made, so a
# program compiled by one worker is read from disk by the other; the controller removes it at exit.
_SHARED = "FITKIT_TESTS_CACHE_DIR"
if "PYTEST_XDIST_WORKER" in os.environ and os.environ.get(_SHARED):
    _CACHE_DIR = os.environ[_SHARED]
else:
    _CACHE_DIR = tempfile.mkdtemp(prefix="fitkit-tests-jax-cache-")
    os.environ[_SHARED] = _CACHE_DIR
    atexit.register(shutil.rmtree, _CACHE_DIR, ignore_errors=True)
os.environ["FITKIT_CACHE_DIR"] = _CACHE_DIR
os.environ.pop("FITKIT_NO_CACHE", None)
enable_compilation_cache(_CACHE_DIR)


_MAPS = pathlib.Path("/proc/self/maps")
_MAX_MAPPINGS = 30_000  # Linux's default vm.max_map_count is 65 530


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop the compiled programs after a test module once the process holds many mappings.

    XLA's CPU executables keep their code in memory mappings (≈ 3 per small program, many more
    per fit); the whole suite in one process passed Linux's default vm.max_map_count (65 530)
    and XLA segfaulted in the next compile or cache read (measured: 29 239 mappings after
    test_fit … test_report alone). A program needed again is read back from the run's disk
    cache above. Cold (empty caches, 2 cores) the suite took 13 min 0 s this way and 13 min 33 s
    clearing after every module without a disk cache.
    """
    yield
    if _MAPS.exists():
        with _MAPS.open() as maps:
            if sum(1 for _ in maps) > _MAX_MAPPINGS:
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


#: The test files that take longest (compilation, mostly), run first: under ``--dist loadfile`` a
#: worker takes one whole file at a time, and xdist's default order (by test count) put the slowest file,
#: test_select_cornell (5 tests), 34th of 44: in a clean-clone run the last 5 % of the tests took 4 of its
#: 11 minutes, one worker left running it. Longest first keeps both workers busy to the end; pyproject's
#: ``--no-loadscope-reorder`` makes xdist keep this order (per-file worker seconds of
#: ``benchmarks/profile_suite.py``, 2-core machine, 24 Dec 2026).
_LONGEST_FIRST = (
    "test_select_cornell.py", "test_fit.py", "test_cli.py", "test_select.py", "test_fit_optimum.py",
    "test_linear.py", "test_sampling.py", "test_readme.py", "test_capture_fit.py", "test_mitsuba.py",
    "test_properties.py", "test_albedo.py", "test_fit_ndf.py", "test_lobes.py", "test_projection.py",
)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(_LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: file order kept otherwise
