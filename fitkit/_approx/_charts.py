"""Charts of speed against accuracy for the cosⁿ substitutes (issue 4), matplotlib Agg.

Errors are the max error relative to the peak at equal energy
(``fitkit._approx._metrics``), every form scaled to the target's normal albedo; the
seed forms and PolyLobes are the energy-exact minimax fits of
:func:`fitkit.approximate`, Schlick and Lyon use their own closed-form normalization.
Blinn–Phong itself (powf) is exact and drawn at the bottom of the axis.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from .._atomic import atomic_path
from .._lobes import Lyon, Schlick
from ._cost import LABELS, POLY_DEGREES, load_costs
from ._metrics import lobe_metrics
from ._minimax import approximate

_EXACT_FLOOR = 1e-4


def form_error(form: str, n: float, tables: dict | None = None) -> float:
    """Max error relative to the peak of ``form`` standing in for normalized (N·H)ⁿ."""
    if form == "blinn_powf":
        return 0.0
    if form == "schlick":
        return lobe_metrics(("blinn", n), Schlick(n)).max_error
    if form == "lyon":
        return lobe_metrics(("blinn", n), Lyon(n)).max_error
    if form == "seed_quadratic":
        return approximate(("blinn", n), form="cosquad").metrics.max_error
    if form == "seed_cubic":
        return approximate(("blinn", n), form="coscubic").metrics.max_error
    if form == "seed_cubic_lstsq":
        return approximate(("blinn", n), form="coscubic", method="lstsq").metrics.max_error
    if form.startswith("poly"):
        k = int(form[4:])
        if tables and k in tables:
            t = tables[k]
            hit = np.isclose(t.exponents, n, rtol=1e-9)
            if hit.any():
                return float(t.max_error[np.argmax(hit)])
        return approximate(("blinn", n), k).metrics.max_error
    raise ValueError(f"form_error(form={form!r}) must be one of {sorted(LABELS) + ['seed_cubic_lstsq']}")


def _pareto(points):
    """Indices on the lower-left front (minimise cost and error)."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], np.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def _figure():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path):
    path = pathlib.Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")


def chart_speed_accuracy(path, *, exponents=(10, 100, 1000), costs=None, cost_key: str = "callgrind",
                         degrees=POLY_DEGREES, errors: dict | None = None) -> pathlib.Path:
    """Cost (x) against max error relative to peak (y), one point per form, Pareto front marked.

    Parameters
    ----------
    path : path-like
        Output image (PNG), written atomically.
    exponents : sequence of float
        One panel per exponent n.
    costs : dict or path-like, optional
        form → cost, or a ``lobe_cost.json``; default ``docs/tables/lobe_cost.json``
        of the source tree, else the arithmetic count by formula.
    cost_key : {"callgrind", "sass", "flops"}
    degrees : sequence of int
        PolyLobe degrees to show.
    errors : dict, optional
        Precomputed {(form, n): error} (as :func:`form_error` returns).
    """
    fig = speed_accuracy_figure(exponents=exponents, costs=costs, cost_key=cost_key, degrees=degrees, errors=errors)
    _save(fig, path)
    _figure().close(fig)
    return pathlib.Path(path)


