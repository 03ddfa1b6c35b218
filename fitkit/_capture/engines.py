"""Where a capture's tiles are fitted: in this process, or as tasks of a Ray cluster.

An engine takes the tile jobs still to do and a ``deliver(job, part)`` callback; it runs
:func:`fit_tile` for each job and delivers each result once, in this (the driver's) process, which alone
writes the tile files (atomically). ``ENGINES`` maps the names to the engines and :func:`run_engine`
dispatches a name or ``"ray:ADDRESS"``.

**Ray** (``fitkit[ray]``; https://docs.ray.io): each job is a Ray task (``max_retries``: a task whose worker
process dies is run again by Ray, on another worker when there is one), at most twice the cluster's
CPUs in flight; its result travels back through Ray's object store. Nothing is written by a worker, so
a lost worker loses nothing and no tile is written twice. Workers read the staged images from the
output folder, which must therefore be on a file system every node sees (one machine, or a shared
mount). ``ray`` alone starts a local cluster for the run (``ray.init()``) and stops it after;
``ray:ADDRESS`` connects to a running one (``ray.init(address=ADDRESS)``, e.g. ``ray:auto``) and leaves it.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import warnings

import jax
import numpy as np

from .._cachedir import cache_folder, enable_compilation_cache
from .._fit._batch import fit_arrays
from .._fit._options import FitOptions
from .._params import natural_names
from .._spec import parse_spec
from ..io._capture import Capture
from .stage import stage_capture, tile_arrays

#: how often Ray runs a tile again whose worker died
RAY_RETRIES = 3


@dataclasses.dataclass(frozen=True)
class TileJob:
    """Everything a tile's fit needs, picklable (a Ray task's argument)."""

    capture: Capture
    stage: str  # the stage folder
    spec: str
    options: FitOptions
    box: tuple  # (y0, y1, x0, x1)
    chunk_size: int
    x64: bool
    cache: str | None  # the persistent compilation cache folder of the driver, or None
    path: str  # the tile file the driver writes


def empty_part(n, P, Pn, C, masked: int):
    return {"params": np.full((n, P), np.nan), "natural": np.full((n, Pn), np.nan), "stderr": np.full((n, Pn), np.nan),
            "result": np.full(n, masked, np.int64), "rel_rmse": np.full(n, np.nan), "rmse": np.full(n, np.nan),
            "condition_number": np.full(n, np.nan),
            "max_albedo": np.full((n, C), np.nan), "iterations": np.zeros(n, np.int64)}


def starts_for(coarse, cy, cx, ys, xs):
    """(T, 4, P) starts: the solutions of the four coarse texels around each texel (ys, xs)."""
    def around(c, v):
        i = np.clip(np.searchsorted(c, v, side="right") - 1, 0, len(c) - 1)
        return i, np.minimum(i + 1, len(c) - 1)

    y0, y1 = around(cy, ys)
    x0, x1 = around(cx, xs)
    return np.stack([coarse[y0, x0], coarse[y0, x1], coarse[y1, x0], coarse[y1, x1]], axis=1)


def fill_part(part, where, r):
    for k in ("params", "natural", "stderr", "result", "rel_rmse", "rmse", "condition_number", "max_albedo",
              "iterations"):
        part[k][where] = getattr(r, k)


def fit_tile(job: TileJob, coarse=None, masked: int = -1, stage=None) -> dict:
    """The fit of one tile: a dict of arrays over its texels (masked ones hold ``masked`` and NaN).

    ``stage``: the opened stage (the local engine opens it once for all its tiles); a Ray task opens it itself.
    """
    if job.x64 and not jax.config.jax_enable_x64:  # a Ray worker: the driver's precision
        jax.config.update("jax_enable_x64", True)
    if job.cache is not None and cache_folder() is None:
        enable_compilation_cache(job.cache)
    spec = parse_spec(job.spec)
    y0, y1, x0, x1 = job.box
    C = len(job.capture.channels)
    P = spec.n_shape + len(spec.terms) * C
    part = empty_part((y1 - y0) * (x1 - x0), P, len(natural_names(spec, C)), C, masked)
    if stage is None:
        stage = stage_capture(job.capture, job.stage, create=False)  # opened, never written, by a tile's worker
    index, wi, wo, v, w = tile_arrays(stage, job.capture, y0, y1, x0, x1)
    if index.size:
        starts = None
        if coarse is not None:
            grid, cy, cx = coarse
            starts = starts_for(grid, cy, cx, y0 + index // (x1 - x0), x0 + index % (x1 - x0))
        r = fit_arrays(spec, job.options, (wi, wo, v, w), job.capture.channels, job.chunk_size, starts,
                       fixed_chunk=True)
        fill_part(part, index, r)
    return part


def run_local(jobs, coarse, deliver, address=None):
    stage = stage_capture(jobs[0].capture, jobs[0].stage, create=False) if jobs else None
    for job in jobs:
        deliver(job, fit_tile(job, coarse, stage=stage))


def run_ray(jobs, coarse, deliver, address=None):
    try:
        import ray
    except ImportError:
        raise ImportError("engine 'ray' needs Ray: pip install 'fitkit[ray]'") from None
    started = not ray.is_initialized()
    if started:
        start_ray(address)
    try:
        task = ray.remote(max_retries=RAY_RETRIES, retry_exceptions=False)(_fit_tile_task)
        coarse_ref = ray.put(coarse)
        limit = max(2 * int(ray.cluster_resources().get("CPU", 1)), 1)
        pending = {}
        todo = list(jobs)
        while todo or pending:
            while todo and len(pending) < limit:
                job = todo.pop(0)
                pending[task.remote(job, coarse_ref)] = job
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                deliver(pending.pop(ref), ray.get(ref))
    finally:
        if started:
            ray.shutdown()


def start_ray(address=None, **options):
    """``ray.init`` for a run: a local cluster (``address`` None) or the one at ``address``.

    Ray starts its processes by fork and exec; JAX warns at every fork of a process that holds its threads
    (a fork that does not exec could deadlock in them), so that one warning is silenced here. So is Ray's notice
    that a new local cluster uses its default, token authentication (printed on stderr at every start, even
    under ``fitkit -q``); its warning that authentication is *disabled* is left to be seen, and so is the line
    its C++ core prints once per machine when it writes the user's token file (``~/.ray/auth_token``).
    """
    import ray

    notices = logging.getLogger(_RAY_AUTH_LOGGER)
    notices.addFilter(_quiet_auth_default)
    try:
        _init_ray(ray, address, options)
    finally:
        notices.removeFilter(_quiet_auth_default)


#: the logger of Ray's token-authentication notices (ray/_private/authentication/authentication_token_setup.py)
_RAY_AUTH_LOGGER = "ray._private.authentication.authentication_token_setup"


def _quiet_auth_default(record) -> bool:
    return not record.getMessage().startswith("Token authentication is enabled for this Ray cluster")


def _init_ray(ray, address, options):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
        if address is None:
            ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **options)
        else:
            ray.init(address=address, log_to_driver=False, configure_logging=False, **options)


def _fit_tile_task(job, coarse):
    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    return fit_tile(job, coarse)


#: engine name → engine(jobs, coarse, deliver, address)
ENGINES = {"local": run_local, "ray": run_ray}


def parse_engine(text: str, owner: str = "fit_capture"):
    """(name, address or None) of ``"local"``, ``"ray"`` or ``"ray:ADDRESS"``; a ValueError names the argument."""
    if not isinstance(text, str):
        raise ValueError(f"{owner}(engine={text!r}) must be one of {', '.join(ENGINES)} or 'ray:ADDRESS'")
    name, _, address = text.partition(":")
    if name not in ENGINES or (address and name != "ray") or (_ and not address):
        raise ValueError(f"{owner}(engine={text!r}) must be one of {', '.join(ENGINES)} or 'ray:ADDRESS'")
    return name, address or None


def run_engine(engine: str, jobs, coarse, deliver):
    name, address = parse_engine(engine)
    ENGINES[name](jobs, coarse, deliver, address)
