"""Starting shapes: the data-driven guess and a grid over every lobe's width (and f0).

A fit is started from many shapes at once; ``_core`` solves the linear parameters (scales,
polynomial coefficients) exactly at each of them and keeps the best for the local solve. The
candidates are

- the data-driven guess (:func:`data_start`): the brightest sample above the diffuse floor and
  the width of the peak around it, as a Blinn-equivalent exponent n; for specs with two or more
  specular lobes both rules of :func:`lobe_starts` (the second lobe as the first one's tail, or a
  lobe under it);
- a grid (:func:`grid_starts`): every specular lobe at Blinn-equivalent exponents from
  :data:`WIDTHS` and the data-driven n × 4^±1 (two lobes: the pairs at least 4× apart, sharper
  first), Fresnel terms at f0 ∈ :data:`F0_GRID`. Every family is started "as wide as (N·H)ⁿ"
  through its record's ``init_raw``.

Scanning the widths matters where a lobe can vanish: at zero weight a lobe's shape has no
gradient, so a local solve that lets the diffuse term take the whole signal never returns
(a sharp GGX lobe with Fresnel on glossy data: docs/fitting.md).
"""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

from .._geometry import halfway
from ._data import masked_quantile

#: Blinn-equivalent exponents of the grid: a lobe from 80° to 0.4° wide at half maximum (×2.5 steps).
WIDTHS = (1.5, 4.0, 10.0, 25.0, 60.0, 150.0, 400.0, 1000.0, 2500.0, 6000.0, 15000.0)
#: f0 of the grid for the first Fresnel term (dielectric, metal); further Fresnel terms start at 0.1.
F0_GRID = (0.04, 0.5)
_F0_OTHER = 0.1
_MAX_CANDIDATES = 160


def lobe_starts(excess, valid, u, count: int, floor, separate: bool):
    """[(Blinn exponent n, peak (C,))] for ``count`` specular terms, sharpest first (traceable).

    Term 1: the brightest sample above the floor, n = ln ½ / ln cos θ½ with θ½ the widest
    halfway angle whose value is above half that peak. Each further term starts 4× wider at
    half the height of the one before (``separate=False``: a second lobe as the first one's
    tail), or (``separate=True``) the same as term 1 over the samples whose halfway angle is
    beyond 4 θ½ of the term before (a Blinn lobe is down to 2⁻¹⁶ there), at least 4× wider:
    a lobe under the first at its own width and height (a clear coat over metallic flakes).
    With no sample left there, the nested rule.
    """
    lum = jnp.mean(excess, axis=-1)
    tiny = 1e-6 * jnp.maximum(jnp.max(jnp.abs(floor)), 1e-12)
    theta = jnp.arccos(jnp.clip(u, -1.0, 1.0))
    region = valid
    out, prev = [], None
    for _ in range(count):
        masked = jnp.where(region, lum, -jnp.inf)
        k = jnp.argmax(masked)
        have = jnp.any(region) & jnp.isfinite(masked[k]) & (masked[k] > 0)
        above = region & (lum >= 0.5 * masked[k])
        u_half = jnp.clip(jnp.min(jnp.where(above, u, 1.0)), 0.05, 1.0 - 1e-6)
        n = jnp.clip(jnp.log(0.5) / jnp.log(u_half), 1.0, 1e4)
        peak = jnp.maximum(excess[k], tiny)
        if prev is not None:
            have = have & separate
            n = jnp.where(have, jnp.minimum(n, prev[0] / 4.0), prev[0] / 4.0)
            peak = jnp.where(have, peak, prev[1] / 2.0)
        out.append((n, peak))
        prev = (n, peak)
        half_width = jnp.arccos(0.5 ** (1.0 / n))  # of the exponent kept, cap included
        region = region & (theta > 4.0 * half_width)
    return out


def data_exponents(spec, data, separate: bool):
    """Blinn-equivalent exponents (n_specular,) of the data-driven guess (traceable)."""
    valid = data.w > 0
    floor = jnp.nan_to_num(masked_quantile(data.y, valid, 0.1), nan=0.0)
    excess = jnp.where(valid[:, None], data.y - floor[None], -jnp.inf)
    u = halfway(data.wi, data.wo)[..., 2]
    starts = lobe_starts(excess, valid, u, max(spec.n_specular, 1), floor, separate)
    return jnp.stack([n for n, _ in starts])


