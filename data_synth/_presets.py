"""Ground-truth materials: named presets, RGB and spectral.

Every preset is a :class:`fitkit.Model` whose lobes are normalized (maximum
directional albedo 1, in closed form for Blinn–Phong: seed eq. 9, corrected; see
``fitkit.BlinnPhong``) or physically bounded (GGX with Schlick Fresnel, whose single-
scattering albedo is below 1), with per-channel weights whose sum is below 1. The
maximum albedo of a sum is at most the sum of the maxima, so each preset conserves
energy; ``tests/test_synth.py`` measures it with ``fitkit.max_albedo``.

Spectral presets reuse the lobes of the RGB preset and give each lobe a reflectance
spectrum at 400, 410, …, 700 nm (31 bands): diffuse lobes take a patch of the
ColorChecker (N. Ohta's measurements, as shipped by colour-science), specular lobes
of dielectrics are flat, metallic ones take a smooth analytic spectrum.

References
----------
- Blinn, J. F. (1977). Models of light reflection for computer synthesized pictures.
- Walter, B. et al. (2007). Microfacet models for refraction through rough surfaces.
- Schlick, C. (1994). An inexpensive BRDF model for physically-based rendering.
- Ohta, N. (1997). The basis of color reproduction engineering (ColorChecker spectra),
  via ``colour.SDS_COLOURCHECKERS["ColorChecker N Ohta"]``.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

import fitkit
from fitkit._validate import validate_method

__all__ = ["PRESETS", "SPECTRAL_PRESETS", "WAVELENGTHS", "preset", "spectral_preset"]

WAVELENGTHS = np.arange(400.0, 701.0, 10.0)
"""Wavelengths (nm) of the spectral presets: 400 to 700 in 10 nm steps (31 bands)."""

RGB = ("r", "g", "b")


def _blinn(n: float):
    """Blinn–Phong lobe scaled by 1/A(n), its closed-form normal albedo (its maximum)."""
    lobe = fitkit.BlinnPhong(n)
    return fitkit.Scaled(lobe, 1.0 / lobe.normal_albedo())


def _ggx_fresnel(alpha: float, f0: float):
    return fitkit.SchlickFresnel(fitkit.GGX(alpha), f0)


@dataclasses.dataclass(frozen=True)
class PresetSpec:
    """A preset: lobe constructors with their parameters, RGB weights, spectra.

    ``lobes`` holds ``(kind, params)``; ``rgb`` one (r, g, b) weight per lobe;
    ``spectra`` one spectrum name per lobe (see :data:`SPECTRA`) with a scale.
    """

    description: str
    lobes: tuple
    rgb: tuple
    spectra: tuple


_LOBE_KINDS = {
    "lambert": lambda: fitkit.Lambert(),
    "blinn": _blinn,
    "ggx_fresnel": _ggx_fresnel,
}

PRESETS: dict[str, PresetSpec] = {
    "plastic": PresetSpec(
        "red plastic: Lambert + normalized Blinn–Phong n=200",
        (("lambert", {}), ("blinn", {"n": 200.0})),
        ((0.60, 0.12, 0.08), (0.06, 0.06, 0.06)),
        (("red", 0.85), ("flat", 0.06)),
    ),
    "painted_metal": PresetSpec(
        "metallic paint: weak Lambert + broad coloured normalized Blinn–Phong n=40",
        (("lambert", {}), ("blinn", {"n": 40.0})),
        ((0.08, 0.10, 0.16), (0.50, 0.46, 0.40)),
        (("blue", 0.40), ("gold", 0.55)),
    ),
    "near_mirror": PresetSpec(
        "near mirror: very sharp normalized Blinn–Phong n=5000 + faint Lambert",
        (("lambert", {}), ("blinn", {"n": 5000.0})),
        ((0.01, 0.01, 0.01), (0.90, 0.90, 0.90)),
        (("flat", 0.01), ("flat", 0.90)),
    ),
    "rough_clay": PresetSpec(
        "rough clay: nearly diffuse, Lambert + wide normalized Blinn–Phong n=3",
        (("lambert", {}), ("blinn", {"n": 3.0})),
        ((0.55, 0.36, 0.25), (0.05, 0.05, 0.05)),
        (("orange", 0.85), ("flat", 0.05)),
    ),
    "car_paint": PresetSpec(
        "two-lobe car paint: Lambert base + metallic-flake Blinn n=30 + clear-coat Blinn n=2000",
        (("lambert", {}), ("blinn", {"n": 30.0}), ("blinn", {"n": 2000.0})),
        ((0.05, 0.09, 0.30), (0.15, 0.22, 0.35), (0.05, 0.05, 0.05)),
        (("blue", 0.40), ("blue", 0.45), ("flat", 0.05)),
    ),
    "ggx_fresnel": PresetSpec(
        "cross-family truth: Lambert + GGX α=0.2 (height-correlated Smith) × Schlick Fresnel F0=0.04",
        (("lambert", {}), ("ggx_fresnel", {"alpha": 0.2, "f0": 0.04})),
        ((0.45, 0.30, 0.15), (1.0, 1.0, 1.0)),
        (("yellow", 0.65), ("flat", 1.0)),
    ),
}
"""Named RGB presets: lobes, parameters and weights (see docs/synth.md)."""


def _smooth(lo, hi, centre, width):
    return lo + (hi - lo) / (1.0 + np.exp(-(WAVELENGTHS - centre) / width))


def _checker(name: str):
    import colour  # NumPy-side dependency, only for the spectral presets

    sd = colour.SDS_COLOURCHECKERS["ColorChecker N Ohta"][name]
    return np.interp(WAVELENGTHS, sd.wavelengths, sd.values)


SPECTRA = {
    "flat": lambda: np.ones_like(WAVELENGTHS),
    "red": lambda: _checker("red"),
    "blue": lambda: _checker("blue"),
    "orange": lambda: _checker("orange"),
    "yellow": lambda: _checker("yellow"),
    # smooth analytic gold-like metal: 0.35 in the blue rising to 0.95 past 560 nm
    "gold": lambda: _smooth(0.35, 0.95, 530.0, 18.0),
}
"""Reflectance spectra (unitless, at :data:`WAVELENGTHS`), each scaled so its maximum is 1
before the preset's scale multiplies it (ColorChecker patches, analytic curves)."""


