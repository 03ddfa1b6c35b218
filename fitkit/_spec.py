"""Model specs: short strings such as ``"lambert+poly4:fresnel"`` and their parametrisation.

Grammar (docs/fitting.md)::

    spec    := term ("+" term)*
    term    := name [":fresnel"]
    name    := "lambert" | "phong" | "blinn" | "schlick" | "lyon" | "cosquad"
             | "coscubic" | "poly" N | "ndfpoly" N | "ggx"      (N = 1 … 12)

Each term is one lobe with one scale per channel (a colour) and shape parameters
shared by every channel, as in Ngan et al. (2005, §4). ``:fresnel`` multiplies the
lobe by Schlick's Fresnel factor (Schlick 1994, eq. 24) with its own fitted f0,
shared by all channels.

A spec maps a flat, unconstrained parameter vector to a :class:`fitkit.Model`; the
constraints hold by construction (no clipping, no penalty):

- exponents n = exp(log lo + (log hi − log lo)·σ(θ)), σ the logistic function, with
  the ranges of ``EXPONENT_RANGE``; a fit whose σ(θ) reaches 1 − 1e-6 is flagged
  ``parameter_at_bound`` (an exponent running off to infinity);
- polynomial coefficients (``polyN``, ``ndfpolyN``, ``cosquad``, ``coscubic``) in the
  Bernstein basis with coefficients ≥ 0, so the lobe is
  non-negative on its whole support (Farouki 2012, the Bernstein basis' convex-hull
  property); the magnitude lives in the per-channel scale. For the plain lobes (``polyN``,
  ``cosquad``, ``coscubic``) the coefficients are also non-decreasing, bₖ = Σ_{j≤k} softmax(θ, 0)ⱼ,
  so the lobe never decreases towards the peak and its closed-form normal albedo bounds its
  albedo at every incidence (``_monotone_bernstein``); ``ndfpolyN`` takes b = softmax(θ, 0), any
  non-negative shape, since the microfacet normalization bounds its albedo. They are converted to
  the power basis for :class:`fitkit.PolyLobe` (exact, ``bernstein_to_power``);
- the cutoff u0 = 1 − 10^(−4σ(θ)) ∈ (0, 0.9999), uniform in log(1 − u0) (0.9999 ≈ a Blinn exponent of 7·10⁴);
- f0 = σ(θ) ∈ (0, 1); GGX α = exp(log 1e-3 + (log 2 − log 1e-3)·σ(θ)) ∈ (1e-3, 2).

The per-channel scales are not part of a lobe's shape block; ``fitkit._fit._params``
lays them out after all the shape blocks and applies the energy constraint.
"""

from __future__ import annotations

import dataclasses
import math
import re

import jax
import jax.numpy as jnp
import numpy as np

from ._lobes import (
    GGX,
    BlinnPhong,
    CosCubic,
    CosQuadratic,
    Lambert,
    Lyon,
    Phong,
    PolyLobe,
    PolyNDF,
    Schlick,
    SchlickFresnel,
)

EXPONENT_RANGE = {"phong": (0.1, 1e5), "blinn": (0.1, 1e5), "schlick": (0.1, 1e5), "lyon": (2.0, 1e5)}
ALPHA_RANGE = (1e-3, 2.0)
CUTOFF_MAX = 0.9999
# The cutoff is mapped on log(1 − u0): 1 − u0 = CUTOFF_MAX_GAP^σ(θ), so that sharp lobes (1 − u0 ~ 1/n) get
# the same resolution as wide ones, like the log-range exponents (a linear σ map squeezes every exponent above
# ~10³ into the last per mille of the logistic and stalls there).
_LOG_GAP = math.log(1.0 - CUTOFF_MAX)
MAX_DEGREE = 12
_AT_BOUND = 1e-6
_LOG_EPS = math.log(1e3)  # poly lobes: the cutoff keeps the lobe down to 1e-3 of its peak

_FIXED_NAMES = ("lambert", "phong", "blinn", "schlick", "lyon", "cosquad", "coscubic", "ggx")
VALID_NAMES = _FIXED_NAMES + ("polyN", "ndfpolyN")


def _logit(p):
    return jnp.log(p) - jnp.log1p(-p)


def _log_range(raw, lo, hi):
    return jnp.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * jax.nn.sigmoid(raw))


