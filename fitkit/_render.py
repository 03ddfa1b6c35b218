"""Render a unit sphere of a material under a scene; a data-derived reference render.

:func:`render_sphere` shades an orthographic view of a unit sphere: per pixel the normal
n, the view direction wo = +z (camera frame, see :mod:`fitkit._scene`), an orthonormal
frame at n (Duff et al. 2017), and the reflected radiance

    L(wo) = Σ_lights f(wi, wo) cos θi E_light  +  ∫ f(wi, wo) L_env(wi) cos θi dωi.

The environment integral uses one fixed, deterministic set of directions per pixel
(a rank-1 R2 lattice, Roberts 2018), drawn from a mixture of a cosine lobe about n and
power-cosine lobes cos^k about the mirror direction (k = 8, 64, 512, 4096), combined
with the balance heuristic over the whole mixture (Veach & Guibas 1995, the
"deterministic mixture" estimator) — unbiased for any lobe; a white furnace reproduces
the directional albedo to about 1% (tests/test_render.py). No
per-pixel Python: the shading is jitted and vmapped in pixel batches.

:func:`render_sphere_from_samples` renders the *measured* material: the samples are
reduced by isotropy (θi, θo, φd = |φi − φo|) and reciprocity (each sample also counts
as (wo, wi)), interpolated by inverse-distance weighting (Shepard 1968) onto a regular
(θi, θo, φd) table in a chord metric that is smooth at the pole, and looked up
trilinearly. A table node is *covered* when a sample lies within a radius of it; a pixel
is covered when at least ``min_coverage`` of its rendered radiance comes from covered
configurations. This is the reference a fitted model is compared with (issue 8).

References
----------
Duff, T. et al. (2017). Building an orthonormal basis, revisited. JCGT 6(1).
Roberts, M. (2018). The unreasonable effectiveness of quasirandom sequences (the R2 sequence).
Veach, E. & Guibas, L. (1995). Optimally combining sampling techniques for Monte Carlo
rendering. SIGGRAPH (the balance heuristic).
Shepard, D. (1968). A two-dimensional interpolation function for irregularly-spaced data.
Rusinkiewicz, S. (1998). A new change of variables for efficient BRDF representation.
"""

from __future__ import annotations

import math
import re
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._lobes import AbstractLobe
from ._scene import Scene, environment_radiance, load_scene
from ._validate import validate_method
from .io import spectral_to_rgb_matrix

__all__ = ["render_sphere", "render_sphere_from_samples", "sphere_alpha", "sphere_normals", "TabulatedBRDF",
           "tabulate_samples", "ReferenceRender", "rgb_view", "TABULATION_METHODS",
           "DEFAULT_TABULATION"]

#: Mixture of the environment sampler: (kind, exponent, fraction).
_MIXTURE = (("cosine", 1, 0.25), ("power", 8, 0.1875), ("power", 64, 0.1875), ("power", 512, 0.1875),
            ("power", 4096, 0.1875))
_BATCH = 128  # pixels per vmapped batch
_WAVELENGTH = re.compile(r"^\s*(\d+(?:\.\d*)?)\s*nm\s*$", re.IGNORECASE)


# -- channels -----------------------------------------------------------------------------


def _channels_of(brdf):
    if isinstance(brdf, AbstractLobe):
        return ("c0",)
    ch = getattr(brdf, "channels", None)
    if ch is None:
        raise TypeError(f"render_sphere(brdf=...) must be a fitkit Model, lobe or TabulatedBRDF, "
                        f"got {type(brdf).__name__}")
    return tuple(ch)


def rgb_matrix_for(channels, *, owner: str = "render_sphere"):
    """(C, 3) matrix from C channels to linear sRGB: None for RGB, ones for grey, CIE for spectra."""
    channels = tuple(channels)
    if len(channels) == 3:
        return None
    if len(channels) == 1:
        return np.ones((1, 3))
    wl = []
    for name in channels:
        m = _WAVELENGTH.match(str(name))
        if m is None:
            raise ValueError(f"{owner}: {len(channels)} channels {channels[:4]}...; expected 1 (grey), 3 (RGB) or "
                             f"wavelength channels named like '400nm' (got {name!r})")
        wl.append(float(m.group(1)))

    return np.asarray(spectral_to_rgb_matrix(np.array(wl)), dtype=float)


