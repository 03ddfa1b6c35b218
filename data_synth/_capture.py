"""Synthetic spatially varying captures: a procedural material photographed under distant lights.

:func:`synthesize_capture` writes a capture folder in the ``fitkit-capture`` format (version 1,
docs/synth.md "Spatially varying captures"): a JSON manifest ``capture.json``, one linear EXR image
per (light, view) configuration, an optional ``mask.exr`` and ``truth.exr``, the natural parameters
of the truth at every texel, named as ``fitkit.fit`` reports them.

The material is a handful of regions (Voronoi cells of seeded points, sharp edges between them),
each with its own base parameters, modulated inside the region by a smooth low-frequency field (a
sum of three plane sinusoids per parameter). Pixel values come from fitkit's own lobes
(``fitkit.Lambert``, ``fitkit.GGX``, ``fitkit.SchlickFresnel``, ``fitkit.PolyLobe`` in a
``fitkit.Model``), evaluated for all texels at once with ``jax.vmap`` in chunks, in float64.

Rigs (:data:`RIGS`, dispatcher :func:`capture_rig`, string form ``"dome:lights=8,views=8"``) give
the configurations as two (K, 3) arrays of unit vectors in the surface's local frame (z = normal,
both pointing away from the surface).

References
----------
- Lensch, H. P. A., Kautz, J., Goesele, M., Heidrich, W., Seidel, H.-P. (2003). Image-based
  reconstruction of spatial appearance and geometric detail. ACM TOG 22(2). (distant lights and
  views, per-texel lobe fits, clusters of materials)
- Aittala, M., Weyrich, T., Lehtinen, J. (2015). Two-shot SVBRDF capture for stationary materials.
  ACM TOG 34(4). (a phone's flash beside its camera)
- González, Á. (2010). Measurement of areas on a sphere using Fibonacci and latitude–longitude
  lattices. Mathematical Geosciences 42. (the Fibonacci layout of the dome)
"""

from __future__ import annotations

import functools
import json
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

import fitkit
from fitkit._atomic import write_text
from fitkit._maps import bernstein_to_power
from fitkit._params import natural_names
from fitkit._validate import validate_method
from fitkit.export import write_exr_table

from ._geometry import _from_angles, _unit, parse_params

__all__ = ["CHANNELS", "RIGS", "SPECS", "capture_rig", "rig_dome", "rig_handheld", "synthesize_capture"]

#: Channel names of every image, in the manifest's order.
CHANNELS = ("R", "G", "B")
#: Largest width or height, and the most configurations a capture may have.
MAX_SIZE = 8192
MAX_CONFIGURATIONS = 1024
#: The specs a truth can be drawn for (``polyN``: N = 1 … 12, any masking for ``ggx``).
SPECS = ("lambert+ggx:fresnel", "lambert+ggx", "lambert+polyN")
#: Texels evaluated per call of the compiled program (bounds memory: 65 536 × 3 float64 per call).
_CHUNK = 1 << 16
_GOLDEN = math.pi * (3.0 - math.sqrt(5.0))  # the golden angle (radians)
#: Upper bound of fitkit's energy bound A_l (the fitter's ``albedo_bound``, 1.02 × the maximum albedo) of
#: SchlickFresnel(GGX(α), f0) over α ≥ 0.12, f0 ≤ 0.08: fitkit.max_albedo gives 0.4017 at α = 0.12,
#: f0 = 0.08 (θi = 89.9°), the corner where it is largest (it grows as α falls and as f0 rises).
_GGX_FRESNEL_BOUND = 0.42
#: Every channel's Σ_l scale_l · A_l stays at or below this (fitkit's strict fits need < 1).
_ENERGY = 0.95


# -- rigs -------------------------------------------------------------------------------------------------------


