"""Abstract lobe and the helpers every lobe uses."""

from __future__ import annotations

import abc
import math
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._custom_types import Direction, Scalar, Values
from .._geometry import above_horizon
from .._pretty import readable


def is_concrete(x) -> bool:
    """True for values known at trace time (Python or NumPy numbers, concrete arrays)."""
    return not isinstance(x, jax.core.Tracer)


def check_scalar(owner: str, name: str, value, *, lower=None, upper=None,
                 lower_open=False, upper_open=False):
    """Validate a concrete shape parameter at the boundary; tracers pass untouched.

    Raises ``ValueError`` naming ``owner(name=...)`` and the valid range, as
    optimistix does for its solver options.
    """
    if not is_concrete(value):
        return
    arr = np.asarray(value)
    if arr.size == 0:
        raise ValueError(f"{owner}({name}=...) must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}({name}={value!r}) must be finite")
    lo_txt = "-inf" if lower is None else f"{lower}"
    hi_txt = "inf" if upper is None else f"{upper}"
    rng = ("(" if lower_open else "[") + f"{lo_txt}, {hi_txt}" + (")" if upper_open or upper is None else "]")
    if lower is not None and (np.any(arr <= lower) if lower_open else np.any(arr < lower)):
        raise ValueError(f"{owner}({name}={value!r}) must lie in {rng}")
    if upper is not None and (np.any(arr >= upper) if upper_open else np.any(arr > upper)):
        raise ValueError(f"{owner}({name}={value!r}) must lie in {rng}")