class _RGBView(eqx.Module):
    brdf: object
    matrix: object  # (C, 3) or None
    lobe: bool = eqx.field(static=True)

    def __call__(self, wi, wo):
        v = self.brdf(wi, wo)
        if self.lobe:
            v = v[..., None]
        if self.matrix is None:
            return v
        return jnp.tensordot(v, jnp.asarray(self.matrix, v.dtype), axes=1)


def rgb_view(brdf):
    """``brdf`` as a callable (wi, wo) → linear sRGB (..., 3) (grey and spectral converted)."""
    if isinstance(brdf, _RGBView):
        return brdf
    m = rgb_matrix_for(_channels_of(brdf))
    return _RGBView(brdf, None if m is None else jnp.asarray(m), isinstance(brdf, AbstractLobe))


# -- geometry -----------------------------------------------------------------------------


def sphere_normals(size: int):
    """Normals (size, size, 3) of the orthographic unit sphere (zeros outside) and the disc mask."""
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 8 <= size <= 4096:
        raise ValueError(f"render_sphere(size={size!r}) must be an integer in [8, 4096]")
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)
    r2 = x * x + y * y
    inside = r2 < 1.0
    z = np.sqrt(np.clip(1.0 - r2, 0.0, 1.0))
    n = np.stack([x, y, z], axis=-1) * inside[..., None]
    return n, inside


def sphere_alpha(size: int, scene="studio") -> np.ndarray:
    """Visible-pixel mask (size, size) bool: on the sphere and inside the scene's view range."""
    scene = load_scene(scene)
    n, inside = sphere_normals(size)
    theta_o = np.degrees(np.arccos(np.clip(n[..., 2], -1.0, 1.0)))
    return inside & (theta_o >= scene.min_angle) & (theta_o <= scene.max_angle)