def _count(owner: str, name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ValueError(f"{owner}({name}={value!r}) must be an integer in [{lo}, {hi}]")
    return int(value)


def _number(owner: str, name: str, value, lo: float, hi: float, *, lo_open: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
        interval = ("(" if lo_open else "[") + f"{lo}, {hi}]"
        raise ValueError(f"{owner}({name}={value!r}) must be a number in {interval}")
    return v


def _fibonacci(n: int, max_theta_deg: float, phase: float) -> np.ndarray:
    """n directions on the spherical cap θ ≤ max_theta, equal solid angle each (a Fibonacci spiral)."""
    i = np.arange(n) + 0.5
    z = 1.0 - i / n * (1.0 - math.cos(math.radians(max_theta_deg)))
    return _from_angles(np.arccos(z), phase + _GOLDEN * np.arange(n))


def rig_dome(lights: int = 8, views: int = 8, max_theta: float = 75.0, offset: float = 12.0):
    """A light dome: every one of ``lights`` distant lights with every one of ``views`` distant cameras.

    Lights and views each lie on a Fibonacci spiral over θ ≤ ``max_theta`` (degrees; equal solid angle
    per direction, deterministic). The lights' spiral is the views' mirrored through the normal and turned
    by ``offset`` degrees of azimuth, so with as many lights as views, light j and view j are within
    ``offset`` · sin θ of the mirror configuration (≤ 11.6° for the defaults: θh ≤ 5.8°, where a glossy
    lobe is seen); the other pairs spread over the hemisphere.

    Returns
    -------
    wi, wo : ndarray (lights · views, 3)
        Configuration ``i · views + j`` is light i, view j.
    """
    k = _count("dome", "lights", lights, 1, MAX_CONFIGURATIONS)
    m = _count("dome", "views", views, 1, MAX_CONFIGURATIONS)
    if k * m > MAX_CONFIGURATIONS:
        raise ValueError(f"dome(lights={k}, views={m}) gives {k * m} configurations; at most {MAX_CONFIGURATIONS}")
    max_theta = _number("dome", "max_theta", max_theta, 0.0, 85.0, lo_open=True)
    offset = _number("dome", "offset", offset, -180.0, 180.0)
    light = _unit(_fibonacci(k, max_theta, math.pi + math.radians(offset)))
    view = _unit(_fibonacci(m, max_theta, 0.0))
    return np.repeat(light, m, axis=0), np.tile(view, (k, 1))


def rig_handheld(n: int = 64, flash: float = 5.0, max_theta: float = 70.0, turns: float = 3.0,
                 jitter: float = 2.0, seed: int = 0):
    """A phone moved over the sample with its flash on: the light is always a few degrees off the camera.

    The view wo follows a spiral path from near the normal to θ = ``max_theta`` (degrees) in ``turns``
    turns, jittered by Gaussian steps of ``jitter`` degrees (seeded by ``seed``, clipped to the cap); the
    light wi is wo turned by ``flash`` degrees towards a random roll of the phone about its view axis. The
    configurations are all near retro-reflection; the glossy peak is seen where θo is small.

    Returns
    -------
    wi, wo : ndarray (n, 3)
    """
    n = _count("handheld", "n", n, 1, MAX_CONFIGURATIONS)
    flash = _number("handheld", "flash", flash, 0.0, 20.0, lo_open=True)
    max_theta = _number("handheld", "max_theta", max_theta, 0.0, 80.0, lo_open=True)
    turns = _number("handheld", "turns", turns, 0.0, 100.0)
    jitter = _number("handheld", "jitter", jitter, 0.0, 10.0)
    seed = _count("handheld", "seed", seed, 0, 2**63 - 1)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x4A4E]))
    t = (np.arange(n) + 0.5) / n
    theta = np.radians(max_theta * t + jitter * rng.standard_normal(n))
    theta = np.clip(np.abs(theta), 0.0, math.radians(max_theta))
    phi = 2.0 * math.pi * turns * t + np.radians(jitter) * rng.standard_normal(n) / np.maximum(np.sin(theta), 0.05)
    roll = 2.0 * math.pi * rng.random(n)
    wo = _from_angles(theta, phi)
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    e_theta = np.stack([ct * cp, ct * sp, -st], axis=-1)  # tangent basis at wo
    e_phi = np.stack([-sp, cp, np.zeros(n)], axis=-1)
    u = np.cos(roll)[:, None] * e_theta + np.sin(roll)[:, None] * e_phi
    f = math.radians(flash)
    wi = math.cos(f) * wo + math.sin(f) * u
    return _unit(wi), _unit(wo)


RIGS = {"dome": rig_dome, "handheld": rig_handheld}
"""Capture rigs by name: each returns ``(wi, wo)``, (K, 3) unit vectors, one row per image."""


