"""Energy summary of a lobe or model: what ``fitkit albedo`` prints."""

from __future__ import annotations

import numpy as np

from ._albedo import albedo, max_albedo
from ._atomic import write_text
from ._cachedir import cache_folder
from ._door.model_file import is_model_file_argument
from ._fit._energy import bound_without_quadrature
from ._lobe_string import lobe_from_string
from ._lobes import AbstractLobe
from ._model import Model
from ._model_file import load_model, model_to_dict, spec_of_model


def load_brdf(text_or_path):
    """A lobe or model from a lobe string (``"blinn(100)"``) or a fitted model file (``*.json``)."""
    text = str(text_or_path)
    if is_model_file_argument(text):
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
        # NaN and a negative maximum are not "conserving": only a finite value in [0, limit + 1e-6] is
        "conserves_energy": bool(np.all(np.isfinite(value) & (value >= 0.0) & (value <= limit + 1e-6))),
        "limit": limit,
    }


#: a model exported or reported as physical has max albedo ≤ 1 + ENERGY_TOLERANCE in every channel
ENERGY_TOLERANCE = 1e-6


def _as_model(brdf):
    return Model([brdf], np.ones((1, 1))) if isinstance(brdf, AbstractLobe) else brdf


def _static_violation(model) -> str | None:
    """Why the model is not physical without measuring anything (parameters, weights, polynomial lobes), or None."""
    import jax

    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(model)
              if isinstance(x, (int, float)) or hasattr(x, "dtype")]
    if not all(np.all(np.isfinite(x)) for x in leaves if np.issubdtype(x.dtype, np.number)):
        return "a parameter or weight is not finite"
    weights = np.asarray(model.weights)
    if np.any(weights < 0):
        return f"a weight is negative ({weights.min():.6g})"
    for k, lobe in enumerate(model.lobes):
        base = getattr(lobe, "lobe", lobe)
        if hasattr(base, "min_on_support") and float(base.min_on_support()) < -1e-12:
            return f"lobe {k} ({type(base).__name__}) is negative on its support ({float(base.min_on_support()):.6g})"
    return None


def _bounded_max_albedo(model):
    """The model's max albedo per channel where a closed form or the lobes' bounds decide the check, else None.

    Per lobe the exact maximum (closed form) or an upper bound (``_fit._energy.bound_without_quadrature``); their
    weighted sum bounds the model's maximum. An inexact sum above 1 + ``ENERGY_TOLERANCE`` does not decide.
    """
    try:
        terms = spec_of_model(model).terms
    except ValueError:  # lobes without a spec name: measured
        return None
    bounds = [bound_without_quadrature(t, lobe) for t, lobe in zip(terms, model.lobes)]
    if any(b is None for b in bounds):
        return None
    value = np.sum(np.asarray(bounds)[:, None] * np.asarray(model.weights).reshape(len(terms), -1), axis=0)
    exact = all(t.closed_form_max for t in terms)
    return None if (not exact and np.any(value > 1.0 + ENERGY_TOLERANCE)) else value


def physical_violation(brdf, *, on_measure=None) -> str | None:
    """Why a lobe or model is not physical, or None when it is (the checks every fitted model passes).

    Finite parameters; non-negative weights and polynomial lobes (checked on the lobe's support); max
    directional albedo ≤ 1 + ``ENERGY_TOLERANCE`` per channel — the closed-form normal albedo where every
    lobe's maximum is at normal incidence (``_families``: no Fresnel, no microfacet), the weighted sum of the
    lobes' bounds (``_fit._energy.bound_without_quadrature``) where that sum decides, else the dense ``fitkit.max_albedo``
    (remembered by the model's content). ``on_measure()``, when given, is called right before that dense
    measurement (seconds; tens of seconds for a Smith-masked polynomial NDF), and only then.
    """
    model = _as_model(brdf)
    reason = _static_violation(model)
    if reason is not None:
        return reason
    value = _bounded_max_albedo(model)
    if value is None:
        value = _cached_dense(model)
        if value is None:
            if on_measure is not None:
                on_measure()
            value = np.asarray(max_albedo(model).value, np.float64)
            record_dense(model, value)
    value = np.atleast_1d(value)
    if not np.all(np.isfinite(value)) or np.any(value > 1.0 + ENERGY_TOLERANCE):
        channels = getattr(model, "channels", None) or [f"c{c}" for c in range(value.size)]
        worst = int(np.nanargmax(np.where(np.isfinite(value), value, np.inf)))
        return (f"max albedo {value[worst]:.6g} > 1 in channel {channels[worst]!r} "
                "(it reflects more light than it receives)")
    return None


def _content_key(model) -> str:
    """A digest of what a model *is* (lobes, parameters, weights, channels), not where it came from."""
    import hashlib
    import json

    d = model_to_dict(model)
    for k in ("diagnostics", "source", "source_hash", "fitkit_version", "spec"):
        d.pop(k, None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:32]


def _dense_path(model):
    folder = cache_folder()
    return None if folder is None else folder / "physics" / f"{_content_key(model)}.json"


def _cached_dense(model):
    """The dense max albedo fitkit measured earlier for exactly this model (this user's cache), or None.

    Keyed by the model's content, so an edited model file misses; entries are written only by fitkit's own
    measurements (:func:`record_dense`), never taken from the model file.
    """
    import json

    path = _dense_path(model)
    if path is None or not path.is_file():
        return None
    try:
        value = np.asarray(json.loads(path.read_text(encoding="utf-8"))["max_albedo"], np.float64)
    except (OSError, ValueError, KeyError, TypeError):
        return None
    channels = np.asarray(model.weights).shape[-1]
    return value if value.shape == (channels,) and np.all(np.isfinite(value)) else None


def record_dense(model, value) -> None:
    """Remember a dense max albedo measured for ``model`` (a fit's energy check, an export's physics check), so
    that a later ``fitkit export`` of the same model skips the quadrature."""
    import json

    try:
        path = _dense_path(model)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps({"max_albedo": np.atleast_1d(np.asarray(value, np.float64)).tolist()}))
    except (OSError, ValueError, TypeError):  # a read-only cache, or a model without a file form
        pass
