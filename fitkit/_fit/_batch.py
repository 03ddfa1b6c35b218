"""fitkit.fit_batch: many materials at once, jit + vmap, chunked.

Every element runs the same traced phases as :func:`fitkit.fit` (``_core``: data checks,
scan, local solve; then the diagnostics program) under ``jax.vmap``; solvers run with ``throw=False`` so a
failed element only sets its own result code. The batch is cut into chunks of ``chunk_size``
elements held on the host (NumPy) and sent to the device one chunk at a time, so memory stays
bounded for 10⁶ fits; the last chunk is padded by repeating its first element, so a single
compiled function serves them all. Under ``energy="strict"`` the elements whose free optimum
breaks the energy bound (closed form, unit bound or reduced quadrature) are solved again by the
strict phase, in chunks of their own (:func:`power_of_two_chunk`: no larger than they need).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np

from .._params import natural_names
from .._samples import Samples
from ._core import fit_free_core, fit_strict_core, fit_warm_core
from ._fit import free_options, spec_of, submit_program
from ._options import FitOptions, fit_options
from ._programs import Program, pad_samples
from ._result import RESULTS, BatchFitResult, code_of

_free_vmapped = Program("fit-batch-free", fit_free_core, vmapped=True, n_arrays=4)
_strict_vmapped = Program("fit-batch-strict", fit_strict_core, vmapped=True, n_arrays=5)
_warm_vmapped = Program("fit-batch-warm", fit_warm_core, vmapped=True, n_arrays=5)

#: the most starts one element may be given (``fit_batch(starts=...)``)
MAX_STARTS = 16
#: warm-started solves run in rounds of at most these many steps (then ``max_steps``); the elements still
#: iterating go on, from where they stopped, in smaller chunks (:func:`_warm_rounds`)
WARM_ROUNDS = (8, 32)
#: the later rounds run in chunks this many times smaller than the first: on a 256² lambert+poly4 capture's
#: warm tiles (12 022 texels, 1 582 of them in the second round) 2 took the second round 1.53–1.55 s against
#: 1.73–1.94 s with 4 (a session script, two interleaved pairs; the same results, bit for bit)
WARM_SHRINK = 2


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


def _starts(spec, starts, B: int, C: int) -> np.ndarray:
    """``fit_batch(starts=...)`` checked and as a (B, K, P) float64 array."""
    P = spec.n_shape + len(spec.terms) * C
    try:
        a = np.asarray(starts, np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"fit_batch(starts=...) must be an array of numbers: {err}") from None
    if a.ndim == 2:
        a = a[:, None, :]
    if a.ndim != 3 or a.shape[0] != B or a.shape[2] != P or not 1 <= a.shape[1] <= MAX_STARTS:
        raise ValueError(f"fit_batch(starts=...) must have shape ({B}, {P}) or ({B}, K, {P}) with K in 1 … "
                         f"{MAX_STARTS} (B elements, P parameters of {spec} on {C} channels); got {a.shape}")
    return a


def _warm_rounds(spec, opts, arrays, starts, chunk, devices):
    """The warm-started free phase in rounds of growing step limits (``WARM_ROUNDS``, then ``max_steps``).

    A vmapped solve runs as many steps as its slowest element: on a capture's tiles (lambert+poly4, 128²
    texels from neighbours' starts) the median element converged in 4 steps and the slowest of each
    chunk of 256 in 35–52, so most of the work was idle lanes. After each round the elements that hit
    the round's limit go on from their current solution, as a warm start of their own, in chunks
    ``WARM_SHRINK`` times smaller (one compiled program per round); iterations add up across rounds.
    """
    B = arrays[2].shape[0]
    free = free_options(opts)
    limits = [s for s in WARM_ROUNDS if s < opts.max_steps] + [opts.max_steps]
    out = _chunked(_warm_vmapped, spec, dataclasses.replace(free, max_steps=limits[0]), arrays + (starts,),
                   np.arange(B), chunk, devices)
    late = code_of(RESULTS.nonlinear_max_steps_reached)
    small = max(chunk // WARM_SHRINK, 1)
    for limit in limits[1:]:
        going = np.flatnonzero(out["result"] == late)
        if not going.size:
            break
        more = _chunked(_warm_vmapped, spec, dataclasses.replace(free, max_steps=limit),
                        arrays + (out["params"][:, None, :],), going, small, devices)
        more["iterations"] = more["iterations"] + out["iterations"][going]
        for k in out:
            out[k][going] = more[k]
    return out


def power_of_two_chunk(count: int, chunk: int) -> int:
    """The chunk for ``count`` elements when fewer than ``chunk`` need one: the smallest power of two that holds
    them, at most ``chunk``. A chunk is padded by repeating an element, and every padded lane costs a full solve:
    one element beyond the budget in a strict re-run chunk of 128 cost 128 strict solves. Powers of two keep the
    compiled programs few (log₂ chunk + 1 widths at most, each cached): the strict re-run's, and the free phase's
    of a batch smaller than its ``chunk_size`` (batches of 5, 6, 7 or 8 materials share one program)."""
    return min(chunk, 1 << max(count - 1, 0).bit_length())


def batch_devices(devices=None, owner: str = "fit_batch") -> tuple:
    """The devices a batch is spread over: ``devices`` checked (a sequence of JAX devices), or by default
    JAX's default device when one is configured (``jax_default_device``), else every local device of the
    default backend (one CPU, several GPUs, or the CPU host devices of XLA's
    ``--xla_force_host_platform_device_count``)."""
    if devices is None:
        default = jax.config.jax_default_device
        if isinstance(default, jax.Device):
            return (default,)
        return tuple(jax.local_devices(backend=default)) if isinstance(default, str) else tuple(jax.local_devices())
    try:
        devices = tuple(devices)
    except TypeError:
        devices = None
    if not devices or not all(isinstance(d, jax.Device) for d in devices):
        raise ValueError(f"{owner}(devices=...) must be a non-empty sequence of JAX devices (jax.devices())")
    return devices


def _chunked(program, spec, opts, arrays, index, chunk, devices=(None,)):
    """Run ``program`` over the elements ``index`` of ``arrays``, ``chunk`` at a time; outputs stacked.

    With several ``devices`` the chunks go to them in turn, one in flight per device (JAX dispatches
    asynchronously: the next chunk is placed on its device while the others run), and are collected in order;
    the same compiled program runs on each, so the results do not depend on the number of devices. CPU host
    devices (XLA's ``--xla_force_host_platform_device_count``) take their chunks one at a time: run
    concurrently, XLA:CPU (jaxlib 0.10.2) hung with every thread idle, on a 64² capture's warm-started tiles.
    """
    outs, pending = [], []
    in_flight = 1 if devices[0] is None or devices[0].platform == "cpu" else len(devices)
    for k, start in enumerate(range(0, len(index), chunk)):
        if len(pending) == in_flight:
            n, out = pending.pop(0)
            outs.append({key: np.asarray(v)[:n] for key, v in out.items()})
        idx = index[start:start + chunk]
        n = len(idx)
        if n == chunk and np.all(np.diff(idx) == 1):
            part = tuple(a[idx[0]:idx[0] + n] for a in arrays)  # a run of elements: views, no copy
        else:
            idx = np.concatenate([idx, np.full(chunk - n, idx[0])]) if n < chunk else idx
            part = tuple(a[idx] for a in arrays)
        # samples (padded to a bucket), then extras
        pending.append((n, submit_program(program, spec, opts, part[:4], *part[4:], device=devices[k % len(devices)])))
    outs.extend({key: np.asarray(v)[:n] for key, v in out.items()} for n, out in pending)
    return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}


def fit_batch(spec, batch, *, options: FitOptions | None = None, chunk_size: int = 32, starts=None,
              devices=None, **keywords) -> BatchFitResult:
    """Fit the same spec to B materials; one result code per element (never raises for one element).

    Parameters
    ----------
    spec : str or ModelSpec
    batch : Samples with a leading batch axis (``Samples.stack``), or a list of Samples
        (stacked here, shorter ones padded with zero-weight rows).
    chunk_size : int
        Elements per device call (memory ∝ chunk_size × N × parameters). The default 32 was the
        fastest measured on a 2-core CPU (docs/fitting.md); a GPU wants thousands.
    starts : array (B, P) or (B, K, P), optional
        Warm starts: K ≤ 16 solutions per element in the layout of ``BatchFitResult.params`` (P values),
        for example a neighbouring texel's or a coarser level's fit. Each element's free phase then ranks
        its starts (linear parameters solved again for its data, next to the data-driven start; a
        non-finite start is replaced by it) and runs one local solve from the best, instead of the grid
        of starts and ``restarts``: much cheaper where neighbours share a basin (``fitkit.fit_capture``).
    devices : sequence of jax.Device, optional
        The devices the chunks are spread over, in turn (GPUs concurrently, one chunk in flight on each;
        CPU host devices one chunk at a time, see ``_chunked``). Default: JAX's
        default device if one is configured (``jax_default_device``), else every local device of the
        default backend. The results are the same whatever the devices (one compiled program runs on each).
    options : fitkit.FitOptions, optional; **keywords
        As for :func:`fitkit.fit` (``throw`` is always False here). Whether the strict
    phase runs is decided by the in-program energy bound (``BatchFitResult.max_albedo`` is the
    closed form, the unit bound or the reduced quadrature), not by the dense check of ``fit``.

    Returns
    -------
    BatchFitResult
    """
    t0 = time.perf_counter()
    spec = spec_of(spec, "fit_batch")
    opts = fit_options("fit_batch", options, keywords)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"fit_batch(chunk_size={chunk_size!r}) must be an integer ≥ 1")
    wi, wo, y, w, channels = _as_arrays(batch)
    if y.shape[0] == 0:
        raise ValueError("fit_batch(batch=...) is empty")
    if starts is not None:
        starts = _starts(spec, starts, y.shape[0], y.shape[-1])
    return fit_arrays(spec, opts, (wi, wo, y, w), channels, chunk_size, starts, t0, devices=devices)


def fit_arrays(spec, opts: FitOptions, arrays, channels, chunk_size: int, starts=None, t0=None, *,
               fixed_chunk: bool = False, devices=None) -> BatchFitResult:
    """:func:`fit_batch` on checked arrays (wi, wo, values, weights) with a leading batch axis, and checked
    ``starts`` (B, K, P) or None: the path of callers that build the arrays themselves (``fit_capture``).

    ``fixed_chunk``: every call in chunks of ``chunk_size`` even when B is smaller (padded), so that batches of
    varying sizes (a capture's tiles, whose masked texels differ) share one compiled program per phase.
    ``devices``: as :func:`batch_devices` (checked); without ``fixed_chunk`` a batch smaller than ``chunk_size``
    × devices is cut into one chunk per device, the smallest power of two that holds its share (:func:`power_of_two_chunk`).
    """
    t0 = time.perf_counter() if t0 is None else t0
    # padded to the sample bucket once for the whole batch, not once per chunk (``submit_program`` then has
    # nothing to pad)
    arrays = pad_samples(*(np.asarray(a) for a in arrays))
    wi, wo, y, w = arrays
    B = y.shape[0]
    devices = batch_devices(devices)
    if len(devices) == 1 and devices[0] == batch_devices()[0]:
        devices = (None,)  # JAX's first default device: the arrays go where JAX puts them, uncommitted
    chunk = chunk_size if fixed_chunk else power_of_two_chunk(-(-B // len(devices)), chunk_size)
    if starts is None:
        out = _chunked(_free_vmapped, spec, free_options(opts), arrays, np.arange(B), chunk, devices)
    else:
        out = _warm_rounds(spec, opts, arrays, starts, chunk, devices)
    active = np.zeros(B, bool)
    if opts.energy == "strict":
        finite = np.all(np.isfinite(out["params"]), axis=1)
        redo = np.flatnonzero(finite & np.any(out["energy"] > 1.0, axis=1))
        if redo.size:
            strict = _chunked(_strict_vmapped, spec, opts, arrays + (out["params"],), redo,
                              power_of_two_chunk(-(-redo.size // len(devices)), chunk), devices)
            for k in out:
                out[k][redo] = strict[k]
            active[redo] = True
    C = y.shape[-1]
    return BatchFitResult(
        spec=spec, channels=channels, params=out["params"], result=out["result"].astype(np.int64),
        iterations=out["iterations"], loss=out["loss"], rmse=out["rmse"], rel_rmse=out["rel_rmse"],
        max_albedo=out["max_albedo"], stderr=out["stderr"], natural=out["natural"],
        natural_names=natural_names(spec, C), condition_number=out["condition_number"],
        wall_time=time.perf_counter() - t0, energy=opts.energy, loss_name=opts.loss, constraint_active=active,
    )