def _rig(rig, owner: str, argument: str):
    if not isinstance(rig, str) or not rig.strip():
        raise ValueError(f"{owner}({argument}={rig!r}) must be a rig name or 'name:key=val,...' "
                         f"with a name from: {', '.join(RIGS)}")
    name, _, rest = rig.strip().partition(":")
    name = name.strip()
    validate_method(name, RIGS, owner, argument)
    params = parse_params(rest, owner=f"{owner}({argument}={rig!r})")
    try:
        wi, wo = RIGS[name](**params)
    except TypeError as err:  # an unknown keyword
        raise ValueError(f"{owner}({argument}={rig!r}): {err}") from None
    return wi, wo


def capture_rig(name: str, **params):
    """The configurations of a named rig: ``(wi, wo)``, NumPy arrays (K, 3), row k = image k.

    Parameters
    ----------
    name : str
        One of :data:`RIGS` (``dome``, ``handheld``) or the string form ``"name:key=val,key=val"``;
        keywords given here override those in the string.

    Examples
    --------
    >>> wi, wo = capture_rig("dome:lights=4,views=6")
    >>> wi.shape
    (24, 3)
    """
    if params:
        if not isinstance(name, str):
            raise ValueError(f"capture_rig(name={name!r}) must be a rig name or 'name:key=val,...'")
        base, _, rest = name.partition(":")
        merged = parse_params(rest, owner=f"capture_rig(name={name!r})")
        merged.update(params)
        name = base + ":" + ",".join(f"{k}={v}" for k, v in merged.items())
    return _rig(name, "capture_rig", "name")


# -- the truth ----------------------------------------------------------------------------------------------------


def _spec_kind(spec):
    """(canonical spec, its ModelSpec, kind) for the specs a truth can be drawn for."""

    parsed = fitkit.parse_spec(spec)
    terms = parsed.terms
    ok = len(terms) == 2 and terms[0].name == "lambert" and not terms[0].fresnel
    kind = None
    if ok and terms[1].name == "ggx":
        kind = "ggx_fresnel" if terms[1].fresnel else "ggx"
    elif ok and terms[1].name == "poly" and not terms[1].fresnel:
        kind = "poly"
    if kind is None:
        raise ValueError(f"synthesize_capture(spec={spec!r}) must be one of: {', '.join(SPECS)} "
                         "(polyN with N = 1 … 12)")
    return str(parsed), parsed, kind


def _fields(rng, n_fields: int, height: int, width: int) -> np.ndarray:
    """(n_fields, H, W) smooth fields in [−1, 1]: the mean of three plane sinusoids, 0.5–2 cycles per image."""
    size = max(height, width)
    y = (np.arange(height) + 0.5)[:, None] / size
    x = (np.arange(width) + 0.5)[None, :] / size
    out = np.zeros((n_fields, height, width))
    for f in range(n_fields):
        for _ in range(3):
            freq = rng.uniform(0.5, 2.0)
            ang = rng.uniform(0.0, 2.0 * math.pi)
            phase = rng.uniform(0.0, 2.0 * math.pi)
            out[f] += np.sin(2.0 * math.pi * freq * (math.cos(ang) * x + math.sin(ang) * y) + phase)
    return out / 3.0


def _regions(rng, n_regions: int, height: int, width: int) -> np.ndarray:
    """(H, W) region index: the Voronoi cells of ``n_regions`` seeded points (pixel-centre distances)."""
    pts = rng.random((n_regions, 2)) * np.array([width, height])
    y = np.arange(height) + 0.5
    x = np.arange(width) + 0.5
    d = (x[None, None, :] - pts[:, 0, None, None]) ** 2 + (y[None, :, None] - pts[:, 1, None, None]) ** 2
    return np.argmin(d, axis=0)


#: Ranges of the specular term's per-channel value: its scale (GGX), its share of the energy budget (poly).
_SPEC_RANGE = {"ggx_fresnel": (0.2, 1.0), "ggx": (0.05, 0.4), "poly": (0.1, 0.4)}


