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
