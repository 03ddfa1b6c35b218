"""The cache folder fitkit writes reusable artefacts to (compiled programs, colorimetric tables).

It is JAX's persistent compilation cache folder, set by ``fitkit.enable_compilation_cache``
(the CLI turns it on; ``FITKIT_NO_CACHE=1`` turns it off). Without it nothing is written.
"""

from __future__ import annotations

import os
import pathlib


def default_cache_folder() -> pathlib.Path:
    """Where ``fitkit.enable_compilation_cache()`` puts the cache: ``$FITKIT_CACHE_DIR`` or ``~/.cache/fitkit/jax``."""
    return pathlib.Path(os.environ.get("FITKIT_CACHE_DIR") or pathlib.Path.home() / ".cache" / "fitkit" / "jax")


def cache_folder() -> pathlib.Path | None:
    """The cache folder when the persistent cache is on, else None (JAX is not imported for it)."""
    if os.environ.get("FITKIT_NO_CACHE"):
        return None
    import sys

    jax = sys.modules.get("jax")
    folder = jax.config.jax_compilation_cache_dir if jax is not None else None
    return pathlib.Path(folder) if folder else None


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
