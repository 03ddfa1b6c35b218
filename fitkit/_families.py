"""One record per lobe family: how a spec term is parametrised, started, bounded and solved.

A spec term (``fitkit._spec.LobeSpec``) is a family name, a degree for the polynomial
families and a Fresnel flag. Everything the fitter needs to know about a family lives in
its record here, in :data:`FAMILIES`; the spec grammar, the parameter layout, the energy
bounds and the starts are derived from it:

- ``n_base(degree)`` and ``base_names(degree)``: the size and names of the shape block
  (the Fresnel f0, when present, is appended by the term);
- ``natural(raw, degree)``: the unconstrained block to the constrained parameters
  (exponents, roughness, Bernstein coefficients, cutoffs) — maps in the module docstring of
  ``fitkit._spec``;
- ``lobe(natural, degree)``: the fitkit lobe;
- ``init_raw(n, degree, dtype)``: a raw block for a Blinn-equivalent exponent n (the common
  currency of starts: every family can be started at "a lobe about as wide as (N·H)ⁿ");
- ``closed_form_max``: the lobe's maximum directional albedo is its closed-form normal albedo;
  ``unit_bound``: a microfacet lobe, whose albedo is ≤ 1 by the masking normalization;
- ``linear``: for the polynomial families, the lobe is linear in its Bernstein coefficients
  once the cutoff is fixed (``linear_basis``), which the fitter solves exactly
  (``fitkit._fit._linear``);
- ``cls``: the lobe class, whose name is the lobe's type in a model file (its fields and the ranges
  accepted from an untrusted file, checked before JAX is loaded, are ``FILE_FORMS[cls.__name__]`` in
  ``fitkit._door.model_file``, docs/formats.md); ``spec_term(lobe)``: the lobe's term in a spec
  (``fitkit._model_file.spec_of_model``);
- ``canonical(degree)`` and ``cost(degree)``: the representative instance whose exported C
  ``fitkit.spec_cost`` measures, and the operation-count estimate of its shape in that C
  (``fitkit._scene.cost.estimate_cost``).

Adding a family is one lobe file in ``fitkit/_lobes``, one record here and its emitter in
``fitkit/export/_codegen.py`` (docs/fitting.md, "Adding a lobe family", with Beckmann as the example).
"""

from __future__ import annotations

import abc
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ._geometry import cos_theta, halfway
from ._lobes import GGX, Beckmann, BlinnPhong, CosCubic, CosQuadratic, Lambert, Lyon, Phong, PolyLobe, PolyNDF, Schlick
from ._lobes._microfacet import microfacet
from ._lobes._polynomial import horner
from ._lobes.beckmann import BECKMANN_MASKINGS
from ._lobes.ggx import GGX_MASKINGS
from ._lobes.poly_ndf import POLY_NDF_MASKINGS
from ._maps import (
    LOG_EPS,
    albedo_moments,
    bernstein_rows,
    bernstein_to_power,
    cutoff_for_exponent,
    cutoff_from_raw,
    exp_bernstein,
    inv_log_range,
    log_range,
    monotone_bernstein,
    ndf_moments,
    raw_from_cutoff,
    raw_from_weights,
    softmax_last_fixed,
)

_AT_BOUND = 1e-6
MAX_DEGREE = 12



class AbstractFamily(abc.ABC):
    """A lobe family: the record the spec grammar, the fitter, the model file, the energy bound and the
    selection cost are derived from (the module docstring lists what each entry serves)."""

    name: str
    #: the lobe class (``fitkit._lobes``); its name is the family's type in a model file
    cls: type
    has_degree: bool = False
    closed_form_max: bool = True
    unit_bound: bool = False
    linear: bool = False
    #: masking functions a microfacet family accepts in a spec (the first is the default)
    maskings: tuple = ()
    #: operation-count estimate of the lobe's shape in the exported C, for families without a degree
    shape_cost: int = 0
    #: natural shape parameters of the canonical instance (families without a degree)
    canonical_natural: tuple = ()

    @abc.abstractmethod
    def n_base(self, degree: int) -> int:
        """Length of the raw shape block (without Fresnel)."""

    @abc.abstractmethod
    def base_names(self, degree: int) -> tuple:
        """Names of the natural shape parameters, in ``natural`` order."""

    @abc.abstractmethod
    def natural(self, raw, degree: int):
        """Constrained shape parameters from the raw block."""

    @abc.abstractmethod
    def lobe(self, nat, degree: int, masking: str | None = None):
        """The fitkit lobe for natural parameters (traced values allowed)."""

    @abc.abstractmethod
    def init_raw(self, n, degree: int, dtype):
        """A raw block for a lobe about as wide as the Blinn–Phong lobe (N·H)ⁿ."""

    def at_bound(self, raw, degree: int):
        """True when the width parameter sits at the end of its range."""
        return jnp.asarray(False)

    def width_exponent(self, nat, degree: int):
        """The Blinn-equivalent exponent of a lobe (None for Lambert): inverse of ``init_raw``'s map."""
        return None

    def n_coefficient_raws(self, degree: int) -> int:
        """How many leading raws of the block are polynomial coefficients (solved exactly by the fitter)."""
        return 0

    def spec_term(self, lobe) -> str:
        """The spec term of a lobe of this family, without masking or Fresnel (``"blinn"``, ``"poly4"``)."""
        return self.name

    def canonical(self, degree: int) -> tuple:
        """Natural shape parameters of the representative instance whose exported C is measured for the
        selection cost: moderate widths, and for polynomials flat coefficients with the cutoff at 0 (the
        Horner loop runs for every direction: the worst case, as a shader pays for its slowest lane)."""
        return self.canonical_natural

    def cost(self, degree: int) -> int:
        """Estimated instructions of the lobe's shape in the exported C (calibrated against callgrind)."""
        return self.shape_cost


