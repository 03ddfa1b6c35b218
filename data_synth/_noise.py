"""Noise and defects of a gonioreflectometer campaign, composable and seeded.

A campaign goes through a list of noise terms in order. Each term sees a
:class:`Campaign` (true directions, the directions the instrument *reports*, the
values, a keep mask) and returns a new one. Each term draws from its own NumPy
``Generator``, seeded from the campaign seed, the term's name and its occurrence
(or from the term's own ``seed=`` parameter), so a campaign is deterministic and
adding a term does not change the draws of the others.

String form (:func:`parse_noise`): comma-separated terms ``name[:value]``; a
``key=value`` token continues the term before it::

    "mult:0.01,poisson:1e4,ref=0.5,outliers:0.001,scale=20,jitter:0.1"

The value after ``:`` sets the term's main parameter (first in the table).

=========  ===================  ===========================================================
term       parameters           effect
=========  ===================  ===========================================================
mult       sigma                v ← v·(1 + σ·ε), ε ~ N(0, 1) per value (relative noise)
add        sigma                v ← v + σ·ε (1/sr)
poisson    counts, ref=1/π      v ← ref·K/counts, K ~ Poisson(counts·v/ref): photon noise,
                                ``counts`` photons for a value ``ref`` (white Lambertian)
jitter     sigma, sigma_phi     reported θi, φi, θo, φo ← true + σ·ε (degrees); values stay
                                at the true directions (goniometer arm error)
gain       sigma, per_channel=0 v ← g·v, one g = 1 + σ·ε per campaign (or per channel)
outliers   rate, scale=10       a fraction ``rate`` of rows × scale^(±U(½, 1))
grazing    theta=80, p=1        rows with θi or θo > theta dropped with probability p
dark       sigma=1e-3, bias=σ   v ← v − bias + σ·ε (dark-current over-subtraction: small
                                negative values where the signal is weak)
=========  ===================  ===========================================================
"""

from __future__ import annotations

import dataclasses
import math
import zlib

import numpy as np

from ._geometry import _MIN_COS, _from_angles, _unit

__all__ = ["Campaign", "NOISES", "NoiseTerm", "apply_noise", "format_noise", "parse_noise", "term_rng"]


@dataclasses.dataclass(frozen=True)
class Campaign:
    """State of a synthetic campaign passed through the noise terms (NumPy arrays).

    Attributes
    ----------
    wi, wo : (N, 3)
        Directions the truth was evaluated at.
    wi_reported, wo_reported : (N, 3)
        Directions the instrument reports (differ from wi, wo under ``jitter``).
    values : (N, C)
    keep : (N,) bool
        Rows still in the campaign (``grazing`` drops rows).
    """

    wi: np.ndarray
    wo: np.ndarray
    wi_reported: np.ndarray
    wo_reported: np.ndarray
    values: np.ndarray
    keep: np.ndarray

    def replace(self, **kw) -> "Campaign":
        return dataclasses.replace(self, **kw)


def _pos(owner, name, v, *, strict=False, allow_zero=True):
    v = float(v)
    bad = not math.isfinite(v) or v < 0 or (v == 0 and (strict or not allow_zero))
    if bad:
        raise ValueError(f"noise {owner!r}: {name}={v!r} must be {'> 0' if strict else '≥ 0'}")
    return v


def mult(c: Campaign, rng, sigma=0.01) -> Campaign:
    """Multiplicative Gaussian noise v·(1 + σε): mean v, variance σ²v²."""
    sigma = _pos("mult", "sigma", sigma)
    return c.replace(values=c.values * (1.0 + sigma * rng.standard_normal(c.values.shape)))


def add(c: Campaign, rng, sigma=1e-3) -> Campaign:
    """Additive Gaussian noise v + σε (σ in 1/sr): mean v, variance σ²."""
    sigma = _pos("add", "sigma", sigma)
    return c.replace(values=c.values + sigma * rng.standard_normal(c.values.shape))


def poisson(c: Campaign, rng, counts=1e4, ref=1.0 / math.pi) -> Campaign:
    """Photon noise: K ~ Poisson(counts·v/ref), v ← ref·K/counts; mean v, variance ref·v/counts.

    ``counts`` is the expected photon count for a value ``ref`` (default 1/π, a white
    Lambertian standard, the usual calibration target). Negative inputs count as zero.
    """
    counts = _pos("poisson", "counts", counts, strict=True)
    ref = _pos("poisson", "ref", ref, strict=True)
    lam = counts * np.maximum(c.values, 0.0) / ref
    return c.replace(values=rng.poisson(lam).astype(np.float64) * (ref / counts))


