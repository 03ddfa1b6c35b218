"""Model specs: short strings such as ``"lambert+poly4:fresnel"`` and their parametrisation.

Grammar (docs/fitting.md)::

    spec     := term ("+" term)*
    term     := name [":" masking] [":fresnel"]
    name     := "lambert" | "phong" | "blinn" | "schlick" | "lyon" | "cosquad"
              | "coscubic" | "poly" N | "ndfpoly" N | "ggx" | "beckmann"    (N = 1 … 12)
    masking  := "correlated" | "smith" | "vcavity"   (the microfacet families: ggx, beckmann, ndfpoly)

The names are the keys of ``fitkit._families.FAMILIES`` (one record per family).

Each term is one lobe with one scale per channel (a colour) and shape parameters
shared by every channel, as in Ngan et al. (2005, §4). ``:fresnel`` multiplies the
lobe by Schlick's Fresnel factor (Schlick 1994, eq. 24) with its own fitted f0,
shared by all channels. A microfacet term may name its shadowing–masking function
(``ggx:smith``); without one it is height-correlated Smith (``correlated``) for both
microfacet families.

A spec maps a flat, unconstrained parameter vector to a :class:`fitkit.Model`; the
constraints hold by construction (no clipping, no penalty). Each family's map is in
its record (``fitkit._families``):

- exponents n = exp(log lo + (log hi − log lo)·σ(θ)), σ the logistic function, with
  the ranges of ``EXPONENT_RANGE``; a fit whose σ(θ) reaches 1 − 1e-6 is flagged
  ``parameter_at_bound`` (an exponent running off to infinity);
- polynomial coefficients (``polyN``, ``ndfpolyN``, ``cosquad``, ``coscubic``) in the
  Bernstein basis with coefficients ≥ 0, so the lobe is non-negative on its whole
  support (Farouki 2012, the Bernstein basis' convex-hull property); the magnitude lives
  in the per-channel scale. For the plain lobes (``polyN``, ``cosquad``, ``coscubic``)
  the coefficients are also non-decreasing, bₖ = Σ_{j≤k} softmax(θ, 0)ⱼ, so the lobe
  never decreases towards the peak and its closed-form normal albedo bounds its albedo at
  every incidence; ``ndfpolyN`` takes b = softmax(θ, 0), any non-negative shape, since the
  microfacet normalization bounds its albedo. They are converted to the power basis for
  :class:`fitkit.PolyLobe` (exact, ``bernstein_to_power``);
- the cutoff u0 = 1 − 10^(−4σ(θ)) ∈ (0, 0.9999), uniform in log(1 − u0) (0.9999 ≈ a Blinn exponent of 7·10⁴);
- f0 = σ(θ) ∈ (0, 1); GGX α = exp(log 1e-3 + (log 2 − log 1e-3)·σ(θ)) ∈ (1e-3, 2).

The per-channel scales are not part of a lobe's shape block; ``fitkit._params``
lays them out after all the shape blocks.
"""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp

from ._door.spec_text import check_spec_text
from ._families import ALPHA_RANGE as ALPHA_RANGE
from ._families import EXPONENT_RANGE as EXPONENT_RANGE
from ._families import FAMILIES, MAX_DEGREE
from ._lobes import SchlickFresnel
from ._maps import CUTOFF_MAX as CUTOFF_MAX
from ._maps import bernstein_to_power as bernstein_to_power
from ._maps import logit
from ._params import model_from_params

_FIXED_NAMES = tuple(name for name, fam in FAMILIES.items() if not fam.has_degree)
VALID_NAMES = _FIXED_NAMES + tuple(f"{name}N" for name, fam in FAMILIES.items() if fam.has_degree)
_F0_START = 0.1


