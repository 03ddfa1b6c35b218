"""The channels of a BRDF as linear sRGB: grey (1 channel), RGB (3), or spectral channels named like ``"550nm"``
(CIE 1931 2°, D65: ``fitkit.io.spectral_to_rgb_matrix``). Renders, tables, metrics and the report work in
linear sRGB."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._lobes import AbstractLobe
from ..io import channel_wavelength, spectral_to_rgb_matrix


def _channels_of(brdf):
    if isinstance(brdf, AbstractLobe):
        return ("c0",)
    ch = getattr(brdf, "channels", None)
    if ch is None:
        raise TypeError(f"render_sphere(brdf=...) must be a fitkit Model, lobe or TabulatedBRDF, "
                        f"got {type(brdf).__name__}")
    return tuple(ch)


def rgb_matrix_for(channels, *, owner: str = "render_sphere"):
    """(C, 3) matrix from C channels to linear sRGB: None for RGB, ones for grey, CIE for spectra."""
    channels = tuple(channels)
    if len(channels) == 3:
        return None
    if len(channels) == 1:
        return np.ones((1, 3))
    wl = []
    for name in channels:
        w = channel_wavelength(name)
        if w is None:
            raise ValueError(f"{owner}: {len(channels)} channels {channels[:4]}...; expected 1 (grey), 3 (RGB) or "
                             f"wavelength channels named like '400nm' (got {name!r})")
        wl.append(w)
    return np.asarray(spectral_to_rgb_matrix(np.array(wl)), dtype=float)


class _RGBView(eqx.Module):
    brdf: object
    matrix: object  # (C, 3) or None
    lobe: bool = eqx.field(static=True)

    def __call__(self, wi, wo):
        v = self.brdf(wi, wo)
        if self.lobe:
            v = v[..., None]
        if self.matrix is None:
            return v
        return jnp.tensordot(v, jnp.asarray(self.matrix, v.dtype), axes=1)


def rgb_view(brdf):
    """``brdf`` as a callable (wi, wo) → linear sRGB (..., 3) (grey and spectral converted)."""
    if isinstance(brdf, _RGBView):
        return brdf
    m = rgb_matrix_for(_channels_of(brdf))
    return _RGBView(brdf, None if m is None else jnp.asarray(m), isinstance(brdf, AbstractLobe))