def _angles(w):
    return np.arccos(np.clip(w[:, 2], -1.0, 1.0)), np.arctan2(w[:, 1], w[:, 0])


def _jitter_dirs(w, rng, s_t, s_p):
    t, p = _angles(w)
    t = t + s_t * rng.standard_normal(t.shape)
    p = p + s_p * rng.standard_normal(p.shape)
    # An arm reading past the pole is the same direction on the other side.
    p = np.where(t < 0, p + math.pi, p)
    t = np.minimum(np.abs(t), math.acos(_MIN_COS))
    return _unit(_from_angles(t, p))


def jitter(c: Campaign, rng, sigma=0.1, sigma_phi=None) -> Campaign:
    """Angular jitter of the goniometer arms (degrees, Gaussian per encoder).

    The reported θi, φi, θo, φo are the true ones plus σ·ε; the values stay those of
    the truth at the true directions. A reported θ past the pole flips φ by 180°; one
    past 89.95° is held there so reported directions stay above the horizon.
    """
    s_t = math.radians(_pos("jitter", "sigma", sigma))
    s_p = s_t if sigma_phi is None else math.radians(_pos("jitter", "sigma_phi", sigma_phi))
    return c.replace(wi_reported=_jitter_dirs(c.wi_reported, rng, s_t, s_p),
                     wo_reported=_jitter_dirs(c.wo_reported, rng, s_t, s_p))


def gain(c: Campaign, rng, sigma=0.02, per_channel=0) -> Campaign:
    """Calibration gain error: v ← g·v with g = 1 + σε once per campaign (per channel if set)."""
    sigma = _pos("gain", "sigma", sigma)
    shape = (c.values.shape[1],) if int(per_channel) else (1,)
    g = 1.0 + sigma * rng.standard_normal(shape)
    return c.replace(values=c.values * g)


def outliers(c: Campaign, rng, rate=1e-3, scale=10.0) -> Campaign:
    """A fraction ``rate`` of rows (Bernoulli per row) multiplied by scale^(±u), u ~ U(½, 1).

    Models dust, specks and detector glitches: every outlier is off by at least √scale.
    """
    rate = _pos("outliers", "rate", rate)
    if rate > 1:
        raise ValueError(f"noise 'outliers': rate={rate!r} must be in [0, 1]")
    scale = float(scale)
    if not (math.isfinite(scale) and scale > 1):
        raise ValueError(f"noise 'outliers': scale={scale!r} must be > 1")
    n = c.values.shape[0]
    hit = rng.random(n) < rate
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    factor = np.where(hit, scale ** (sign * rng.uniform(0.5, 1.0, n)), 1.0)
    return c.replace(values=c.values * factor[:, None])


def grazing(c: Campaign, rng, theta=80.0, p=1.0) -> Campaign:
    """Drop rows with θi or θo (true) above ``theta`` degrees, each with probability ``p``."""
    theta = float(theta)
    if not (math.isfinite(theta) and 0 < theta <= 90):
        raise ValueError(f"noise 'grazing': theta={theta!r} must be in (0, 90] degrees")
    p = float(p)
    if not 0 <= p <= 1:
        raise ValueError(f"noise 'grazing': p={p!r} must be in [0, 1]")
    cmin = math.cos(math.radians(theta))
    grazing_rows = (c.wi[:, 2] < cmin) | (c.wo[:, 2] < cmin)
    drop = grazing_rows & (rng.random(c.values.shape[0]) < p)
    return c.replace(keep=c.keep & ~drop)


def dark(c: Campaign, rng, sigma=1e-3, bias=None) -> Campaign:
    """Dark-current subtraction error: v ← v − bias + σε (1/sr); bias defaults to σ.

    Where the signal is weak the result is negative, as in real campaigns; synthesize
    keeps those values (``Samples(negative="keep")``).
    """
    sigma = _pos("dark", "sigma", sigma)
    bias = sigma if bias is None else float(bias)
    return c.replace(values=c.values - bias + sigma * rng.standard_normal(c.values.shape))


NOISES = {
    "mult": mult,
    "add": add,
    "poisson": poisson,
    "jitter": jitter,
    "gain": gain,
    "outliers": outliers,
    "grazing": grazing,
    "dark": dark,
}
"""Noise terms by name; each ``f(campaign, rng, **params) -> campaign``."""

_MAIN = {"mult": "sigma", "add": "sigma", "poisson": "counts", "jitter": "sigma", "gain": "sigma",
         "outliers": "rate", "grazing": "theta", "dark": "sigma"}


