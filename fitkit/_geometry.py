"""Vector helpers in the z-up local shading frame.

Conventions (used everywhere in fitkit): ``wi`` and ``wo`` are unit vectors in the
local frame, z is the surface normal, both point away from the surface. Every
helper works on one sample and broadcasts over leading axes (the last axis holds
x, y, z), so callers may pass batches or ``jax.vmap`` over them.
"""

import jax.numpy as jnp

from ._custom_types import Direction, DirectionLike, Values


def dot(a: DirectionLike, b: DirectionLike) -> Values:
    """Dot product over the last axis.

    Written out by component: a reduction over a size-3 minor axis vectorises poorly on
    XLA's CPU backend (measured: 2000 halfway vectors 0.071 ms as a reduction, 0.029 ms
    written out, float64), and these helpers run at every sample of every solver step.
    """
    a, b = jnp.asarray(a), jnp.asarray(b)
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def cos_theta(w: DirectionLike) -> Values:
    """cos θ of a direction in the local frame: its z component."""
    return jnp.asarray(w)[..., 2]


def above_horizon(wi: DirectionLike, wo: DirectionLike) -> Values:
    """True where both directions are strictly above the surface."""
    return (cos_theta(wi) > 0) & (cos_theta(wo) > 0)


def halfway(wi: DirectionLike, wo: DirectionLike) -> Direction:
    """Unit halfway vector H = (wi + wo) / |wi + wo|.

    Safe for differentiation: where wi = −wo (only possible at the horizon) it
    returns the normal instead of dividing by zero.
    """
    s = jnp.asarray(wi) + jnp.asarray(wo)
    norm2 = (s[..., 0] * s[..., 0] + s[..., 1] * s[..., 1] + s[..., 2] * s[..., 2])[..., None]
    ok = norm2 > 1e-30
    up = jnp.zeros_like(s).at[..., 2].set(1.0)
    safe = jnp.where(ok, s, up)
    return safe / jnp.sqrt(jnp.where(ok, norm2, 1.0))


def reflect(w: DirectionLike) -> Direction:
    """Mirror direction of ``w`` about the normal z: (−x, −y, z)."""
    w = jnp.asarray(w)
    return jnp.stack([-w[..., 0], -w[..., 1], w[..., 2]], axis=-1)


def from_angles(theta, phi) -> Direction:
    """Unit direction from polar angle θ (from the normal) and azimuth φ, in radians."""
    theta = jnp.asarray(theta)
    phi = jnp.asarray(phi)
    st = jnp.sin(theta)
    return jnp.stack([st * jnp.cos(phi), st * jnp.sin(phi), jnp.cos(theta)], axis=-1)


def to_angles(w: DirectionLike) -> tuple:
    """(θ, φ) in radians of a unit direction; φ in (−π, π]."""
    w = jnp.asarray(w)
    theta = jnp.arccos(jnp.clip(w[..., 2], -1.0, 1.0))
    phi = jnp.arctan2(w[..., 1], w[..., 0])
    return theta, phi
