"""JAX's persistent compilation cache, so a second run (CLI, benchmark) does not recompile."""

from __future__ import annotations

import pathlib

from .._cachedir import default_cache_folder


def enable_compilation_cache(path=None) -> pathlib.Path:
    """Turn on JAX's persistent compilation cache at ``path``.

    Default: ``$FITKIT_CACHE_DIR`` or ``~/.cache/fitkit/jax``. Every compiled program
    (the jitted fits included) is cached regardless of size or compile time
    (``jax_persistent_cache_min_compile_time_secs = 0``). Returns the folder.
    """
    import jax

    folder = pathlib.Path(path) if path else default_cache_folder()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
