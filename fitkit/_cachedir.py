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
