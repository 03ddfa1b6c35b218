"""Fill the persistent cache with the fit programs a command will need, before it needs them.

A fit program is keyed by its spec, its options and its sample bucket (``_programs.bucket``), not
by the data: running each program once on synthetic samples of the right size stores it (the
exported module and XLA's compiled executable) for every later process. ``fitkit cache warm``
calls :func:`warm_cache`.
"""

from __future__ import annotations

import time

import numpy as np

from .._cachedir import cache_folder
from .._spec import parse_spec
from ._fit import FREE, STRICT, closed_form, dense_energy, free_options, run_program
from ._losses import LOSS_METHODS
from ._options import FitOptions
from ._programs import bucket

#: Samples of the default warm-up: the size of a Cornell file (718 records, bucket 768), which also
#: covers the four fifths the reference trend of ``select_model`` is fitted to.
DEFAULT_WARM_SAMPLES = 718
MAX_WARM_SAMPLES = 1 << 20


def _synthetic(n: int, channels: int) -> tuple:
    """(wi, wo, values, weights): a Lambert + Blinn–Phong material on random upper-hemisphere directions."""
    rng = np.random.default_rng(0)

    def hemisphere(k):
        v = rng.normal(size=(k, 3))
        v[:, 2] = np.abs(v[:, 2]) + 1e-3
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    wi, wo = hemisphere(n), hemisphere(n)
    h = wi + wo
    u = np.clip(h[:, 2] / np.linalg.norm(h, axis=1), 0.0, 1.0)
    base = 0.2 / np.pi + 3.0 * u**200
    values = base[:, None] * np.linspace(1.0, 0.6, channels)[None]
    return wi, wo, values, np.ones(n)


def warm_cache(specs, *, n_samples: int = DEFAULT_WARM_SAMPLES, n_channels: int = 3, losses=("l2",),
               energy: str = "strict", progress=None) -> list[dict]:
    """Compile and store the fit programs of ``specs`` × ``losses`` for ``n_samples`` × ``n_channels`` data.

    Needs the persistent cache (``fitkit.enable_compilation_cache``). Each spec and loss runs the free
    phase, the strict phase (``energy="strict"``) and the dense energy check (specs without a
    closed-form bound). Returns one dict per (spec, loss): ``spec``, ``loss``, ``seconds``; ``progress``,
    when given, is called with each as it completes.
    """
    if cache_folder() is None:
        raise RuntimeError("warm_cache: the persistent cache is off (call fitkit.enable_compilation_cache() first)")
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or not 1 <= n_samples <= MAX_WARM_SAMPLES:
        raise ValueError(f"warm_cache(n_samples={n_samples!r}) must be an integer in 1 … {MAX_WARM_SAMPLES}")
    if isinstance(n_channels, bool) or not isinstance(n_channels, int) or not 1 <= n_channels <= 64:
        raise ValueError(f"warm_cache(n_channels={n_channels!r}) must be an integer in 1 … 64")
    losses = (losses,) if isinstance(losses, str) else tuple(losses)
    for loss in losses:
        if loss not in LOSS_METHODS:
            raise ValueError(f"warm_cache(losses=...): {loss!r} is not one of {', '.join(LOSS_METHODS)}")
    specs = [parse_spec(s) for s in ([specs] if isinstance(specs, str) else specs)]
    arrays = _synthetic(bucket(n_samples), n_channels)
    done = []
    for spec in specs:
        for loss in losses:
            t0 = time.perf_counter()
            opts = FitOptions(loss=loss, energy=energy)
            out = run_program(FREE, spec, free_options(opts), arrays)
            if energy == "strict":
                run_program(STRICT, spec, opts, arrays, out["params"])
            if not closed_form(spec) and np.all(np.isfinite(out["params"])):
                dense_energy(spec, out["params"], n_channels)
            item = {"spec": str(spec), "loss": loss, "seconds": time.perf_counter() - t0}
            done.append(item)
            if progress is not None:
                progress(item)
    return done