def speed_accuracy_figure(*, exponents=(10, 100, 1000), costs=None, cost_key: str = "callgrind",
                          degrees=POLY_DEGREES, errors: dict | None = None):
    """The figure of :func:`chart_speed_accuracy` (laid out, not saved; the caller closes it)."""
    if isinstance(costs, dict):
        cost, xlabel = costs, f"cost ({cost_key})"
    else:
        cost, xlabel = load_costs(costs, cost_key)
    forms = ["blinn_powf", "schlick", "lyon", "seed_quadratic", "seed_cubic"] + [f"poly{k}" for k in degrees]
    forms = [f for f in forms if f in cost]
    plt = _figure()
    from matplotlib import ticker

    fig, axes = plt.subplots(1, len(exponents), figsize=(5.2 * len(exponents), 4.6), sharey=True, squeeze=False)
    for ax, n in zip(axes[0], exponents):
        pts = []
        for f in forms:
            e = errors[(f, n)] if errors and (f, n) in errors else form_error(f, n)
            pts.append((float(cost[f]), max(e, _EXACT_FLOOR)))
        front = _pareto(pts)
        fx = [pts[i][0] for i in front]
        fy = [pts[i][1] for i in front]
        ax.step(fx, fy, where="post", color="0.6", lw=1.5, zorder=1)
        placed = []  # (log x, log y) of the labels already drawn: a label near one moves down a line
        for i, (f, (x, y)) in enumerate(zip(forms, pts)):
            on = i in front
            ax.scatter([x], [y], s=60 if on else 30, zorder=3, edgecolor="k" if on else "none",
                       color="C3" if f.startswith("poly") else "C0")
            here = (math.log10(x), math.log10(y))
            # a label within ~a label's width (0.35 decades) and a line (0.15 decades) of one drawn moves down
            crowd = sum(abs(here[0] - p[0]) < 0.35 and abs(here[1] - p[1]) < 0.15 for p in placed)
            placed.append(here)
            if f == "blinn_powf":  # the costliest form: its label to the left, inside the panel
                ax.annotate(f"{LABELS[f]} (exact; drawn at {_EXACT_FLOOR:g})", (x, y), fontsize=7, ha="right",
                            xytext=(-6, 6), textcoords="offset points")
            else:
                ax.annotate(LABELS[f], (x, y), fontsize=7, xytext=(4, 3 - 9 * crowd), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(ticker.NullFormatter())
        ax.set_title(f"n = {n:g}")
        ax.set_xlabel(xlabel, fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("max error relative to peak (equal energy)")
    from matplotlib.lines import Line2D

    axes[0][0].legend(handles=[
        Line2D([], [], color="0.6", lw=1.5, label="Pareto front"),
        Line2D([], [], color="C3", marker="o", ls="none", label="fitkit PolyLobe (degree K)"),
        Line2D([], [], color="C0", marker="o", ls="none", label="closed-form substitutes"),
        Line2D([], [], color="C0", marker="o", mec="k", ls="none", label="on the front (black edge)")],
        fontsize=7, loc="upper right")
    fig.suptitle("cosⁿ substitutes: cost against accuracy (fitkit.chart_speed_accuracy)", fontsize=10)
    fig.tight_layout()
    return fig


def chart_error_vs_exponent(path, *, exponents=None, degrees=POLY_DEGREES, tables: dict | None = None,
                            seed: bool = True, errors: dict | None = None, points: int = 16) -> pathlib.Path:
    """Max error relative to peak against n for every form: where each one breaks down.

    Parameters
    ----------
    path : path-like
        Output image (PNG), written atomically.
    exponents : array_like, optional
        Default ``np.geomspace(1, 1000, points)``.
    degrees : sequence of int
        PolyLobe degrees.
    tables : dict[int, Table], optional
        Reuse table rows (exact exponents) instead of refitting.
    seed : bool
        Include the seed's full-hemisphere forms (minimax and least-squares cubic).
    errors : dict, optional
        Precomputed {(form, n): error}.
    """
    ex = np.geomspace(1, 1000, int(points)) if exponents is None else np.asarray(exponents, float)
    forms = [f"poly{k}" for k in degrees] + ["schlick", "lyon"]
    if seed:
        forms += ["seed_quadratic", "seed_cubic", "seed_cubic_lstsq"]
    labels = dict(LABELS, seed_cubic_lstsq="seed cos-cubic (least squares)")
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    for i, f in enumerate(forms):
        ys = [errors[(f, n)] if errors and (f, n) in errors else form_error(f, float(n), tables) for n in ex]
        ys = np.maximum(ys, 1e-6)
        style = "-" if f.startswith("poly") else "--"
        ax.plot(ex, ys, style, marker="o", ms=3, label=labels[f], color=f"C{i % 10}")
    for bound, k in ((0.06, 2), (0.02, 3), (0.009, 4), (0.003, 5)):
        if k in degrees:
            ax.axhline(bound, color="0.75", lw=0.8, ls=":")
            ax.annotate(f"issue bound deg {k}", (ex[0], bound), fontsize=6, color="0.5", xytext=(0, 2),
                        textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("Blinn–Phong exponent n")
    ax.set_ylabel("max error relative to peak (equal energy)")
    ax.set_title("Error against exponent (fitkit.chart_error_vs_exponent)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return pathlib.Path(path)
