"""The fit report: a static HTML page with PNG figures, EXR renders and the numbers.

Figures (described in ``docs/report.md``), in the spirit of Disney's BRDF Explorer
(Burley 2012): in-plane slices of data and model at several incidence angles (linear and
log), residual maps over (θh, θd) and over the outgoing hemisphere, directional albedo
against incidence with the energy limit 1, θh × θd images of model and data
(Rusinkiewicz 1998, φd = 90°), and spheres rendered from the model and from the data
(:func:`fitkit.render_sphere`, :func:`fitkit.render_sphere_from_samples`) under a point
light and under an environment, compared with SSIM and CIEDE2000
(:func:`fitkit.image_difference`); the figures are drawn by ``fitkit._scene.report_figures``, the page by
``fitkit._scene.report_page``, and this module stages the folder and writes the numbers.

Every file goes through :mod:`fitkit._atomic`; ``index.html`` is written last, so a
report folder with an ``index.html`` is complete. matplotlib is used through its
object-oriented API on the Agg canvas (no pyplot state).

References
----------
Burley, B. (2012). BRDF Explorer. Walt Disney Animation Studios (github.com/wdas/brdf).
Rusinkiewicz, S. (1998). A new change of variables for efficient BRDF representation. EGWR.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

from .._atomic import Staged, write_text
from .._door.paths import is_report_folder
from .._fit import FitResult
from .._lobes import AbstractLobe
from .colour import rgb_matrix_for, rgb_view
from .report_figures import (
    Context,
    albedo_figure,
    angles,
    display,
    halfdiff_figure,
    relative_rmse,
    render_figures,
    residuals_figure,
    slices_figure,
)
from .report_page import html_page
from .scene import load_scene
from .tabulate import tabulate_samples

__all__ = ["write_report"]


def write_report(model, samples, out_dir, *, scene="studio", title: str | None = None, fit_result=None,
                 size: int = 128, truth=None) -> pathlib.Path:
    """Write the HTML fit report of ``model`` against ``samples`` into ``out_dir`` (see :func:`stage_report`)."""
    with Staged() as stage:
        return stage_report(stage, model, samples, out_dir, scene=scene, title=title, fit_result=fit_result,
                            size=size, truth=truth)


def stage_report(stage, model, samples, out_dir, *, scene="studio", title: str | None = None, fit_result=None,
                 size: int = 128, truth=None) -> pathlib.Path:
    """The report of :func:`write_report` as part of a ``fitkit._atomic.Staged`` transaction (renamed into
    place when the transaction commits, with the other outputs of a command).

    Parameters
    ----------
    model : fitkit.Model, fitkit lobe or fitkit.FitResult
        A FitResult also provides the fit summary (``fit_result``).
    samples : fitkit.Samples
        The measured (or synthetic) data, with the model's channels (1, 3 or spectral).
    out_dir : path-like
        Created if absent (its parent must exist). Holds ``index.html``, PNG figures,
        EXR renders and ``report.json`` (all numbers of the page). Written as a whole: the files go to a
        temporary folder beside it, which then replaces ``out_dir``, so an error or Ctrl-C leaves the previous
        report (or nothing) in place. An existing ``out_dir`` that holds other files is refused.
    scene : str, path or Scene
        The environment scene of the second render (``"studio"`` by default); the first
        render is always the ``"point"`` preset.
    title : str, optional
    fit_result : fitkit.FitResult, optional
        Adds spec, loss, rel-RMSE, iterations and max albedo per channel.
    size : int
        Render size in pixels.
    truth : list of dict, optional
        For synthetic data with a known truth: rows ``{"quantity", "truth", "fit", "relative_error"}``
        (``data_synth.compare_to_truth``), shown beside the fit and stored in report.json.

    Returns
    -------
    pathlib.Path
        ``out_dir / "index.html"``.
    """
    if isinstance(model, FitResult):
        fit_result = model if fit_result is None else fit_result
        model = model.model
    if not isinstance(model, AbstractLobe) and not hasattr(model, "weights"):
        raise TypeError(f"write_report(model=...) must be a fitkit Model, lobe or FitResult, got {type(model).__name__}")
    m_channels = ("c0",) if isinstance(model, AbstractLobe) else tuple(model.channels)
    if len(m_channels) != samples.n_channels:
        raise ValueError(f"write_report: the model has {len(m_channels)} channels {m_channels[:4]}, the samples "
                         f"{samples.n_channels} {tuple(samples.channels)[:4]}; they must match")
    env_scene = load_scene(scene)
    target = pathlib.Path(out_dir)
    out = stage.folder(target, replaceable=is_report_folder)
    _write_into(out, model, samples, env_scene, title, fit_result, size, m_channels, truth)
    return target / "index.html"


def _write_into(out, model, samples, env_scene, title, fit_result, size, m_channels, truth=None):
    """Every file of the report into the (staged) folder ``out``; index.html last."""

    matrix = rgb_matrix_for(m_channels, owner="write_report")
    rgbm = rgb_view(model)
    wi, wo = np.asarray(samples.wi, float), np.asarray(samples.wo, float)
    raw_f = np.asarray(model(wi, wo), float)
    raw_f = raw_f[:, None] if raw_f.ndim == 1 else raw_f
    k = 1 if len(m_channels) == 1 else 3
    y = np.asarray(samples.values, float) if k == 1 else display(samples.values, matrix)
    f = raw_f if k == 1 else display(raw_f, matrix)
    ctx = Context(model, rgbm, samples, matrix, k, y, f, angles(wi, wo))

    levels = slices_figure(ctx, out)
    rel, rel_scale = residuals_figure(ctx, out)
    names, amax, amax_at = albedo_figure(ctx, out)
    table = tabulate_samples(samples)
    halfdiff = halfdiff_figure(ctx, table, out)
    scenes = [("point light", load_scene("point"))]
    if env_scene.name != "point":
        scenes.append(("environment" if env_scene.environment is not None else "scene", env_scene))
    renders = render_figures(ctx, table, scenes, size, out)

    rel_rmse = relative_rmse(samples, raw_f)
    numbers = {
        "title": title, "source": samples.provenance.source, "n_samples": int(samples.n_samples),
        "channels": list(m_channels), "rel_rmse": rel_rmse, "median_abs_relative_residual": float(np.median(np.abs(rel))),
        "max_albedo": {"channels": list(names), "value": amax.tolist(), "theta_i_deg": amax_at.tolist()},
        "renders": {tag: {"scene": sc.name, **m} for _, sc, tag, m in renders},
        # the colour scales of the figures and the data they show, for a check that each scale spans its data
        "scales": {"residuals": {"scale": rel_scale,
                                 "abs_max_data": float(np.nanmax(np.abs(rel))) if rel.size else 0.0},
                   "halfdiff": {"log10_range": halfdiff["log10_range"],
                                "p2_p98": np.percentile(halfdiff["values"], [2, 98]).tolist()
                                if halfdiff["values"].size else [0.0, 0.0],
                                "fraction_at_bottom": float(np.mean(halfdiff["values"] <= halfdiff["log10_range"][0]
                                                                    + 0.05 * np.diff(halfdiff["log10_range"])[0]))
                                if halfdiff["values"].size else 0.0}},
    }
    if fit_result is not None:
        numbers["fit"] = {
            "spec": str(fit_result.spec), "loss_name": fit_result.loss_name, "loss": float(fit_result.loss),
            "rmse": float(fit_result.rmse), "rel_rmse": float(fit_result.rel_rmse),
            "converged": bool(fit_result.converged), "result": fit_result.result_name,
            "iterations": int(fit_result.iterations), "max_albedo": np.asarray(fit_result.max_albedo).tolist(),
            "wall_time_s": float(fit_result.wall_time), "quality_warning": fit_result.quality_warning,
        }
    if truth:
        numbers["truth_vs_fit"] = truth
    write_text(out / "report.json", json.dumps(numbers, indent=2, allow_nan=True) + "\n")
    page = html_page(title=title or f"fitkit report: {pathlib.Path(samples.provenance.source).name}",
                     samples=samples, model=model, m_channels=m_channels, shown_as_srgb=matrix is not None and k == 3,
                     numbers=numbers, truth=truth, albedo=(names, amax, amax_at), renders=renders, levels=levels,
                     size=size)
    return write_text(out / "index.html", page)