def _draw_truth(kind: str, degree: int, rng, n_regions: int, region, fields, normal_albedo) -> dict:
    """Per-texel truth: ``{"shape": (N, S) natural shape parameters, "weights": (N, 2, C) scales}``.

    Each region draws base parameters; inside it the smooth ``fields`` (4, H, W) modulate them by a few
    percent (then clipped to the ranges). The diffuse albedo is drawn per region in [0.05, 0.8] below the
    energy budget the specular term leaves and low enough that the highlight's peak at normal incidence is
    at least half the diffuse level, so every region shows its lobe. ``normal_albedo(shapes)`` is fitkit's
    closed-form normal albedo of the poly lobe of each row (unused for GGX).
    """
    C = len(CHANNELS)
    r = region.ravel()
    g = fields.reshape(fields.shape[0], -1)  # (4, N)
    lo, hi = _SPEC_RANGE[kind]
    spec = rng.uniform(lo, hi, (n_regions, C))
    spec_t = np.clip(spec[r] * (1.0 + 0.08 * g[0][:, None]), lo, hi)
    if kind in ("ggx", "ggx_fresnel"):
        alpha = np.exp(rng.uniform(math.log(0.12), math.log(0.5), n_regions))
        shape_r, shape_t = [alpha], [np.clip(alpha[r] * np.exp(0.1 * g[1]), 0.12, 0.5)]
        peak = spec / (4.0 * alpha[:, None] ** 2)  # π × the peak at normal incidence: D(n) = 1/(πα²), G ≈ 1
        bound = np.ones(1)  # A_l of the specular term: 1 for GGX (the masking normalization)
        if kind == "ggx_fresnel":
            f0 = rng.uniform(0.02, 0.08, n_regions)
            shape_r.append(f0)
            shape_t.append(np.clip(f0[r] * (1.0 + 0.1 * g[2]), 0.02, 0.08))
            peak = peak * f0[:, None]
            bound = np.full(1, _GGX_FRESNEL_BOUND)
        shape_r, shape_t = np.stack(shape_r, axis=-1), np.stack(shape_t, axis=-1)
        weight_t = spec_t
    else:
        # Bernstein coefficients b_k = (k/N)^p (0 = b0 ≤ … ≤ bN = 1, as the fitter's poly lobes have them) and
        # the cutoff u0 = cos θc: a peak of height 1 at the mirror direction, falling to 0 at θh = θc.
        p = rng.uniform(1.5, 4.0, n_regions)
        tc = rng.uniform(14.0, 32.0, n_regions)
        k = np.arange(degree + 1) / degree

        def poly_shape(p, tc):
            return np.concatenate([k[None, :] ** p[:, None], np.cos(np.radians(tc))[:, None]], axis=-1)

        shape_r = poly_shape(p, tc)
        shape_t = poly_shape(np.clip(p[r] * (1.0 + 0.08 * g[1]), 1.5, 4.0),
                             np.clip(tc[r] * (1.0 + 0.05 * g[2]), 14.0, 32.0))
        peak = math.pi * spec / normal_albedo(shape_r)[:, None]  # π × the peak: the scale (bN = 1)
        bound = np.ones(1)  # ``spec`` is already the share: scale × A_l
        weight_t = spec_t / normal_albedo(shape_t)[:, None]  # the share → the scale
    top = np.maximum(np.minimum(np.minimum(0.8, _ENERGY - bound * spec), 2.0 * peak), 0.05)
    diffuse = 0.05 + (top - 0.05) * rng.random((n_regions, C))
    diffuse_t = np.clip(diffuse[r] * (1.0 + 0.08 * g[3][:, None]), 0.05, 0.8)
    diffuse_t = np.minimum(diffuse_t, _ENERGY - bound * spec_t)  # the energy budget at every texel
    return {"shape": shape_t, "weights": np.stack([diffuse_t, weight_t], axis=1)}


def _model(kind: str, degree: int, masking: str, shape, weights):
    """The truth Model of one texel from its natural shape parameters and (2, C) scales (traceable)."""


    if kind == "poly":
        c = jnp.asarray(bernstein_to_power(degree), shape.dtype) @ shape[: degree + 1]
        spec = fitkit.PolyLobe(c, shape[degree + 1])
    else:
        spec = fitkit.GGX(shape[0], masking=masking)
        if kind == "ggx_fresnel":
            spec = fitkit.SchlickFresnel(spec, shape[1])
    return fitkit.Model([fitkit.Lambert(), spec], weights)