def _lobes(spec: PresetSpec):
    return [_LOBE_KINDS[kind](**params) for kind, params in spec.lobes]


def _spec(name: str, table) -> PresetSpec:
    return table[validate_method(name, table, "preset", "name")]


@functools.lru_cache(maxsize=None)
def preset(name: str) -> fitkit.Model:
    """The RGB ground-truth model of a named preset (channels ``("r", "g", "b")``).

    Parameters
    ----------
    name : str
        One of :data:`PRESETS`: ``plastic``, ``painted_metal``, ``near_mirror``,
        ``rough_clay``, ``car_paint``, ``ggx_fresnel``.
    """
    spec = _spec(name, PRESETS)
    return fitkit.Model(_lobes(spec), np.asarray(spec.rgb, dtype=np.float64), channels=RGB)


SPECTRAL_PRESETS = PRESETS


def _spectrum(name: str, scale: float) -> np.ndarray:
    s = np.asarray(SPECTRA[name](), dtype=np.float64)
    return scale * s / s.max()


@functools.lru_cache(maxsize=None)
def spectral_preset(name: str) -> fitkit.Model:
    """The spectral ground-truth model of a named preset: 31 channels, 400–700 nm step 10.

    Same lobes as :func:`preset`; each lobe's weight is a reflectance spectrum (see
    :data:`SPECTRA`) whose maximum is the preset's scale, so energy is conserved in
    every band. Channel names are the wavelengths as ``"400nm"``, ``"410nm"``, … (as fitkit.io names them).
    """
    spec = _spec(name, PRESETS)
    weights = np.stack([_spectrum(s, k) for s, k in spec.spectra])
    return fitkit.Model(_lobes(spec), weights, channels=tuple(f"{w:g}nm" for w in WAVELENGTHS))