def _frame(n):
    """Orthonormal t, b with (t, b, n) right-handed (Duff et al. 2017, listing 3)."""
    sign = jnp.where(n[..., 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n[..., 2])
    b = n[..., 0] * n[..., 1] * a
    t = jnp.stack([1.0 + sign * n[..., 0] ** 2 * a, sign * b, -sign * n[..., 0]], axis=-1)
    bb = jnp.stack([b, sign + n[..., 1] ** 2 * a, -n[..., 1]], axis=-1)
    return t, bb


def _local(w, t, b, n):
    return jnp.stack([w @ t, w @ b, w @ n], axis=-1)


# -- environment sampler ------------------------------------------------------------------


def _r2(count: int, offset: int) -> np.ndarray:
    """``count`` points of the R2 sequence in [0, 1)² (Roberts 2018), starting at ``offset``."""
    g = 1.32471795724474602596
    k = np.arange(offset, offset + count, dtype=np.float64)
    return np.stack([(0.5 + k / g) % 1.0, (0.5 + k / g**2) % 1.0], axis=-1)


def _sampler_plan(total: int):
    """Per-component unit-square points, (kind, k, points) with counts summing to ``total``."""
    counts = [int(round(frac * total)) for _, _, frac in _MIXTURE]
    counts[0] += total - sum(counts)
    plan, offset = [], 0
    for (kind, k, _), cnt in zip(_MIXTURE, counts):
        plan.append((kind, k, cnt, _r2(cnt, offset)))
        offset += cnt
    return plan


def _sampler_local(total: int):
    """Fixed local directions of each component (NumPy): [(kind, k, (cnt, 3) unit vectors)]."""
    out = []
    for kind, k, cnt, pts in _sampler_plan(total):
        u, v = pts[:, 0], pts[:, 1]
        cos_a = np.sqrt(1.0 - u) if kind == "cosine" else (1.0 - u) ** (1.0 / (k + 1.0))
        sin_a = np.sqrt(np.clip(1.0 - cos_a**2, 0.0, 1.0))
        phi = 2.0 * math.pi * v
        out.append((kind, k, cnt, np.stack([sin_a * np.cos(phi), sin_a * np.sin(phi), cos_a], axis=-1)))
    return out


def _env_pixel(brdf, env, plan, total, n, wo):
    """Environment term of one pixel (normal n, view wo; world frame)."""
    dt = n.dtype
    t, b = _frame(n)
    r = 2.0 * jnp.sum(n * wo) * n - wo
    tr, br = _frame(r)
    dirs = []
    for kind, k, cnt, loc in plan:
        basis = jnp.stack([t, b, n]) if kind == "cosine" else jnp.stack([tr, br, r])
        dirs.append(jnp.asarray(loc, dt) @ basis)
    w = jnp.concatenate(dirs, axis=0)  # (total, 3)
    cos_i = w @ n
    cos_r = jnp.clip(w @ r, 0.0, None)
    pdf = 0.0
    for kind, k, cnt, _ in plan:
        frac = cnt / total
        if kind == "cosine":
            pdf = pdf + frac * jnp.clip(cos_i, 0.0, None) / math.pi
        else:
            pdf = pdf + frac * (k + 1.0) / (2.0 * math.pi) * cos_r**k
    ok = (cos_i > 0) & (pdf > 0)
    wi_l = _local(w, t, b, n)
    wo_l = jnp.broadcast_to(_local(wo, t, b, n), wi_l.shape)
    f = brdf(wi_l, wo_l)  # (total, 3)
    L = environment_radiance(env, w)
    weight = jnp.where(ok, cos_i / jnp.where(ok, pdf, 1.0), 0.0)
    return jnp.sum(f * L * weight[:, None], axis=0) / total


def _lights_pixel(brdf, lights, n, wo):
    t, b = _frame(n)
    wo_l = _local(wo, t, b, n)
    out = jnp.zeros(3, n.dtype)
    for light in lights:
        vec = jnp.asarray(light.vector, n.dtype)
        if light.type == "directional":
            wi, scale = vec, 1.0
        else:
            d = vec - n  # the surface point of a unit sphere is its normal
            d2 = jnp.sum(d * d)
            wi, scale = d / jnp.sqrt(d2), 1.0 / d2
        wi_l = _local(wi, t, b, n)
        cos_i = jnp.clip(wi_l[2], 0.0, None)
        f = brdf(wi_l, wo_l)
        out = out + f * cos_i * scale * jnp.asarray(light.rgb, n.dtype)
    return out


@eqx.filter_jit
def _shade(brdf, scene: Scene, normals):
    wo = jnp.asarray([0.0, 0.0, 1.0], normals.dtype)
    plan = None if scene.environment is None else _sampler_local(scene.environment.samples)

    def one(n):
        out = _lights_pixel(brdf, scene.lights, n, wo)
        if plan is not None:
            out = out + _env_pixel(brdf, scene.environment, plan, scene.environment.samples, n, wo)
        return out

    return jax.lax.map(one, normals, batch_size=_BATCH)


def _render(brdf, scene, size):
    alpha = sphere_alpha(size, scene)
    normals, _ = sphere_normals(size)
    dtype = jnp.result_type(float)
    pix = jnp.asarray(normals[alpha], dtype)
    img = np.zeros((size, size, 3), dtype=np.dtype(dtype))
    if pix.shape[0]:
        img[alpha] = np.asarray(_shade(brdf, scene, pix))
    return img, alpha


def render_sphere(brdf, scene="studio", *, size: int = 128) -> np.ndarray:
    """Linear RGB radiance of an orthographic unit sphere of ``brdf`` under ``scene``.

    Parameters
    ----------
    brdf : fitkit.Model, fitkit lobe or TabulatedBRDF
        One channel renders grey; spectral channels (named like ``"400nm"``) are
        converted to linear sRGB (CIE 1931 2°, D65; :func:`fitkit.io.spectral_to_rgb_matrix`)
        before shading, since the scene's lights are RGB.
    scene : str, path or Scene
        A preset name, a JSON scene file or a :class:`fitkit.Scene` (:func:`fitkit.load_scene`).
    size : int
        Image width and height in pixels.

    Returns
    -------
    ndarray (size, size, 3)
        Linear radiance (W/m²/sr for irradiance in W/m²); exposure is *not* applied.
        Pixels off the sphere or outside the scene's view range are 0; the matching
        mask is :func:`fitkit.sphere_alpha`.

    Notes
    -----
    Directional light: f(wi, wo) cos θi E; point light: f cos θi I/d². The environment
    integral uses ``scene.environment.samples`` fixed directions per pixel (module
    docstring): a white furnace (radiance 1) shows the directional albedo a(θo).
    """
    scene = load_scene(scene)
    img, _ = _render(rgb_view(brdf), scene, size)
    return img


# -- tabulated (measured) BRDF ------------------------------------------------------------


def _reduced_angles(wi, wo, xp):
    ti = xp.arccos(xp.clip(wi[..., 2], -1.0, 1.0))
    to = xp.arccos(xp.clip(wo[..., 2], -1.0, 1.0))
    cross = wi[..., 0] * wo[..., 1] - wi[..., 1] * wo[..., 0]
    dot = wi[..., 0] * wo[..., 0] + wi[..., 1] * wo[..., 1]
    pd = xp.arctan2(xp.abs(cross), dot)  # |φi − φo| folded to [0, π]; 0 at the pole
    return ti, to, pd


def _half_diff_angles(wi, wo, xp):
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


def _half_diff_dirs(th, td, pd):
    """(wi, wo) (NumPy, φh = 0) of halfway/difference angles: the inverse of :func:`_half_diff_angles`."""
    d = np.stack([np.sin(td) * np.cos(pd), np.sin(td) * np.sin(pd), np.cos(td)], axis=-1)
    ct, st = np.cos(th), np.sin(th)
    wi = np.stack([ct * d[:, 0] + st * d[:, 2], d[:, 1], -st * d[:, 0] + ct * d[:, 2]], axis=-1)
    h = np.stack([st, np.zeros_like(th), ct], axis=-1)
    wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    return wi, wo


def _features(ti, to, pd):
    """Chord-metric embedding of an isotropic configuration (wo rotated to φo = 0)."""
    return np.stack([np.sin(ti) * np.cos(pd), np.sin(ti) * np.sin(pd), np.cos(ti), np.sin(to), np.cos(to)], axis=-1)


#: Weight of the warped halfway coordinate u = √(θh / 90°) in the half/difference metric
#: (u spans [0, 1], θd spans [0, π/2]): chosen by the held-out error of
#: benchmarks/reference_error.py.
_HALF_WEIGHT = 8.0


def _half_features(u, td, pd):
    """Euclidean embedding of (u = √(θh/90°), θd, φd ∈ [0, π/2]), continuous where φd is undefined.

    φd is meaningless at θh = 0 and at θd = 0 (Rusinkiewicz 1998, §3): it enters through a
    disc of radius ρ = u sin θd at angle 2φd (mirror-folded, so 2φd ∈ [0, π]).
    """
    rho = u * np.sin(td)
    return np.stack([_HALF_WEIGHT * u, td, rho * np.cos(2.0 * pd), rho * np.sin(2.0 * pd)], axis=-1)


def _grid_coords(param, wi, wo, xp):
    """Fractional table coordinates in [0, 1]³ of (wi, wo) for a table parametrisation."""
    if param == "angles":
        ti, to, pd = _reduced_angles(wi, wo, xp)
        return ti / (math.pi / 2), to / (math.pi / 2), pd / math.pi
    th, td, pd = _half_diff_angles(wi, wo, xp)
    return xp.sqrt(xp.clip(th / (math.pi / 2), 0.0, 1.0)), td / (math.pi / 2), pd / (math.pi / 2)


class TabulatedBRDF(eqx.Module):
    """A BRDF tabulated on a regular grid of isotropic coordinates, looked up trilinearly (jit-safe).

    ``param="angles"``: ``values`` (T, T, P, C) over θi, θo ∈ [0, π/2] and φd = |φi − φo| ∈
    [0, π]. ``param="halfdiff"``: over u = √(θh / 90°) ∈ [0, 1] (the square-root warp of
    Matusik et al. 2003, which puts nodes near the specular peak), θd ∈ [0, π/2] and
    φd ∈ [0, π/2] (Rusinkiewicz 1998; reciprocity and mirror symmetry folded). ``covered``
    (T, T, P) is 1 where a measured sample lies within the coverage radius of the node.
    Build one from samples with :func:`tabulate_samples`. Zero below the horizon.
    """

    values: object
    covered: object
    channels: tuple = eqx.field(static=True)
    param: str = eqx.field(static=True, default="angles")
    #: Optional smooth trend (a callable (wi, wo) → (..., C) in the table's channels): the table
    #: then holds the samples' residuals from it and a lookup returns max(trend + residual, 0).
    trend: object = None

    def _lookup(self, grid, wi, wo):
        gi, go, gp = _grid_coords(self.param, wi, wo, jnp)
        T1, T2, P = grid.shape[0], grid.shape[1], grid.shape[2]
        fi = jnp.clip(gi * (T1 - 1), 0.0, T1 - 1.0)
        fo = jnp.clip(go * (T2 - 1), 0.0, T2 - 1.0)
        fp = jnp.clip(gp * (P - 1), 0.0, P - 1.0)
        i0 = jnp.clip(jnp.floor(fi).astype(jnp.int32), 0, T1 - 2)
        j0 = jnp.clip(jnp.floor(fo).astype(jnp.int32), 0, T2 - 2)
        k0 = jnp.clip(jnp.floor(fp).astype(jnp.int32), 0, P - 2)
        a, b, c = fi - i0, fo - j0, fp - k0
        extra = grid.ndim - 3
        out = 0.0
        for di in (0, 1):
            for dj in (0, 1):
                for dk in (0, 1):
                    wgt = (a if di else 1 - a) * (b if dj else 1 - b) * (c if dk else 1 - c)
                    val = grid[i0 + di, j0 + dj, k0 + dk]
                    out = out + jnp.reshape(wgt, wgt.shape + (1,) * extra) * val
        above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        return jnp.where(jnp.reshape(above, above.shape + (1,) * extra), out, 0.0)

    def __call__(self, wi, wo):
        out = self._lookup(jnp.asarray(self.values), wi, wo)
        if self.trend is None:
            return out
        above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        total = jnp.maximum(out + self.trend(wi, wo), 0.0)
        return jnp.where(above[..., None], total, 0.0)

    def coverage(self, wi, wo):
        """Interpolated coverage in [0, 1] at (wi, wo)."""
        return self._lookup(jnp.asarray(self.covered), wi, wo)


def _idw(feat, data, q, neighbours, log):
    """Shepard (1968) inverse-distance weights 1/(d² + 10⁻⁶) over the nearest ``neighbours``.

    ``log``: average log(v + ε) and exponentiate (a weighted geometric mean), ε = 10⁻³ × the
    channel's mean |value|: a peak sample no longer lifts its far neighbours linearly.
    Returns (values (Q, C), distance to the nearest sample (Q,)).
    """
    from scipy.spatial import cKDTree

    k = int(min(neighbours, feat.shape[0]))
    dist, idx = cKDTree(feat).query(q, k=k)
    dist, idx = dist.reshape(len(q), k), idx.reshape(len(q), k)
    w = 1.0 / (dist**2 + 1e-6)
    w = w / np.sum(w, axis=1, keepdims=True)
    if not log:
        return np.einsum("qk,qkc->qc", w, data[idx]), dist[:, 0]
    eps = 1e-3 * np.maximum(np.mean(np.abs(data), axis=0), 1e-30)
    lg = np.log(np.clip(data, 0.0, None) + eps)
    return np.exp(np.einsum("qk,qkc->qc", w, lg[idx])) - eps, dist[:, 0]


def _default_radius(feat_one):
    """Twice the median spacing between distinct configurations, clipped to [0.03, 0.35].

    Configurations that coincide in the isotropic (θi, θo, |φi − φo|) embedding count once:
    a grid symmetric in azimuth (an RGL table holds φ and −φ) would otherwise have every
    sample a twin at distance 0, and the radius would fall to its floor for dense data.
    """
    from scipy.spatial import cKDTree

    distinct = np.unique(np.round(feat_one, 6), axis=0)  # a twin differs by float32 rounding (~1e-9)
    if len(distinct) < 2:
        return 0.35
    d, _ = cKDTree(distinct).query(distinct, k=2)
    return float(np.clip(2.0 * np.median(d[:, 1]), 0.03, 0.35))


def _tabulate_angles(wi, wo, vals, T, P, neighbours, radius, log):
    """IDW onto (θi, θo, φd) in the chord metric; reciprocity by doubling the samples."""
    ti, to, pd = _reduced_angles(wi, wo, np)
    feat = np.concatenate([_features(ti, to, pd), _features(to, ti, pd)])
    data = np.concatenate([vals, vals])
    if radius is None:
        radius = _default_radius(_features(ti, to, pd))
    gt = np.linspace(0.0, math.pi / 2, T)
    gp = np.linspace(0.0, math.pi, P)
    GI, GO, GP = np.meshgrid(gt, gt, gp, indexing="ij")
    table, d0 = _idw(feat, data, _features(GI.ravel(), GO.ravel(), GP.ravel()), neighbours, log)
    covered = (d0 <= radius).astype(float).reshape(T, T, P)
    table = table.reshape(T, T, P, -1)
    # The chord metric is not exactly symmetric under wi ↔ wo: make the table reciprocal.
    table = 0.5 * (table + table.transpose(1, 0, 2, 3))
    covered = np.maximum(covered, covered.transpose(1, 0, 2))
    return table, covered, "angles"


def _tabulate_halfdiff(wi, wo, vals, T, P, neighbours, radius, log):
    """IDW onto (√θh, θd, φd) (Rusinkiewicz 1998); reciprocity is built into the coordinates."""
    th, td, pd = _half_diff_angles(wi, wo, np)
    feat = _half_features(np.sqrt(np.clip(th / (math.pi / 2), 0.0, 1.0)), td, pd)
    gu = np.linspace(0.0, 1.0, T)
    gd = np.linspace(0.0, math.pi / 2, T)
    gp = np.linspace(0.0, math.pi / 2, P)
    GU, GD, GP = np.meshgrid(gu, gd, gp, indexing="ij")
    GU, GD, GP = GU.ravel(), GD.ravel(), GP.ravel()
    table, _ = _idw(feat, vals, _half_features(GU, GD, GP), neighbours, log)
    # Coverage in the (θi, θo, φd) chord metric, as for "idw": a property of the data, the
    # same pixels whatever the interpolant. Nodes below the horizon are not covered.
    ti, to, pdr = _reduced_angles(wi, wo, np)
    feat_c = np.concatenate([_features(ti, to, pdr), _features(to, ti, pdr)])
    if radius is None:
        radius = _default_radius(_features(ti, to, pdr))
    nwi, nwo = _half_diff_dirs(GU**2 * (math.pi / 2), GD, GP)
    nti, nto, npd = _reduced_angles(nwi, nwo, np)
    _, d0 = _idw(feat_c, np.zeros((len(feat_c), 1)), _features(nti, nto, npd), 1, False)
    covered = (d0 <= radius) & (nwi[:, 2] > 0) & (nwo[:, 2] > 0)
    return table.reshape(T, T, P, -1), covered.astype(float).reshape(T, T, P), "halfdiff"


#: Reference interpolants by name (:func:`tabulate_samples`): the table's parametrisation and
#: whether inverse-distance weighting averages values or their logarithms.
TABULATION_METHODS = {
    "idw": lambda *a: _tabulate_angles(*a, log=False),
    "idw_log": lambda *a: _tabulate_angles(*a, log=True),
    "halfdiff": lambda *a: _tabulate_halfdiff(*a, log=False),
    "halfdiff_log": lambda *a: _tabulate_halfdiff(*a, log=True),
}

#: The default of :func:`tabulate_samples` (chosen by benchmarks/reference_error.py).
DEFAULT_TABULATION = "halfdiff"


# one compiled evaluation per BRDF structure and sample shape (a fresh lambda per call would recompile)
_evaluate = eqx.filter_jit(lambda brdf, wi, wo: brdf(wi, wo))


def tabulate_samples(samples, *, resolution=(46, 61), neighbours: int = 8, radius: float | None = None,
                     rgb: bool = True, method: str | None = None, trend=None) -> TabulatedBRDF:
    """Interpolate samples onto a table of isotropic coordinates (NumPy/SciPy; once, outside jit).

    Parameters
    ----------
    samples : fitkit.Samples
    resolution : (int, int)
        Nodes along the first two axes (θi and θo over [0°, 90°], or u = √(θh/90°) and θd)
        and along φd (over [0°, 180°], or [0°, 90°] for the half/difference table).
    neighbours : int
        Inverse-distance weighting over this many nearest samples, weights 1/(d² + ε²)
        with ε = 10⁻³ (Shepard 1968), in the metric of the method.
    radius : float, optional
        Coverage radius (in the method's metric; ≈ radians). Default: 2 × the median
        distance of a sample to its nearest other sample, clipped to [0.03, 0.35].
    rgb : bool
        Convert spectral or grey values to linear sRGB first (linear interpolation
        commutes with conversion after the lookup; the log methods interpolate the RGB).
    method : str, optional
        One of :data:`TABULATION_METHODS` (default :data:`DEFAULT_TABULATION`):
        ``"idw"`` — (θi, θo, φd) table, chord metric, reciprocity by doubling the samples;
        ``"idw_log"`` — the same averaging log(value + ε);
        ``"halfdiff"`` — (√θh, θd, φd) table and metric (Rusinkiewicz 1998), where a
        specular peak is a function of θh mostly, so samples at other θi inform it;
        ``"halfdiff_log"`` — the same averaging log(value + ε).
        docs/report.md reports the held-out error of each.
    trend : fitkit.Model, optional
        A smooth model fitted to the same samples ("regression kriging": trend plus
        interpolated residual, e.g. Hengl et al. 2007). The table then interpolates the
        residuals y − trend, and a lookup returns max(trend + residual, 0): it still passes
        through the samples, and between sparse samples of a sharp peak it follows the trend's
        shape instead of averaging the peak into its neighbours. docs/select.md measures it.
    """
    method = DEFAULT_TABULATION if method is None else method
    validate_method(method, TABULATION_METHODS, "tabulate_samples", "method")
    T, P = (int(r) for r in resolution)
    if T < 2 or P < 2:
        raise ValueError(f"tabulate_samples(resolution={resolution!r}) needs at least 2 nodes per axis")
    wi, wo = np.asarray(samples.wi, float), np.asarray(samples.wo, float)
    vals = np.asarray(samples.values, float)
    channels = tuple(samples.channels)
    if rgb:
        m = rgb_matrix_for(channels, owner="render_sphere_from_samples")
        if m is not None:
            vals, channels = vals @ m, ("r", "g", "b")
    trend_rgb = None
    if trend is not None:
        if method.endswith("_log"):
            raise ValueError(f"tabulate_samples(method={method!r}, trend=...): residuals from a trend can be "
                             "negative; use a linear method (idw or halfdiff) with a trend")
        trend_rgb = rgb_view(trend) if rgb else trend
        if not rgb and len(_channels_of(trend)) != vals.shape[-1]:
            raise ValueError(f"tabulate_samples(trend=...): the trend has channels {_channels_of(trend)}, "
                             f"the samples {tuple(samples.channels)}")
        vals = vals - np.asarray(_evaluate(trend_rgb, jnp.asarray(wi), jnp.asarray(wo)), float)
    table, covered, param = TABULATION_METHODS[method](wi, wo, vals, T, P, neighbours, radius)
    dtype = jnp.result_type(float)
    return TabulatedBRDF(jnp.asarray(table, dtype), jnp.asarray(covered, dtype), channels, param, trend_rgb)


class ReferenceRender(NamedTuple):
    """A data-derived render: linear RGB ``image`` (H, W, 3) and the ``covered`` mask (H, W)."""

    image: np.ndarray
    covered: np.ndarray


def render_sphere_from_samples(samples, scene="studio", *, size: int = 128, min_coverage: float = 0.9,
                               table: TabulatedBRDF | None = None, **tabulate) -> ReferenceRender:
    """Render the measured material (the reference a fitted model is compared with).

    Parameters
    ----------
    samples : fitkit.Samples
    scene, size
        As for :func:`render_sphere`.
    min_coverage : float
        A pixel is covered when at least this fraction of its rendered radiance comes from
        table nodes with a sample within the coverage radius.
    table : TabulatedBRDF, optional
        A prebuilt table (:func:`tabulate_samples`); else built with ``**tabulate``.

    Returns
    -------
    ReferenceRender
        ``image``: linear RGB, extrapolated by the interpolant where not covered;
        ``covered``: bool (H, W), False off the sphere and where the data do not cover
        the configurations the pixel needs.
    """
    scene = load_scene(scene)
    if not 0.0 <= min_coverage <= 1.0:
        raise ValueError(f"render_sphere_from_samples(min_coverage={min_coverage!r}) must be in [0, 1]")
    if table is None:
        table = tabulate_samples(samples, **tabulate)
    img, alpha = _render(rgb_view(table), scene, size)
    # Coverage is a property of the data, not of the interpolant: always measured on the
    # (θi, θo, φd) table. On the half/difference grid the radiance of a pixel comes mostly from
    # peak nodes, and the same 300 MERL-cell samples covered 6 studio pixels instead of 25.
    cov = table if (table.param == "angles" and table.trend is None) else tabulate_samples(
        samples, method="idw", **{k: v for k, v in tabulate.items() if k not in ("method", "trend")})
    weighted = TabulatedBRDF(cov.values * cov.covered[..., None], cov.covered, cov.channels, cov.param)
    full, _ = _render(rgb_view(cov), scene, size)
    cov_img, _ = _render(rgb_view(weighted), scene, size)
    lum = full.sum(-1)
    eps = 1e-9 * max(float(lum.max()), 1e-30)
    frac = (cov_img.sum(-1) + eps) / (lum + eps)
    return ReferenceRender(img, alpha & (frac >= min_coverage))
