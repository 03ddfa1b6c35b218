"""Coefficient tables of PolyLobe approximations over exponents, for engines (issue 4).

A table holds one row per exponent n (log-spaced): the cutoff u0, log(1 − u0), the
normalizing factor and the ascending coefficients c₀…c_K of p(s) = Σₖ cₖ sᵏ,
s = (u − u0)/(1 − u0), u = N·H, fitted by :func:`fitkit.approximate`. The lobe a
renderer evaluates is

    f(u) = normalization · p(s)  for u ≥ u0,   0 below,

with unit normal albedo (the normalized Blinn–Phong lobe it replaces is
uⁿ (n + 2)(n + 4) / (8π (2^(−n/2) + n))).

Interpolation rule between rows i and i + 1 (n_i ≤ n ≤ n_{i+1}), t = (ln n − ln n_i)/(ln n_{i+1} − ln n_i):

    cₖ, log(1 − u0), ln(normalization)   each linear in t;  u0 = 1 − exp(log(1 − u0)),

clamped to the first/last row outside the table. Its error is measured at the
geometric midpoints of every pair of rows (the worst case of a piecewise-linear
rule) and stored in the table's metadata (``interpolation``).

The table record, its interpolation rule and its files (JSON, C, GLSL, HLSL, EXR) are in
``fitkit._approx._table_files``; this module makes the tables.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from .._atomic import Staged
from .._lobes import PolyLobe
from .._validate import validate_method
from .._version import __version__
from ._metrics import profile_metrics
from ._minimax import approximate
from ._table_files import (
    EVALUATION,
    EXTENSIONS,
    FORMATS,
    INTERPOLATION_RULE,
    SUFFIXES,
    TARGET_LOBES,
    Table,
    interpolate_rows,
)
from ._targets import as_target


def _interp_check(table_rows, target_kind: str, **kw) -> dict:
    """Error of the interpolation rule at the geometric midpoints between rows."""
    ex, lu, norm, coeffs, errs = table_rows
    worst = {"max_error": 0.0, "excess_over_rows": -math.inf, "energy_error": 0.0, "at_n": None, "midpoints": 0}
    for i in range(len(ex) - 1):
        n = math.sqrt(ex[i] * ex[i + 1])
        tgt = as_target((target_kind, n))
        c, u0, nm = interpolate_rows(ex, lu, norm, coeffs, n)
        # renderer scale: nm·p approximates g / A_g; compare at the target's scale.
        scale = nm * tgt.albedo

        a_p = float(PolyLobe(c, u0).normal_albedo())

        def h(u, c=c, u0=u0, scale=scale):
            s = (u - u0) / (1.0 - u0)
            return np.where(u >= u0, scale * np.polynomial.polynomial.polyval(s, c), 0.0)

        m = profile_metrics(tgt, h, scale * a_p, cutoff=u0)
        worst["midpoints"] += 1
        excess = m.max_error - max(errs[i], errs[i + 1])
        worst["excess_over_rows"] = max(worst["excess_over_rows"], excess)
        worst["energy_error"] = max(worst["energy_error"], m.energy_error)
        if m.max_error > worst["max_error"]:
            worst["max_error"], worst["at_n"] = m.max_error, n
    if worst["midpoints"] == 0:
        worst["excess_over_rows"] = 0.0
    return worst


def approximation_table(exponents, degree: int, *, target: str = "blinn", c1: bool = False,
                        check_interpolation: bool = True, progress=None, **kw) -> Table:
    """Fit one PolyLobe per exponent and collect a :class:`Table`.

    Parameters
    ----------
    exponents : array_like
        Strictly increasing positive exponents (log-spaced is what the
        interpolation rule is designed for: ``np.geomspace(1, 1000, 64)``).
    degree : int
        Polynomial degree.
    target : {"blinn", "phong"}
        The cosⁿ family (``("blinn", n)`` per row).
    c1 : bool
        C¹ at the cutoff.
    check_interpolation : bool
        Measure the interpolation error at the midpoints (one metric per pair).
    progress : callable(done, total), optional
        Called after each row (the command line draws a progress bar with it).
    **kw
        Passed to :func:`fitkit.approximate` (e.g. ``samples``).
    """
    ex = np.asarray(exponents, float)
    if ex.ndim != 1 or ex.size == 0 or not np.all(np.isfinite(ex)) or np.any(ex <= 0):
        raise ValueError("approximation_table(exponents=...) must be a non-empty 1-D array of positive numbers")
    if ex.size > 1 and np.any(np.diff(ex) <= 0):
        raise ValueError("approximation_table(exponents=...) must be strictly increasing")
    validate_method(target, TARGET_LOBES, "approximation_table", "target")
    fits = []
    for k, n in enumerate(ex):
        fits.append(approximate((target, float(n)), degree, c1=c1, **kw))
        if progress is not None:
            progress(k + 1, ex.size)
    u0 = np.array([f.cutoff for f in fits])
    lu = np.array([math.log1p(-f.cutoff) for f in fits])
    norm = np.array([f.normalization for f in fits])
    coeffs = np.stack([f.coeffs for f in fits])
    err = np.array([f.metrics.max_error for f in fits])
    een = np.array([f.metrics.energy_error for f in fits])
    meta = {
        "target": target, "degree": int(degree), "c1": bool(c1), "form": "poly",
        "variable": "s = (u - u0)/(1 - u0), u = N.H; coefficients ascending in s",
        "evaluation": EVALUATION, "interpolation_rule": INTERPOLATION_RULE,
        "error_metric": "max |f - g| / max g over u in [0, 1] at equal energy (fitkit._approx._metrics)",
        "fit": "energy-exact minimax (fitkit.approximate: LP + cutoff search)",
        "fitkit_version": __version__,
        "max_row_error": float(err.max()), "max_row_energy_error": float(een.max()),
    }
    if check_interpolation:
        meta["interpolation"] = _interp_check((ex, lu, norm, coeffs, err), target)
    return Table(ex, u0, lu, norm, coeffs, err, een, meta)


# -- writers ----------------------------------------------------------------------------------

def write_approximation_tables(out, exponents=(1, 1000), count: int = 64, degree=3,
                               formats=("json", "c", "glsl", "hlsl", "exr"), **kw) -> list[pathlib.Path]:
    """Fit and write tables: the library call behind ``fitkit approx``.

    Parameters
    ----------
    out : path-like
        A file with a table extension (.json/.h/.glsl/.hlsl/.exr: that format only), or
        a prefix: ``PREFIX.json``, ``PREFIX.h``, ... (``PREFIX_deg{K}.*`` when several
        degrees are given).
    exponents : (float, float) or array_like
        ``(lo, hi)``: ``count`` log-spaced exponents; or the explicit exponents.
    count : int
    degree : int or sequence of int
    formats : sequence of {"json", "c", "glsl", "hlsl", "exr"}
    **kw
        Passed to :func:`approximation_table` (``target``, ``c1``, ``samples``).

    Returns
    -------
    list of pathlib.Path
    """
    out = pathlib.Path(out)
    ex = np.asarray(exponents, float)
    if ex.shape == (2,):
        if not (0 < ex[0] < ex[1]) or int(count) < 2:
            raise ValueError(f"write_approximation_tables(exponents={tuple(exponents)!r}, count={count!r}): "
                             "need 0 < lo < hi and count ≥ 2")
        ex = np.geomspace(ex[0], ex[1], int(count))
    degrees = [degree] if isinstance(degree, int) else list(degree)
    single = EXTENSIONS.get(out.suffix.lower())
    fmts = [single] if single else list(formats)
    for f in fmts:
        validate_method(f, FORMATS, "write_approximation_tables", "formats")
    if single and len(degrees) > 1:
        raise ValueError(f"write_approximation_tables: {out} names one file; several degrees need a prefix")
    # One transaction: every table is written under a temporary name beside its target and all are renamed
    # at the end, so a failure (a degree that does not fit, a full disk, Ctrl-C) leaves every previous file.
    written = []
    with Staged() as stage:
        for K in degrees:
            table = approximation_table(ex, K, **kw)
            for f in fmts:
                if single:
                    path = out
                else:
                    stem = f"{out.name}_deg{K}" if len(degrees) > 1 else out.name
                    path = out.with_name(stem + SUFFIXES[f])
                table.write(stage.file(path), f)
                written.append(path)
    return written