class Lambert_(AbstractFamily):
    name = "lambert"
    cls = Lambert

    def n_base(self, degree):
        return 0

    def base_names(self, degree):
        return ()

    def natural(self, raw, degree):
        return jnp.zeros((0,), raw.dtype)

    def lobe(self, nat, degree, masking=None):
        return Lambert()

    def init_raw(self, n, degree, dtype):
        return jnp.zeros((0,), dtype)


@dataclasses.dataclass(frozen=True)
class Exponent(AbstractFamily):
    """One exponent n on a log-logistic map over ``bounds`` (Phong, Blinn–Phong, Schlick, Lyon)."""

    name: str
    cls: type
    bounds: tuple
    shape_cost: int
    #: the family's n for a Blinn exponent: Phong's R·V angle is twice the halfway angle, so n/4
    per_blinn: float = 1.0
    canonical_natural: tuple = (10.0,)

    def n_base(self, degree):
        return 1

    def base_names(self, degree):
        return ("n",)

    def natural(self, raw, degree):
        return log_range(raw[:1], *self.bounds)

    def lobe(self, nat, degree, masking=None):
        return self.cls(nat[0])

    def init_raw(self, n, degree, dtype):
        return inv_log_range(jnp.asarray(n, dtype) * self.per_blinn, *self.bounds, dtype)[None]

    def at_bound(self, raw, degree):
        s = jax.nn.sigmoid(raw[0])
        return (s > 1 - _AT_BOUND) | (s < _AT_BOUND)

    def width_exponent(self, nat, degree):
        return nat[0] / self.per_blinn


ALPHA_RANGE = (1e-3, 2.0)


@dataclasses.dataclass(frozen=True)
class Microfacet(AbstractFamily):
    """A microfacet NDF of one roughness α (GGX, Beckmann) on a log-logistic map over (1e-3, 2), with
    its masking functions; started by the Beckmann–Blinn match α² = 2/(n + 2) (Walter et al. 2007, §5.2:
    exact for Beckmann, the usual match for GGX). Its albedo is ≤ 1 by the masking normalization."""

    name: str
    cls: type
    maskings: tuple
    shape_cost: int
    closed_form_max: bool = False
    unit_bound: bool = True
    canonical_natural: tuple = (0.3,)

    def n_base(self, degree):
        return 1

    def base_names(self, degree):
        return ("alpha",)

    def natural(self, raw, degree):
        return log_range(raw[:1], *ALPHA_RANGE)

    def lobe(self, nat, degree, masking=None):
        return self.cls(nat[0], masking=masking or self.maskings[0])

    def init_raw(self, n, degree, dtype):
        n = jnp.asarray(n, dtype)
        return inv_log_range(jnp.sqrt(2.0 / (n + 2.0)), *ALPHA_RANGE, dtype)[None]

    def at_bound(self, raw, degree):
        s = jax.nn.sigmoid(raw[0])
        return (s > 1 - _AT_BOUND) | (s < _AT_BOUND)

    def width_exponent(self, nat, degree):
        return 2.0 / (nat[0] * nat[0]) - 2.0


