"""Flat parameter vector <-> Model.

Layout of the flat (unconstrained) vector for a spec of L lobes and C channels::

    [shape block of lobe 0 | … | shape block of lobe L−1 | r (L × C), row-major]

The shape blocks map to constrained shape parameters through each family's record
(``fitkit._families``). The scales: weight_{l,c} = exp(r_{l,c}) / N_l with N_l the lobe's
*normalizer* (:func:`normalizer`): its closed-form normal albedo when it has one (the lobe
without Fresnel for ``:fresnel`` terms), else 1. N_l bounds the lobe's maximum albedo over
incidence from above (the closed-form families peak at normal incidence and F ≤ 1; microfacet
lobes have albedo ≤ 1), so exp(r_{l,c}) is an upper bound of the share of channel c's energy
held by lobe l, and it costs no quadrature. This is the layout of ``FitResult.params`` for
every energy mode; ``energy="strict"`` is how the fit was solved (``fitkit._fit._core``), not
a different layout.

The strict solve (``_core``) uses the budget parametrisation t_{·,c} = softmax(ρ_{·,c}, 0)[:L]
(Σ_l t_{l,c} < 1) with weight = t / A_l and A_l the tight bound of ``_energy.albedo_bound``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._model import Model
from ._validate import validate_method

ENERGY_MODES = ("strict", "none")


def check_energy(energy, owner: str = "fit"):
    validate_method(energy, ENERGY_MODES, owner, "energy")


def split(spec, raw, n_channels):
    shapes = [raw[s] for s in spec.shape_slices()]
    r = raw[spec.n_shape:].reshape(len(spec.terms), n_channels)
    return shapes, r


def naturals_of(spec, theta):
    return [term.natural(theta[sl]) for term, sl in zip(spec.terms, spec.shape_slices())]


def lobes_of(spec, naturals):
    return [term.lobe_from_natural(nat) for term, nat in zip(spec.terms, naturals)]


def normalizer(term, nat, dtype):
    """N_l: the closed-form normal albedo of the term's lobe without Fresnel, or 1 (see the module docstring)."""
    if term.family.closed_form_max:
        return jnp.asarray(term.base_lobe(nat).normal_albedo(), dtype)
    return jnp.ones((), dtype)


def normalizers(spec, naturals, dtype):
    return jnp.stack([normalizer(t, nat, dtype) for t, nat in zip(spec.terms, naturals)])


def lobes_and_scales(spec, raw, n_channels):
    """(lobes, naturals, normalizers (L,), weights (L, C)) of a flat vector (traceable)."""
    shapes, r = split(spec, raw, n_channels)
    naturals = [term.natural(s) for term, s in zip(spec.terms, shapes)]
    lobes = lobes_of(spec, naturals)
    norm = normalizers(spec, naturals, raw.dtype)
    return lobes, naturals, norm, jnp.exp(r) / norm[:, None]


def model_from_params(spec, raw, n_channels, *, channels=None) -> Model:
    lobes, _, _, weights = lobes_and_scales(spec, raw, n_channels)
    return Model(lobes, weights, channels=channels)


def raw_scales(weights, norm):
    """r (L, C) of weights, the inverse of :func:`lobes_and_scales`' map (weight 0 → exp(−354) in float64)."""
    small = jnp.finfo(weights.dtype).tiny ** 0.5
    return jnp.log(jnp.maximum(weights * norm[:, None], small))


def budget_fractions(rho):
    """t (L, C) = softmax(ρ, 0)[:L] per channel: Σ_l t_{l,c} < 1 (the last entry is the unused energy)."""
    full = jnp.concatenate([rho, jnp.zeros((1, rho.shape[1]), rho.dtype)], axis=0)
    return jax.nn.softmax(full, axis=0)[:-1]


def budget_raw(t):
    """ρ of budget fractions t (L, C) with Σt < 1 (the inverse of :func:`budget_fractions`)."""
    small = jnp.finfo(t.dtype).tiny ** 0.5
    slack = jnp.maximum(1.0 - jnp.sum(t, axis=0, keepdims=True), small)
    return jnp.log(jnp.maximum(t, small)) - jnp.log(slack)


def natural_names(spec, n_channels):
    names = []
    for k, term in enumerate(spec.terms):
        names += [f"{k}:{term}.{n}" for n in term.shape_names()]
    for k, term in enumerate(spec.terms):
        names += [f"{k}:{term}.scale[{c}]" for c in range(n_channels)]
    return tuple(names)


def at_bound(spec, raw):
    flags = [term.at_bound(raw[s]) for term, s in zip(spec.terms, spec.shape_slices())]
    return jnp.any(jnp.stack([jnp.asarray(f) for f in flags]))
