"""Target lobes of the approximation problem, as 1-D profiles in u = N·H.

The polynomial lobes of fitkit depend on u = N·H only, so a target is reduced to
its profile g(u) on a domain [u_lo, 1] together with its exact normal-incidence
albedo A (the energy the approximation must match):

- ``("blinn", n)`` / :class:`fitkit.BlinnPhong`: g(u) = uⁿ on [0, 1] (Blinn 1977),
  A in closed form (``fitkit._lobes._polynomial.blinn_normal_albedo``).
- ``("phong", n)`` / :class:`fitkit.Phong`: with wi = wo = H, R·V = 2u² − 1, and at
  normal incidence R·V = cos α = 2u² − 1 as well, so g(u) = max(0, 2u² − 1)ⁿ on
  [0, 1]; A = 2π/(n + 2) (Lewis 1994).
- ``("ggx", α)`` / :class:`fitkit.GGX` (a stretch goal of issue 4): GGX is not a
  function of u alone; fitkit fits its normal-incidence profile (wi = N, cos θo =
  2u² − 1, height-correlated Smith G₂, Heitz 2014 eq. 99), which simplifies to
  g(u) = D(u) / (2 (c + √(c² + α²(1 − c²)))), c = 2u² − 1, finite at the horizon,
  on [1/√2, 1]; A by ``fitkit.albedo`` at θi = 0 (quadrature, ~1e-12).
- ``("schlick", n)`` and ``("lyon", n)`` are accepted too (their profiles in u).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from .._albedo import albedo
from .._lobes import GGX, BlinnPhong, Lyon, Phong, Schlick

INV_SQRT2 = 1.0 / math.sqrt(2.0)


@dataclasses.dataclass(frozen=True)
class Target:
    """A target lobe reduced to its profile in u = N·H (module docstring).

    Attributes
    ----------
    kind : str
        ``"blinn"``, ``"phong"``, ``"ggx"``, ``"schlick"`` or ``"lyon"``.
    parameter : float
        The exponent n (or GGX α).
    profile : callable
        g(u), NumPy float64 in and out.
    lo : float
        Lower end of the domain in u where g is defined and the error is measured.
    albedo : float
        Exact normal-incidence albedo of the (unnormalised) target.
    peak : float
        max g (at u = 1 for every supported kind).
    lobe : fitkit lobe
        The target as a fitkit lobe (for ``fitkit.max_albedo``).
    """

    kind: str
    parameter: float
    profile: Callable
    lo: float
    albedo: float
    peak: float
    lobe: object

    @property
    def label(self) -> str:
        sym = "α" if self.kind == "ggx" else "n"
        return f"{self.kind}({sym}={self.parameter:g})"


def _pow0(base, n):
    base = np.maximum(base, 0.0)
    with np.errstate(divide="ignore"):
        return np.where(base > 0, np.exp(n * np.log(np.where(base > 0, base, 1.0))), 0.0 if n > 0 else 1.0)


def _blinn(n: float) -> Target:
    lobe = BlinnPhong(n)
    return Target("blinn", n, lambda u: _pow0(np.asarray(u, float), n), 0.0,
                  float(lobe.normal_albedo()), 1.0, lobe)


def _phong(n: float) -> Target:
    lobe = Phong(n)
    return Target("phong", n, lambda u: _pow0(2.0 * np.asarray(u, float) ** 2 - 1.0, n), 0.0,
                  float(lobe.normal_albedo()), 1.0, lobe)


def _schlick(n: float) -> Target:
    lobe = Schlick(n)

    def g(u):
        u = np.clip(np.asarray(u, float), 0.0, 1.0)
        return u / (n - n * u + u)

    return Target("schlick", n, g, 0.0, float(lobe.normal_albedo()), 1.0, lobe)


def _lyon(n: float) -> Target:
    lobe = Lyon(n)
    gamma = lobe.gamma
    return Target("lyon", n, lambda u: np.maximum(1.0 - n * (1.0 - np.asarray(u, float)) / gamma, 0.0) ** gamma,
                  0.0, float(lobe.normal_albedo()), 1.0, lobe)


def ggx_normal_profile(u, alpha: float):
    """GGX·Smith G₂ BRDF at normal incidence as a function of u = N·H (module docstring)."""
    u = np.asarray(u, float)
    a2 = alpha * alpha
    t = (a2 - 1.0) * u * u + 1.0
    d = a2 / (math.pi * t * t)
    c = np.clip(2.0 * u * u - 1.0, 0.0, 1.0)
    return d / (2.0 * (c + np.sqrt(c * c + a2 * (1.0 - c * c))))


def _ggx(alpha: float) -> Target:
    lobe = GGX(alpha)
    a = float(albedo(lobe, np.float64(0.0), radial_order=16, azimuth_order=48))
    return Target("ggx", alpha, lambda u: ggx_normal_profile(u, alpha), INV_SQRT2, a,
                  float(ggx_normal_profile(1.0, alpha)), lobe)


TARGETS = {"blinn": _blinn, "phong": _phong, "ggx": _ggx, "schlick": _schlick, "lyon": _lyon}
_CLASSES = ((BlinnPhong, "blinn", "n"), (Phong, "phong", "n"), (GGX, "ggx", "alpha"),
            (Schlick, "schlick", "n"), (Lyon, "lyon", "n"))


def as_target(spec) -> Target:
    """A :class:`Target` from ``(kind, parameter)``, a fitkit lobe, or a Target.

    Raises
    ------
    ValueError
        For an unknown kind (the message lists the valid ones) or a bad parameter.
    """
    if isinstance(spec, Target):
        return spec
    for cls, kind, field in _CLASSES:
        if isinstance(spec, cls):
            if kind == "lyon" and spec.gamma != 2:
                raise ValueError("approximate(target=Lyon(...)): only gamma=2 is supported as a target")
            return as_target((kind, float(np.asarray(getattr(spec, field)))))
    if isinstance(spec, tuple) and len(spec) == 2 and isinstance(spec[0], str):
        kind, value = spec
        if kind not in TARGETS:
            raise ValueError(f"approximate(target=({kind!r}, ...)): kind must be one of {sorted(TARGETS)}")
        value = float(value)
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"approximate(target=({kind!r}, {value!r})): the parameter must be finite and > 0")
        return TARGETS[kind](value)
    raise TypeError("approximate(target=...) must be (kind, parameter) with kind in "
                    f"{sorted(TARGETS)}, or a BlinnPhong/Phong/GGX/Schlick/Lyon lobe; got {spec!r}")
