"""Render a unit sphere of a material under a scene; a data-derived reference render.

:func:`render_sphere` shades an orthographic view of a unit sphere: per pixel the normal
n, the view direction wo = +z (camera frame, see :mod:`fitkit._scene.scene`), an orthonormal
frame at n (Duff et al. 2017), and the reflected radiance

    L(wo) = Σ_lights f(wi, wo) cos θi E_light  +  ∫ f(wi, wo) L_env(wi) cos θi dωi.

The environment integral uses one fixed, deterministic set of directions per pixel
(a rank-1 R2 lattice, Roberts 2018), drawn from a mixture of a cosine lobe about n,
power-cosine lobes cos^k about the mirror direction (k = 8, 64, 512, 4096) and, for the
studio, a cone about each soft box (emitter sampling: half the directions), combined
with the balance heuristic over the whole mixture (Veach & Guibas 1995, the
"deterministic mixture" estimator) — unbiased for any lobe; a white furnace reproduces
the directional albedo to about 1% (tests/test_render.py). No
per-pixel Python: the shading is jitted and vmapped in pixel batches.

:func:`render_sphere_from_samples` renders the *measured* material: the samples tabulated
(:mod:`fitkit._scene.tabulate`: isotropic or half/difference coordinates, inverse-distance
weighting, trilinear lookup) and rendered like a model. A pixel is covered when at least
``min_coverage`` of its rendered radiance comes from covered table nodes. This is the
reference a fitted model is compared with.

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
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._geometry import orthonormal_basis
from .colour import rgb_view
from .scene import Scene, environment_radiance, load_scene
from .tabulate import TabulatedBRDF, tabulate_samples

__all__ = ["render_sphere", "render_sphere_from_samples", "sphere_alpha", "sphere_normals", "ReferenceRender"]

#: Mixture of the environment sampler: (kind, exponent, fraction).
_MIXTURE = (("cosine", 1, 0.25), ("power", 8, 0.1875), ("power", 64, 0.1875), ("power", 512, 0.1875),
            ("power", 4096, 0.1875))
_BATCH = 128  # pixels per vmapped batch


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


def _local(w, t, b, n):
    return jnp.stack([w @ t, w @ b, w @ n], axis=-1)


# -- environment sampler ------------------------------------------------------------------


def _r2(count: int, offset: int) -> np.ndarray:
    """``count`` points of the R2 sequence in [0, 1)² (Roberts 2018), starting at ``offset``."""
    g = 1.32471795724474602596
    k = np.arange(offset, offset + count, dtype=np.float64)
    return np.stack([(0.5 + k / g) % 1.0, (0.5 + k / g**2) % 1.0], axis=-1)


#: the share of the environment samples drawn towards the studio's soft boxes (emitter sampling)
_LIGHT_SHARE = 0.5


def _mixture(env):
    """(kind, parameter, fraction) of the environment sampler: the BRDF-side mixture (``_MIXTURE``), and for an
    environment of small bright regions (the studio's soft boxes) a cone about each box, uniform over its
    solid angle (emitter sampling), taking ``_LIGHT_SHARE`` of the samples in proportion to each box's power.
    Without the cones the studio's 512 directions left fitkit's sphere ΔE2000 ≈ 1.2–2.0 from Mitsuba's
    converged render (benchmarks/mitsuba_spheres.py): the boxes are 10–16° wide, and a BRDF-driven direction
    rarely hits one."""
    boxes = getattr(env, "softboxes", ()) if env is not None and env.type == "studio" else ()
    if not boxes:
        return _MIXTURE
    cones = []
    for box in boxes:
        cos_r = math.cos(min(box.radius * 1.15, math.pi / 2))  # the soft edge ends at 1.15 × the radius
        cones.append((tuple(box.direction), cos_r, float(np.mean(box.rgb)) * (1.0 - cos_r)))
    power = sum(c[2] for c in cones)
    if not power > 0:
        return _MIXTURE
    return tuple((kind, k, frac * (1.0 - _LIGHT_SHARE)) for kind, k, frac in _MIXTURE) + tuple(
        ("cone", (d, cos_r), _LIGHT_SHARE * p / power) for d, cos_r, p in cones)


def _sampler_plan(total: int, env=None):
    """Per-component unit-square points, (kind, parameter, count, points) with counts summing to ``total``."""
    mixture = _mixture(env)
    counts = [int(round(frac * total)) for _, _, frac in mixture]
    counts[0] += total - sum(counts)
    plan, offset = [], 0
    for (kind, k, _), cnt in zip(mixture, counts):
        plan.append((kind, k, cnt, _r2(cnt, offset)))
        offset += cnt
    return plan


def _basis_np(d):
    """(t, b) of a unit vector d (NumPy, Duff et al. 2017, listing 3)."""
    sign = 1.0 if d[2] >= 0 else -1.0
    a = -1.0 / (sign + d[2])
    b = d[0] * d[1] * a
    return (np.array([1.0 + sign * d[0] ** 2 * a, sign * b, -sign * d[0]]),
            np.array([b, sign + d[1] ** 2 * a, -d[1]]))


def _sampler_local(total: int, env=None):
    """Fixed directions of each component (NumPy): [(kind, parameter, count, (count, 3) unit vectors)] — local
    to the pixel's frame (cosine: about n; power: about the mirror direction), in the camera frame for a
    cone (about a soft box)."""
    out = []
    for kind, k, cnt, pts in _sampler_plan(total, env):
        u, v = pts[:, 0], pts[:, 1]
        if kind == "cone":
            d, cos_r = np.asarray(k[0], float), k[1]
            cos_a = 1.0 - u * (1.0 - cos_r)
        else:
            cos_a = np.sqrt(1.0 - u) if kind == "cosine" else (1.0 - u) ** (1.0 / (k + 1.0))
        sin_a = np.sqrt(np.clip(1.0 - cos_a**2, 0.0, 1.0))
        phi = 2.0 * math.pi * v
        local = np.stack([sin_a * np.cos(phi), sin_a * np.sin(phi), cos_a], axis=-1)
        if kind == "cone":
            t, b = _basis_np(d)
            local = local @ np.stack([t, b, d])
        out.append((kind, k, cnt, local))
    return out


def _env_pixel(brdf, env, plan, total, n, wo):
    """Environment term of one pixel (normal n, view wo; world frame)."""
    dt = n.dtype
    t, b = orthonormal_basis(n)
    r = 2.0 * jnp.sum(n * wo) * n - wo
    tr, br = orthonormal_basis(r)
    dirs = []
    for kind, k, cnt, loc in plan:
        if kind == "cone":  # already in the camera frame
            dirs.append(jnp.asarray(loc, dt))
            continue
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
        elif kind == "cone":
            inside = (w @ jnp.asarray(k[0], dt)) >= k[1]
            pdf = pdf + frac * jnp.where(inside, 1.0 / (2.0 * math.pi * (1.0 - k[1])), 0.0)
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
    t, b = orthonormal_basis(n)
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
    plan = None if scene.environment is None else _sampler_local(scene.environment.samples, scene.environment)

    def one(n):
        out = _lights_pixel(brdf, scene.lights, n, wo)
        if plan is not None:
            out = out + _env_pixel(brdf, scene.environment, plan, scene.environment.samples, n, wo)
        return out

    # padded to whole batches (normals facing the camera, dropped after): lax.map shades a remainder with a
    # second, separately compiled copy of ``one``; whole batches compile it once
    n = normals.shape[0]
    pad = -n % _BATCH
    if pad:
        normals = jnp.concatenate([normals, jnp.broadcast_to(wo, (pad, 3))])
    return jax.lax.map(one, normals, batch_size=_BATCH)[:n]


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