@dataclasses.dataclass(frozen=True)
class LobeSpec:
    """One term of a spec: a lobe family, its degree (poly lobes), a masking function and a Fresnel flag."""

    name: str
    degree: int = 0
    fresnel: bool = False
    masking: str | None = None

    def __post_init__(self):
        fam = FAMILIES.get(self.name)
        if fam is None:
            raise ValueError(f"LobeSpec(name={self.name!r}) must be one of {', '.join(VALID_NAMES)}")
        if self.masking is not None and self.masking not in fam.maskings:
            allowed = ", ".join(fam.maskings) if fam.maskings else "none (not a microfacet lobe)"
            raise ValueError(f"LobeSpec(masking={self.masking!r}) for '{self.name}': must be one of {allowed}")
        if self.masking is not None and self.masking == fam.maskings[0]:
            object.__setattr__(self, "masking", None)  # the default: one canonical form

    @property
    def family(self):
        return FAMILIES[self.name]

    @property
    def masking_name(self):
        """The masking function used (the family's default when the spec names none); None if not microfacet."""
        maskings = self.family.maskings
        return self.masking or (maskings[0] if maskings else None)

    def __str__(self) -> str:
        base = f"{self.name}{self.degree}" if self.family.has_degree else self.name
        if self.masking is not None:
            base += f":{self.masking}"
        return base + (":fresnel" if self.fresnel else "")

    # -- shape block layout ------------------------------------------------------------
    @property
    def n_base(self) -> int:
        return self.family.n_base(self.degree)

    @property
    def n_shape(self) -> int:
        return self.n_base + (1 if self.fresnel else 0)

    @property
    def closed_form_max(self) -> bool:
        """True when max albedo over incidence = the closed-form normal albedo (no Fresnel, N·H or R·V lobes)."""
        return not self.fresnel and self.family.closed_form_max

    @property
    def unit_bound(self) -> bool:
        """True for microfacet terms without Fresnel, whose max albedo is ≤ 1 by the masking normalization."""
        return not self.fresnel and self.family.unit_bound

    @property
    def specular(self) -> bool:
        return self.name != "lambert"

    def shape_names(self) -> tuple[str, ...]:
        """Names of the natural (constrained) shape parameters, in ``natural`` order."""
        return self.family.base_names(self.degree) + (("f0",) if self.fresnel else ())

    # -- raw -> natural -> lobe ---------------------------------------------------------
    def natural(self, raw) -> jax.Array:
        """Constrained shape parameters from the raw block (``shape_names`` order)."""
        base = self.family.natural(raw[: self.n_base], self.degree)
        if self.fresnel:
            base = jnp.concatenate([base, jax.nn.sigmoid(raw[self.n_base:self.n_base + 1])])
        return base

    def base_lobe(self, nat):
        """The lobe without its Fresnel factor."""
        return self.family.lobe(nat, self.degree, self.masking_name)

    def lobe_from_natural(self, nat):
        """The fitkit lobe for natural parameters (traced values allowed)."""
        lobe = self.base_lobe(nat)
        return SchlickFresnel(lobe, nat[-1]) if self.fresnel else lobe

    def at_bound(self, raw) -> jax.Array:
        """True when an exponent / roughness / cutoff sits at the end of its range."""
        return self.family.at_bound(raw[: self.n_base], self.degree)

    def init_raw(self, n_blinn, dtype, f0=_F0_START) -> jax.Array:
        """Raw shape block from a Blinn-equivalent exponent estimated from the data.

        Phong's R·V angle is twice the halfway angle, so n_phong ≈ n/4; GGX uses the
        Beckmann–Blinn correspondence α² = 2/(n + 2) (Walter et al. 2007, §5.2);
        polynomial lobes the exact Bernstein coefficients of exp(L(s − 1)) with the
        cutoff where (N·H)ⁿ falls to 1e-3 (docs/lobes.md). ``f0`` starts the Fresnel factor.
        """
        base = self.family.init_raw(n_blinn, self.degree, dtype)
        if self.fresnel:
            f0 = jnp.clip(jnp.asarray(f0, dtype), 1e-4, 1 - 1e-4)
            base = jnp.concatenate([base, logit(f0)[None].astype(dtype)])
        return base


_TERM = re.compile(r"^(?P<name>[a-z]+?)(?P<deg>[0-9]+)?(?P<mods>(:[a-z]+)*)$")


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

    @property
    def n_specular(self) -> int:
        return sum(t.specular for t in self.terms)

    def n_params(self, n_channels: int) -> int:
        """Length of the flat parameter vector: shape blocks, then (L, C) scales."""
        return self.n_shape + len(self.terms) * n_channels

    def shape_slices(self) -> tuple[slice, ...]:
        out, start = [], 0
        for t in self.terms:
            out.append(slice(start, start + t.n_shape))
            start += t.n_shape
        return tuple(out)

    def model(self, params, n_channels: int, *, channels=None):
        """The :class:`fitkit.Model` for a flat parameter vector (layout: ``fitkit._params``)."""
        return model_from_params(self, jnp.asarray(params), n_channels, channels=channels)


_MASKING_HELP = "; ".join(f"{name}: {', '.join(fam.maskings)}" for name, fam in FAMILIES.items() if fam.maskings)


def _unknown(spec, raw):
    return ValueError(
        f"parse_spec(spec={spec!r}): unknown term {raw!r}; valid lobe names: "
        f"{', '.join(VALID_NAMES)} (N = 1 … {MAX_DEGREE}), optionally followed by ':MASKING' "
        f"({_MASKING_HELP}) and ':fresnel', joined with '+'"
    )


def parse_spec(spec) -> ModelSpec:
    """Parse a model spec string (grammar in the module docstring and docs/fitting.md).

    Examples
    --------
    >>> str(parse_spec("Lambert + poly4:fresnel"))
    'lambert+poly4:fresnel'
    """
    if isinstance(spec, ModelSpec):
        return spec
    check_spec_text(spec)  # length, characters, number of terms
    text = spec.replace(" ", "").lower()
    if not text:
        raise ValueError(f"parse_spec(spec={spec!r}): empty spec; valid lobe names: {', '.join(VALID_NAMES)}")
    parts = text.split("+")
    terms = []
    for raw in parts:
        m = _TERM.match(raw)
        if m is None:
            raise _unknown(spec, raw)
        name, deg = m.group("name"), m.group("deg")
        fam = FAMILIES.get(name)
        if fam is None or fam.has_degree != (deg is not None):
            raise _unknown(spec, raw)
        mods = [x for x in m.group("mods").split(":") if x]
        fresnel, masking = False, None
        for mod in mods:
            if mod == "fresnel" and not fresnel:
                fresnel = True
            elif mod in fam.maskings and masking is None and not fresnel:
                masking = mod
            else:
                where = (f"'{name}' takes the masking {', '.join(fam.maskings)}" if fam.maskings
                         else f"'{name}' takes no masking")
                raise ValueError(f"parse_spec(spec={spec!r}): modifier ':{mod}' of {raw!r} is not allowed "
                                 f"({where}; ':fresnel' comes last, once)")
        degree = int(deg) if deg is not None else 0
        if fam.has_degree and not 1 <= degree <= MAX_DEGREE:
            raise ValueError(f"parse_spec(spec={spec!r}): degree of {raw!r} must be 1 … {MAX_DEGREE}")
        if name == "lambert" and fresnel:
            raise ValueError(f"parse_spec(spec={spec!r}): 'lambert:fresnel' is not supported (a Fresnel "
                             "factor on a diffuse lobe has no halfway vector meaning); use it on a specular lobe")
        terms.append(LobeSpec(name, degree, fresnel, masking))
    return ModelSpec(tuple(terms))
