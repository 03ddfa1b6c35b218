"""Fit time against fit error, per solver: the chart behind ``fitkit chart solvers``."""

from __future__ import annotations

import pathlib
import time

import numpy as np

from ._atomic import atomic_path
from ._fit import fit
from ._fit._solvers import SOLVER_METHODS


def solver_timings(samples, spec: str = "lambert+blinn", *, solvers=None, repeats: int = 3, **fit_options) -> list:
    """Fit ``spec`` with each solver; the warm (compiled) median time and the final error of each.

    The first fit of each solver compiles and is not timed; ``repeats`` further fits are. Returns a list of
    dicts: ``solver``, ``time`` (median seconds, warm), ``first_time`` (with compilation), ``rel_rmse``,
    ``loss``, ``converged``, ``result``.
    """
    rows = []
    for name in solvers or tuple(SOLVER_METHODS):
        t0 = time.perf_counter()
        first = fit(spec, samples, solver=name, throw=False, **fit_options)
        first_time = time.perf_counter() - t0
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = fit(spec, samples, solver=name, throw=False, **fit_options)
            times.append(time.perf_counter() - t0)
        rows.append({"solver": name, "time": float(np.median(times)), "first_time": first_time,
                     "rel_rmse": float(r.rel_rmse), "loss": float(r.loss), "converged": bool(r.converged),
                     "result": r.result_name, "iterations": int(first.iterations)})
    return rows


def chart_solvers(path, samples, spec: str = "lambert+blinn", *, solvers=None, repeats: int = 3) -> pathlib.Path:
    """Scatter of warm fit time (x, log) against cosine-weighted relative RMSE (y), one point per solver."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = solver_timings(samples, spec, solvers=solvers, repeats=repeats)
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for k, r in enumerate(rows):
        marker = "o" if r["converged"] else "x"
        ax.scatter(r["time"], r["rel_rmse"], marker=marker, s=50)
        ax.annotate(f"{r['solver']} ({r['iterations']} it)", (r["time"], r["rel_rmse"]),
                    textcoords="offset points", xytext=(6, 6 + 11 * k), fontsize=8,
                    arrowprops={"arrowstyle": "-", "lw": 0.5})
    errs = [r["rel_rmse"] for r in rows if np.isfinite(r["rel_rmse"])]
    if errs:  # solvers that agree would otherwise collapse onto an offset axis
        ax.set_ylim(0.8 * min(errs), 1.25 * max(errs) + 1e-12)
    ax.ticklabel_format(axis="y", useOffset=False)
    ax.set_xscale("log")
    ax.set_xlabel("warm fit time [s] (median of %d)" % repeats)
    ax.set_ylabel("cosine-weighted relative RMSE")
    ax.set_title(f"{spec}: {samples.n_samples} samples  (x = not converged)")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path = pathlib.Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
