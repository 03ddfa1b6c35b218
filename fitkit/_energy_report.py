"""Energy summary of a lobe or model: what ``fitkit albedo`` prints."""

from __future__ import annotations

import pathlib

import numpy as np

from ._albedo import albedo, max_albedo
from ._lobe_string import lobe_from_string


def load_brdf(text_or_path):
    """A lobe or model from a lobe string (``"blinn(100)"``) or a fitted model file (``*.json``)."""
    text = str(text_or_path)
    if text.endswith(".json") or pathlib.Path(text).is_file():
        from ._model_file import load_model

        return load_model(text)
    return lobe_from_string(text)


def albedo_report(brdf, theta_deg=(0.0, 30.0, 60.0, 80.0), *, limit: float = 1.0) -> dict:
    """Directional albedo at the given incidences (degrees), the maximum over incidence, the closed form.

    Returns a JSON-ready dict: ``theta_deg``, ``albedo`` (per angle; a list per channel for a model),
    ``normal_albedo`` (closed form or None where none exists), ``max_albedo``, ``max_theta_deg``,
    ``conserves_energy`` (max albedo ≤ limit + 1e-6 in every channel).
    """
    theta = np.asarray(theta_deg, dtype=np.float64)
    if theta.ndim != 1 or theta.size == 0 or np.any(~np.isfinite(theta)) or np.any(theta < 0) or np.any(theta >= 90):
        raise ValueError(f"theta: expected incidence angles in [0, 90) degrees, got {theta_deg!r}")
    a = np.asarray(albedo(brdf, np.deg2rad(theta)))
    m = max_albedo(brdf)
    try:
        closed = np.asarray(brdf.normal_albedo()).tolist()
    except TypeError:
        closed = None
    value = np.asarray(m.value)
    return {
        "theta_deg": theta.tolist(),
        "albedo": a.tolist(),
        "normal_albedo": closed,
        "max_albedo": value.tolist(),
        "max_theta_deg": np.rad2deg(np.asarray(m.theta_i)).tolist(),
        "conserves_energy": bool(np.all(value <= limit + 1e-6)),
        "limit": limit,
    }



