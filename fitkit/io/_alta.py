"""ALTA's text data layout (Belcour et al., the ALTA BRDF analysis library; ``sources/core/data_storage.cpp``).

Layout (see docs/formats.md)::

    #DIM 3 1                               input coordinates, output values per record
    #PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI    how the inputs encode (L, V)
    #PARAM_OUT INV_STERADIAN               what the outputs are (optional)
    #VS 0                                  a confidence interval after the outputs: 0, 1 (±dt) or 2 (min, max)
    0.2617 -1.5707 0.0000 0.000731         one record per line, whitespace-separated

The inputs are converted to the light direction L (fitkit's ``wi``) and the view V
(``wo``) with ALTA's own formulas (``sources/core/params.cpp``, ``params::to_cartesian`` and
``from_cartesian``; ALTA puts V in coordinates 0..2 and L in 3..5). Parametrisations read:

- ``ISOTROPIC_TL_TV_PROJ_DPHI`` (θl, θv cos Δφ, θv sin Δφ), L in the x–z plane and V at
  azimuth Δφ, as ALTA's ``to_cartesian`` reads it (its ``from_cartesian`` writes
  Δφ = φl − φv, the mirror image: the same isotropic BRDF);
- ``SPHERICAL_TL_PL_TV_PV`` (θl, φl, θv, φv);
- ``ISOTROPIC_TV_TL_DPHI`` (θv, θl, Δφ = φl − φv), V in the x–z plane;
- ``RUSIN_TH_TD_PD`` (θh, θd, φd) and ``RUSIN_TH_PH_TD_PD`` (θh, φh, θd, φd), Rusinkiewicz's
  half/difference angles, V the difference vector in the half-vector frame;
- ``CARTESIAN`` (Vx, Vy, Vz, Lx, Ly, Lz).

Outputs: ``INV_STERADIAN`` (BRDF in 1/sr, one channel per output), ``RGB_COLOR`` (three
channels, 1/sr), ``INV_STERADIAN_COSINE_FACTOR`` (BRDF × cos θv, divided here by cos θv).
A file without ``#PARAM_OUT`` is ALTA's ``UNKNOWN_OUTPUT``, which ALTA's fitters treat as
BRDF values: read as 1/sr with a provenance note, or as the unit passed in ``output=``.
Anything else is rejected by name.
"""

from __future__ import annotations

import pathlib

import numpy as np

from .._samples import Samples
from ._errors import FormatError, numeric_rows, read_text

__all__ = ["read_alta", "ALTA_INPUTS", "ALTA_OUTPUTS"]


def _spherical(theta, phi):
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def _tl_tv_proj_dphi(x):
    theta_v = np.hypot(x[:, 1], x[:, 2])
    safe = np.where(theta_v > 0, theta_v, 1.0)
    s = np.where(theta_v > 0, np.sin(theta_v) / safe, 0.0)
    v = np.stack([x[:, 1] * s, x[:, 2] * s, np.cos(theta_v)], axis=-1)
    return _spherical(x[:, 0], 0.0 * x[:, 0]), v


def _spherical_tl_pl_tv_pv(x):
    return _spherical(x[:, 0], x[:, 1]), _spherical(x[:, 2], x[:, 3])


def _tv_tl_dphi(x):
    return _spherical(x[:, 1], x[:, 2]), _spherical(x[:, 0], 0.0 * x[:, 0])


def _rusinkiewicz(theta_h, phi_h, theta_d, phi_d):
    """(L, V) from half/difference angles: V is the difference vector rotated into the half frame."""
    d = _spherical(theta_d, phi_d)
    # rotate by θh about y, then φh about z (the inverse of ALTA's rotate(diff, -φh, -θh))
    ct, st = np.cos(theta_h), np.sin(theta_h)
    x = ct * d[:, 0] + st * d[:, 2]
    z = -st * d[:, 0] + ct * d[:, 2]
    y = d[:, 1]
    cp, sp = np.cos(phi_h), np.sin(phi_h)
    v = np.stack([cp * x - sp * y, sp * x + cp * y, z], axis=-1)
    h = _spherical(theta_h, phi_h)
    light = 2.0 * np.sum(v * h, axis=-1, keepdims=True) * h - v
    return light, v


def _cartesian(x):
    return x[:, 3:6], x[:, 0:3]


