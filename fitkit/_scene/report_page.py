"""The report's HTML page: the numbers of ``report.json`` and the figures, as one static page.

Every figure has a caption saying how it is made (docs/report.md); an inline script marks images that fail
to load (a test opens the page in headless Chromium). No template engine: the page is small and built from
escaped strings.
"""

from __future__ import annotations

import html

import numpy as np

from .._lobes import AbstractLobe
from .._model_file import spec_of_model
from .._pretty import readable
from .._version import __version__

_CHECK_SCRIPT = """<script>
window.__fitkitErrors = [];
window.addEventListener('error', function (e) { window.__fitkitErrors.push(String(e.message || e.type)); }, true);
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var broken = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); })
                   .map(function (i) { return i.getAttribute('src'); });
  document.body.setAttribute('data-images', String(imgs.length));
  document.body.setAttribute('data-broken-images', broken.join(' '));
  document.body.setAttribute('data-errors', window.__fitkitErrors.join(' | '));
  document.body.setAttribute('data-checked', 'yes');
});
</script>"""

_CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}img{max-width:100%}
figure{margin:1em 0}figcaption{color:#555;font-size:0.9em}code{background:#f5f5f5}
.warning{background:#fff3cd;border:1px solid #e0b84c;padding:0.4em 0.8em}"""


def _fmt(x, digits=4):
    if isinstance(x, (float, np.floating)):
        return "nan" if not np.isfinite(x) else f"{x:.{digits}g}"
    return html.escape(str(x))


def _table(header, rows):
    h = "".join(f"<th>{html.escape(c)}</th>" for c in header)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def html_page(*, title, samples, model, m_channels, shown_as_srgb, numbers, truth, albedo, renders, levels, size) -> str:
    """The page of a report whose figures are in its folder and whose numbers are ``numbers``."""
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             f"<style>{_CSS}</style>{_CHECK_SCRIPT}</head><body>", f"<h1>{html.escape(title)}</h1>",
             f"<p>Data: <code>{html.escape(samples.provenance.source)}</code>, {samples.n_samples} samples, "
             f"{len(m_channels)} channel(s){' (shown as linear sRGB)' if shown_as_srgb else ''}. "
             f"Model: <code>{html.escape(_model_text(model))}</code>.</p>", "<h2>Summary</h2>"]
    rel_rmse = numbers["rel_rmse"]
    names, amax, amax_at = albedo
    if "fit" in numbers:
        fr = numbers["fit"]
        if fr["quality_warning"]:
            parts.append(f"<p class='warning'><strong>Warning:</strong> {html.escape(fr['quality_warning'])}</p>")
        parts.append(_table(["spec", "loss", "value", "rel-RMSE", "RMSE (1/sr)", "converged", "iterations", "time (s)"],
                            [[fr["spec"], fr["loss_name"], fr["loss"], fr["rel_rmse"], fr["rmse"],
                              f"{fr['converged']} ({fr['result']})", fr["iterations"], fr["wall_time_s"]]]))
    if truth:
        parts.append("<h2>Known truth beside the fit</h2><p>Synthetic data: the truth is known. Each lobe's "
                     "shape and its albedo at normal incidence (weight × the lobe's normal albedo), one "
                     "parametrisation for both.</p>")
        parts.append(_table(["quantity", "truth", "fit", "relative error"],
                            [[r["quantity"], _cell(r["truth"]), _cell(r["fit"]), _cell(r["relative_error"])]
                             for r in truth]))
    parts.append(_table(["quantity", "value"], [["rel-RMSE (cosine-weighted)", rel_rmse],
                                                 ["median |relative residual|", numbers["median_abs_relative_residual"]]]))
    parts.append(_table(["channel"] + [str(c) for c in _short(names)],
                        [["max albedo over θi (fitkit.max_albedo)"] + _short(amax.tolist()),
                         ["at θi (°)"] + _short(amax_at.tolist())]))
    parts.append("<h2>Renders: model vs measured</h2>")
    parts.append(_table(["scene", "SSIM", "ΔE2000 mean", "ΔE2000 p95", "ΔE2000 max", "covered pixels"],
                        [[f"{lab}: {sc.name}", m["ssim"], m["delta_e_mean"], m["delta_e_p95"], m["delta_e_max"],
                          f"{m['n_pixels']} ({100 * m['covered_fraction']:.0f}%)"] for lab, sc, _, m in renders]))
    for lab, sc, tag, _ in renders:
        parts.append(_img(f"spheres_{tag}.png", f"{lab} ({html.escape(sc.name)}: {html.escape(sc.description)}); "
                          f"exposure {sc.exposure:g}. Linear renders: <a href='render_{tag}_model.exr'>model EXR</a>, "
                          f"<a href='render_{tag}_measured.exr'>measured EXR</a> (alpha: covered)."))
        parts.append(f"<p><img src='render_{tag}_model.png' alt='model sphere' width='{size}'> "
                     f"<img src='render_{tag}_measured.png' alt='measured sphere' width='{size}'></p>")
    parts.append("<h2>In-plane slices</h2>")
    parts.append(_img("slices.png", "Measured (circles), the model at the same directions (crosses) and the model "
                                    f"in the exact plane (thin lines) near the incidence plane at θi ≈ "
                                    f"{', '.join(levels)}; linear and log scale."))
    parts.append("<h2>Residuals</h2>")
    parts.append(_img("residuals.png", "Relative residual (model − data)/data of the channel mean at each sample."))
    parts.append("<h2>Directional albedo</h2>")
    parts.append(_img("albedo.png", "Directional albedo a(θi) = ∫ f cos θo dωo per channel; energy conservation "
                                    "requires a ≤ 1 (dashed)."))
    parts.append("<h2>θh × θd</h2>")
    parts.append(_img("halfdiff.png", "Model and data in Rusinkiewicz's half/difference angles at φd = 90° "
                                      "(grey: below the horizon or not covered)."))
    parts.append(f"<p>Numbers: <a href='report.json'>report.json</a>. Written by fitkit {html.escape(__version__)}; "
                 "how each figure is made is in fitkit's <code>docs/report.md</code>.</p></body></html>\n")
    return "\n".join(parts)



def _short(values, n=8):
    values = list(values)
    if len(values) <= n:
        return values
    idx = np.unique(np.round(np.linspace(0, len(values) - 1, n)).astype(int))
    return [values[i] for i in idx]


def _img(src, caption):
    return f"<figure><img src='{src}' alt='{html.escape(src)}'><figcaption>{caption}</figcaption></figure>"


def _cell(v):
    if isinstance(v, (list, tuple)):
        return " / ".join(f"{x:.4g}" for x in v)
    return f"{v:.4g}" if isinstance(v, float) else v


def _model_text(model):
    """The model named in full: its spec (``lambert+ggx:fresnel``) and every lobe with its parameters."""
    lobes = [model] if isinstance(model, AbstractLobe) else list(model.lobes)
    try:
        spec = str(spec_of_model(model)) if not isinstance(model, AbstractLobe) else None
    except ValueError:
        spec = None
    parts = " + ".join(readable(lobe).replace("\n", " ") for lobe in lobes)
    return f"{spec}: {parts}" if spec else parts
