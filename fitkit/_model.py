"""A reflectance model: a sum of lobes, each with a per-channel scale (colour)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._custom_types import ChannelValues
from ._lobes import AbstractLobe
from ._lobes._base import is_concrete
from ._pretty import readable


class Model(eqx.Module):
    """f_c(wi, wo) = Σ_l weights[l, c] · lobe_l(wi, wo).

    Shape parameters live in the lobes and are shared by all channels; each lobe has
    one scale per channel, as in Ngan et al. (2005) and as engines use them (a
    diffuse colour, a specular colour).

    Parameters
    ----------
    lobes : sequence of AbstractLobe
    weights : array (L, C)
        Per-lobe, per-channel scales. A 1-D array of length L means one channel.
    channels : sequence of str, optional
        Channel names, kept for export and reports.
    """

    def __repr__(self) -> str:
        return readable(self)

    lobes: tuple
    weights: object
    channels: tuple[str, ...] = eqx.field(static=True)

    def __init__(self, lobes, weights, channels=None):
        lobes = tuple(lobes)
        if not lobes:
            raise ValueError("Model(lobes=...) must hold at least one lobe")
        for k, lobe in enumerate(lobes):
            if not isinstance(lobe, AbstractLobe):
                raise TypeError(f"Model(lobes[{k}]=...) must be a fitkit lobe, got {type(lobe).__name__}")
        weights = jnp.asarray(weights)
        if not jnp.issubdtype(weights.dtype, jnp.inexact):
            weights = weights.astype(jnp.result_type(float))
        if weights.ndim == 1:
            weights = weights[:, None]
        if weights.ndim != 2 or weights.shape[0] != len(lobes):
            raise ValueError(
                f"Model(weights=...) must have shape ({len(lobes)}, C), one row per lobe; got {weights.shape}"
            )
        if is_concrete(weights) and not np.all(np.isfinite(np.asarray(weights))):
            raise ValueError("Model(weights=...) must be finite")
        if channels is None:
            channels = tuple(f"c{k}" for k in range(weights.shape[1]))
        channels = tuple(channels)
        if len(channels) != weights.shape[1]:
            raise ValueError(f"Model(channels=...) must name {weights.shape[1]} channels, got {len(channels)}")
        self.lobes = lobes
        self.weights = weights
        self.channels = channels

    @property
    def n_channels(self) -> int:
        return self.weights.shape[1]

    @eqx.filter_jit
    def __call__(self, wi, wo) -> ChannelValues:
        total = 0.0
        for k, lobe in enumerate(self.lobes):
            value = lobe(wi, wo)[..., None]
            total = total + value * jnp.reshape(self.weights[k], (1,) * (value.ndim - 1) + (-1,))
        return total

    def normal_albedo(self):
        """Per-channel normal albedo, Σ_l weights[l] · normal_albedo(lobe_l); shape (C,)."""
        per_lobe = jnp.stack([jnp.asarray(lobe.normal_albedo()) for lobe in self.lobes])
        return jnp.sum(per_lobe[:, None] * self.weights, axis=0)

    def lobe_probabilities(self, wi):
        """(L, ...) probabilities with which :meth:`sample` picks each lobe at ``wi``: the lobe's mean weight over
        the channels times its albedo estimate (``AbstractLobe.sampling_weight``), normalised; uniform where
        every estimate is zero."""
        wi = jnp.asarray(wi)
        scale = jnp.maximum(jnp.mean(self.weights, axis=1), 0.0)
        raw = jnp.stack([s * jnp.maximum(lobe.sampling_weight(wi), 0.0) for s, lobe in zip(scale, self.lobes)])
        total = jnp.sum(raw, axis=0, keepdims=True)
        uniform = jnp.full_like(raw, 1.0 / len(self.lobes))
        return jnp.where(total > 0.0, raw / jnp.where(total > 0.0, total, 1.0), uniform)

    def pdf(self, wi, wo):
        """Density in solid angle with which :meth:`sample` draws ``wo`` for ``wi``: the mixture of the lobes'
        densities weighted by :meth:`lobe_probabilities` (one-sample multiple importance sampling, Veach
        1997, §9.2.4)."""
        wi, wo = jnp.asarray(wi), jnp.asarray(wo)
        probs = self.lobe_probabilities(wi)
        return sum(probs[k] * lobe.pdf(wi, wo) for k, lobe in enumerate(self.lobes))

    def sample(self, wi, u1, u2):
        """``(wo, pdf, weight)``: a lobe picked by ``u1`` (uniform in [0, 1)) with :meth:`lobe_probabilities`,
        ``wo`` drawn by that lobe's sampler from ``u2`` (``(..., 2)``), the mixture density :meth:`pdf` and the
        per-channel weight f(wi, wo) cos θo / pdf (zero below the horizon), as a path tracer uses them."""
        wi, u1, u2 = jnp.asarray(wi), jnp.asarray(u1), jnp.asarray(u2)
        probs = self.lobe_probabilities(wi)
        cdf = jnp.cumsum(probs, axis=0)
        choice = jnp.sum(u1[None] >= cdf[:-1], axis=0)  # index of the picked lobe
        drawn = [lobe.sample(wi, u2)[0] for lobe in self.lobes]
        wo = drawn[0]
        for k in range(1, len(drawn)):
            wo = jnp.where((choice == k)[..., None], drawn[k], wo)
        pdf = self.pdf(wi, wo)
        f = self(wi, wo)
        ok = (pdf > 0.0) & (wo[..., 2] > 0.0)
        weight = jnp.where(ok[..., None], f * wo[..., 2:] / jnp.where(ok, pdf, 1.0)[..., None], 0.0)
        return wo, pdf, weight
