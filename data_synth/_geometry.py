"""Measurement geometries: where a gonioreflectometer puts its source and detector.

Every generator returns ``(wi, wo)``, two NumPy arrays of shape (N, 3) of unit vectors
in fitkit's local frame (z = normal, both pointing away from the surface), strictly
above the horizon (z > 0). Generators are selected by name through
:data:`GEOMETRIES` and the dispatcher :func:`geometry`, which also accepts the string
form ``"name:key=val,key=val"`` (:func:`parse_geometry`).

Two instrument limits apply to every geometry (keywords of :func:`geometry`):

- ``min_retro_angle`` (degrees): no sample with an angle between wi and wo below
  it, where a real detector arm would shadow the source (retro-reflection).
- ``max_theta`` (degrees): no θi or θo above it.

Random geometries draw fresh batches until ``n`` pairs pass the limits, so ``n`` is
kept; grid geometries drop the rows that fail.

References
----------
- Rusinkiewicz, S. (1998). A new change of variables for efficient BRDF
  representation. Eurographics Rendering Workshop. (half/difference angles)
- Matusik, W., Pfister, H., Brand, M., McMillan, L. (2003). A data-driven
  reflectance model. ACM TOG 22(3). (the MERL grid: θh non-linear, 90×90×180)
- Marschner, S. et al. (1999); Cornell Program of Computer Graphics light
  measurement lab; CEA gonioreflectometers: in-plane scans θi 10°..80° step 10°.
"""

from __future__ import annotations

import math

import numpy as np

from fitkit._validate import validate_method

__all__ = [
    "GEOMETRIES",
    "apply_limits",
    "geometry",
    "geometry_cosine",
    "geometry_hemisphere",
    "geometry_inplane",
    "geometry_merl",
    "geometry_sweep",
    "parse_geometry",
    "parse_params",
]

# Lowest cos θ any generator emits: θ ≤ 89.95°, so directions stay strictly inside
# the hemisphere even after an arm jitter is folded back (see _noise.jitter).
_MIN_COS = math.cos(math.radians(89.95))


def _unit(w: np.ndarray) -> np.ndarray:
    """Normalise rows to unit length, iterated so a second normalisation changes nothing.

    ``fitkit.Samples`` divides by the norm again; normalising to a fixed point keeps
    the directions bit-identical through it, so noise-free values equal the truth
    evaluated at ``samples.wi, samples.wo`` exactly.
    """
    w = np.array(w, dtype=np.float64)

    def renorm(v):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    for _ in range(4):
        nxt = renorm(w)
        if np.array_equal(nxt, w):
            return w
        w = nxt
    # Rows that oscillate between neighbours: nudge components by one ulp until fixed.
    bad = np.flatnonzero(~np.all(renorm(w) == w, axis=-1))
    for axis in (2, 0, 1, 2, 0, 1):
        if bad.size == 0:
            break
        for direction in (np.inf, -np.inf):
            cand = w[bad].copy()
            cand[:, axis] = np.nextafter(cand[:, axis], direction)
            fixed = np.all(renorm(cand) == cand, axis=-1)
            w[bad[fixed]] = cand[fixed]
            bad = bad[~fixed]
            if bad.size == 0:
                break
        else:
            w[bad] = renorm(w[bad])
    return w


def _from_angles(theta, phi) -> np.ndarray:
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def _check_n(owner: str, n) -> int:
    if isinstance(n, float) and n.is_integer():
        n = int(n)
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"{owner}(n={n!r}) must be a positive integer")
    return int(n)


def _check_angle(owner: str, name: str, value, lo: float, hi: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{owner}({name}={value!r}) must be in [{lo}, {hi}] degrees")
    return value


def _rng(seed) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0x6E0]))