class SeedPolynomial(AbstractFamily):
    """The seed's full-hemisphere cosine polynomials (cutoff 0), non-decreasing Bernstein coefficients."""

    linear = True

    def __init__(self, name, degree, cls, shape_cost):
        self.name, self._degree, self.cls, self.shape_cost = name, degree, cls, shape_cost
        self.canonical_natural = (1.0 / (degree + 1),) * (degree + 1)

    def n_base(self, degree):
        return self._degree

    def base_names(self, degree):
        return tuple(f"b{k}" for k in range(self._degree + 1))

    def natural(self, raw, degree):
        return monotone_bernstein(raw[: self._degree])

    def power(self, nat):
        K = self._degree
        return jnp.asarray(bernstein_to_power(K), nat.dtype) @ nat[: K + 1]

    def lobe(self, nat, degree, masking=None):
        c = self.power(nat)
        return CosQuadratic(c[2], c[1], c[0]) if self._degree == 2 else CosCubic(c[3], c[2], c[1], c[0])

    def init_raw(self, n, degree, dtype):
        K = self._degree
        b = exp_bernstein(jnp.minimum(jnp.asarray(n, dtype), 30.0), K, dtype)
        return raw_from_weights(jnp.concatenate([b[:1], jnp.diff(b)]) + 0.05)

    # -- linear structure: p(s) = Σ bₖ Bₖ(s), here s = u ---------------------------------------
    def linear_degree(self, degree):
        return self._degree

    def linear_basis(self, nat, degree, wi, wo, masking=None):
        u = cos_theta(halfway(wi, wo))
        return bernstein_rows(self._degree, u), albedo_moments(self._degree, jnp.zeros((), u.dtype))

    def free_coefficients(self, degree):
        return slice(0, self._degree + 1)

    def n_coefficient_raws(self, degree):
        return self._degree

    def coefficients_to_raw(self, b, raw, degree):
        inc = jnp.concatenate([b[:1], jnp.diff(b)])
        return raw_from_weights(jnp.maximum(inc, 0.0))

    monotone = True


@dataclasses.dataclass(frozen=True)
class CutoffPolynomial(AbstractFamily):
    """A polynomial of degree N in s = (u − u0)/(1 − u0) on u ≥ u0, Bernstein coefficients, fitted cutoff.

    b₀ = 0: the lobe is continuous at its cutoff (a jump there would draw a ring around every
    highlight, and a loss that moves only when the cutoff crosses a sample has no derivative in it:
    a fit with a free b₀ stopped where it started, docs/fitting.md). ``poly``: non-decreasing
    coefficients 0 = b₀ ≤ b₁ ≤ … ≤ b_N = 1 (increments softmax(θ, 0); the closed-form normal albedo
    is the maximum). ``ndfpoly``: any non-negative b₁ … b_N = softmax(θ, 0), used as a microfacet NDF
    with the masking of its term (height-correlated Smith by default; its albedo is ≤ 1 by the masking
    normalization).
    """

    name: str
    cls: type
    monotone: bool
    has_degree: bool = True
    linear: bool = True

    def spec_term(self, lobe):
        return f"{self.name}{np.shape(lobe.coeffs)[-1] - 1}"

    def canonical(self, degree):
        return (1.0 / (degree + 1),) * (degree + 1) + (0.0,)

    def cost(self, degree):
        """Cutoff test, rescaling and N Horner multiply-adds (2N + 4); an NDF adds its normalisation and
        masking (2N + 71)."""
        return 2 * degree + (4 if self.monotone else 71)

    @property
    def closed_form_max(self):
        return self.monotone

    @property
    def unit_bound(self):
        return not self.monotone

    @property
    def maskings(self):
        return () if self.monotone else POLY_NDF_MASKINGS

    def n_base(self, degree):
        return degree  # N − 1 softmax raws and the cutoff

    def base_names(self, degree):
        return tuple(f"b{k}" for k in range(degree + 1)) + ("cutoff",)

    def _coefficients(self, raw, degree):
        w = softmax_last_fixed(raw[: degree - 1])  # b₁ … b_N (monotone: their increments)
        b = jnp.cumsum(w) if self.monotone else w
        return jnp.concatenate([jnp.zeros((1,), raw.dtype), b])

    def natural(self, raw, degree):
        return jnp.concatenate([self._coefficients(raw, degree), cutoff_from_raw(raw[degree - 1:degree])])

    def lobe(self, nat, degree, masking=None):
        c = jnp.asarray(bernstein_to_power(degree), nat.dtype) @ nat[: degree + 1]
        if self.monotone:
            return PolyLobe(c, nat[degree + 1])
        return PolyNDF(c, nat[degree + 1], masking=masking or POLY_NDF_MASKINGS[0])

    def init_raw(self, n, degree, dtype):
        n = jnp.asarray(n, dtype)
        u0 = cutoff_for_exponent(n)
        L = jnp.minimum(n * (1.0 - u0), 30.0)
        b = exp_bernstein(L, degree, dtype).at[0].set(0.0)
        w = (jnp.diff(b) if self.monotone else b[1:]) + 0.05
        return jnp.concatenate([raw_from_weights(w), raw_from_cutoff(u0, dtype)[None]])

    def at_bound(self, raw, degree):
        return jax.nn.sigmoid(raw[degree - 1]) > 1 - _AT_BOUND

    def width_exponent(self, nat, degree):
        return LOG_EPS / jnp.maximum(1.0 - nat[degree + 1], 1e-12)

    # -- linear structure ------------------------------------------------------------------------
    def linear_degree(self, degree):
        return degree

    def free_coefficients(self, degree):
        """The Bernstein coefficients the linear solve moves (b₀ = 0 is fixed)."""
        return slice(1, degree + 1)

    def n_coefficient_raws(self, degree):
        return degree - 1

    def linear_basis(self, nat, degree, wi, wo, masking=None):
        """(β (K+1, N), n (K+1,)) with the lobe = Σ bₖ βₖ / Σ bₖ nₖ up to its per-channel scale.

        ``poly``: βₖ = Bₖ(s) on the support and nₖ the closed-form normal albedo of Bₖ (the albedo
        is linear in b), so the scale is the share of the energy budget. ``ndfpoly``: βₖ = Bₖ(s) ·
        G/(4 cos θi cos θo) and nₖ the NDF normalization of Bₖ (PolyNDF divides by Σ bₖ nₖ); the
        V-cavity G does not depend on b, Smith's G does (through Λ) and is taken at the coefficients
        of ``nat``, so the basis is exact for V-cavity and a linearisation for Smith. Directions are
        above the horizon (the caller masks the rest).
        """
        h = halfway(wi, wo)
        u = cos_theta(h)
        u0 = nat[degree + 1]
        s = (u - u0) / (1.0 - u0)
        rows = jnp.where(u[None] >= u0, bernstein_rows(degree, s), 0.0)
        if self.monotone:
            return rows, albedo_moments(degree, u0)
        g = self.lobe(nat, degree, masking).masking_term(wi, wo, h)
        return rows * microfacet(1.0, g, wi, wo)[None], ndf_moments(degree, u0)

    def coefficients_to_raw(self, b, raw, degree):
        """Raw block of free coefficients b₁ … b_N (any positive scale), keeping the cutoff of ``raw``."""
        w = jnp.diff(jnp.concatenate([jnp.zeros((1,), b.dtype), b])) if self.monotone else b
        return jnp.concatenate([raw_from_weights(jnp.maximum(w, 0.0)), raw[degree - 1:]])