def as_float(x):
    """Shape parameter as an inexact JAX array, keeping its dtype when it has one."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.inexact):
        x = x.astype(jnp.result_type(float))
    return x


def safe_log(base: Values):
    """(base > 0, log of the positive part): the parameter-free half of a lobe's power.

    Lobe powers are evaluated as exp(n·log u) on the positive part (:func:`pow_from_log`):
    a plain pow has a NaN gradient with respect to the exponent at base 0, and ``where``
    alone does not stop it.
    """
    positive = base > 0
    return positive, jnp.log(jnp.where(positive, base, 1.0))


def pow_from_log(log_base, exponent) -> Values:
    """base**exponent from ``safe_log(base)`` for base ≥ 0: zero where base ≤ 0, finite gradients."""
    positive, log = log_base
    return jnp.where(positive, jnp.exp(exponent * log), 0.0)


class QuadratureHint(eqx.Module):
    """How ``fitkit.albedo`` should lay out its grid for a lobe.

    ``frame`` is ``"halfway"`` (polar coordinates of H around the normal: lobes in
    N·H) or ``"reflect"`` (polar coordinates of wo around the mirror direction:
    lobes in R·V and Lambert). ``width`` is the lobe's angular scale in that frame's
    polar angle (radians); ``kinks`` are polar angles where the lobe is not smooth
    (polynomial cutoffs), used as panel boundaries.
    """

    frame: str = eqx.field(static=True)
    width: Scalar
    kinks: tuple = ()


def _or_normal(w):
    """``w`` where it is above the horizon, the normal (0, 0, 1) elsewhere; same shape as ``w``."""
    up = jnp.zeros((1,) * (w.ndim - 1) + (3,), w.dtype).at[..., 2].set(1.0)
    return jnp.where((w[..., 2] > 0)[..., None], w, up)


class AbstractLobe(eqx.Module):
    """A reflectance lobe: f(wi, wo) in 1/sr, one sample, broadcasting over leading axes.

    Directions are unit vectors in the z-up local frame, both pointing away from the
    surface. Every lobe returns zero when either direction is at or below the
    horizon, and is jit-, vmap- and grad-safe.

    Concrete lobes implement :meth:`_eval` (the formula, on directions known to be
    above the horizon) and :meth:`quadrature_hint`. Lobes with a closed-form albedo
    at normal incidence implement :meth:`normal_albedo`.

    A lobe whose parameters enter only after a parameter-free stage (the halfway cosine
    and its logarithm for Blinn) also splits its formula into :meth:`geometry` and
    :meth:`shade`: a fit evaluates the same samples at every solver step, and
    :meth:`prepare` lets it compute that stage once (``fitkit/_fit/_fit.py``; measured in
    benchmarks/bench_fit_batch.py).
    """

    def __repr__(self) -> str:
        return readable(self)

    reciprocal: ClassVar[bool] = True

    @abc.abstractmethod
    def _eval(self, wi: Direction, wo: Direction) -> Values:
        """The lobe formula; directions are above the horizon."""

    @abc.abstractmethod
    def quadrature_hint(self) -> QuadratureHint:
        """Grid layout for numerical albedo integration."""

    def normal_albedo(self) -> Scalar:
        """Closed-form directional albedo at normal incidence, ∫ f(n, wo) cos θo dωo."""
        raise TypeError(
            f"{type(self).__name__} has no closed-form normal albedo; "
            "use fitkit.albedo(lobe, 0.0) (numerical quadrature) instead"
        )

    def sample(self, wi: Direction, u):
        """``(wo, pdf)``: a direction drawn for ``wi`` from ``u`` (uniform in [0, 1)², shape ``(..., 2)``) with a
        density close to the lobe's shape, and that density in solid angle (:meth:`pdf`). Conventions in
        ``fitkit._lobes._sampling``: the density covers the whole sphere, directions below the horizon
        included (the BRDF is zero there). jit/vmap-safe."""
        raise TypeError(f"{type(self).__name__} has no sampler; lobes with one: {', '.join(sampled_lobes())}")

    def pdf(self, wi: Direction, wo: Direction) -> Values:
        """The density in solid angle with which :meth:`sample` draws ``wo`` for ``wi``."""
        raise TypeError(f"{type(self).__name__} has no sampler; lobes with one: {', '.join(sampled_lobes())}")

    def sampling_weight(self, wi: Direction) -> Values:
        """An estimate of the lobe's directional albedo at ``wi``, by which a model's sampler chooses among
        its lobes (any positive value keeps that sampler unbiased; a closer one lowers its variance): the
        closed-form normal albedo where there is one, else 1."""
        try:
            value = self.normal_albedo()
        except TypeError:
            value = 1.0
        return jnp.broadcast_to(jnp.asarray(value, jnp.result_type(float)), jnp.shape(wi)[:-1])

    @classmethod
    def geometry(cls, wi: Direction, wo: Direction):
        """The parameter-free quantities the formula needs (a pytree of per-sample arrays).

        Depends on the class only, never on the parameters; the default is the pair of
        directions itself, with :meth:`shade` calling :meth:`_eval`.
        """
        return wi, wo

    def shade(self, geometry) -> Values:
        """The formula from :meth:`geometry` of directions above the horizon."""
        return self._eval(*geometry)

    def prepare(self, wi, wo):
        """(above-horizon mask, :meth:`geometry`) of sample directions, for :meth:`evaluate_prepared`.

        Valid for every lobe of the same class whatever its parameters.
        """
        wi = jnp.asarray(wi)
        wo = jnp.asarray(wo)
        ok = above_horizon(wi, wo)
        # Evaluate on a safe direction where invalid so gradients stay finite: each direction below the horizon
        # replaced by the normal on its own, so that a direction shared by many (an albedo quadrature's wi, of
        # shape (1, …, 3) against (…, 3) outgoing ones) stays unbroadcast and what depends on it alone (Smith's
        # Λ(wi)) is computed once
        return ok, self.geometry(_or_normal(wi), _or_normal(wo))

    def evaluate_prepared(self, prepared) -> Values:
        """The lobe at samples prepared by :meth:`prepare` (zero below the horizon)."""
        ok, geometry = prepared
        return jnp.where(ok, self.shade(geometry), 0.0)

    @eqx.filter_jit
    def __call__(self, wi, wo) -> Values:
        return self.evaluate_prepared(self.prepare(wi, wo))


PI = math.pi


def sampled_lobes() -> list:
    """The names of the lobe classes with a sampler (they override :meth:`AbstractLobe.sample`)."""

    def walk(cls):
        for sub in cls.__subclasses__():
            yield sub
            yield from walk(sub)

    return sorted({c.__name__ for c in walk(AbstractLobe)
                   if c.sample is not AbstractLobe.sample and not getattr(c, "__abstractmethods__", None)})