def apply_limits(wi, wo, *, min_retro_angle: float = 0.0, max_theta: float = 90.0):
    """Boolean mask of the pairs an instrument with these limits can measure.

    Parameters
    ----------
    wi, wo : array (N, 3)
    min_retro_angle : float
        Degrees; pairs with angle(wi, wo) < this are excluded (detector shadows source).
    max_theta : float
        Degrees; pairs with θi or θo > this are excluded.

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    min_retro_angle = _check_angle("apply_limits", "min_retro_angle", min_retro_angle, 0.0, 180.0)
    max_theta = _check_angle("apply_limits", "max_theta", max_theta, 0.0, 90.0)
    wi = np.asarray(wi)
    wo = np.asarray(wo)
    cos_max = max(math.cos(math.radians(max_theta)), 0.0)
    ok = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    ok &= (wi[:, 2] >= cos_max) & (wo[:, 2] >= cos_max)
    if min_retro_angle > 0:
        c = np.clip(np.sum(wi * wo, axis=-1), -1.0, 1.0)
        ok &= np.arccos(c) >= math.radians(min_retro_angle)
    return ok


def _uniform_dirs(rng: np.random.Generator, n: int) -> np.ndarray:
    z = _MIN_COS + (1.0 - _MIN_COS) * (1.0 - rng.random(n))  # (cos 89.95°, 1]
    phi = 2.0 * math.pi * rng.random(n)
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def _cosine_dirs(rng: np.random.Generator, n: int) -> np.ndarray:
    # Malley's method: uniform on the unit disk, projected up (pdf = cos θ / π).
    r2 = (1.0 - _MIN_COS**2) * rng.random(n)
    phi = 2.0 * math.pi * rng.random(n)
    r = np.sqrt(r2)
    z = np.sqrt(1.0 - r2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def _random_pairs(owner, draw, n, seed, limits):
    n = _check_n(owner, n)
    rng = _rng(seed)
    wi_all, wo_all, have = [], [], 0
    for _ in range(1000):
        m = max(2 * (n - have), 64)
        wi = _unit(draw(rng, m))
        wo = _unit(draw(rng, m))
        ok = apply_limits(wi, wo, **limits)
        wi_all.append(wi[ok])
        wo_all.append(wo[ok])
        have += int(ok.sum())
        if have >= n:
            break
    else:
        raise ValueError(f"{owner}: the limits {limits} leave (almost) no measurable pairs")
    return np.concatenate(wi_all)[:n], np.concatenate(wo_all)[:n]


def geometry_hemisphere(n: int = 2000, seed: int = 0, **limits):
    """``n`` pairs, wi and wo independently uniform over the hemisphere (pdf 1/2π each).

    Parameters
    ----------
    n : int
        Number of pairs.
    seed : int
        Seed of the NumPy Generator drawing the directions.
    """
    return _random_pairs("hemisphere", _uniform_dirs, n, seed, limits)


def geometry_cosine(n: int = 2000, seed: int = 0, **limits):
    """``n`` pairs, wi and wo independently cosine-weighted (pdf cos θ/π; Malley's method)."""
    return _random_pairs("cosine", _cosine_dirs, n, seed, limits)


def _steps(owner, name_lo, lo, name_hi, hi, name_step, step, upper):
    lo = _check_angle(owner, name_lo, lo, 0.0, upper)
    hi = _check_angle(owner, name_hi, hi, 0.0, upper)
    step = float(step)
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"{owner}({name_step}={step!r}) must be a positive number of degrees")
    if hi < lo:
        raise ValueError(f"{owner}({name_hi}={hi!r}) must be ≥ {name_lo}={lo!r}")
    k = int(math.floor((hi - lo) / step + 1e-9))
    return lo + step * np.arange(k + 1)


def geometry_inplane(ti_min: float = 10.0, ti_max: float = 80.0, ti_step: float = 10.0,
                     to_min: float = 0.0, to_max: float = 80.0, to_step: float = 2.0, **limits):
    """In-plane scan: φi = 0, φo ∈ {0°, 180°}, θi and θo on regular steps (degrees).

    The defaults follow the in-plane scans of the Cornell and CEA gonioreflectometers:
    θi = 10°, 20°, …, 80° and θo = 0°, 2°, …, 80° on both sides of the normal
    (φo = 180° is the specular side). θo = 0 appears once per θi.
    """
    ti = _steps("inplane", "ti_min", ti_min, "ti_max", ti_max, "ti_step", ti_step, 89.95)
    to = _steps("inplane", "to_min", to_min, "to_max", to_max, "to_step", to_step, 89.95)
    rows = []
    for t_i in ti:
        for side in (180.0, 0.0):
            for t_o in to:
                if t_o == 0.0 and side == 0.0:
                    continue
                rows.append((t_i, 0.0, t_o, side))
    a = np.deg2rad(np.asarray(rows, dtype=np.float64))
    wi, wo = _unit(_from_angles(a[:, 0], a[:, 1])), _unit(_from_angles(a[:, 2], a[:, 3]))
    ok = apply_limits(wi, wo, **limits)
    return wi[ok], wo[ok]


