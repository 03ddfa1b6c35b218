"""The demo: synthesise a campaign with known truth, fit it, save the model and a C header."""

from __future__ import annotations

import pathlib
import time

import fitkit
import fitkit.export

from ._campaign import synthesize, write_campaign
from ._presets import PRESETS, preset

__all__ = ["DEMO", "run_demo"]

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
        report's index.html), ``truth_params``, ``timings`` (seconds).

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
    report = pathlib.Path(fitkit.write_report(result, samples, out / "report", title="fitkit demo: plastic",
                                              size=64 if quick else 96))
    t4 = time.perf_counter()
    return {
        "samples": samples,
        "truth": preset(DEMO["material"]),
        "truth_params": _truth_params(DEMO["material"]),
        "result": result,
        "campaign": pathlib.Path(campaign),
        "model": model_path,
        "header": header,
        "report": report,
        "settings": dict(DEMO, geometry=geometry, seed=seed),
        "timings": {"synthesize": t1 - t0, "fit": t2 - t1, "write": t3 - t2, "report": t4 - t3, "total": t4 - t0},
    }

