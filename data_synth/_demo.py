"""The demo: synthesise a campaign with known truth, fit it, save the model and a C header."""

from __future__ import annotations

import pathlib
import time

import fitkit
import fitkit.export

from ._campaign import synthesize, write_campaign
from ._presets import PRESETS, preset

__all__ = ["DEMO", "compare_to_truth", "run_demo"]

DEMO = {
    "material": "plastic",
    "geometry": "instrument:base=cosine,n=1200",
    "geometry_quick": "instrument:base=cosine,n=400",
    "noise": "mult:0.02,gain:0.005,dark:1e-4",
    "spec": "lambert+blinn",
}
"""What :func:`run_demo` synthesises and fits (the plastic preset, instrument limits
min_retro_angle=5°, max_theta=80°, 2 % multiplicative noise, a 0.5 % gain error and a
slight dark over-subtraction), fitted with the truth's own family."""


def _truth_params(name: str) -> dict:
    spec = PRESETS[name]
    return {"lobes": [f"{kind}{params or ''}" for kind, params in spec.lobes],
            "weights": [list(w) for w in spec.rgb]}


def _base(lobe):
    while hasattr(lobe, "lobe"):  # Scaled, SchlickFresnel: the shape lives in the wrapped lobe
        lobe = lobe.lobe
    return lobe


def compare_to_truth(truth, model, samples=None) -> list[dict]:
    """Truth and fit side by side in one parametrisation: each lobe's shape parameters and its albedo at normal
    incidence per channel (weight × the lobe's normal albedo: the energy it reflects, whatever the lobe's own
    normalization), with the relative error; with ``samples``, the fit's rel-RMSE against the noise-free truth
    at the samples' directions.

    Returns rows ``{"quantity", "truth", "fit", "relative_error"}`` (numbers or per-channel lists).
    """
    import dataclasses

    import numpy as np

    rows = []
    if len(truth.lobes) != len(model.lobes):
        return rows
    for k, (lt, lf) in enumerate(zip(truth.lobes, model.lobes)):
        bt, bf = _base(lt), _base(lf)
        name = type(bt).__name__
        if type(bf) is type(bt):
            for field in dataclasses.fields(bt):
                vt, vf = getattr(bt, field.name), getattr(bf, field.name)
                if np.ndim(vt) == 0 and np.ndim(vf) == 0 and not isinstance(vt, str):
                    vt, vf = float(vt), float(vf)
                    rows.append({"quantity": f"lobe {k} ({name}) {field.name}", "truth": vt, "fit": vf,
                                 "relative_error": abs(vf - vt) / max(abs(vt), 1e-300)})
        at = np.asarray(truth.weights)[k] * float(lt.normal_albedo())
        af = np.asarray(model.weights)[k] * float(lf.normal_albedo())
        rows.append({"quantity": f"lobe {k} ({name}) albedo at normal incidence", "truth": at.tolist(),
                     "fit": af.tolist(), "relative_error": (np.abs(af - at) / np.maximum(np.abs(at), 1e-300)).tolist()})
    if samples is not None:
        wi, wo = np.asarray(samples.wi), np.asarray(samples.wo)
        f, y = np.asarray(model(wi, wo)), np.asarray(truth(wi, wo))
        c2 = wi[:, 2:3] ** 2
        err = float(np.sqrt(np.sum(c2 * (f - y) ** 2) / np.sum(c2 * y**2)))
        rows.append({"quantity": "rel-RMSE of the fit against the noise-free truth", "truth": 0.0, "fit": err,
                     "relative_error": err})
    return rows


def run_demo(out_dir, *, seed: int = 0, quick: bool = False) -> dict:
    """Synthesise a plastic campaign, fit it, and write the campaign, model and C header.

    Parameters
    ----------
    out_dir : path-like
        Created if missing. Receives ``campaign.csv``, ``model.json``, ``brdf.h`` and ``report/index.html``.
    seed : int
        Campaign seed.
    quick : bool
        Fewer samples (400 instead of 1200), for tests.

    Returns
    -------
    dict
        ``samples`` (fitkit.Samples), ``truth`` (fitkit.Model), ``result`` (FitResult),
        ``campaign``, ``model``, ``header`` (paths; ``header`` the C header, ``report`` the
        report's index.html), ``truth_params``, ``truth_vs_fit`` (:func:`compare_to_truth`), ``timings`` (seconds).

    """
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    geometry = DEMO["geometry_quick" if quick else "geometry"]
    samples = synthesize(DEMO["material"], geometry, noise=DEMO["noise"], seed=seed)
    campaign = write_campaign(samples, out / "campaign.csv")
    t1 = time.perf_counter()
    result = fitkit.fit(DEMO["spec"], samples)
    t2 = time.perf_counter()
    model_path = out / "model.json"
    fitkit.save_model(result, model_path)
    header = pathlib.Path(fitkit.export.write(result.model, out / "brdf.h"))
    t3 = time.perf_counter()
    truth = preset(DEMO["material"])
    comparison = compare_to_truth(truth, result.model, samples)
    report = pathlib.Path(fitkit.write_report(result, samples, out / "report", title="fitkit demo: plastic",
                                              size=64 if quick else 96, truth=comparison))
    t4 = time.perf_counter()
    return {
        "samples": samples,
        "truth": truth,
        "truth_params": _truth_params(DEMO["material"]),
        "truth_vs_fit": comparison,
        "result": result,
        "campaign": pathlib.Path(campaign),
        "model": model_path,
        "header": header,
        "report": report,
        "settings": dict(DEMO, geometry=geometry, seed=seed),
        "timings": {"synthesize": t1 - t0, "fit": t2 - t1, "write": t3 - t2, "report": t4 - t3, "total": t4 - t0},
    }

