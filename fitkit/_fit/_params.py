"""Flat parameter vector <-> Model, with the energy constraint built in.

Layout of the flat (unconstrained) vector θ for a spec of L lobes and C channels::

    [shape block of lobe 0 | … | shape block of lobe L−1 | r (L × C), row-major]

``energy="strict"``: t_{·,c} = softmax(r_{0,c} … r_{L−1,c}, 0)[:L], so t ≥ 0 and
Σ_l t_{l,c} < 1 (the last entry is the unused energy), and scale_{l,c} = t_{l,c}/A_l with
A_l the albedo bound of ``_energy``: every channel's max albedo over incidence is < 1
for every θ, so the fit never leaves the physical set and nothing is clipped after.
``energy="none"``: scale_{l,c} = exp(r_{l,c}) / A_l (non-negative, unbounded).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._model import Model
from ._energy import albedo_bound

ENERGY_MODES = ("strict", "none")


def check_energy(energy):
    if energy not in ENERGY_MODES:
        raise ValueError(f"fit(energy={energy!r}) must be one of {ENERGY_MODES}")


def split(spec, raw, n_channels):
    shapes = [raw[s] for s in spec.shape_slices()]
    r = raw[spec.n_shape:].reshape(len(spec.terms), n_channels)
    return shapes, r


def fractions(r, energy):
    """t (L, C): fraction of the energy budget per lobe and channel."""
    if energy == "strict":
        full = jnp.concatenate([r, jnp.zeros((1, r.shape[1]), r.dtype)], axis=0)
        return jax.nn.softmax(full, axis=0)[:-1]
    return jnp.exp(r)


def lobes_and_scales(spec, raw, n_channels, energy):
    """(lobes, naturals, bounds (L,), weights (L, C)) for a raw vector (traceable)."""
    shapes, r = split(spec, raw, n_channels)
    naturals = [term.natural(s) for term, s in zip(spec.terms, shapes)]
    lobes = [term.lobe_from_natural(nat) for term, nat in zip(spec.terms, naturals)]
    bounds = jnp.stack([albedo_bound(term, lobe, raw.dtype) for term, lobe in zip(spec.terms, lobes)])
    weights = fractions(r, energy) / bounds[:, None]
    return lobes, naturals, bounds, weights


def model_from_params(spec, raw, n_channels, *, energy="strict", channels=None) -> Model:
    check_energy(energy)
    lobes, _, _, weights = lobes_and_scales(spec, raw, n_channels, energy)
    return Model(lobes, weights, channels=channels)


def natural_vector(spec, raw, n_channels, energy):
    """All constrained parameters as one vector: shapes, then scales (L × C)."""
    _, naturals, _, weights = lobes_and_scales(spec, raw, n_channels, energy)
    return jnp.concatenate(naturals + [weights.reshape(-1)])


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


def raw_scales_from_fractions(t, energy):
    """Inverse of :func:`fractions` for an initial guess t (L, C)."""
    if energy == "strict":
        total = jnp.sum(t, axis=0, keepdims=True)
        t = t * jnp.minimum(1.0, 0.95 / jnp.maximum(total, 1e-30))
        slack = 1.0 - jnp.sum(t, axis=0, keepdims=True)
        return jnp.log(t) - jnp.log(slack)
    return jnp.log(t)
