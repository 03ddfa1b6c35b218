"""Vector helpers in the z-up local shading frame.

Conventions (used everywhere in fitkit): ``wi`` and ``wo`` are unit vectors in the
local frame, z is the surface normal, both point away from the surface. Every
helper works on one sample and broadcasts over leading axes (the last axis holds
x, y, z), so callers may pass batches or ``jax.vmap`` over them.
"""

import math

import jax.numpy as jnp
import numpy as np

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


# -- isotropic coordinates of direction pairs (the scene side's tables and the report) ------------


def orthonormal_basis(n, xp=jnp):
    """Unit vectors (t, b) with (t, b, n) a right-handed orthonormal frame about unit normals n (…, 3), without
    a branch or a near-zero division (Duff et al. 2017, "Building an orthonormal basis, revisited", JCGT 6(1),
    listing 3). ``xp``: ``jax.numpy`` (traceable) or ``numpy``."""
    sign = xp.where(n[..., 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n[..., 2])
    b = n[..., 0] * n[..., 1] * a
    t = xp.stack([1.0 + sign * n[..., 0] ** 2 * a, sign * b, -sign * n[..., 0]], axis=-1)
    bb = xp.stack([b, sign + n[..., 1] ** 2 * a, -n[..., 1]], axis=-1)
    return t, bb


def reduced_angles(wi, wo, xp=np):
    """(θi, θo, |φi − φo| folded to [0, π]) of direction pairs; φ difference 0 at the pole (NumPy or ``xp``)."""
    ti = xp.arccos(xp.clip(wi[..., 2], -1.0, 1.0))
    to = xp.arccos(xp.clip(wo[..., 2], -1.0, 1.0))
    cross = wi[..., 0] * wo[..., 1] - wi[..., 1] * wo[..., 0]
    dot = wi[..., 0] * wo[..., 0] + wi[..., 1] * wo[..., 1]
    pd = xp.arctan2(xp.abs(cross), dot)  # |φi − φo| folded to [0, π]; 0 at the pole
    return ti, to, pd


def half_diff_angles(wi, wo, xp=np):
    """Rusinkiewicz (1998) halfway/difference angles (θh, θd, φd), φd folded to [0, π/2].

    θh is the angle of h = (wi + wo)/|wi + wo| from the normal; d is wi in the frame that
    takes h to the pole (rotate by −φh about z, then by −θh about y); θd, φd are its polar
    angles. An isotropic BRDF is even in φd (mirror symmetry) and π-periodic in φd
    (reciprocity: wi ↔ wo maps φd to φd + π), so φd is folded to [0, π/2].
    """
    h = wi + wo
    hn = xp.sqrt(xp.sum(h * h, axis=-1))
    h = h / xp.where(hn > 0, hn, 1.0)[..., None]
    th = xp.arccos(xp.clip(h[..., 2], -1.0, 1.0))
    ph = xp.arctan2(h[..., 1], h[..., 0])
    cp, sp, ct, st = xp.cos(ph), xp.sin(ph), xp.cos(th), xp.sin(th)
    x1 = cp * wi[..., 0] + sp * wi[..., 1]
    y1 = -sp * wi[..., 0] + cp * wi[..., 1]
    x2 = ct * x1 - st * wi[..., 2]
    z2 = st * x1 + ct * wi[..., 2]
    td = xp.arccos(xp.clip(z2, -1.0, 1.0))
    pd = xp.abs(xp.arctan2(y1, x2))  # [0, π]
    pd = xp.minimum(pd, math.pi - pd)  # [0, π/2]
    return th, td, pd


def half_diff_dirs(th, td, pd):
    """(wi, wo) (NumPy, φh = 0) of halfway/difference angles: the inverse of :func:`half_diff_angles`."""
    d = np.stack([np.sin(td) * np.cos(pd), np.sin(td) * np.sin(pd), np.cos(td)], axis=-1)
    ct, st = np.cos(th), np.sin(th)
    wi = np.stack([ct * d[:, 0] + st * d[:, 2], d[:, 1], -st * d[:, 0] + ct * d[:, 2]], axis=-1)
    h = np.stack([st, np.zeros_like(th), ct], axis=-1)
    wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    return wi, wo