@dataclasses.dataclass(frozen=True)
class NoiseTerm:
    """One noise term: its name and parameters (``seed`` optional)."""

    name: str
    params: tuple = ()

    def kwargs(self) -> dict:
        return dict(self.params)


def _value(owner: str, key: str, text: str):
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"noise {owner!r}: {key}={text!r} must be a number") from None


def parse_noise(text) -> tuple[NoiseTerm, ...]:
    """Parse the noise string form into terms.

    Parameters
    ----------
    text : str, sequence of NoiseTerm, or None
        ``"mult:0.01,poisson:1e4,outliers:0.001"``; ``key=value`` tokens continue the
        previous term (``"outliers:0.001,scale=20"``). ``None``, ``""`` and ``"none"``
        mean no noise.

    Returns
    -------
    tuple of NoiseTerm

    Examples
    --------
    >>> parse_noise("mult:0.01,poisson:1e4,ref=0.5")
    (NoiseTerm(name='mult', params=(('sigma', 0.01),)), NoiseTerm(name='poisson', params=(('counts', 10000.0), ('ref', 0.5))))
    """
    if text is None:
        return ()
    if not isinstance(text, str):
        terms = tuple(text)
        for t in terms:
            if not isinstance(t, NoiseTerm) or t.name not in NOISES:
                raise ValueError(f"parse_noise: {t!r} must be a NoiseTerm named one of {sorted(NOISES)}")
        return terms
    if text.strip().lower() in ("", "none"):
        return ()
    terms: list[tuple[str, dict]] = []
    for tok in (t.strip() for t in text.split(",")):
        if not tok:
            continue
        head, colon, rest = tok.partition(":")
        if "=" in head and not colon:  # key=value continues the previous term
            if not terms:
                raise ValueError(f"noise {text!r}: parameter {tok!r} comes before any term name")
            key, _, val = tok.partition("=")
            name, params = terms[-1]
            key = key.strip()
            if key in params:
                raise ValueError(f"noise {text!r}: {name} parameter {key!r} given twice")
            params[key] = _value(name, key, val.strip())
            continue
        name = head.strip()
        if name not in NOISES:
            raise ValueError(f"noise term {name!r} (in {text!r}) must be one of {sorted(NOISES)}")
        params = {}
        rest = rest.strip()
        if rest:
            key, eq, val = rest.partition("=")
            if eq:
                params[key.strip()] = _value(name, key.strip(), val.strip())
            else:
                params[_MAIN[name]] = _value(name, _MAIN[name], rest)
        terms.append((name, params))
    out = []
    for name, params in terms:
        allowed = set(NOISES[name].__code__.co_varnames[2:NOISES[name].__code__.co_argcount]) | {"seed"}
        unknown = sorted(set(params) - allowed)
        if unknown:
            raise ValueError(f"noise term {name!r}: unknown parameter(s) {unknown}; "
                             f"expected some of {sorted(allowed)}")
        out.append(NoiseTerm(name, tuple(params.items())))
    return tuple(out)


def format_noise(terms) -> str:
    """Inverse of :func:`parse_noise`: the canonical string of the terms."""
    parts = []
    for t in parse_noise(terms):
        main = [f"{v:g}" for k, v in t.params if k == _MAIN[t.name]]
        kv = [f"{k}={v:g}" for k, v in t.params if k != _MAIN[t.name]]
        parts.append(",".join([t.name + (":" + main[0] if main else "")] + kv))
    return ",".join(parts)


def term_rng(seed: int, name: str, occurrence: int, own_seed=None) -> np.random.Generator:
    """The Generator of one term: from its own seed if given, else the campaign seed,
    the term's name (CRC-32) and its occurrence among terms of that name."""
    if own_seed is not None:
        entropy = [int(own_seed), zlib.crc32(name.encode())]
    else:
        entropy = [int(seed), zlib.crc32(name.encode()), int(occurrence), 0x5EED]
    return np.random.default_rng(np.random.SeedSequence(entropy))


def apply_noise(campaign: Campaign, noise, seed: int = 0) -> Campaign:
    """Pass a campaign through the noise terms (string form or parsed), in order."""
    seen: dict[str, int] = {}
    for term in parse_noise(noise):
        kw = term.kwargs()
        own = kw.pop("seed", None)
        k = seen.get(term.name, 0)
        seen[term.name] = k + 1
        campaign = NOISES[term.name](campaign, term_rng(seed, term.name, k, own), **kw)
    return campaign
