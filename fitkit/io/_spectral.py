"""Spectral BRDF values to linear RGB, with colour-science's colorimetric data.

A BRDF spectrum f(λ) (1/sr) is a reflectance-like quantity per steradian: lit by an
illuminant S(λ) it reflects S(λ)·f(λ) per sr. Its tristimulus values follow the CIE
integration of a reflecting object (CIE 15:2004, eq. 7.1-7.3; ASTM E308):

    X_k = Σ_λ f(λ) S(λ) x̄_k(λ) Δλ

which are then adapted to the colourspace's whitepoint (von Kries / CAT02) and taken
to linear RGB with the colourspace's XYZ→RGB matrix. Finally each channel is divided
by the RGB of the flat unit spectrum, so that **a flat spectrum of value v maps to
RGB (v, v, v)**: the illuminant is the white. That normalization equals the usual
``k = 1 / Σ S ȳ Δλ`` luminance normalization up to a diagonal correction of order
1e-4 (the tabulated illuminant's white point differs slightly from the colourspace's
nominal one), and it makes grey materials stay exactly grey.

The result is linear (no transfer function): RGB BRDF values in 1/sr.
"""

from __future__ import annotations

import hashlib
import json
import re

import numpy as np

from .._atomic import write_text
from .._cachedir import cache_folder

__all__ = ["channel_wavelength", "spectral_to_rgb", "spectral_to_rgb_matrix", "wavelength_channel"]

#: A spectral channel's name: a wavelength in nm, with or without the unit (``"400nm"``, ``"400 nm"``, ``"400"``)
_WAVELENGTH = re.compile(r"^\s*(\d+(?:\.\d*)?(?:[eE][+-]?\d+)?)\s*(?:nm)?\s*$", re.IGNORECASE | re.ASCII)


def channel_wavelength(name) -> float | None:
    """The wavelength (nm) a channel name stands for, or None when it is not one (``"r"``, ``"c0"``).

    The one grammar of spectral channel names in fitkit (readers, writers, renders, data_synth):
    a positive decimal number of nanometres, optionally followed by ``nm`` (any case, spaces allowed).
    """
    m = _WAVELENGTH.match(str(name))
    if m is None:
        return None
    value = float(m.group(1))
    return value if 0.0 < value < float("inf") else None


def wavelength_channel(wavelength) -> str:
    """The channel name fitkit gives a wavelength in nm: ``"400nm"``, ``"412.5nm"``."""
    return f"{float(wavelength):g}nm"


def _lookup(kind: str, mapping, name):
    if not isinstance(name, str):
        return name
    try:
        return mapping[name]
    except KeyError:
        valid = sorted(str(k) for k in mapping.keys())
        shown = ", ".join(valid[:25]) + (", ..." if len(valid) > 25 else "")
        raise ValueError(f"spectral_to_rgb({kind}={name!r}) must be one of: {shown}") from None


def spectral_to_rgb_matrix(
    wavelengths,
    *,
    illuminant="D65",
    observer="CIE 1931 2 Degree Standard Observer",
    colourspace="sRGB",
    chromatic_adaptation_transform="CAT02",
) -> np.ndarray:
    """The (n_wavelengths, 3) matrix T with rgb = values @ T (see module docstring).

    Columns of T sum to one, so a flat spectrum maps to equal channels.

    Parameters
    ----------
    wavelengths : array (n,)
        Band centres in nm, strictly increasing, inside the domains of the observer's
        colour matching functions and of the illuminant (no extrapolation).
    illuminant : str or colour.SpectralDistribution
        A key of ``colour.SDS_ILLUMINANTS`` (``"D65"``, ``"A"``, ``"D50"``...).
    observer : str or colour.MultiSpectralDistributions
        A key of ``colour.MSDS_CMFS``.
    colourspace : str or colour.RGB_Colourspace
        A key of ``colour.RGB_COLOURSPACES``; the linear (decoded) space is used.
    chromatic_adaptation_transform : str
        Transform from the illuminant's white to the colourspace's whitepoint, as for
        ``colour.adaptation.matrix_chromatic_adaptation_VonKries``.
    """
    wl = np.asarray(wavelengths, dtype=np.float64).reshape(-1)
    if wl.size == 0 or not np.all(np.isfinite(wl)):
        raise ValueError(f"spectral_to_rgb(wavelengths=...) must be finite numbers in nm, got {wl!r}")
    if wl.size > 1 and not np.all(np.diff(wl) > 0):
        raise ValueError("spectral_to_rgb(wavelengths=...) must be strictly increasing")
    names = (illuminant, observer, colourspace, chromatic_adaptation_transform)
    if all(isinstance(n, str) for n in names):
        return _cached_matrix(wl, names)
    return _matrix(wl, *names)