@functools.lru_cache(maxsize=16)
def _programs(kind: str, degree: int, masking: str):
    """Compiled, texel-vmapped programs: ``brdf(shape, weights, wi, wo) -> (n, C)`` and the poly albedo."""

    def brdf(shape, weights, wi, wo):
        return _model(kind, degree, masking, shape, weights)(wi[None], wo[None])[0]

    def albedo(shape):
        return _model(kind, degree, masking, shape, np.ones((2, 1))).lobes[1].normal_albedo()

    return (jax.jit(jax.vmap(brdf, in_axes=(0, 0, None, None))), jax.jit(jax.vmap(albedo)))


def _chunked(fn, arrays, *rest):
    """``fn`` over the leading axis of ``arrays`` in chunks of one padded size (one compilation per size)."""

    n = arrays[0].shape[0]
    size = min(_CHUNK, max(256, 1 << (n - 1).bit_length()))
    out = []
    for start in range(0, n, size):
        part = [a[start:start + size] for a in arrays]
        m = part[0].shape[0]
        if m < size:  # pad with the chunk's first texel (valid parameters)
            part = [np.concatenate([p, np.repeat(p[:1], size - m, axis=0)]) for p in part]
        out.append(np.asarray(fn(*(jnp.asarray(p) for p in part), *rest))[:m])
    return np.concatenate(out)


# -- masks and files ------------------------------------------------------------------------------------------------


def _mask(rng, fraction: float, height: int, width: int) -> np.ndarray:
    """(H, W) bool, True where masked: discs of radius 0–3 pixels at random centres until ``fraction``."""
    masked = np.zeros((height, width), dtype=bool)
    target = round(fraction * height * width)
    if target == 0:
        return masked
    count = 0
    while count < target:
        cy, cx, r = (int(v) for v in rng.integers(0, (height, width, 4)))
        y0, y1, x0, x1 = max(cy - r, 0), min(cy + r + 1, height), max(cx - r, 0), min(cx + r + 1, width)
        yy, xx = np.ogrid[y0:y1, x0:x1]
        disc = (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r
        count += int(np.count_nonzero(disc & ~masked[y0:y1, x0:x1]))
        masked[y0:y1, x0:x1] |= disc
    return masked


def _scales(scale, k: int) -> np.ndarray:
    arr = np.asarray(scale, dtype=np.float64) if not isinstance(scale, (str, bytes)) else np.array(np.nan)
    if arr.ndim == 0:
        arr = np.full(k, float(arr))
    if arr.shape != (k,) or not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"synthesize_capture(scale={scale!r}) must be a positive number or {k} positive numbers "
                         "(one per image)")
    return arr


def _write_manifest(path: pathlib.Path, manifest: dict) -> None:

    write_text(path, json.dumps(manifest, indent=1) + "\n")


