"""The albedo bound A_l of each lobe, used to make energy conservation hold by construction.

With scale_{l,c} = t_{l,c} / A_l and Σ_l t_{l,c} < 1 (``_params``), every channel has
max_θi Σ_l scale_{l,c} a_l(θi) ≤ Σ_l t_{l,c} · max_θi a_l(θi) / A_l ≤ 1 as soon as A_l is
an upper bound of the lobe's maximum directional albedo over incidence.

- Lobes in N·H or R·V without Fresnel (Lambert, Phong, Blinn, Schlick, Lyon and the
  polynomial lobes) reach their maximum at normal incidence, so A_l is the core's
  closed-form ``normal_albedo`` (exact; verified against ``fitkit.max_albedo`` in
  tests/test_fit.py).
- Microfacet lobes without Fresnel (GGX with Smith masking, PolyNDF with V-cavity
  masking): A_l = 1. Both masking functions satisfy the projected-area normalization
  ∫ G1(wi, h) D(h) ⟨wi·h⟩ dωh = cos θi for any normalized D (Heitz 2014, "Understanding
  the masking-shadowing function in microfacet-based BRDFs", eqs. 2 and 6, §5.3 for the
  V-cavity), and G2 ≤ G1(wi), so a(θi) = ∫ D G2 (wi·h)/cos θi dωh ≤ 1 for every θi.
  The bound is tight: dense ``fitkit.max_albedo`` gives 0.979–1.0 for GGX α ∈ [0.01, 2]
  and 0.9987–1.0 for PolyNDF shapes (tests/test_fit_ndf.py), tighter than the 1.02 margin
  of the quadrature bound below, and it costs nothing to compile or evaluate.
- Fresnel products have no closed form and the
  maximum can sit away from the normal. A_l is then a reduced-order version of
  fitkit's peak-following quadrature (``fitkit._albedo``), evaluated inside jit on
  ``_THETA_GRID`` incidence angles (0–89.9°), maximised, and inflated by ``MARGIN``; it is
  differentiable in the lobe parameters. The final model is re-checked with the dense
  ``fitkit.max_albedo`` by :func:`fitkit.fit`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._albedo import _lobe_albedo_one

MARGIN = 1.02
RADIAL_ORDER = 4
AZIMUTH_ORDER = 16
# sin-spaced (dense towards grazing, where Fresnel growth happens) plus 80°–89.9°: with a sharp lobe
# the Fresnel albedo keeps growing up to the 89.9° end of the dense check (``fitkit.max_albedo``); a
# grid ending at 89° under-estimated it by ~6% (a Cornell cayman fit reached 1.037, docs/cornell_heldout.md)
_THETA_GRID = tuple(sorted(
    [float(t) for t in np.arcsin(np.linspace(0.0, math.sin(math.radians(75.0)), 10))]
    + [math.radians(d) for d in (80.0, 84.0, 87.0, 88.5, 89.3, 89.9)]
))


def quadrature_max_albedo(lobe, dtype, *, grid=_THETA_GRID, radial_order=RADIAL_ORDER,
                          azimuth_order=AZIMUTH_ORDER):
    """max over a fixed θi grid of the reduced-order quadrature albedo (traceable)."""
    theta = jnp.asarray(grid, dtype)
    curve = jax.vmap(lambda t: _lobe_albedo_one(lobe, t, radial_order, azimuth_order))(theta)
    return jnp.max(curve)


def unit_bound(term) -> bool:
    """True for microfacet terms without Fresnel, whose max albedo is ≤ 1 by the masking normalization."""
    return term.name in ("ggx", "ndfpoly") and not term.fresnel


def albedo_bound(term, lobe, dtype):
    """A_l for one spec term and its lobe (traceable)."""
    if term.closed_form_max:
        return jnp.asarray(lobe.normal_albedo(), dtype)
    if unit_bound(term):
        return jnp.ones((), dtype)
    return MARGIN * quadrature_max_albedo(lobe, dtype)