#: ALTA input parametrisation → (dimension, coordinate names, converter to (L, V)).
ALTA_INPUTS = {
    "ISOTROPIC_TL_TV_PROJ_DPHI": (3, ("theta_l", "theta_v_cos_dphi", "theta_v_sin_dphi"), _tl_tv_proj_dphi),
    "SPHERICAL_TL_PL_TV_PV": (4, ("theta_l", "phi_l", "theta_v", "phi_v"), _spherical_tl_pl_tv_pv),
    "ISOTROPIC_TV_TL_DPHI": (3, ("theta_v", "theta_l", "dphi"), _tv_tl_dphi),
    "RUSIN_TH_TD_PD": (3, ("theta_h", "theta_d", "phi_d"),
                       lambda x: _rusinkiewicz(x[:, 0], 0.0 * x[:, 0], x[:, 1], x[:, 2])),
    "RUSIN_TH_PH_TD_PD": (4, ("theta_h", "phi_h", "theta_d", "phi_d"),
                          lambda x: _rusinkiewicz(x[:, 0], x[:, 1], x[:, 2], x[:, 3])),
    "CARTESIAN": (6, ("vx", "vy", "vz", "lx", "ly", "lz"), _cartesian),
}
#: ALTA output parametrisations read, and what each value is.
ALTA_OUTPUTS = {
    "INV_STERADIAN": "BRDF in 1/sr",
    "RGB_COLOR": "BRDF in 1/sr, three channels r, g, b",
    "INV_STERADIAN_COSINE_FACTOR": "BRDF × cos θv in 1/sr (divided by cos θv on reading)",
}
_MAX_OUTPUTS = 10_000


def _header_value(path, line, key, value, expected):
    if not value:
        raise FormatError(path, f"line {line}", f"#{key} followed by {expected}", "nothing")
    return value


