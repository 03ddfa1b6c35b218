"""Model selection: the cheapest model whose error, as a scene shows it, is under a tolerance.

:func:`select_model` fits a ladder of candidate specs (cheapest to richest), measures each
candidate's

- **cost**: instructions per evaluation of its exported C function
  (:func:`fitkit.export.instruction_count`, gcc -O2 + callgrind), or — when gcc or
  valgrind is absent — the arithmetic-operation estimate of :func:`estimate_cost`; the
  ``cost_source`` of the :class:`Selection` says which;
- **scene error**: CIEDE2000 (mean and 95th percentile) and SSIM between a render of the
  fitted model and the data-derived reference render (:func:`fitkit.render_sphere`,
  :func:`fitkit.render_sphere_from_samples`) under the scene's lights/environment, view
  range and exposure, over the pixels the data cover (:func:`fitkit.image_difference`);
- **information criteria**: AIC and BIC of the least-squares fit (Akaike 1974;
  Schwarz 1978), with n = samples × channels and k = the spec's parameter count,

and picks the cheapest candidate whose error is at most the tolerance. The information
criteria are reported, not used, so that the perceptual choice can be checked against a
purely statistical one (``Selection.aic_choice`` / ``bic_choice``).

References
----------
Akaike, H. (1974), A new look at the statistical model identification, IEEE TAC 19(6).
Schwarz, G. (1978), Estimating the dimension of a model, Ann. Statist. 6(2).
Burnham, K. & Anderson, D. (2002), Model Selection and Multimodel Inference, §2.2 (AIC from
the residual sum of squares).
Sharma, G., Wu, W. & Dalal, E. (2005), The CIEDE2000 color-difference formula.
Nethercote, N. & Seward, J. (2007), Valgrind: a framework for heavyweight dynamic binary
instrumentation, PLDI.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from .._fit import FitOptions, fit
from .._fit._options import fit_options
from .._model import Model
from .._model_file import save_model
from .._samples import Samples
from .._spec import ModelSpec, parse_spec
from .._validate import validate_method
from .cost import have_callgrind, spec_cost
from .imagemetrics import image_difference
from .reference import DEFAULT_SELECT_LOSSES, DEFAULT_TREND, loss_names, reference_trend, trend_loss
from .render import render_sphere, render_sphere_from_samples
from .scene import load_scene
from .tabulate import tabulate_samples

__all__ = ["DEFAULT_LADDER", "DEFAULT_TOLERANCE", "METRICS", "Selection", "information_criteria", "select_model"]

#: Candidate specs, cheapest to richest (docs/select.md): a diffuse lobe; one specular lobe
#: of increasing flexibility (a one-parameter Schlick lobe, polynomial lobes of degree 2–4);
#: a Fresnel factor; two specular lobes; a microfacet lobe with Fresnel; a clear coat (the
#: microfacet lobe with Fresnel) over a polynomial base lobe — the layered car-paint model
#: (coat over metallic flakes: Cornell cayman, docs/select.md).
DEFAULT_LADDER = (
    "lambert",
    "lambert+schlick",
    "lambert+poly2",
    "lambert+poly3",
    "lambert+poly4",
    "lambert+poly4:fresnel",
    "lambert+poly4+poly2",
    "lambert+ggx:fresnel",
    "lambert+ggx:fresnel+poly2",
)

#: Default tolerance on the default metric (mean CIEDE2000 over the covered pixels): 2.0,
#: the upper end of the just-noticeable difference (ΔE2000 ≈ 1–2; Sharma et al. 2005).
DEFAULT_TOLERANCE = 2.0


def _err_delta_e_mean(m):
    return float(m["delta_e_mean"])


def _err_delta_e_p95(m):
    return float(m["delta_e_p95"])


def _err_delta_e_max(m):
    return float(m["delta_e_max"])


def _err_dssim(m):
    return 1.0 - float(m["ssim"])


#: Scene-error metrics by name: the error compared with the tolerance (lower is better).
#: ``"dssim"`` is 1 − SSIM.
METRICS = {
    "delta_e_mean": _err_delta_e_mean,
    "delta_e_p95": _err_delta_e_p95,
    "delta_e_max": _err_delta_e_max,
    "dssim": _err_dssim,
}


def _metric_function(metric: str):
    validate_method(metric, METRICS, "select_model", "metric")
    return METRICS[metric]


# -- information criteria -------------------------------------------------------------------


def information_criteria(model, samples: Samples, n_params: int) -> tuple[float, float, float]:
    """(rss, AIC, BIC) of a least-squares fit with Gaussian residuals.

    RSS = Σ w (f − y)² over samples × channels (weights normalised to mean 1), n the number
    of (sample, channel) values with non-zero weight, k = ``n_params``:
    AIC = n ln(RSS/n) + 2k (Akaike 1974; Burnham & Anderson 2002, eq. 2.13),
    BIC = n ln(RSS/n) + k ln n (Schwarz 1978). Lower is better; only differences between
    candidates fitted to the same data mean anything.
    """
    f = np.asarray(model(samples.wi, samples.wo), float)
    y = np.asarray(samples.values, float)
    w = np.ones(y.shape[0]) if samples.weights is None else np.asarray(samples.weights, float)
    live = w > 0
    w = w / max(float(np.mean(w[live])), 1e-300) if live.any() else w
    rss = float(np.sum(w[:, None] * (f - y) ** 2))
    n = int(np.count_nonzero(live)) * y.shape[1]
    k = int(n_params)
    if n == 0:
        return rss, math.nan, math.nan
    ll = n * math.log(max(rss, 1e-300) / n)
    return rss, ll + 2 * k, ll + k * math.log(n)


# -- selection ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Selection:
    """The outcome of :func:`select_model`.

    Attributes
    ----------
    chosen : str
        Canonical spec string of the chosen candidate.
    model : fitkit.Model
        Its fitted model (``fit_result`` is its :class:`fitkit.FitResult`).
    candidates : list of dict
        One per fitted ladder entry (every entry with ``stop_early=False``), in ladder order:
        ``spec``, ``cost``, ``error`` (the chosen metric), ``ssim``, ``delta_e_mean``, ``delta_e_p95``, ``delta_e_max``, ``aic``,
        ``bic``, ``rss``, ``n_params``, ``rel_rmse``, ``converged``, ``result``,
        ``max_albedo`` (max over channels), ``under_tolerance``, ``loss`` (of the kept fit),
        ``chosen``, ``fit_time`` (all its fits).
    tolerance : float
    metric : str
    scene : str
        The scene's name.
    cost_source : str
        ``"callgrind"`` (instruction counts) or ``"estimate"`` (:func:`estimate_cost`).
    met_tolerance : bool
        False when no candidate was under the tolerance (then ``chosen`` is the one with
        the lowest error).
    n_covered : int
        Pixels the scene error is computed over.
    aic_choice, bic_choice : str
        The candidates with the lowest AIC and BIC, for comparison.
    trend : str or None
        The spec of the reference's trend (None: interpolation alone, also when the trend
        lost the held-out check of :func:`reference_trend`).
    reference_check : dict
        Held-out relative RMS error of the reference with and without the trend (per loss).
    trend_loss : str or None
        The loss the kept trend was fitted with.
    complete : bool
        Every ladder entry was fitted (False when the selection stopped at the first candidate
        within the tolerance).
    """

    chosen: str
    model: Any
    fit_result: Any
    candidates: list
    tolerance: float
    metric: str
    scene: str
    cost_source: str
    met_tolerance: bool
    n_covered: int
    aic_choice: str
    bic_choice: str
    size: int
    wall_time: float
    trend: str | None = None
    reference_check: dict = dataclasses.field(default_factory=dict)
    trend_loss: str | None = None
    complete: bool = True

    def to_dict(self) -> dict:
        """A JSON-ready dict: ``chosen``, ``candidates`` and the settings (no model)."""
        return {
            "chosen": self.chosen,
            "candidates": [dict(c) for c in self.candidates],
            "tolerance": self.tolerance,
            "metric": self.metric,
            "scene": self.scene,
            "cost_source": self.cost_source,
            "met_tolerance": self.met_tolerance,
            "n_covered": self.n_covered,
            "aic_choice": self.aic_choice,
            "bic_choice": self.bic_choice,
            "size": self.size,
            "wall_time": self.wall_time,
            "trend": self.trend,
            "reference_check": dict(self.reference_check),
            "trend_loss": self.trend_loss,
            "complete": self.complete,
        }

    def table(self) -> str:
        """The candidates as a Markdown table (the ``*`` row is the chosen one)."""
        head = ("| spec | cost | loss | ΔE mean | ΔE p95 | SSIM | AIC | BIC | rel-RMSE | converged | chosen |\n"
                "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |")
        rows = [head]
        for c in self.candidates:
            rows.append(
                f"| {c['spec']} | {c['cost']} | {c['loss']} | {c['delta_e_mean']:.2f} | {c['delta_e_p95']:.2f} | "
                f"{c['ssim']:.3f} | {c['aic']:.0f} | {c['bic']:.0f} | {c['rel_rmse']:.3f} | "
                f"{'yes' if c['converged'] else 'no'} | {'*' if c['chosen'] else ''} |")
        return "\n".join(rows)


def _check_tolerance(tolerance):
    try:
        t = float(tolerance)
    except (TypeError, ValueError):
        raise TypeError(f"select_model(tolerance={tolerance!r}) must be a number") from None
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"select_model(tolerance={tolerance!r}) must be a finite number ≥ 0")
    return t


def select_model(samples: Samples, *, scene="studio", tolerance: float = DEFAULT_TOLERANCE,
                 metric: str = "delta_e_mean", ladder=None, size: int = 64, output=None,
                 cost: str = "auto", trend=DEFAULT_TREND, loss=DEFAULT_SELECT_LOSSES, stop_early: bool = True,
                 progress=None, options: FitOptions | None = None, **keywords) -> Selection:
    """Fit a ladder of specs and pick the cheapest whose scene error is within ``tolerance``.

    Parameters
    ----------
    samples : fitkit.Samples
        The measured (or synthetic) material; spectral channels are rendered in linear sRGB.
    scene : str, path or Scene
        Preset name, JSON scene file or :class:`fitkit.Scene` (:func:`fitkit.load_scene`).
    tolerance : float
        Largest acceptable error in ``metric`` units (default 2.0 ΔE2000, docs/select.md).
    metric : str
        A key of :data:`METRICS`: ``"delta_e_mean"`` (default), ``"delta_e_p95"``,
        ``"delta_e_max"`` or ``"dssim"`` (1 − SSIM).
    ladder : sequence of str, optional
        Candidate specs; default :data:`DEFAULT_LADDER`. Duplicates (same canonical spec)
        are an error.
    size : int
        Render width/height in pixels (64: about 2 400 sphere pixels).
    output : path, optional
        Write the chosen model there (:func:`fitkit.save_model`, atomic).
    cost : {"auto", "callgrind", "estimate"}
        ``"auto"``: callgrind when gcc and valgrind are on PATH, else the estimate.
    trend : str, fitkit.Model or None
        The reference is trend + interpolated residual (:func:`fitkit.tabulate_samples`):
        a spec string is fitted to the samples and kept only when it predicts held-out
        samples better than interpolation alone (:func:`reference_trend`); a Model is used
        as given; None interpolates the samples alone. Default :data:`DEFAULT_TREND`
        (Cornell files, every 5th record held out, cosine loss: relative RMS error 0.09–3.08
        with the trend vs 0.65–3.41 without; the trend won on all five, docs/select.md).
    loss : str or sequence of str
        Each candidate is fitted with each loss and the fit with the lowest scene error is
        kept (its ``loss`` is recorded); the trend is fitted with each too and the best on
        the held-out check kept. Default :data:`DEFAULT_SELECT_LOSSES` (cosine, cbrt).
    options : fitkit.FitOptions, optional; **keywords
        The fits' other options, as for :func:`fitkit.fit` (``solver``, ``restarts``, …; the loss is
        ``loss`` above); ``throw`` is forced to False: a candidate whose fit fails is kept with
        ``converged=False``.

    Returns
    -------
    Selection

    Notes
    -----
    The reference table (:func:`fitkit.tabulate_samples`) and reference render are built
    once; each candidate is fitted and rendered once per loss. Ties in cost keep ladder order.
    A candidate whose render is not finite gets error = inf. ``candidates`` are listed in ladder order.
    """
    t0 = time.perf_counter()
    if not isinstance(samples, Samples):
        raise TypeError(f"select_model(samples=...) must be a fitkit.Samples, got {type(samples).__name__}")
    tolerance = _check_tolerance(tolerance)
    error_of = _metric_function(metric)
    validate_method(cost, ("auto", "callgrind", "estimate"), "select_model", "cost")
    if not isinstance(size, int) or size < 8:
        raise ValueError(f"select_model(size={size!r}) must be an integer ≥ 8")
    if "throw" in keywords:
        raise TypeError("select_model: 'throw' is not a fit option here (failed candidates are kept and flagged)")
    opts = fit_options("select_model", options, keywords)
    ladder = DEFAULT_LADDER if ladder is None else ladder
    if isinstance(ladder, str) or len(ladder) == 0:
        raise ValueError(f"select_model(ladder={ladder!r}) must be a non-empty sequence of spec strings")
    specs = [parse_spec(s) for s in ladder]
    names = [str(s) for s in specs]
    if len(set(names)) != len(names):
        raise ValueError(f"select_model(ladder=...): duplicate specs in {names}")
    use_callgrind = {"auto": have_callgrind(), "callgrind": True, "estimate": False}[cost]
    if cost == "callgrind" and not have_callgrind():
        raise RuntimeError("select_model(cost='callgrind'): gcc or valgrind not found on PATH")

    losses = loss_names(loss)
    sc = load_scene(scene)
    trend_model, trend_name, reference_check = None, None, {}
    if isinstance(trend, (str, ModelSpec)):
        trend_model, trend_name, reference_check = reference_trend(samples, trend, loss=losses, options=opts)
    elif trend is not None:
        if not isinstance(trend, Model):
            raise TypeError(f"select_model(trend=...) must be a spec string or a fitkit.Model, "
                            f"got {type(trend).__name__}")
        trend_model, trend_name = trend, "model"
    table = tabulate_samples(samples, trend=trend_model)
    ref = render_sphere_from_samples(samples, sc, size=size, table=table)
    n_covered = int(np.count_nonzero(ref.covered))
    if n_covered == 0:
        raise ValueError(f"select_model: the data cover no pixel of scene {sc.name!r} (view range "
                         f"{sc.min_angle}–{sc.max_angle}°); pick a scene the measurement covers")

    if progress is not None:
        progress({"stage": "reference", "elapsed": time.perf_counter() - t0})

    def scene_error(r):
        img = render_sphere(r.model, sc, size=size)
        if np.all(np.isfinite(img)):
            m = image_difference(img, ref.image, ref.covered, sc.exposure)
            return error_of(m), m
        return math.inf, {"ssim": math.nan, "delta_e_mean": math.inf, "delta_e_p95": math.inf,
                          "delta_e_max": math.inf}

    costs = [spec_cost(spec, source="callgrind" if use_callgrind else "estimate") for spec in specs]
    fitting_order = sorted(range(len(specs)), key=lambda i: (costs[i], i))
    fitted = {}
    for step, i in enumerate(fitting_order, start=1):
        spec, name = specs[i], names[i]
        t1 = time.perf_counter()
        best = None
        for name_loss in losses:
            r = fit(spec, samples, options=opts, throw=False, **({} if name_loss is None else {"loss": name_loss}))
            err, m = scene_error(r)
            if best is None or err < best[0]:
                best = (err, m, r, name_loss)
        err, m, r, kept_loss = best
        k = spec.n_params(samples.n_channels)
        rss, aic, bic = information_criteria(r.model, samples, k)
        fitted[i] = (r, {
            "spec": name,
            "cost": costs[i],
            "error": float(err),
            "ssim": float(m["ssim"]),
            "delta_e_mean": float(m["delta_e_mean"]),
            "delta_e_p95": float(m["delta_e_p95"]),
            "delta_e_max": float(m["delta_e_max"]),
            "aic": float(aic),
            "bic": float(bic),
            "rss": rss,
            "n_params": int(k),
            "rel_rmse": float(r.rel_rmse),
            "converged": bool(r.converged),
            "result": r.result_name,
            "max_albedo": float(np.max(np.asarray(r.max_albedo))),
            "under_tolerance": bool(err <= tolerance),
            "loss": kept_loss if kept_loss is not None else r.loss_name,
            "chosen": False,
            "fit_time": time.perf_counter() - t1,
        })
        if progress is not None:
            progress({"stage": "candidate", "spec": name, "error": float(err), "under_tolerance": bool(err <= tolerance), "index": step,
                      "total": len(specs), "elapsed": time.perf_counter() - t0})
        if err <= tolerance and stop_early:
            break  # every cheaper candidate was fitted and missed the tolerance: this is the rule's choice

    kept = sorted(fitted)
    results = [fitted[i][0] for i in kept]
    candidates = [fitted[i][1] for i in kept]
    names = [names[i] for i in kept]
    order = sorted(range(len(candidates)), key=lambda i: (candidates[i]["cost"], i))
    under = [i for i in order if candidates[i]["under_tolerance"]]
    met = bool(under)
    if met:
        best = under[0]
    else:
        best = min(order, key=lambda i: (candidates[i]["error"], candidates[i]["cost"], i))
    candidates[best]["chosen"] = True

    def _argmin(key):
        vals = [c[key] if math.isfinite(c[key]) else math.inf for c in candidates]
        return candidates[int(np.argmin(vals))]["spec"]

    sel = Selection(
        chosen=names[best], model=results[best].model, fit_result=results[best], candidates=candidates,
        tolerance=tolerance, metric=metric, scene=sc.name,
        cost_source="callgrind" if use_callgrind else "estimate", met_tolerance=met, n_covered=n_covered,
        aic_choice=_argmin("aic"), bic_choice=_argmin("bic"), size=size, wall_time=time.perf_counter() - t0,
        trend=trend_name, reference_check=reference_check,
        trend_loss=trend_loss(reference_check) if trend_name is not None else None,
        complete=len(candidates) == len(specs),
    )
    if output is not None:
        save_model(results[best], output)
    return sel
