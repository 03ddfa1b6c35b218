"""RGL (EPFL) measured BRDFs, ``.bsdf`` tensor files: the samples each table entry stands for.

Dupuy & Jakob, "An Adaptive Parameterization for Efficient Material Acquisition and
Rendering", ACM TOG 37(6), 2018, section 5; the evaluation below follows Mitsuba 3's
``measured`` plugin (``src/bsdfs/measured.cpp``) and its ``Marginal2D`` warp
(``include/mitsuba/core/distr_2d.h``), which render these files.

A file stores, per incidence θi (and φi, one value for an isotropic material), a
32 × 32 table of reflectance (``rgb``, or ``spectra`` at ``wavelengths``) on the
*sample space* of the visible-normal distribution: the grid point ``s = (j/31, i/31)``
stands for the microfacet normal ``m`` reached by warping ``s`` through the VNDF table
(``vndf``, 128 × 128 over ``u_m = (√(2θm/π), (φm − φi + π)/2π)``), and for the outgoing
direction ``wo = 2 (wi·m) m − wi``. Mitsuba's ``eval`` (which returns BRDF × cos θo) is

    eval(wi, wo) = table(s) · D(u_m) / (4 σ(u_wi))        (when the ``jacobian`` flag is 1)

with ``D`` the ``ndf`` table and ``σ`` the projected-area table ``sigma``, both
bilinear on their 2 × 128 grids. The BRDF value of a sample is ``eval / cos θo``
(fitkit's samples carry no cosine factor).

The reader returns one sample per table entry at every incidence below 90° (at most
7 × 1024 for the database's isotropic files), leaving out, with their counts in the
provenance notes: the grazing incidence θi = 90° (cos θi = 0; Mitsuba evaluates 0
there), entries stored as 0 in every channel (the tables are zero-filled where the
gonioreflectometer did not reach: near-horizon outgoing directions), and entries whose
``wo`` falls below the horizon. The ``valid`` bit field is not used: Mitsuba ignores it,
and its meaning differs between the database's files (in ``paper_white`` its set bits
cover the zero-filled region, in ``cc_ibiza_sunset`` nearly every entry).
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from .._samples import Samples
from ._errors import FormatError
from ._spectral import spectral_to_rgb, wavelength_channel
from ._tensorfile import read_tensor_file

__all__ = ["read_rgl"]

_EPS = 2.0 ** -24  # dr::Epsilon<float>: the sample clip of Marginal2D
_GRAZING = 1e-6


def _lerp(a, b, t):
    return a + (b - a) * t


def _bilinear(table: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Marginal2D::eval of an unnormalised table (h, w) at unit coordinates (x, y)."""
    h, w = table.shape
    px = np.clip(x, 0.0, 1.0) * (w - 1)
    py = np.clip(y, 0.0, 1.0) * (h - 1)
    ox = np.minimum(px.astype(np.int64), w - 2)
    oy = np.minimum(py.astype(np.int64), h - 2)
    fx, fy = px - ox, py - oy
    v00, v10 = table[oy, ox], table[oy, ox + 1]
    v01, v11 = table[oy + 1, ox], table[oy + 1, ox + 1]
    return _lerp(_lerp(v00, v10, fx), _lerp(v01, v11, fx), fy)


def _sample_segment(s, inv_width, v0, v1):
    """Invert the CDF of a linear density from v0 to v1 on one cell (Marginal2D::sample_segment)."""
    non_const = np.abs(v0 - v1) > 1e-4 * (v0 + v1)
    divisor = np.where(non_const, v0 - v1, v0 + v1)
    s = s * 2.0 * inv_width
    s = np.where(non_const, v0 - np.sqrt(np.maximum(v0 * v0 + s * (v1 - v0), 0.0)), s)
    safe = np.where(divisor != 0.0, divisor, 1.0)
    return np.where(divisor != 0.0, s / safe, s)