def synthesize_capture(outdir, *, width: int = 256, height: int = 256, spec: str = "lambert+ggx:fresnel",
                       rig: str = "dome", noise: float = 0.01, saturation: float | None = None,
                       masked: float = 0.02, seed: int = 0, regions: int = 8, scale=1.0) -> pathlib.Path:
    """Write a synthetic spatially varying capture with known truth; return the manifest's path.

    Parameters
    ----------
    outdir : path-like
        The capture folder (created if missing). Files of these names in it are replaced.
    width, height : int
        Image size in texels, 1 … 8192 each.
    spec : str
        The truth's model spec: ``lambert+ggx:fresnel``, ``lambert+ggx`` (any masking) or ``lambert+polyN``.
    rig : str
        A rig of :data:`RIGS` or its string form (``"dome:lights=8,views=8"``, ``"handheld:n=32"``);
        at most 1024 configurations.
    noise : float
        Relative σ of multiplicative Gaussian noise, value · (1 + σε) per pixel and channel (0 … 1).
    saturation : float, optional
        Pixel values at or above it are clipped to it (after noise); recorded in the manifest.
    masked : float
        Fraction of texels masked out (small discs; 0 … 0.5): 0 in ``mask.exr`` and in every image.
        0 writes no mask.
    seed : int
        Seeds the material, the mask and the noise (independent streams).
    regions : int
        Number of material regions (Voronoi cells), 1 … 64.
    scale : float or sequence of float
        The manifest's ``scale`` of every image (or one per image): pixel = f · cos θi / scale.

    Returns
    -------
    pathlib.Path
        ``outdir / "capture.json"``.
    """
    owner = "synthesize_capture"
    width = _count(owner, "width", width, 1, MAX_SIZE)
    height = _count(owner, "height", height, 1, MAX_SIZE)
    seed = _count(owner, "seed", seed, 0, 2**63 - 1)
    n_regions = _count(owner, "regions", regions, 1, 64)
    noise = _number(owner, "noise", noise, 0.0, 1.0)
    masked = _number(owner, "masked", masked, 0.0, 0.5)
    if saturation is not None:
        # the nearest float32, so a clipped pixel (float32) equals the manifest's value and a reader's test
        # "pixel >= saturation" finds it
        saturation = float(np.float32(_number(owner, "saturation", saturation, 1e-30, 3.0e38)))
    if not isinstance(spec, str):
        raise TypeError(f"{owner}(spec=...) must be a model spec string (one of: {', '.join(SPECS)}), "
                        f"got {type(spec).__name__}")
    spec_text, parsed, kind = _spec_kind(spec)
    term = parsed.terms[1]
    degree = term.degree
    masking = term.masking_name or ""
    wi, wo = _rig(rig, owner, "rig")
    if wi.shape[0] > MAX_CONFIGURATIONS:
        raise ValueError(f"{owner}(rig={rig!r}) gives {wi.shape[0]} configurations; at most {MAX_CONFIGURATIONS}")
    scales = _scales(scale, wi.shape[0])
    outdir = pathlib.Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)



    C = len(CHANNELS)
    names = natural_names(parsed, C)
    streams = np.random.SeedSequence([seed, 0xCA97]).spawn(3)
    rng_material, rng_mask, rng_noise = (np.random.default_rng(s) for s in streams)
    region = _regions(rng_material, n_regions, height, width)
    fields = _fields(rng_material, 4, height, width)
    brdf, albedo = _programs(kind, degree, masking)
    with jax.enable_x64(True):
        truth = _draw_truth(kind, degree, rng_material, n_regions, region, fields,
                            lambda rows: _chunked(albedo, [rows]))
        shape, weights = truth["shape"], truth["weights"]
        hole = _mask(rng_mask, masked, height, width)
        files = []
        for k in range(wi.shape[0]):
            f = _chunked(brdf, [shape, weights], jax.numpy.asarray(wi[k]), jax.numpy.asarray(wo[k]))
            img = (f * (wi[k, 2] / scales[k])).reshape(height, width, C)
            if noise > 0:
                img = img * (1.0 + noise * rng_noise.standard_normal(img.shape))
            if saturation is not None:
                img = np.minimum(img, saturation)
            img[hole] = 0.0
            name = f"img_{k:03d}.exr" if wi.shape[0] <= 1000 else f"img_{k:04d}.exr"
            write_exr_table(outdir / name, {c: img[..., i].astype(np.float32) for i, c in enumerate(CHANNELS)})
            files.append(name)
    natural = np.concatenate([shape, weights.reshape(-1, 2 * C)], axis=1)  # the order of ``natural_names``
    columns = {n: natural[:, i].reshape(height, width).astype(np.float32) for i, n in enumerate(names)}
    columns["region"] = region.astype(np.float32)
    attributes = {"data_synth.spec": spec_text, "data_synth.rig": str(rig), "data_synth.seed": str(seed),
                  "data_synth.noise": repr(noise), "data_synth.masked": repr(masked),
                  "data_synth.regions": str(n_regions)}
    write_exr_table(outdir / "truth.exr", columns, attributes=attributes)
    manifest = {"format": "fitkit-capture", "version": 1, "width": width, "height": height,
                "channels": list(CHANNELS), "values": "radiance"}
    if saturation is not None:
        manifest["saturation"] = saturation
    if hole.any():
        write_exr_table(outdir / "mask.exr", {"Y": (~hole).astype(np.float32)})
        manifest["mask"] = "mask.exr"
    manifest["images"] = [{"file": name, "wi": [float(v) for v in wi[k]], "wo": [float(v) for v in wo[k]],
                           "scale": float(scales[k])} for k, name in enumerate(files)]
    path = outdir / "capture.json"
    _write_manifest(path, manifest)
    return path