EXPONENT_RANGE = {"phong": (0.1, 1e5), "blinn": (0.1, 1e5), "schlick": (0.1, 1e5), "lyon": (2.0, 1e5)}

FAMILIES: dict[str, AbstractFamily] = {
    "lambert": Lambert_(),
    "phong": Exponent("phong", Phong, EXPONENT_RANGE["phong"], 85, per_blinn=0.25),  # reflect, dot, clamp, powf
    "blinn": Exponent("blinn", BlinnPhong, EXPONENT_RANGE["blinn"], 79),  # clamp, powf
    "schlick": Exponent("schlick", Schlick, EXPONENT_RANGE["schlick"], 10),  # u / (n − n u + u): one division
    "lyon": Exponent("lyon", Lyon, EXPONENT_RANGE["lyon"], 80),  # clamp, powf
    "cosquad": SeedPolynomial("cosquad", 2, CosQuadratic, 6),
    "coscubic": SeedPolynomial("coscubic", 3, CosCubic, 8),
    "ggx": Microfacet("ggx", GGX, GGX_MASKINGS, 65),  # D and the height-correlated Smith term: sqrt, divisions
    "beckmann": Microfacet("beckmann", Beckmann, BECKMANN_MASKINGS, 238),  # three expf, two sqrtf, divisions
    "poly": CutoffPolynomial("poly", PolyLobe, monotone=True),
    "ndfpoly": CutoffPolynomial("ndfpoly", PolyNDF, monotone=False),
}
"""Every lobe family a spec can name, by name (``polyN`` and ``ndfpolyN`` take a degree)."""


def family(name: str) -> AbstractFamily:
    return FAMILIES[name]


def family_of_lobe(lobe) -> AbstractFamily | None:
    """The family whose lobe class ``lobe`` is (None for wrappers and lobes no family fits)."""
    for fam in FAMILIES.values():
        if type(lobe) is fam.cls:
            return fam
    return None


__all__ = ["FAMILIES", "AbstractFamily", "family", "family_of_lobe", "horner"]