def geometry_sweep(theta_i: float = 30.0, to_step: float = 5.0, po_step: float = 10.0,
                   to_max: float = 85.0, **limits):
    """Fixed incidence θi (φi = 0), wo over the whole hemisphere on a (θo, φo) grid.

    θo = 0, to_step, …, to_max and φo = 0, po_step, … < 360 (degrees); the pole once.
    """
    t_i = _check_angle("sweep", "theta_i", theta_i, 0.0, 89.95)
    to = _steps("sweep", "to_min", 0.0, "to_max", to_max, "to_step", to_step, 89.95)
    po_step = float(po_step)
    if not (math.isfinite(po_step) and 0 < po_step <= 360):
        raise ValueError(f"sweep(po_step={po_step!r}) must be in (0, 360] degrees")
    po = po_step * np.arange(int(math.ceil(360.0 / po_step - 1e-9)))
    t, p = np.meshgrid(to[1:], po, indexing="ij") if to.size > 1 else (np.empty(0), np.empty(0))
    t = np.concatenate([[0.0], np.ravel(t)]) if to[0] == 0.0 else np.ravel(t)
    p = np.concatenate([[0.0], np.ravel(p)]) if to[0] == 0.0 else np.ravel(p)
    wo = _unit(_from_angles(np.deg2rad(t), np.deg2rad(p)))
    wi = np.broadcast_to(_unit(_from_angles(math.radians(t_i), 0.0)), wo.shape).copy()
    ok = apply_limits(wi, wo, **limits)
    return wi[ok], wo[ok]


MERL_THETA_H = 90
MERL_THETA_D = 90
MERL_PHI_D = 180


def merl_bin_centres():
    """(θh, θd, φd) bin centres of the MERL grid, radians, each 1-D.

    MERL indices (Matusik et al. 2003, ``BRDFRead.cpp``): θh index = ⌊√(θh/90°)·90⌋,
    θd index = ⌊θd/90°·90⌋, φd index = ⌊φd/180°·180⌋ with φd ∈ [0°, 180°) by
    reciprocity. The centre of bin i in index space is i + ½, so
    θh = ((i + ½)/90)²·90°, θd = (j + ½)°, φd = (k + ½)°: floor-based readers map
    each centre back to its own bin without rounding ambiguity.
    """
    i = np.arange(MERL_THETA_H) + 0.5
    th = (i / MERL_THETA_H) ** 2 * (0.5 * math.pi)
    td = (np.arange(MERL_THETA_D) + 0.5) / MERL_THETA_D * (0.5 * math.pi)
    pd = (np.arange(MERL_PHI_D) + 0.5) / MERL_PHI_D * math.pi
    return th, td, pd


def half_diff_to_dirs(theta_h, theta_d, phi_d, phi_h=0.0):
    """(wi, wo) from Rusinkiewicz's half/difference angles (radians, broadcast).

    wi = Rz(φh) Ry(θh) d with d = (sinθd cosφd, sinθd sinφd, cosθd), h = Rz(φh) Ry(θh) ẑ,
    wo = 2 (wi·h) h − wi (Rusinkiewicz 1998).
    """
    th, td, pd, ph = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (theta_h, theta_d, phi_d, phi_h)))
    d = _from_angles(td, pd)
    ct, st = np.cos(th), np.sin(th)
    # Ry(θh): x' = cos·x + sin·z, z' = −sin·x + cos·z
    x = ct * d[..., 0] + st * d[..., 2]
    y = d[..., 1]
    z = -st * d[..., 0] + ct * d[..., 2]
    cp, sp = np.cos(ph), np.sin(ph)
    wi = np.stack([cp * x - sp * y, sp * x + cp * y, z], axis=-1)
    h = np.stack([cp * st, sp * st, ct], axis=-1)
    wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    return wi, wo