def _cached_matrix(wl, names):
    """:func:`_matrix` for named data, kept in the cache folder (JSON numbers) so that a later process
    converts without importing colour-science (≈ 0.9 s); recomputed when absent or unreadable."""
    folder = cache_folder()
    if folder is None:
        return _matrix(wl, *names)
    import importlib.metadata

    try:
        version = importlib.metadata.version("colour-science")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - a dependency
        version = "?"
    key = json.dumps([wl.tolist(), list(names), version])
    path = folder / "colour" / (hashlib.sha256(key.encode()).hexdigest()[:32] + ".json")
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
        if stored.get("key") == key:
            matrix = np.asarray(stored["matrix"], dtype=np.float64)
            if matrix.shape == (wl.size, 3) and np.all(np.isfinite(matrix)):
                return matrix
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        pass
    matrix = _matrix(wl, *names)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps({"key": key, "matrix": matrix.tolist()}))
    except OSError:  # a read-only cache folder: work without writing
        pass
    return matrix


def _matrix(wl, illuminant, observer, colourspace, chromatic_adaptation_transform):
    import colour  # colour-science: imported only when a matrix is computed (it takes ≈ 0.9 s)

    cmfs = _lookup("observer", colour.MSDS_CMFS, observer)
    sd = _lookup("illuminant", colour.SDS_ILLUMINANTS, illuminant)
    space = _lookup("colourspace", colour.RGB_COLOURSPACES, colourspace)
    for what, dist in (("observer", cmfs), ("illuminant", sd)):
        lo, hi = float(dist.domain[0]), float(dist.domain[-1])
        if wl[0] < lo or wl[-1] > hi:
            raise ValueError(
                f"spectral_to_rgb(wavelengths=...) spans {wl[0]:g}-{wl[-1]:g} nm, outside the {what} "
                f"{dist.name!r} domain {lo:g}-{hi:g} nm"
            )
    step = np.gradient(wl) if wl.size > 1 else np.ones(1)
    # CIE 15:2004 eq. 7.1-7.3 (rectangle rule), one row per wavelength.
    weights = np.asarray(cmfs[wl], dtype=np.float64) * (np.asarray(sd[wl], dtype=np.float64) * step)[:, None]
    white_xyz = weights.sum(axis=0)
    target_xyz = colour.xy_to_XYZ(space.whitepoint) * white_xyz[1]
    adapt = colour.adaptation.matrix_chromatic_adaptation_VonKries(
        white_xyz, target_xyz, transform=chromatic_adaptation_transform
    )
    to_rgb = np.asarray(space.matrix_XYZ_to_RGB, dtype=np.float64) @ adapt
    matrix = weights @ to_rgb.T
    total = matrix.sum(axis=0)
    if not np.all(total > 0):
        raise ValueError(
            f"spectral_to_rgb: the flat spectrum has RGB {total} in {space.name!r}; cannot normalise "
            "(is the illuminant zero over these wavelengths?)"
        )
    return matrix / total


def spectral_to_rgb(
    values,
    wavelengths,
    *,
    illuminant="D65",
    observer="CIE 1931 2 Degree Standard Observer",
    colourspace="sRGB",
    chromatic_adaptation_transform="CAT02",
) -> np.ndarray:
    """Linear RGB of spectral BRDF values, shape (..., 3).

    Parameters
    ----------
    values : array (..., n_wavelengths)
        Spectral BRDF values (1/sr), channel last.
    wavelengths : array (n_wavelengths,)
        Band centres in nm.
    illuminant, observer, colourspace, chromatic_adaptation_transform
        As for :func:`spectral_to_rgb_matrix`.

    Returns
    -------
    array (..., 3)
        Linear RGB in 1/sr. Saturated spectra may give negative components (outside
        the colourspace's gamut); readers apply their ``negative`` policy afterwards.

    Notes
    -----
    A flat spectrum of value v maps to (v, v, v) to rounding (columns of the matrix
    sum to one). References: CIE 15:2004 *Colorimetry*, §7; ASTM E308-15; colour-science
    (Mansencal et al.) for the CMFs, illuminants and colourspace matrices.

    Examples
    --------
    >>> import numpy as np
    >>> wl = np.arange(400.0, 701.0, 10.0)
    >>> np.allclose(spectral_to_rgb(np.full(31, 0.5), wl), 0.5, rtol=1e-12)
    True
    """
    values = np.asarray(values, dtype=np.float64)
    wl = np.asarray(wavelengths, dtype=np.float64).reshape(-1)
    if values.shape[-1:] != wl.shape:
        raise ValueError(
            f"spectral_to_rgb(values=...) must have {wl.size} values on its last axis (one per wavelength), "
            f"got shape {values.shape}"
        )
    matrix = spectral_to_rgb_matrix(
        wl, illuminant=illuminant, observer=observer, colourspace=colourspace,
        chromatic_adaptation_transform=chromatic_adaptation_transform,
    )
    return values @ matrix
