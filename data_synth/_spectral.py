"""Spectral campaigns to RGB: illuminant D65, CIE 1931 2° observer, linear sRGB.

The conversion is ``fitkit.io.spectral_to_rgb`` (CIE 15:2004 §7 integration of a
reflecting object, CAT02 adaptation to the sRGB whitepoint, columns normalised so a
flat spectrum v maps to RGB (v, v, v)).
"""

from __future__ import annotations

import numpy as np

import fitkit
from fitkit.io import channel_wavelength, spectral_to_rgb_matrix

__all__ = ["ILLUMINANT", "OBSERVER", "rgb_matrix", "to_rgb", "wavelengths_of"]

ILLUMINANT = "D65"
OBSERVER = "CIE 1931 2 Degree Standard Observer"


def rgb_matrix(wavelengths) -> np.ndarray:
    """The (n_wavelengths, 3) matrix T with rgb = spectral @ T (D65, CIE 1931 2°, linear sRGB)."""
    return spectral_to_rgb_matrix(wavelengths, illuminant=ILLUMINANT, observer=OBSERVER, colourspace="sRGB")


def wavelengths_of(samples: fitkit.Samples) -> np.ndarray:
    """Wavelengths (nm) from the channel names of a spectral campaign (``"400"``, ``"400nm"``)."""
    out = []
    for name in samples.channels:
        w = channel_wavelength(name)
        if w is None:
            raise ValueError(f"to_rgb(samples=...): channel {name!r} is not a wavelength in nm; "
                             "expected names like '400' or '400nm'")
        out.append(w)
    return np.asarray(out)


def to_rgb(samples: fitkit.Samples) -> fitkit.Samples:
    """The same campaign in linear sRGB (D65, CIE 1931 2° observer); channels r, g, b.

    Directions, weights and provenance notes are kept; the conversion is recorded in
    the notes. Negative components (saturated spectra outside the sRGB gamut, or
    negative noisy values) are kept, as in the spectral campaign.
    """
    wl = wavelengths_of(samples)
    rgb = np.asarray(samples.values) @ rgb_matrix(wl)
    note = f"rgb: linear sRGB from {wl.size} bands {wl[0]:g}-{wl[-1]:g} nm, illuminant {ILLUMINANT}, {OBSERVER}"
    return fitkit.Samples(np.asarray(samples.wi), np.asarray(samples.wo), rgb, np.asarray(samples.weights),
                          channels=("r", "g", "b"), negative="keep", source=samples.provenance.source,
                          notes=samples.provenance.notes + (note,), dtype=samples.values.dtype)
