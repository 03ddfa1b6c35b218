"""Error metrics of an approximation to a target lobe (issue 4).

All errors compare the approximation h(u) with the target g(u) on the target's
domain u ∈ [u_lo, 1] (u = N·H; [0, 1] for Blinn–Phong and Phong), *including the
part below a polynomial's cutoff u0*, where h = 0 but g is not. Both are at the
same energy scale (an approximation is scaled so that its normal albedo equals the
target's before it is measured), so "relative to the peak" means relative to the
normalized target's peak:

- ``max_error``       max |h − g| / max g                       (the minimax objective)
- ``highlight_error`` max |h − g| / g   where g ≥ ½ max g       (relative, in the highlight)
- ``tail_error``      max |h − g| / max g   where g < 10⁻³ max g (leakage into the tail)
- ``l2_error``        ‖h − g‖ / ‖g‖ in L²(8π(2u³ − u) du, [1/√2, 1]), the measure of the
                      normal-incidence albedo integral (``fitkit._lobes._polynomial``)
- ``energy_error``    |A_h − A_g| / A_g, closed-form normal albedos
- ``max_albedo``      max over incidence of the directional albedo of h/A_g
                      (``fitkit.max_albedo``; 1 at normal incidence by construction)
- ``min_value``       min of h on its support / max g (negative: not a valid BRDF)
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._albedo import max_albedo as _max_albedo
from .._lobes import Scaled
from ._targets import INV_SQRT2, Target, as_target

_UNIFORM = 20001
_SUPPORT = 4097


@dataclasses.dataclass(frozen=True)
class Metrics:
    """Errors of one approximation (module docstring for the definitions)."""

    max_error: float
    highlight_error: float
    tail_error: float
    l2_error: float
    energy_error: float
    min_value: float
    max_albedo: float | None = None
    max_albedo_theta: float | None = None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def metric_grid(target: Target, cutoff: float | None = None) -> np.ndarray:
    """Sorted u grid on the target's domain, dense on a cut-off support and at its edge."""
    parts = [np.linspace(target.lo, 1.0, _UNIFORM)]
    if cutoff is not None:
        u0 = float(cutoff)
        parts.append(u0 + (1.0 - u0) * np.linspace(0.0, 1.0, _SUPPORT))
        parts.append(np.array([np.nextafter(u0, -np.inf), u0]))
    # The highlight of a sharp target is narrow: resolve it on its own scale.
    half = 1.0 - np.geomspace(1e-9, 1.0 - target.lo, 2049)
    parts.append(half)
    u = np.unique(np.concatenate(parts))
    return u[(u >= target.lo) & (u <= 1.0)]


def _l2(u, h, g):
    m = u >= INV_SQRT2
    u, h, g = u[m], h[m], g[m]
    w = 8.0 * math.pi * (2.0 * u**3 - u)
    num = np.trapezoid((h - g) ** 2 * w, u)
    den = np.trapezoid(g**2 * w, u)
    return float(math.sqrt(num / den)) if den > 0 else float("nan")


def profile_metrics(target: Target, approx_profile, approx_albedo: float, *, cutoff: float | None = None,
                    lobe=None, max_albedo: bool = False) -> Metrics:
    """Metrics of the approximation ``approx_profile`` (a function of u) to ``target``.

    Parameters
    ----------
    target : Target
    approx_profile : callable
        h(u), NumPy in and out, zero where the approximation is zero.
    approx_albedo : float
        Closed-form normal albedo of h (for ``energy_error``).
    cutoff : float, optional
        u0 of a cut-off support, to refine the grid at the edge.
    lobe : fitkit lobe, optional
        h as a fitkit lobe; needed for ``max_albedo``.
    max_albedo : bool
        Measure the maximum albedo over incidence (``fitkit.max_albedo``, ~1 s).
    """
    u = metric_grid(target, cutoff)
    g = target.profile(u)
    h = approx_profile(u)
    peak = target.peak
    err = np.abs(h - g)
    hi = g >= 0.5 * peak
    tail = g < 1e-3 * peak
    support = u >= (cutoff if cutoff is not None else target.lo)
    ma = mt = None
    if max_albedo:
        if lobe is None:
            raise ValueError("profile_metrics(max_albedo=True) needs lobe=...")

        res = _max_albedo(Scaled(lobe, 1.0 / target.albedo))
        ma, mt = float(res.value), float(res.theta_i)
    return Metrics(
        max_error=float(err.max() / peak),
        highlight_error=float((err[hi] / g[hi]).max()) if hi.any() else 0.0,
        tail_error=float(err[tail].max() / peak) if tail.any() else 0.0,
        l2_error=_l2(u, h, g),
        energy_error=float(abs(approx_albedo - target.albedo) / target.albedo),
        min_value=float(h[support].min() / peak) if support.any() else 0.0,
        max_albedo=ma,
        max_albedo_theta=mt,
    )


def lobe_metrics(target, lobe, *, max_albedo: bool = False) -> Metrics:
    """Metrics of any fitkit lobe in u = N·H (Schlick, Lyon, Blinn–Phong...) used for ``target``.

    The lobe is first scaled by A_target / A_lobe (its normalizing factor, as a
    renderer would use it), then measured with :func:`profile_metrics`.
    """
    target = as_target(target)
    own = as_target(lobe)
    scale = target.albedo / own.albedo
    cutoff = getattr(lobe, "cutoff", None)
    cutoff = None if cutoff is None else float(np.clip(np.asarray(cutoff), 0.0, 1.0))
    return profile_metrics(target, lambda u: scale * own.profile(u), scale * own.albedo, cutoff=cutoff,
                           lobe=Scaled(lobe, scale), max_albedo=max_albedo)