def _warp_vndf(density: np.ndarray, sx: np.ndarray, sy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Marginal2D<…, Continuous=true>::sample of one VNDF slice (h, w): sample space → u_m.

    The density is bilinear over the grid and normalised to integrate to one; rows (y)
    are sampled from the marginal, then the column (x) from the conditional, each
    within its cell by inverting the piecewise-linear CDF.
    """
    d = np.asarray(density, dtype=np.float64)
    h, w = d.shape
    cond = np.cumsum(0.5 / (w - 1) * (d[:, :-1] + d[:, 1:]), axis=1)  # (h, w-1)
    marg = np.cumsum(0.5 / (h - 1) * (cond[:-1, -1] + cond[1:, -1]))  # (h-1,)
    norm = 1.0 / marg[-1]
    cond, marg, d = cond * norm, marg * norm, d * norm
    sx = np.clip(sx, _EPS, 1.0 - _EPS)
    sy = np.clip(sy, _EPS, 1.0 - _EPS)
    row = np.minimum(np.searchsorted(marg, sy, side="left"), h - 2)
    sy = sy - np.where(row > 0, marg[np.maximum(row - 1, 0)], 0.0)
    r0, r1 = cond[row, -1], cond[row + 1, -1]
    sy = _sample_segment(sy, h - 1, r0, r1)
    sx = sx * _lerp(r0, r1, sy)
    lerped = _lerp(cond[row], cond[row + 1], sy[:, None])  # (N, w-1)
    col = np.minimum(np.sum(lerped < sx[:, None], axis=1), w - 2)
    sx = sx - np.where(col > 0, lerped[np.arange(col.size), np.maximum(col - 1, 0)], 0.0)
    c0 = _lerp(d[row, col], d[row + 1, col], sy)
    c1 = _lerp(d[row, col + 1], d[row + 1, col + 1], sy)
    sx = _sample_segment(sx, w - 1, c0, c1)
    return (col + sx) / (w - 1), (row + sy) / (h - 1)


def _field(path, fields, name, dtype, rank):
    if name not in fields:
        raise FormatError(path, "header", f"a field {name!r} (an RGL BRDF file holds theta_i, phi_i, ndf, sigma, "
                          "vndf and rgb or spectra)", f"fields {sorted(fields)}")
    f = fields[name]
    if f.data.dtype != np.dtype(dtype) or f.data.ndim != rank:
        raise FormatError(path, f"byte offset {f.offset}, field {name!r}", f"a rank-{rank} {np.dtype(dtype).name} "
                          "array", f"{f.data.dtype.name} of shape {list(f.data.shape)}")
    return f.data


def _shape_error(path, fields, name, expected):
    f = fields[name]
    return FormatError(path, f"byte offset {f.offset}, field {name!r}", f"shape {expected}", str(list(f.data.shape)))


def read_rgl(path, *, rgb=True, negative: str = "clamp", illuminant="D65") -> Samples:
    """Read an RGL material-database ``.bsdf`` file (isotropic, RGB or spectral) as BRDF samples.

    Parameters
    ----------
    path : path-like
    rgb : {True, False, "srgb"}
        For a spectral file (``spectra`` and ``wavelengths`` fields): ``True``/``"srgb"``
        converts to linear sRGB through :func:`fitkit.io.spectral_to_rgb`; ``False`` keeps
        one channel per wavelength (``"400nm"``...). An RGB file (``rgb`` field) always
        gives ``r, g, b``.
    negative : {"clamp", "drop", "error", "keep"}
        Policy for negative values (measurement noise after colour conversion), as for
        :class:`fitkit.Samples`; the count is kept in ``provenance.n_negative``.
    illuminant : str
        Illuminant of the spectral→RGB conversion.

    Returns
    -------
    Samples
        One sample per measured table entry at every incidence below 90°, values in 1/sr
        (no cosine factor), with provenance (description, counts of the entries left out).

    Raises
    ------
    FormatError (a ValueError)
        Naming the file, the field and what was expected: a malformed container (see
        :func:`fitkit.io._tensorfile.read_tensor_file`), a missing field, a type or shape
        that does not match the others, non-finite tables, or an anisotropic file
        (several φi tables), which this reader does not evaluate.
    """
    if rgb not in (False, True, "srgb"):
        raise ValueError(f"read_rgl(rgb={rgb!r}) must be False, True or 'srgb'")
    path = pathlib.Path(path)
    fields = read_tensor_file(path)
    theta_i = _field(path, fields, "theta_i", np.float32, 1).astype(np.float64)
    phi_i = _field(path, fields, "phi_i", np.float32, 1).astype(np.float64)
    ndf = _field(path, fields, "ndf", np.float32, 2).astype(np.float64)
    sigma = _field(path, fields, "sigma", np.float32, 2).astype(np.float64)
    vndf = _field(path, fields, "vndf", np.float32, 4)
    if phi_i.size > 2:
        raise FormatError(path, f"byte offset {fields['phi_i'].offset}, field 'phi_i'",
                          "one φi value (an isotropic material)",
                          f"{phi_i.size} φi tables: an anisotropic RGL file, which fitkit does not read yet")
    n_phi, n_theta = phi_i.size, theta_i.size
    if n_theta < 1 or n_phi < 1:
        raise _shape_error(path, fields, "theta_i" if n_theta < 1 else "phi_i", "[at least 1]")
    for name, table in (("ndf", ndf), ("sigma", sigma)):
        if table.shape[0] < 2 or table.shape[1] < 2:
            raise _shape_error(path, fields, name, "[≥ 2, ≥ 2]")
    if vndf.shape[:2] != (n_phi, n_theta) or vndf.shape[2] < 2 or vndf.shape[3] < 2:
        raise _shape_error(path, fields, "vndf", f"[{n_phi}, {n_theta}, ≥ 2, ≥ 2] (φi, θi, then the grid)")
    if "rgb" in fields:
        table = _field(path, fields, "rgb", np.float32, 5)
        wavelengths = None
        n_channels = 3
        kind = "rgb"
    elif "spectra" in fields:
        table = _field(path, fields, "spectra", np.float32, 5)
        wavelengths = _field(path, fields, "wavelengths", np.float32, 1).astype(np.float64)
        n_channels = wavelengths.size
        kind = "spectra"
        if not (n_channels >= 1 and np.all(np.isfinite(wavelengths)) and np.all(wavelengths > 0)
                and np.all(np.diff(wavelengths) > 0)):
            raise FormatError(path, f"byte offset {fields['wavelengths'].offset}, field 'wavelengths'",
                              "positive, strictly increasing wavelengths in nm", f"{wavelengths[:8].tolist()}")
    else:
        raise FormatError(path, "header", "a field 'rgb' or 'spectra' (the reflectance tables)",
                          f"fields {sorted(fields)}")
    if table.shape[:3] != (n_phi, n_theta, n_channels) or table.shape[3] < 2 or table.shape[4] < 2:
        raise _shape_error(path, fields, kind, f"[{n_phi}, {n_theta}, {n_channels}, ≥ 2, ≥ 2]")
    grid_h, grid_w = table.shape[3], table.shape[4]
    for name, arr in (("theta_i", theta_i), ("phi_i", phi_i), ("ndf", ndf), ("sigma", sigma), ("vndf", vndf),
                      (kind, table)):
        if not np.all(np.isfinite(arr)):
            raise FormatError(path, f"byte offset {fields[name].offset}, field {name!r}", "finite values",
                              "NaN or infinity")
    if not (np.all(theta_i >= 0) and np.all(theta_i <= math.pi / 2 + 1e-5) and np.all(np.diff(theta_i) > 0)):
        raise FormatError(path, f"byte offset {fields['theta_i'].offset}, field 'theta_i'",
                          "increasing incidence angles in [0, π/2] radians", f"{theta_i.tolist()}")
    if np.any(vndf < 0) or np.any(vndf.reshape(n_phi * n_theta, -1).sum(axis=1) <= 0):
        raise FormatError(path, f"byte offset {fields['vndf'].offset}, field 'vndf'",
                          "a non-negative density with some mass in every slice", "a negative or empty slice")
    if np.any(sigma <= 0) or np.any(ndf < 0):
        raise FormatError(path, f"byte offset {fields['sigma'].offset}, field 'sigma'/'ndf'",
                          "a positive projected area and a non-negative NDF", "a value out of range")
    jacobian = True
    if "jacobian" in fields:
        jac = fields["jacobian"].data
        if jac.dtype != np.uint8 or jac.size != 1:
            raise _shape_error(path, fields, "jacobian", "[1] uint8")
        jacobian = bool(jac.ravel()[0])
    phi0 = phi_i[0]
    jy, jx = np.meshgrid(np.arange(grid_h), np.arange(grid_w), indexing="ij")
    sx, sy = (jx / (grid_w - 1)).ravel(), (jy / (grid_h - 1)).ravel()
    wi_all, wo_all, val_all = [], [], []
    n_grazing = n_invalid = n_below = 0
    for t, th in enumerate(theta_i):
        if th >= math.pi / 2 - _GRAZING:
            n_grazing += grid_h * grid_w
            continue
        ux, uy = _warp_vndf(vndf[0, t], sx, sy)
        theta_m = ux * ux * (math.pi / 2)
        phi_m = (2.0 * uy - 1.0) * math.pi + phi0
        m = np.stack([np.cos(phi_m) * np.sin(theta_m), np.sin(phi_m) * np.sin(theta_m), np.cos(theta_m)], axis=1)
        wi = np.array([math.cos(phi0) * math.sin(th), math.sin(phi0) * math.sin(th), math.cos(th)])
        wo = 2.0 * (m @ wi)[:, None] * m - wi
        wo /= np.linalg.norm(wo, axis=1, keepdims=True)
        values = table[0, t].reshape(n_channels, -1).T.astype(np.float64)  # (grid points, channels)
        if jacobian:
            u_wi = (math.sqrt(th * 2.0 / math.pi), 0.5)
            scale = _bilinear(ndf, ux, uy) / (4.0 * _bilinear(sigma, np.array([u_wi[0]]), np.array([u_wi[1]]))[0])
            values = values * scale[:, None]
        keep = np.any(values != 0.0, axis=1)  # zero in every channel: outside the measured range
        n_invalid += int((~keep).sum())
        above = wo[:, 2] > 1e-9
        n_below += int((keep & ~above).sum())
        keep &= above
        wi_all.append(np.broadcast_to(wi, (int(keep.sum()), 3)))
        wo_all.append(wo[keep])
        val_all.append(values[keep] / wo[keep, 2:3])  # Mitsuba's eval holds cos θo; samples do not
    if not wo_all or sum(len(w) for w in wo_all) == 0:
        raise FormatError(path, f"byte offset {fields['theta_i'].offset}, field 'theta_i'",
                          "an incidence below 90° with measured (non-zero) table entries", f"{theta_i.tolist()}")
    values = np.concatenate(val_all)
    channels = ["r", "g", "b"] if kind == "rgb" else [wavelength_channel(w) for w in wavelengths]
    description = bytes(fields["description"].data).decode("utf-8", "replace") if "description" in fields else ""
    notes = [f"format: RGL tensor file ({kind}, {n_theta} incidences × {grid_h}×{grid_w} grid, isotropic)",
             "units: 1/sr (BRDF, no cosine factor): Mitsuba's measured eval divided by cos θo",
             f"left out: {n_grazing} entries at θi = 90°, {n_invalid} zero in every channel (unmeasured), "
             f"{n_below} with wo below the horizon"]
    if description:
        notes.append(f"description: {description}")
    if kind == "spectra" and rgb:
        values = spectral_to_rgb(values, wavelengths, illuminant=illuminant)
        channels = ["r", "g", "b"]
        notes.append(f"rgb: linear sRGB from the spectra, illuminant {illuminant}, CIE 1931 2° observer")
    if negative == "error" and np.any(values < 0):
        r, c = np.argwhere(values < 0)[0]
        raise FormatError(path, f"field {kind!r}, sample {r + 1}, channel {channels[c]}", "a non-negative BRDF value",
                          f"{values[r, c]!r}")
    return Samples(np.concatenate(wi_all), np.concatenate(wo_all), values, channels=channels, negative=negative,
                   source=str(path), notes=tuple(notes))