def shapes_from_exponents(spec, exponents, f0s, dtype):
    """The raw shape vector (k,) with every specular term started at its exponent (and f0)."""
    parts, j, jf = [], 0, 0
    first = exponents[0]
    for term in spec.terms:
        if not term.specular:
            parts.append(term.init_raw(first, dtype))
            continue
        f0 = f0s[jf] if term.fresnel else None
        parts.append(term.init_raw(exponents[j], dtype, f0=f0) if term.fresnel else term.init_raw(exponents[j], dtype))
        jf += int(term.fresnel)
        j += 1
    return jnp.concatenate(parts) if parts else jnp.zeros((0,), dtype)


def grid_table(spec):
    """(widths (S, n_specular), f0 (S, n_fresnel)) of the static grid, and the count of data-relative rows.

    The data-relative rows use the data-driven exponent × (¼, 1, 4) for the first lobe (their
    widths are filled in by :func:`grid_starts`); marked by a negative width −factor.
    """
    n_spec = spec.n_specular
    n_fres = sum(t.fresnel for t in spec.terms)
    f0_rows = [()]
    if n_fres:
        f0_rows = [(f0,) + (_F0_OTHER,) * (n_fres - 1) for f0 in F0_GRID]
    if n_spec == 0:
        return np.zeros((1, 0)), np.zeros((1, n_fres))
    if n_spec == 1:
        width_rows = [(w,) for w in WIDTHS] + [(-0.25,), (-1.0,), (-4.0,)]
    elif n_spec == 2:
        width_rows = [(a, b) for a, b in itertools.combinations(sorted(WIDTHS, reverse=True), 2) if a >= 2.4 * b]
    else:  # three or more: each lobe 6× wider than the one before, from every sharpest width
        width_rows = [tuple(w / 6.0**i for i in range(n_spec)) for w in WIDTHS if w / 6.0 ** (n_spec - 1) >= 1.0]
    rows = [(w, f) for w in width_rows for f in f0_rows]
    if len(rows) > _MAX_CANDIDATES:  # thin the widths evenly, keep every f0
        keep = np.linspace(0, len(width_rows) - 1, max(_MAX_CANDIDATES // len(f0_rows), 1)).round().astype(int)
        rows = [(width_rows[i], f) for i in sorted(set(keep)) for f in f0_rows]
    widths = np.asarray([r[0] for r in rows], np.float64)
    f0 = np.asarray([r[1] for r in rows], np.float64).reshape(len(rows), n_fres)
    return widths, f0


def grid_starts(spec, data, dtype):
    """(S, k) raw shape vectors: the data-driven starts first, then the grid (traceable)."""
    rules = (False, True) if spec.n_specular > 1 else (False,)
    n_fres = sum(t.fresnel for t in spec.terms)
    default_f0 = jnp.asarray((0.1,) * n_fres, dtype)
    rows = []
    data_n = None
    for rule in rules:
        n = data_exponents(spec, data, rule) if spec.n_specular else jnp.ones((1,), dtype)
        data_n = n if data_n is None else data_n
        rows.append(shapes_from_exponents(spec, n, default_f0, dtype))
    widths, f0 = grid_table(spec)
    if spec.n_specular:
        w = jnp.asarray(widths, dtype)
        relative = w[:, :1] < 0  # a data-relative row: every lobe at the data's exponents × the factor
        n = jnp.where(relative, data_n[None] * -w[:, :1], w)
    else:
        n = jnp.ones((widths.shape[0], 1), dtype)
    # one traced row, vmapped over the grid (a Python loop traced every row into the program: up to 160
    # copies of each term's init_raw)
    grid = jax.vmap(lambda n_row, f_row: shapes_from_exponents(spec, n_row, f_row, dtype))(n, jnp.asarray(f0, dtype))
    return jnp.concatenate([jnp.stack(rows), grid])


def n_data_starts(spec) -> int:
    return 2 if spec.n_specular > 1 else 1


__all__ = ["WIDTHS", "F0_GRID", "grid_starts", "lobe_starts", "data_exponents", "shapes_from_exponents",
           "n_data_starts", "math"]