def _inv_log_range(value, lo, hi, dtype):
    s = (jnp.log(jnp.clip(value, lo, hi)) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return _logit(jnp.clip(s, 1e-4, 1 - 1e-4)).astype(dtype)


def bernstein_to_power(degree: int) -> np.ndarray:
    """Matrix M with power coefficients c = M @ b of Σₖ bₖ C(K,k) sᵏ (1−s)^{K−k}."""
    K = degree
    M = np.zeros((K + 1, K + 1))
    for k in range(K + 1):
        for j in range(k, K + 1):
            M[j, k] = math.comb(K, k) * math.comb(K - k, j - k) * (-1.0) ** (j - k)
    return M


def _softmax_last_fixed(raw):
    """softmax(raw₀ … raw_{K−1}, 0): K + 1 non-negative weights summing to one."""
    full = jnp.concatenate([raw, jnp.zeros((1,), raw.dtype)])
    return jax.nn.softmax(full)


def _cutoff(raw):
    """u0 = 1 − (1 − CUTOFF_MAX)^σ(raw) ∈ (0, CUTOFF_MAX): uniform in log(1 − u0) (see ``_LOG_GAP``)."""
    return -jnp.expm1(_LOG_GAP * jax.nn.sigmoid(raw))


def _monotone_bernstein(raw):
    """Non-decreasing Bernstein coefficients bₖ = Σ_{j≤k} wⱼ, w = softmax(raw, 0), so b_K = 1.

    Non-decreasing Bernstein coefficients make p(s) non-decreasing on [0, 1] (its derivative
    has the Bernstein coefficients K(b_{k+1} − bₖ) ≥ 0; Farouki 2012), and a lobe that does not
    decrease with N·H is a positive mixture of the steps 1[u ≥ c], each of which has its maximum
    directional albedo at normal incidence (measured: tests/test_albedo.py::test_step_lobes_peak_at_normal). So the closed-form
    normal albedo bounds the albedo at every incidence, which is what ``energy="strict"`` relies
    on. A free non-negative polynomial does not have that property (a counterexample 3.6 % above
    its normal albedo was found by tests/test_properties.py).
    """
    return jnp.cumsum(_softmax_last_fixed(raw))


def _monotone_bernstein_init(L, degree, dtype):
    """Raw parameters of the increments of bₖ = e^{L(k/K − 1)} (the Bernstein coefficients of a
    rescaled exp(L(s − 1))), mixed with a flat 0.05 so no increment starts in the softmax's flat tail."""
    k = jnp.arange(degree + 1, dtype=dtype)
    b = jnp.exp(L * (k / degree - 1.0))
    w = jnp.concatenate([b[:1], jnp.diff(b)]) + 0.05
    return jnp.log(w[:-1]) - jnp.log(w[-1])


def _bernstein_init(L, degree, dtype):
    """Raw softmax parameters of the Bernstein coefficients of exp(L (s − 1)), exact.

    exp(L s) = (1 − s + s e^{L/K})^K, so bₖ ∝ e^{L k / K}: raw_k = L (k/K − 1), here
    mixed with a flat 0.05 so that no coefficient starts in the flat tail of the softmax.
    """
    k = jnp.arange(degree, dtype=dtype)
    # mixed with 5% of a flat polynomial: a coefficient that starts near zero would sit
    # where the softmax has no gradient
    return jnp.log(jnp.exp(L * (k / degree - 1.0)) + 0.05)


@dataclasses.dataclass(frozen=True)
class LobeSpec:
    """One term of a spec: a lobe family, its degree (poly lobes) and a Fresnel flag."""

    name: str
    degree: int = 0
    fresnel: bool = False

    def __str__(self) -> str:
        base = f"{self.name}{self.degree}" if self.name in ("poly", "ndfpoly") else self.name
        return base + (":fresnel" if self.fresnel else "")

    # -- shape block layout ------------------------------------------------------------
    @property
    def n_base(self) -> int:
        if self.name == "lambert":
            return 0
        if self.name in ("phong", "blinn", "schlick", "lyon", "ggx"):
            return 1
        if self.name == "cosquad":
            return 2
        if self.name == "coscubic":
            return 3
        return self.degree + 1  # poly/ndfpoly: K Bernstein raws + 1 cutoff

    @property
    def n_shape(self) -> int:
        return self.n_base + (1 if self.fresnel else 0)

    @property
    def closed_form_max(self) -> bool:
        """True when max albedo over incidence = the closed-form normal albedo.

        Lobes in N·H or R·V without Fresnel lose energy towards grazing (checked in
        tests/test_fit.py with :func:`fitkit.max_albedo`); microfacet lobes and Fresnel
        products do not have a closed form and use quadrature (``_fit/_energy.py``).
        """
        return not self.fresnel and self.name not in ("ggx", "ndfpoly")

    def shape_names(self) -> tuple[str, ...]:
        """Names of the natural (constrained) shape parameters, in ``natural`` order."""
        if self.name in ("phong", "blinn", "schlick", "lyon"):
            names = ("n",)
        elif self.name == "ggx":
            names = ("alpha",)
        elif self.name in ("cosquad", "coscubic"):
            names = tuple(f"b{k}" for k in range(self.n_base + 1))
        elif self.name in ("poly", "ndfpoly"):
            names = tuple(f"b{k}" for k in range(self.degree + 1)) + ("cutoff",)
        else:
            names = ()
        return names + (("f0",) if self.fresnel else ())

    # -- raw -> natural -> lobe ---------------------------------------------------------
    def natural(self, raw) -> jax.Array:
        """Constrained shape parameters from the raw block (``shape_names`` order)."""
        out = []
        base = raw[: self.n_base]
        if self.name in EXPONENT_RANGE:
            out.append(_log_range(base, *EXPONENT_RANGE[self.name]))
        elif self.name == "ggx":
            out.append(_log_range(base, *ALPHA_RANGE))
        elif self.name in ("cosquad", "coscubic"):
            out.append(_monotone_bernstein(base))
        elif self.name == "poly":
            out.append(_monotone_bernstein(base[: self.degree]))
            out.append(_cutoff(base[self.degree:]))
        elif self.name == "ndfpoly":  # the microfacet normalization bounds the albedo: any shape ≥ 0
            out.append(_softmax_last_fixed(base[: self.degree]))
            out.append(_cutoff(base[self.degree:]))
        if self.fresnel:
            out.append(jax.nn.sigmoid(raw[self.n_base:]))
        if not out:
            return jnp.zeros((0,), raw.dtype)
        return jnp.concatenate(out)

    def lobe_from_natural(self, nat):
        """The fitkit lobe for natural parameters (traced values allowed)."""
        if self.name == "lambert":
            lobe = Lambert()
        elif self.name == "phong":
            lobe = Phong(nat[0])
        elif self.name == "blinn":
            lobe = BlinnPhong(nat[0])
        elif self.name == "schlick":
            lobe = Schlick(nat[0])
        elif self.name == "lyon":
            lobe = Lyon(nat[0])
        elif self.name == "ggx":
            lobe = GGX(nat[0])
        elif self.name in ("cosquad", "coscubic"):
            K = self.n_base
            c = jnp.asarray(bernstein_to_power(K), nat.dtype) @ nat[: K + 1]
            lobe = CosQuadratic(c[2], c[1], c[0]) if K == 2 else CosCubic(c[3], c[2], c[1], c[0])
        else:
            K = self.degree
            c = jnp.asarray(bernstein_to_power(K), nat.dtype) @ nat[: K + 1]
            cls = PolyLobe if self.name == "poly" else PolyNDF
            lobe = cls(c, nat[K + 1])
        if self.fresnel:
            lobe = SchlickFresnel(lobe, nat[-1])
        return lobe

    def at_bound(self, raw) -> jax.Array:
        """True when an exponent / roughness / cutoff sits at the end of its range."""
        if self.name in EXPONENT_RANGE or self.name == "ggx":
            s = jax.nn.sigmoid(raw[0])
            return (s > 1 - _AT_BOUND) | (s < _AT_BOUND)
        if self.name in ("poly", "ndfpoly"):
            return jax.nn.sigmoid(raw[self.degree]) > 1 - _AT_BOUND
        return jnp.asarray(False)

    def init_raw(self, n_blinn, dtype) -> jax.Array:
        """Raw shape block from a Blinn-equivalent exponent estimated from the data.

        Phong's R·V angle is twice the halfway angle, so n_phong ≈ n/4; GGX uses the
        Beckmann–Blinn correspondence α² = 2/(n + 2) (Walter et al. 2007, §5.2);
        polynomial lobes the exact Bernstein coefficients of exp(L(s − 1)) with the
        cutoff where (N·H)ⁿ falls to 1e-3 (docs/lobes.md).
        """
        n = jnp.asarray(n_blinn, dtype)
        parts = []
        if self.name in ("phong", "blinn", "schlick", "lyon"):
            target = n / 4.0 if self.name == "phong" else n
            parts.append(_inv_log_range(target, *EXPONENT_RANGE[self.name], dtype)[None])
        elif self.name == "ggx":
            parts.append(_inv_log_range(jnp.sqrt(2.0 / (n + 2.0)), *ALPHA_RANGE, dtype)[None])
        elif self.name in ("cosquad", "coscubic"):
            parts.append(_monotone_bernstein_init(jnp.minimum(n, 30.0), self.n_base, dtype))
        elif self.name in ("poly", "ndfpoly"):
            u0 = jnp.clip(1.0 - _LOG_EPS / n, 0.0, CUTOFF_MAX * (1 - 1e-3))
            L = jnp.minimum(n * (1.0 - u0), 30.0)
            init = _monotone_bernstein_init if self.name == "poly" else _bernstein_init
            parts.append(init(L, self.degree, dtype))
            parts.append(_logit(jnp.clip(jnp.log1p(-u0) / _LOG_GAP, 1e-3, 1 - 1e-3))[None].astype(dtype))
        if self.fresnel:
            parts.append(jnp.full((1,), _logit(0.1), dtype))
        if not parts:
            return jnp.zeros((0,), dtype)
        return jnp.concatenate(parts)


_TERM = re.compile(r"^(?P<name>[a-z]+?)(?P<deg>\d+)?(?P<fresnel>:fresnel)?$")


@dataclasses.dataclass(frozen=True)
class ModelSpec:
    """A sum of lobes: ``ModelSpec.parse("lambert+blinn")``; ``str(spec)`` gives it back."""

    terms: tuple[LobeSpec, ...]

    def __str__(self) -> str:
        return "+".join(str(t) for t in self.terms)

    def __len__(self) -> int:
        return len(self.terms)

    @classmethod
    def parse(cls, spec: str) -> "ModelSpec":
        return parse_spec(spec)

    @property
    def n_shape(self) -> int:
        return sum(t.n_shape for t in self.terms)

    def n_params(self, n_channels: int) -> int:
        """Length of the flat parameter vector: shape blocks, then (L, C) scales."""
        return self.n_shape + len(self.terms) * n_channels

    def shape_slices(self) -> tuple[slice, ...]:
        out, start = [], 0
        for t in self.terms:
            out.append(slice(start, start + t.n_shape))
            start += t.n_shape
        return tuple(out)

    def model(self, params, n_channels: int, *, channels=None, energy: str = "strict"):
        """The :class:`fitkit.Model` for a flat parameter vector (see ``fitkit._fit._params``)."""
        from ._fit._params import model_from_params

        return model_from_params(self, jnp.asarray(params), n_channels, energy=energy, channels=channels)


def parse_spec(spec) -> ModelSpec:
    """Parse a model spec string (grammar in the module docstring and docs/fitting.md).

    Examples
    --------
    >>> str(parse_spec("Lambert + poly4:fresnel"))
    'lambert+poly4:fresnel'
    """
    if isinstance(spec, ModelSpec):
        return spec
    if not isinstance(spec, str):
        raise TypeError(f"parse_spec(spec=...) must be a string, got {type(spec).__name__}")
    text = spec.replace(" ", "").lower()
    if not text:
        raise ValueError(f"parse_spec(spec={spec!r}): empty spec; valid lobe names: {', '.join(VALID_NAMES)}")
    terms = []
    for raw in text.split("+"):
        m = _TERM.match(raw)
        name, deg = (m.group("name"), m.group("deg")) if m else (raw, None)
        fresnel = bool(m and m.group("fresnel"))
        if m is None or (name in ("poly", "ndfpoly")) != (deg is not None) or (
            name not in _FIXED_NAMES and name not in ("poly", "ndfpoly")
        ):
            raise ValueError(
                f"parse_spec(spec={spec!r}): unknown term {raw!r}; valid lobe names: "
                f"{', '.join(VALID_NAMES)} (N = 1 … {MAX_DEGREE}), optionally followed by ':fresnel', joined with '+'"
            )
        degree = int(deg) if deg is not None else 0
        if name in ("poly", "ndfpoly") and not 1 <= degree <= MAX_DEGREE:
            raise ValueError(f"parse_spec(spec={spec!r}): degree of {raw!r} must be 1 … {MAX_DEGREE}")
        if name == "lambert" and fresnel:
            raise ValueError(f"parse_spec(spec={spec!r}): 'lambert:fresnel' is not supported (a Fresnel "
                             "factor on a diffuse lobe has no halfway vector meaning); use it on a specular lobe")
        terms.append(LobeSpec(name, degree, fresnel))
    return ModelSpec(tuple(terms))