def read_alta(path, *, output: str | None = None, negative: str = "clamp") -> Samples:
    """Read an ALTA text data file.

    Parameters
    ----------
    path : path-like
    output : {None, "INV_STERADIAN", "RGB_COLOR", "INV_STERADIAN_COSINE_FACTOR"}
        What the values are when the file has no ``#PARAM_OUT`` (ALTA's ``UNKNOWN_OUTPUT``);
        ``None`` reads them as BRDF values (1/sr), as ALTA's fitters do, and says so in the
        provenance notes. A file's own ``#PARAM_OUT`` must agree with it when both are given.
    negative : {"clamp", "drop", "error", "keep"}
        Policy for negative values, as for :class:`fitkit.Samples`.

    Records whose L or V lies below the horizon (possible in projected parametrisations)
    are dropped and counted in the notes. With ``#VS 1`` or ``#VS 2`` the record's interval (one, for the
    first output, as ALTA reads it) gives the sample's weight 1/σ² (σ = dt, or half the interval's width).

    Raises
    ------
    FormatError (a ValueError)
        Naming the file and line: a missing or malformed ``#DIM``, an input parametrisation
        fitkit does not convert or whose dimension differs from ``#DIM`` (naming those it
        reads), an output it does not read, a record with the wrong count of numbers, a
        non-number.
    """
    if output is not None and output not in ALTA_OUTPUTS:
        raise ValueError(f"read_alta(output={output!r}) must be None or one of {list(ALTA_OUTPUTS)}")
    path = pathlib.Path(path)
    text = read_text(path)
    header: dict[str, tuple[int, str]] = {}
    rows = []
    for number, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            key, _, value = stripped[1:].strip().partition(" ")
            key = key.upper()
            if key and key not in header:
                header[key] = (number, value.strip())
            continue
        rows.append((number, stripped.split()))
    if "DIM" not in header:
        raise FormatError(path, "line 1", "a '#DIM <inputs> <outputs>' header line (ALTA text data)", "none")
    line_dim, text_dim = header["DIM"]
    try:
        dim_in, dim_out = (int(t) for t in text_dim.split())
    except ValueError:
        raise FormatError(path, f"line {line_dim}", "#DIM followed by two positive integers", repr(text_dim)) from None
    if not (1 <= dim_in <= 6 and 1 <= dim_out <= _MAX_OUTPUTS):
        raise FormatError(path, f"line {line_dim}", f"#DIM with 1..6 inputs and 1..{_MAX_OUTPUTS} outputs",
                          repr(text_dim))
    line_in, param_in = header.get("PARAM_IN", (line_dim, ""))
    param_in = _header_value(path, line_in, "PARAM_IN", param_in.split()[0] if param_in else "",
                             f"an input parametrisation ({', '.join(ALTA_INPUTS)})")
    if param_in not in ALTA_INPUTS:
        raise FormatError(path, f"line {line_in}", f"#PARAM_IN one of {', '.join(ALTA_INPUTS)}", repr(param_in))
    dim, coords, convert = ALTA_INPUTS[param_in]
    if dim != dim_in:
        raise FormatError(path, f"line {line_dim}", f"#DIM {dim} <outputs> for #PARAM_IN {param_in}", repr(text_dim))
    notes = []
    if "PARAM_OUT" in header:
        line_out, text_out = header["PARAM_OUT"]
        param_out = text_out.split()[0] if text_out else ""
        if param_out not in ALTA_OUTPUTS:
            raise FormatError(path, f"line {line_out}", f"#PARAM_OUT one of {', '.join(ALTA_OUTPUTS)}",
                              repr(param_out))
        if output is not None and output != param_out:
            raise ValueError(f"{path}: read_alta(output={output!r}) contradicts the file's #PARAM_OUT {param_out}")
    else:
        param_out = output or "INV_STERADIAN"
        notes.append(f"no #PARAM_OUT (ALTA's UNKNOWN_OUTPUT): values read as {param_out}"
                     + ("" if output else " (pass output=... to say otherwise)"))
    if param_out == "RGB_COLOR" and dim_out != 3:
        raise FormatError(path, f"line {line_dim}", "3 outputs for RGB_COLOR", repr(text_dim))
    vs = 0
    if "VS" in header:
        line_vs, text_vs = header["VS"]
        if text_vs not in ("0", "1", "2"):
            raise FormatError(path, f"line {line_vs}", "#VS 0, 1 or 2", repr(text_vs))
        vs = int(text_vs)
    if not rows:
        raise FormatError(path, "end of file", "records after the header", "none")
    # as ALTA reads it (data_storage.cpp, read_confidence_interval): the interval, when there is one, follows the
    # outputs and belongs to the first output (±dt with #VS 1, min and max with #VS 2)
    width = dim_in + dim_out + vs
    names = list(coords) + [f"value{k}" for k in range(dim_out)]
    names += ["dt"] if vs == 1 else (["min", "max"] if vs == 2 else [])
    table = numeric_rows(path, rows, width, names)
    light, view = convert(table[:, :dim_in])
    values = table[:, dim_in:dim_in + dim_out]
    weights = None
    if vs:
        iv = table[:, dim_in + dim_out:]
        sigma = np.abs(iv[:, 0]) if vs == 1 else 0.5 * np.abs(iv[:, 1] - iv[:, 0])
        if np.any(sigma <= 0):
            r = int(np.argmax(sigma <= 0))
            raise FormatError(path, f"line {rows[r][0]}", "a confidence interval of positive width", "zero")
        weights = 1.0 / sigma**2
    norm_l = np.linalg.norm(light, axis=1)
    norm_v = np.linalg.norm(view, axis=1)
    if np.any(np.abs(norm_l - 1) > 1e-3) or np.any(np.abs(norm_v - 1) > 1e-3):
        r = int(np.argmax((np.abs(norm_l - 1) > 1e-3) | (np.abs(norm_v - 1) > 1e-3)))
        raise FormatError(path, f"line {rows[r][0]}", f"coordinates of unit directions ({param_in})",
                          f"directions of length {norm_l[r]:.4g} and {norm_v[r]:.4g}")
    above = (light[:, 2] > 0) & (view[:, 2] > 0)
    if not above.any():
        raise FormatError(path, f"line {rows[0][0]}", "records with both directions above the horizon", "none")
    if param_out == "INV_STERADIAN_COSINE_FACTOR":
        values = values / np.where(above, view[:, 2], 1.0)[:, None]
    channels = ["r", "g", "b"] if param_out == "RGB_COLOR" else (["value"] if dim_out == 1 else
                                                                 [f"c{k}" for k in range(dim_out)])
    if negative == "error" and np.any(values[above] < 0):
        r = int(np.flatnonzero(np.any(values < 0, axis=1) & above)[0])
        raise FormatError(path, f"line {rows[r][0]}", "a non-negative BRDF value", repr(float(values[r].min())))
    n_below = int((~above).sum())
    notes = [f"format: ALTA text data ({len(rows)} records, #PARAM_IN {param_in}, #PARAM_OUT {param_out}, #VS {vs})",
             "units: 1/sr (BRDF, no cosine factor); wi = ALTA's light L, wo = its view V"] + notes
    if n_below:
        notes.append(f"left out: {n_below} records with L or V below the horizon")
    for key in ("SAMPLE", "ORIGIN", "URL"):
        if key in header and header[key][1]:
            notes.append(f"{key.lower()}: {header[key][1]}")
    keep = above
    return Samples(light[keep], view[keep], values[keep], None if weights is None else weights[keep],
                   channels=channels, negative=negative, source=str(path), notes=tuple(notes))