def geometry_merl(step_h: int = 6, step_d: int = 6, step_phi: int = 12, **limits):
    """The MERL half/difference grid, every ``step_*``-th bin centre (Matusik et al. 2003).

    The full grid has 90 θh × 90 θd × 180 φd = 1 458 000 cells, θh on the non-linear
    MERL axis (see :func:`merl_bin_centres`). Cells whose wi or wo falls at or below
    the horizon (or outside the limits) are dropped. Defaults give about 2 000 pairs.
    """
    steps = []
    for name, s, full in (("step_h", step_h, MERL_THETA_H), ("step_d", step_d, MERL_THETA_D),
                          ("step_phi", step_phi, MERL_PHI_D)):
        if isinstance(s, float) and s.is_integer():
            s = int(s)
        if not isinstance(s, (int, np.integer)) or not 1 <= s <= full:
            raise ValueError(f"merl({name}={s!r}) must be an integer in [1, {full}]")
        steps.append(int(s))
    th, td, pd = merl_bin_centres()
    th, td, pd = th[:: steps[0]], td[:: steps[1]], pd[:: steps[2]]
    TH, TD, PD = np.meshgrid(th, td, pd, indexing="ij")
    wi, wo = half_diff_to_dirs(TH.ravel(), TD.ravel(), PD.ravel())
    inside = (wi[:, 2] >= _MIN_COS) & (wo[:, 2] >= _MIN_COS)
    wi, wo = _unit(wi[inside]), _unit(wo[inside])
    ok = apply_limits(wi, wo, **limits)
    return wi[ok], wo[ok]


def geometry_instrument(base: str = "hemisphere", min_retro_angle: float = 5.0,
                        max_theta: float = 80.0, **params):
    """A geometry under typical instrument limits: ``base`` with min_retro_angle=5°, max_theta=80°.

    ``base`` names any other geometry; its own parameters pass through.
    """
    if base == "instrument" or base not in GEOMETRIES:
        raise ValueError(f"instrument(base={base!r}) must be one of "
                         f"{sorted(k for k in GEOMETRIES if k != 'instrument')}")
    return GEOMETRIES[base](min_retro_angle=min_retro_angle, max_theta=max_theta, **params)


GEOMETRIES = {
    "hemisphere": geometry_hemisphere,
    "cosine": geometry_cosine,
    "inplane": geometry_inplane,
    "sweep": geometry_sweep,
    "merl": geometry_merl,
    "instrument": geometry_instrument,
}


def _parse_value(text: str):
    t = text.strip()
    try:
        v = float(t)
    except ValueError:
        return t
    if v.is_integer() and all(ch not in t.lower() for ch in ".e") and "inf" not in t.lower():
        return int(v)
    return v


def parse_params(text: str, *, owner: str) -> dict:
    """``"key=val,key=val"`` → dict; numbers become int/float, other values stay strings."""
    out = {}
    for tok in filter(None, (t.strip() for t in text.split(","))):
        key, sep, val = tok.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{owner}: parameter {tok!r} must be written key=value")
        out[key.strip()] = _parse_value(val)
    return out


def parse_geometry(text: str) -> tuple[str, dict]:
    """Parse ``"name:key=val,key=val"`` into ``(name, params)``.

    Examples
    --------
    >>> parse_geometry("inplane:ti_step=5,min_retro_angle=3")
    ('inplane', {'ti_step': 5, 'min_retro_angle': 3})
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"geometry {text!r} must be a non-empty string 'name[:key=val,...]'")
    name, _, rest = text.strip().partition(":")
    return name.strip(), parse_params(rest, owner=f"geometry {text!r}")


def geometry(name: str, **params):
    """Directions of a named geometry: ``(wi, wo)``, NumPy arrays (N, 3).

    Parameters
    ----------
    name : str
        One of :data:`GEOMETRIES` (``hemisphere``, ``cosine``, ``inplane``, ``sweep``,
        ``merl``, ``instrument``), or the string form ``"name:key=val,key=val"``;
        keywords given here override those in the string.
    **params
        The generator's parameters, plus ``min_retro_angle`` and ``max_theta``
        (degrees) for every geometry.

    Examples
    --------
    >>> wi, wo = geometry("inplane:ti_step=20")
    >>> wi.shape
    (324, 3)
    """
    if not isinstance(name, str):
        raise TypeError(f"geometry(name=...) must be a string, got {type(name).__name__}")
    base, parsed = parse_geometry(name)
    parsed.update(params)
    validate_method(base, GEOMETRIES, "geometry", "name")
    try:
        wi, wo = GEOMETRIES[base](**parsed)
    except TypeError as err:  # unknown keyword
        raise ValueError(f"geometry {base!r}: {err}") from None
    if wi.shape[0] == 0:
        raise ValueError(f"geometry {name!r} with {parsed} produced no pairs inside its limits")
    return wi, wo
