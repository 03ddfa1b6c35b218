"""The trend under the scene reference of :func:`fitkit.select_model`: a model fitted to four fifths of the
samples whose residual the reference interpolates, kept only where it predicts the held-out fifth better
than interpolation alone (docs/select.md)."""

from __future__ import annotations

import math

import numpy as np

from .._fit import FitOptions, fit
from .._fit._losses import LOSS_METHODS
from .._fit._options import fit_options
from .._samples import Samples
from .._spec import parse_spec
from .._validate import validate_method
from .colour import rgb_matrix_for
from .tabulate import tabulate_samples

__all__ = ["DEFAULT_SELECT_LOSSES", "DEFAULT_TREND", "loss_names", "reference_trend", "trend_loss"]


def _holdout(n: int) -> np.ndarray:
    return (np.arange(n) % 5) == 2


def reference_trend(samples: Samples, spec, *, loss=None, options: FitOptions | None = None, **keywords):
    """(trend model or None, its spec or None, {name: held-out error}) for the scene reference.

    The trend is fitted to four fifths of the samples, once per loss in ``loss`` (a name or a
    sequence; default: :func:`fitkit.fit`'s); the reference with it (trend + interpolated
    residual) and without it (interpolation alone) are built from the same four fifths and
    predict the fifth held out (every 5th record); the best of them is kept (relative RMS
    error over all channels). A trend that fits the data badly (a microfacet lobe on a paint
    whose peak it cannot follow) would otherwise put its own error between the samples. The
    final reference interpolates the residuals of all samples from this trend (fitted to the
    four fifths; it is not refitted). The errors are keyed ``"interpolation"``, ``"trend"``
    (the best trend) and, when ``loss`` is given, ``"trend:LOSS"`` per loss
    (:func:`trend_loss` names the best). ``options``/``keywords``: the fit's other options, as for
    :func:`fitkit.fit`.
    """
    losses = loss_names(loss, "reference_trend")
    opts = fit_options("reference_trend", options, keywords)
    test = _holdout(samples.n_samples)
    if test.sum() < 5 or (~test).sum() < 5:
        return None, None, {}
    train = samples.subset(~test)
    wi, wo = np.asarray(samples.wi)[test], np.asarray(samples.wo)[test]
    y = np.asarray(samples.values, float)[test]
    m = rgb_matrix_for(samples.channels, owner="select_model")  # the tables hold linear sRGB
    y = y if m is None else y @ m

    def held_out(trend_model):
        p = np.asarray(tabulate_samples(train, trend=trend_model)(wi, wo))
        return float(np.linalg.norm(p - y) / max(np.linalg.norm(y), 1e-300))

    errors = {"interpolation": held_out(None)}
    best_model, best_error = None, math.inf
    for name in losses:
        model = fit(spec, train, options=opts, throw=False, **({} if name is None else {"loss": name})).model
        e = held_out(model)
        errors["trend" if name is None else f"trend:{name}"] = e
        if e < best_error:
            best_model, best_error = model, e
    errors["trend"] = best_error
    if best_error < errors["interpolation"]:
        return best_model, str(parse_spec(spec)), errors
    return None, None, errors


#: The trend of the reference (:func:`select_model`): a two-lobe microfacet model (GGX with
#: Schlick Fresnel plus a second GGX lobe) over Lambert — richer than any default candidate.
DEFAULT_TREND = "lambert+ggx:fresnel+ggx"

#: Losses every candidate (and the trend) is fitted with by :func:`select_model`; the fit with
#: the lowest scene error is kept. The cosine-weighted L2 of Ngan et al. (2005) follows the
#: bright peak; the cube-root loss weighs errors closer to how ΔE2000 sees them (L* ∝ Y^⅓),
#: so dim regions count. Neither wins on every Cornell file (docs/select.md).
DEFAULT_SELECT_LOSSES = ("cosine", "cbrt")


def trend_loss(errors: dict):
    """The loss of the best trend in :func:`reference_trend`'s errors (None: fit's default or no trend)."""
    per_loss = [k for k in errors if k.startswith("trend:")]
    return min(per_loss, key=errors.get)[len("trend:"):] if per_loss else None


def loss_names(loss, owner="select_model"):
    """A loss name, a sequence of names, or None (fitkit.fit's default) as a tuple; errors name ``owner``."""
    if loss is None:
        return (None,)
    losses = (loss,) if isinstance(loss, str) else tuple(loss)
    if not losses or not all(isinstance(x, str) for x in losses) or len(set(losses)) != len(losses):
        raise ValueError(f"{owner}(loss={loss!r}) must be a loss name or a non-empty sequence of "
                         "distinct loss names")
    for x in losses:
        validate_method(x, LOSS_METHODS, owner, "loss")
    return losses
