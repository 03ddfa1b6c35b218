"""fitkit.fit_batch: many materials at once, jit + vmap, chunked.

Every element runs the same traced ``fit_core`` as :func:`fitkit.fit` (data checks,
initial guess, solve, diagnostics) under ``jax.vmap``; solvers run with
``throw=False`` so a failed element only sets its own result code. The batch is cut
into chunks of ``chunk_size`` elements held on the host (NumPy) and sent to the
device one chunk at a time, so memory stays bounded for 10⁶ fits; the last chunk is
padded by repeating its first element, so a single compiled function serves them all.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from .._samples import Samples
from ._fit import FitOptions, _spec_of, fit_core
from ._params import natural_names
from ._result import BatchFitResult

_vmapped = jax.jit(jax.vmap(fit_core, in_axes=(None, None, 0, 0, 0, 0)), static_argnums=(0, 1))


def _as_arrays(batch):
    if isinstance(batch, (list, tuple)):
        batch = Samples.stack(batch)
    if isinstance(batch, Samples):
        if batch.values.ndim != 3:
            raise ValueError("fit_batch(batch=...) must have a leading batch axis (values of shape (B, N, C)); "
                             f"got shape {batch.values.shape}; use Samples.stack([...]) or fitkit.fit")
        return (np.asarray(batch.wi), np.asarray(batch.wo), np.asarray(batch.values),
                np.asarray(batch.weights), batch.channels)
    raise TypeError(f"fit_batch(batch=...) must be a batched Samples or a list of Samples, got {type(batch).__name__}")


def fit_batch(spec, batch, *, chunk_size: int = 32, loss: str = "l2", robust: str | None = None,
              robust_scale: float | None = None, solver: str = "levenberg_marquardt", energy: str = "strict",
              restarts: int = 0, precision: str = "float64", max_steps: int = 256, rtol: float | None = None,
              atol: float | None = None, scales: str = "auto") -> BatchFitResult:
    """Fit the same spec to B materials; one result code per element (never raises for one element).

    Parameters
    ----------
    spec : str or ModelSpec
    batch : Samples with a leading batch axis (``Samples.stack``), or a list of Samples
        (stacked here, shorter ones padded with zero-weight rows).
    chunk_size : int
        Elements per device call (memory ∝ chunk_size × N × parameters). The default 32 was the
        fastest measured on a 2-core CPU (docs/fitting.md: at B = 100, Levenberg–Marquardt took 244 ms
        per material with chunks of 100 and 71 ms with 20); a GPU wants thousands.
    Other keywords as for :func:`fitkit.fit` (``throw`` is always False here).

    Returns
    -------
    BatchFitResult
    """
    t0 = time.perf_counter()
    spec = _spec_of(spec)
    opts = FitOptions(loss=loss, robust=robust, robust_scale=robust_scale, solver=solver, energy=energy,
                      restarts=restarts, precision=precision, max_steps=max_steps, rtol=rtol, atol=atol,
                      scales=scales)
    if not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"fit_batch(chunk_size={chunk_size!r}) must be an integer ≥ 1")
    wi, wo, y, w, channels = _as_arrays(batch)
    B = y.shape[0]
    if B == 0:
        raise ValueError("fit_batch(batch=...) is empty")
    chunk = min(chunk_size, B)
    outs = []
    for start in range(0, B, chunk):
        idx = np.arange(start, start + chunk)
        idx = np.where(idx < B, idx, start)
        n = min(chunk, B - start)
        if precision == "float32" and jax.config.jax_enable_x64:
            # as in fit(): optimistix's trust-region step size is a float64 constant under
            # x64, which breaks vmapped float32 LM and dogleg (docs/stability.md); scoped.
            with jax.enable_x64(False):
                out = _vmapped(spec, opts, *(np.asarray(a[idx], np.float32) for a in (wi, wo, y, w)))
                outs.append({k: np.asarray(v)[:n] for k, v in out.items()})
        else:
            out = _vmapped(spec, opts, wi[idx], wo[idx], y[idx], w[idx])
            outs.append({k: np.asarray(v)[:n] for k, v in out.items()})
    cat = {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}
    C = y.shape[-1]
    return BatchFitResult(
        spec=spec, channels=channels, params=cat["params"], result=cat["result"].astype(np.int64),
        iterations=cat["iterations"], loss=cat["loss"], rmse=cat["rmse"], rel_rmse=cat["rel_rmse"],
        max_albedo=cat["max_albedo"], stderr=cat["stderr"], natural=cat["natural"],
        natural_names=natural_names(spec, C), condition_number=cat["condition_number"],
        wall_time=time.perf_counter() - t0, energy=energy, loss_name=loss,
    )
