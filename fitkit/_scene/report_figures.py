"""The figures of the fit report (``fitkit._scene.report``), each a function of the report's context that writes
its PNG (and EXR) files into the staged folder and returns what the page and report.json show.

In-plane slices of data and model at several incidence angles (linear and log), residual maps over (θh, θd)
and over the outgoing hemisphere, directional albedo against incidence with the energy limit 1, θh × θd images
of model and data (Rusinkiewicz 1998, φd = 90°), and spheres rendered from the model and from the data under
each scene, compared with SSIM and CIEDE2000 (:func:`fitkit.image_difference`). matplotlib is used through its
object-oriented API on the Agg canvas (no pyplot state); every file goes through :mod:`fitkit._atomic`.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from .._albedo import albedo, max_albedo
from .._atomic import atomic_path
from .._geometry import half_diff_angles, half_diff_dirs, reduced_angles
from .._lobes import AbstractLobe
from ..export import write_exr_table
from .imagemetrics import delta_e_map, image_difference, to_srgb8
from .render import render_sphere, render_sphere_from_samples, sphere_alpha


def _fig(path, fig):
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=fig.dpi)
    return path


def _figure(w, h):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=80, layout="constrained")


def _png(path, rgba):
    from matplotlib.image import imsave

    with atomic_path(path, suffix=".png") as tmp:
        imsave(tmp, rgba, format="png")
    return path


def _exr(path, image, alpha):
    cols = {"R": image[..., 0].astype(np.float32), "G": image[..., 1].astype(np.float32),
            "B": image[..., 2].astype(np.float32), "A": np.asarray(alpha, np.float32)}
    return write_exr_table(path, cols, attributes={"fitkit.content": "linear sRGB radiance, orthographic unit sphere"})


def display(values, matrix):
    v = np.asarray(values, float)
    return v if matrix is None else v @ matrix


def angles(wi, wo):
    """(θi, θo, |Δφ|, θh, θd, φo − φi) of the samples (the isotropic and half/difference angles of _geometry)."""
    ti, to, pd = reduced_angles(wi, wo)
    th, td, _ = half_diff_angles(wi, wo)
    phi_rel = np.arctan2(wo[:, 1], wo[:, 0]) - np.arctan2(wi[:, 1], wi[:, 0])
    return ti, to, pd, th, td, phi_rel


def _line_colours(k):
    return ["black"] if k == 1 else ["tab:red", "tab:green", "tab:blue"]


def _pick_incidences(ti_deg):
    levels, counts = np.unique(np.round(ti_deg), return_counts=True)
    if len(levels) <= 16 and counts.min() >= 5:
        idx = np.unique(np.round(np.linspace(0, len(levels) - 1, min(4, len(levels)))).astype(int))
        return [(float(levels[i]), 0.6) for i in idx]
    qs = np.quantile(ti_deg, [0.15, 0.4, 0.65, 0.9])
    return [(float(np.round(q)), 4.0) for q in qs]


@dataclasses.dataclass
class Context:
    model: object
    rgb_model: object
    samples: object
    matrix: object
    k: int  # displayed channels: 1 or 3
    y: np.ndarray  # displayed sample values (N, k)
    f: np.ndarray  # displayed model values at the samples (N, k)
    ang: tuple


def slices_figure(ctx, out):
    ti, to, pd, *_ = ctx.ang
    ti_deg, to_deg, pd_deg = np.degrees(ti), np.degrees(to), np.degrees(pd)
    levels = _pick_incidences(ti_deg)
    fig = _figure(10, 2.3 * len(levels) + 0.4)
    axes = fig.subplots(len(levels), 2, squeeze=False)
    cols = _line_colours(ctx.k)
    s = np.radians(np.linspace(-89.0, 89.0, 357))
    for row, (level, tol) in enumerate(levels):
        sel = np.abs(ti_deg - level) <= tol
        t_i = float(np.mean(ti[sel])) if sel.any() else math.radians(level)
        off = 5.0
        inplane = sel & ((pd_deg <= off) | (pd_deg >= 180.0 - off))
        if inplane.sum() < 5:
            off = 12.0
            inplane = sel & ((pd_deg <= off) | (pd_deg >= 180.0 - off))
        signed = np.where(pd_deg[inplane] >= 90.0, to_deg[inplane], -to_deg[inplane])
        wi = np.broadcast_to([math.sin(t_i), 0.0, math.cos(t_i)], (len(s), 3))
        wo = np.stack([-np.sin(s), np.zeros_like(s), np.cos(s)], -1)
        fm = np.asarray(ctx.rgb_model(wi, wo))[:, : ctx.k] if ctx.k == 3 else np.asarray(ctx.rgb_model(wi, wo))[:, :1]
        for col, log in enumerate((False, True)):
            ax = axes[row, col]
            for c in range(ctx.k):
                # the curve: the model in the exact plane at the slice's mean θi; the crosses: the model at each
                # sample's own direction (off the plane and off θi by up to the slice's tolerances), the fair
                # comparison with the circles
                ax.plot(np.degrees(s), fm[:, c], color=cols[c], lw=1.0, alpha=0.6)
                ax.plot(signed, ctx.y[inplane, c], "o", ms=3, mfc="none", color=cols[c])
                ax.plot(signed, ctx.f[inplane, c], "x", ms=3, color=cols[c])
            if log:
                shown = np.concatenate([fm.ravel(), ctx.y[inplane].ravel(), ctx.f[inplane].ravel()])
                pos = shown[shown > 0]
                ax.set_yscale("log")
                if pos.size:
                    ax.set_ylim(max(pos.min() * 0.5, pos.max() * 1e-5), pos.max() * 2.0)
            ax.axvline(math.degrees(t_i), color="0.7", lw=0.8, ls=":")
            ax.set_title(f"θi = {math.degrees(t_i):.1f}° (samples within ±{tol:g}° of θi and {off:g}° of the plane: "
                         f"{int(inplane.sum())})" + (" (log)" if log else ""), fontsize=8)
            ax.set_xlabel("signed θo (°): + toward the mirror direction", fontsize=8)
            ax.set_ylabel("BRDF (1/sr)", fontsize=8)
            ax.set_xlim(-90, 90)
            if row == 0 and col == 0:
                from matplotlib.lines import Line2D

                handles = [Line2D([], [], color="0.3", marker="o", mfc="none", ls="none", label="measured"),
                           Line2D([], [], color="0.3", marker="x", ls="none", label="model at the samples' directions"),
                           Line2D([], [], color="0.3", lw=1.0, alpha=0.6, label="model in the exact plane")]
                if ctx.k == 3:
                    handles += [Line2D([], [], color=cols[c], lw=3, label=name) for c, name in enumerate("rgb")]
                ax.legend(handles=handles, fontsize=7, loc="upper left")
    _fig(out / "slices.png", fig)
    return [f"{lv:.0f}°" for lv, _ in levels]


def _relative_residual(ctx):
    y, f = ctx.y.mean(-1), ctx.f.mean(-1)
    floor = 1e-3 * max(float(np.max(np.abs(y))), 1e-12)
    return (f - y) / np.maximum(np.abs(y), floor)


def residuals_figure(ctx, out):
    _, to, _, th, td, phi_rel = ctx.ang
    rel = _relative_residual(ctx)
    # the colour scale from the data: symmetric, at the 98th percentile of |residual| (a ±1 scale left a good
    # fit's ±0.04 residuals blank)
    finite = np.abs(rel[np.isfinite(rel)])
    vmax = float(max(np.percentile(finite, 98) if finite.size else 1.0, 1e-12))
    fig = _figure(13, 4.2)
    axes = fig.subplots(1, 3)
    sc = axes[0].scatter(np.degrees(th), np.degrees(td), c=rel, cmap="RdBu_r", vmin=-vmax, vmax=vmax, s=6)
    axes[0].set_xlabel("θh (°)")
    axes[0].set_ylabel("θd (°)")
    axes[0].set_title("relative residual (model − data)/data over (θh, θd)", fontsize=9)
    x, yy = np.degrees(to) * np.cos(phi_rel), np.degrees(to) * np.sin(phi_rel)
    axes[1].scatter(x, yy, c=rel, cmap="RdBu_r", vmin=-vmax, vmax=vmax, s=6)
    axes[1].set_aspect("equal")
    axes[1].set_xlim(-92, 92)
    axes[1].set_ylim(-92, 92)
    axes[1].set_xlabel("θo cos(φo − φi) (°)")
    axes[1].set_ylabel("θo sin(φo − φi) (°)")
    axes[1].set_title("over the outgoing hemisphere (mirror at left)", fontsize=9)
    fig.colorbar(sc, ax=axes[:2], shrink=0.8,
                 label=f"relative residual (model − data)/data, scale ±{vmax:.2g} (98th percentile of |residual|)")
    axes[2].hist(np.clip(rel, -2, 2), bins=60, color="0.4")
    axes[2].set_xlabel("relative residual (clipped to ±2)")
    axes[2].set_ylabel("samples")
    axes[2].set_title(f"median |rel| = {np.median(np.abs(rel)):.3g}", fontsize=9)
    _fig(out / "residuals.png", fig)
    return rel, vmax


def albedo_figure(ctx, out):
    theta = np.radians(np.linspace(0.0, 89.0, 46))
    a = np.asarray(albedo(ctx.model, theta))
    if a.ndim == 1:
        a = a[:, None]
    names = (("value",) if isinstance(ctx.model, AbstractLobe) else tuple(ctx.model.channels))
    fig = _figure(7, 4)
    ax = fig.subplots()
    if a.shape[1] == 3:
        cols = _line_colours(3)
    elif a.shape[1] == 1:
        cols = ["black"]
    else:
        from matplotlib import colormaps

        cols = [colormaps["turbo"](x) for x in np.linspace(0.05, 0.95, a.shape[1])]
    for c in range(a.shape[1]):
        ax.plot(np.degrees(theta), a[:, c], color=cols[c], lw=1.2,
                label=names[c] if a.shape[1] <= 3 or c in (0, a.shape[1] - 1) else None)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="energy limit 1")
    ax.set_ylim(0.0, max(1.08, float(a.max()) * 1.05))
    ax.set_xlim(0, 90)
    ax.set_xlabel("θi (°)")
    ax.set_ylabel("directional albedo a(θi)")
    ax.set_title("directional albedo of the model per channel (fitkit.albedo)", fontsize=9)
    # one energy figure, computed one way: the dense maximum over incidence (grid bracket, golden-section
    # refinement, up to 89.9°), the same measure as the fit's energy check

    m = max_albedo(ctx.model)
    value = np.atleast_1d(np.asarray(m.value, float))
    at = np.degrees(np.atleast_1d(np.asarray(m.theta_i, float)))
    ax.plot(at, value, "kx", ms=6, label="maximum (fitkit.max_albedo)")
    ax.legend(fontsize=8)
    _fig(out / "albedo.png", fig)
    return names, value, at


def halfdiff_figure(ctx, table, out):
    n = 90
    g = np.radians((np.arange(n) + 0.5) * 90.0 / n)
    TH, TD = np.meshgrid(g, g, indexing="xy")  # rows: θd, columns: θh
    wi, wo = half_diff_dirs(TH.ravel(), TD.ravel(), np.full(TH.size, math.pi / 2))
    above = (wi[:, 2] > 1e-9) & (wo[:, 2] > 1e-9)
    fm = np.asarray(ctx.rgb_model(wi, wo)).mean(-1)
    fd = np.asarray(table(wi, wo)).mean(-1)
    cov = np.asarray(table.coverage(wi, wo)) >= 0.5
    with np.errstate(divide="ignore", invalid="ignore"):
        lm = np.where(above & (fm > 0), np.log10(np.where(fm > 0, fm, 1.0)), np.nan)
        ld = np.where(above & cov & (fd > 0), np.log10(np.where(fd > 0, fd, 1.0)), np.nan)
    finite = np.concatenate([lm[np.isfinite(lm)], ld[np.isfinite(ld)]])
    # the colour scale from the data: the top at the 99.5th percentile, the bottom as far below the median as
    # the top is above it (at least half a decade), so the bulk of the image (the diffuse level) sits mid-scale
    # instead of black at the 1st percentile
    if finite.size:
        hi, med = float(np.percentile(finite, 99.5)), float(np.median(finite))
        lo = min(float(np.percentile(finite, 1)), med - max(hi - med, 0.5))
    else:
        lo, hi = -3.0, 1.0
    fig = _figure(11, 4.6)
    axes = fig.subplots(1, 2)
    for ax, img, name in ((axes[0], lm, "model"), (axes[1], ld, "data (interpolated, covered only)")):
        ax.set_facecolor("0.85")
        im = ax.imshow(img.reshape(n, n), origin="lower", extent=(0, 90, 0, 90), cmap="magma", vmin=lo, vmax=hi)
        ax.set_xlabel("θh (°)")
        ax.set_ylabel("θd (°)")
        ax.set_title(f"{name}: log10 BRDF at φd = 90°", fontsize=9)
    fig.colorbar(im, ax=axes, shrink=0.85, label="log10 BRDF (1/sr), mean of channels")
    _fig(out / "halfdiff.png", fig)
    return {"log10_range": [lo, hi], "values": finite}


def _safe(name):
    return re.sub(r"[^A-Za-z0-9_-]+", "_", name) or "scene"


def render_figures(ctx, table, scenes, size, out):
    rows = []
    for label, sc in scenes:
        tag = _safe(sc.name)
        alpha = sphere_alpha(size, sc)
        model_img = render_sphere(ctx.model, sc, size=size)
        ref = render_sphere_from_samples(ctx.samples, sc, size=size, table=table)
        _exr(out / f"render_{tag}_model.exr", model_img, alpha)
        _exr(out / f"render_{tag}_measured.exr", ref.image, ref.covered)
        _png(out / f"render_{tag}_model.png", to_srgb8(model_img, sc.exposure, alpha=alpha))
        _png(out / f"render_{tag}_measured.png", to_srgb8(ref.image, sc.exposure, alpha=alpha))
        metrics = image_difference(model_img, ref.image, ref.covered, sc.exposure)
        metrics["covered_fraction"] = float(ref.covered.sum() / max(alpha.sum(), 1))
        de = delta_e_map(model_img, ref.image, sc.exposure)
        fig = _figure(12, 4.2)
        axes = fig.subplots(1, 3)
        axes[0].imshow(to_srgb8(model_img, sc.exposure, alpha=alpha))
        axes[0].set_title("model", fontsize=9)
        shown = to_srgb8(ref.image, sc.exposure, alpha=alpha).astype(float)
        unc = alpha & ~ref.covered
        shown[unc, :3] = 0.5 * shown[unc, :3] + 0.5 * np.array([255.0, 0.0, 255.0])
        axes[1].imshow(shown.astype(np.uint8))
        axes[1].set_title("measured (magenta tint: not covered by the data)", fontsize=9)
        im = axes[2].imshow(np.where(ref.covered, de, np.nan), cmap="viridis", vmin=0, vmax=max(5.0, np.nanmax(
            np.where(ref.covered, de, np.nan)) if ref.covered.any() else 5.0))
        axes[2].set_title("ΔE2000 model vs measured (covered pixels)", fontsize=9)
        fig.colorbar(im, ax=axes[2], shrink=0.8)
        for ax in axes:
            ax.set_axis_off()
        _fig(out / f"spheres_{tag}.png", fig)
        rows.append((label, sc, tag, metrics))
    return rows


def relative_rmse(samples, model_values):
    y = np.asarray(samples.values, float)
    w = np.asarray(samples.weights, float) * np.asarray(samples.wi[:, 2], float) ** 2
    den = np.sum(w[:, None] * y**2)
    return float(np.sqrt(np.sum(w[:, None] * (model_values - y) ** 2) / den)) if den > 0 else float("nan")


