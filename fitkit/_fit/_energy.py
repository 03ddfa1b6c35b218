"""Bounds on each lobe's maximum directional albedo over incidence, for the energy constraint.

With weight_{l,c} = t_{l,c} / A_l and Σ_l t_{l,c} ≤ 1, every channel has
max_θi Σ_l weight_{l,c} a_l(θi) ≤ Σ_l t_{l,c} · max_θi a_l(θi) / A_l ≤ 1 as soon as A_l is
an upper bound of the lobe's maximum directional albedo over incidence.

- Lobes in N·H or R·V without Fresnel (Lambert, Phong, Blinn, Schlick, Lyon and the
  polynomial lobes) reach their maximum at normal incidence, so A_l is the core's
  closed-form ``normal_albedo`` (exact; verified against ``fitkit.max_albedo`` in
  tests/test_fit.py).
- Microfacet lobes without Fresnel (GGX with any of its masking functions, PolyNDF with
  V-cavity masking): A_l = 1. The masking functions satisfy the projected-area normalization
  ∫ G1(wi, h) D(h) ⟨wi·h⟩ dωh = cos θi for any normalized D (Heitz 2014, "Understanding the
  masking-shadowing function in microfacet-based BRDFs", eqs. 2 and 6, §5.3 for the
  V-cavity), and G2 ≤ G1(wi), so a(θi) = ∫ D G2 (wi·h)/cos θi dωh ≤ 1 for every θi.
- Fresnel products have no closed form and the maximum can sit away from the normal (towards
  grazing). A_l is the smaller of the Fresnel-free bound above (F ≤ 1) and a reduced-order
  version of fitkit's peak-following quadrature (``fitkit._albedo``) evaluated inside jit on
  ``_THETA_GRID`` incidence angles (0–89.9°) and ``REFINE_POINTS`` more inside the bracket of
  their maximum, maximised and inflated by ``MARGIN``; it is
  differentiable in the lobe parameters. For GGX with Fresnel (the default ladder's microfacet
  lobe) the maximum comes from a table in α instead (``_albedo_table``: the albedo is linear in f0,
  so two curves per α suffice; as accurate as the quadrature and over 5000 times cheaper:
  benchmarks/bench_albedo_bound.py). ``fitkit.fit``
  re-checks the final model with the dense ``fitkit.max_albedo``.

:func:`albedo_estimate_and_bound` also returns the same figure without ``MARGIN``: the value ``fit_batch``
reports.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._albedo import _lobe_albedo_one
from .._lobes import GGX, SchlickFresnel
from ._albedo_table import ALPHA_RANGE, table_max_albedo

MARGIN = 1.02
RADIAL_ORDER = 4
AZIMUTH_ORDER = 16
#: angles evaluated inside the bracket of the grid's maximum (:func:`quadrature_max_albedo`)
REFINE_POINTS = 8
# sin-spaced (dense towards grazing, where Fresnel growth happens) plus 80°–89.9°: with a sharp lobe
# the Fresnel albedo keeps growing up to the 89.9° end of the dense check (``fitkit.max_albedo``); a
# grid ending at 89° under-estimated it by ~6% (a Cornell cayman fit reached 1.037)
_THETA_GRID = tuple(sorted(
    [float(t) for t in np.arcsin(np.linspace(0.0, math.sin(math.radians(75.0)), 10))]
    + [math.radians(d) for d in (80.0, 84.0, 87.0, 88.5, 89.3, 89.9)]
))


_FOUR = 4


def _in_fours(t):
    """``t`` (n,) as (⌈n/4⌉, 4), the last row filled up with its last angle (a repeat: no new maximum)."""
    n = t.shape[0]
    pad = -n % _FOUR
    if pad:
        t = jnp.concatenate([t, jnp.broadcast_to(t[-1], (pad,))])
    return t.reshape(-1, _FOUR)


def quadrature_max_albedo(lobe, dtype, *, grid=_THETA_GRID, refine=REFINE_POINTS, radial_order=RADIAL_ORDER,
                          azimuth_order=AZIMUTH_ORDER):
    """max over θi of the reduced-order quadrature albedo (traceable): the fixed grid, then ``refine``
    evenly spaced angles inside the bracket of the grid's maximum (its two neighbours).

    The refinement points depend on the parameters only through the argmax, so the derivative flows
    through the albedo values alone. Without it a Fresnel polynomial lobe whose albedo peaks at
    θi ≈ 77° (between grid angles 58.9°, 75° and 80°) was under-estimated by 2.7 %, beyond ``MARGIN``,
    and its strict fit ended at a dense max albedo of 1.0025 (benchmarks/fit_optimum.py).
    """
    # Four angles at a time (vmapped), one loop over the grid's batches and then the refinement's: a
    # Smith-masked polynomial NDF integrates Λ at every quadrature direction, and all angles at once held
    # 1154 MiB per material in the strict phase (XLA's memory analysis of the compiled program; fit_batch of 25
    # ran out of memory), in fours 265 MiB. The refinement's batches run in the same loop as the grid's (its
    # angles chosen once the grid's are in), so the program holds one copy of the quadrature, not two: this
    # bound is traced wherever a scale is (the scan, the strict solve and its derivative, the diagnostics).
    def four(t):
        return jax.vmap(lambda a: _lobe_albedo_one(lobe, a, radial_order, azimuth_order))(t)

    theta = jnp.asarray(grid, dtype)
    G = theta.shape[0]
    if not refine:
        return jnp.max(jax.lax.map(four, _in_fours(theta)))
    nc, nf = -(-G // _FOUR), -(-refine // _FOUR)
    coarse_angles = _in_fours(theta).reshape(-1)
    steps = jnp.linspace(0.0, 1.0, refine + 2, dtype=dtype)[1:-1]

    def batch(j, values):
        coarse, fine = values
        k = jnp.argmax(coarse[:G])
        lo = theta[jnp.maximum(k - 1, 0)]
        hi = theta[jnp.minimum(k + 1, G - 1)]
        fine_angles = _in_fours(jax.lax.stop_gradient(lo + (hi - lo) * steps)).reshape(-1)
        grid_step = j < nc
        at = jnp.where(grid_step, j, j - nc) * _FOUR
        # (dynamic_slice clamps the start: the branch not taken reads a valid batch)
        angles = jnp.where(grid_step, jax.lax.dynamic_slice(coarse_angles, (at,), (_FOUR,)),
                           jax.lax.dynamic_slice(fine_angles, (at,), (_FOUR,)))
        got = four(angles)
        coarse = jnp.where(grid_step, jax.lax.dynamic_update_slice(coarse, got, (at,)), coarse)
        fine = jnp.where(grid_step, fine, jax.lax.dynamic_update_slice(fine, got, (at,)))
        return coarse, fine

    start = (jnp.full((nc * _FOUR,), -jnp.inf, dtype), jnp.full((nf * _FOUR,), -jnp.inf, dtype))
    coarse, fine = jax.lax.fori_loop(0, nc + nf, batch, start)
    return jnp.maximum(jnp.max(coarse[:G]), jnp.max(fine[:refine]))


def unit_bound(term) -> bool:
    """True for microfacet terms without Fresnel, whose max albedo is ≤ 1 by the masking normalization."""
    return term.unit_bound


def _fresnel_free_bound(term, nat, dtype):
    if term.family.closed_form_max:
        return jnp.asarray(term.base_lobe(nat).normal_albedo(), dtype)
    return jnp.ones((), dtype)


def albedo_estimate_and_bound(term, lobe, dtype, nat=None):
    """(estimate, A_l) of one term (traceable): the lobe's maximum albedo — exact (closed form), the unit
    bound, or the reduced quadrature — and the bound the energy constraint uses (the quadrature
    inflated by ``MARGIN``). One quadrature serves both."""
    if term.closed_form_max:
        value = jnp.asarray(lobe.normal_albedo(), dtype)
        return value, value
    if term.unit_bound:
        one = jnp.ones((), dtype)
        return one, one
    if isinstance(lobe, SchlickFresnel) and type(lobe.lobe) is GGX:  # the table in α (``_albedo_table``)
        value = table_max_albedo(lobe.lobe.alpha, lobe.f0, lobe.lobe.masking, dtype)
    else:
        value = quadrature_max_albedo(lobe, dtype)
    bound = MARGIN * value
    if nat is not None:
        free = _fresnel_free_bound(term, nat, dtype)
        value, bound = jnp.minimum(value, free), jnp.minimum(bound, free)
    return value, bound


def bound_without_quadrature(term, lobe) -> float | None:
    """An upper bound of one lobe's maximum directional albedo without a quadrature, or None (then measured), in
    NumPy: the export's physics check (``fitkit._energy_report.physical_violation``) on one concrete model.

    The bounds of the module docstring: the closed-form normal albedo (exact: the maximum of a lobe in N·H or R·V
    without Fresnel); 1 for a microfacet lobe without Fresnel. With Schlick's Fresnel and f0 in [0, 1],
    F ∈ [f0, 1], so the lobe's albedo is at most its base lobe's at every incidence: the base's bound; for
    GGX inside the table's range of α, also the shipped albedo table's maximum inflated by the fit's ``MARGIN``
    (``_albedo_table``, within 2·10⁻³ of the dense ``fitkit.max_albedo`` and below it × ``MARGIN``
    at random (α, f0): tests/test_albedo_table.py); the smaller of the two.
    """
    if term.closed_form_max:
        return float(lobe.normal_albedo())
    if term.unit_bound:
        return 1.0
    if not (isinstance(lobe, SchlickFresnel) and 0.0 <= float(lobe.f0) <= 1.0):
        return None
    bounds = []
    if term.family.closed_form_max:
        bounds.append(float(lobe.lobe.normal_albedo()))
    elif term.family.unit_bound:
        bounds.append(1.0)
    if type(lobe.lobe) is GGX and ALPHA_RANGE[0] <= float(lobe.lobe.alpha) <= ALPHA_RANGE[1]:
        table = table_max_albedo(float(lobe.lobe.alpha), float(lobe.f0), lobe.lobe.masking, np.float64, xp=np)
        bounds.append(MARGIN * float(table))
    return min(bounds) if bounds else None


def albedo_bound(term, lobe, dtype, nat=None):
    """A_l for one spec term and its lobe (traceable); ``nat`` its natural parameters (for Fresnel terms)."""
    return albedo_estimate_and_bound(term, lobe, dtype, nat)[1]
