"""Readable reprs: the numbers a user reads, not equinox's array shapes (``BlinnPhong(n=10.0)``, not
``BlinnPhong(n=weak_f64[])``)."""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np

#: arrays up to this many elements are shown in full (6 significant digits); larger ones as their shape
MAX_SHOWN = 24


def _leaf(x):
    if isinstance(x, jax.core.Tracer) or not hasattr(x, "shape") or not hasattr(x, "dtype"):
        return x
    a = np.asarray(x)
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)) or a.size > MAX_SHOWN:
        return x
    shown = np.vectorize(lambda v: float(f"{v:.6g}"), otypes=[float])(a.astype(float))
    return float(shown) if a.ndim == 0 else shown.tolist()


def readable(tree) -> str:
    """``tree``'s equinox repr with its concrete small arrays as numbers (a traced one keeps its shape)."""
    return eqx.tree_pformat(jax.tree_util.tree_map(_leaf, tree), short_arrays=True)
