"""The samples of one fit, checked and laid out once (traceable, per material)."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._result import RESULTS, code_of

_SINGLE_INCIDENCE_RAD = math.radians(0.5)


def data_code(wi, wo, y, w):
    """(cleaned weights, RESULTS code) of the data checks (traceable, per element)."""
    finite = jnp.all(jnp.isfinite(y), axis=-1) & jnp.all(jnp.isfinite(wi), axis=-1) & jnp.all(jnp.isfinite(wo), axis=-1)
    nonfinite = jnp.any(~finite & (w > 0))
    w = jnp.where(finite, w, 0.0)
    valid = w > 0
    y0 = jnp.where(finite[:, None], y, 0.0)
    zero = jnp.sum(jnp.where(valid[:, None], jnp.abs(y0), 0.0)) <= 0
    # the spread of θi from the extreme cosines (arccos is decreasing): two arccos, not one per sample
    cos_i = jnp.clip(jnp.where(finite, wi[:, 2], 1.0), -1.0, 1.0)
    lowest = jnp.min(jnp.where(valid, cos_i, jnp.inf))
    highest = jnp.max(jnp.where(valid, cos_i, -jnp.inf))
    spread = jnp.arccos(jnp.minimum(lowest, 1.0)) - jnp.arccos(jnp.maximum(highest, -1.0))
    single = ~(spread >= _SINGLE_INCIDENCE_RAD)
    code = RESULTS.successful
    code = RESULTS.where(single, RESULTS.single_incidence, code)
    code = RESULTS.where(zero, RESULTS.all_zero_data, code)
    code = RESULTS.where(nonfinite, RESULTS.nonfinite_data, code)
    return w, code


def masked_quantile(y, valid, q, *, iterations: int = 20):
    """Per-column q-quantile of y (N, C) over the valid rows, by bisection on the count (traceable).

    A sort costs ~0.9 ms for 2000 × 3 values on XLA's CPU backend (measured: more than the
    whole solve of a lambert+blinn fit); 20 bisections of an O(N) count cost 0.058 ms and
    resolve the value to 2⁻²⁰ of the range. NaN where no row is valid.
    """
    big = jnp.finfo(y.dtype).max
    lo = jnp.min(jnp.where(valid[:, None], y, big), axis=0)
    hi = jnp.max(jnp.where(valid[:, None], y, -big), axis=0)
    target = q * jnp.sum(valid)

    def step(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        below = jnp.sum(valid[:, None] & (y <= mid[None]), axis=0)
        return jnp.where(below >= target, lo, mid), jnp.where(below >= target, mid, hi)

    # a loop, not unrolled: the same bits and, alone and vmapped (1–300 materials, 2048 × 1 or 3 samples), the
    # same run time to the noise, while the unrolled copies cost XLA 0.3–0.4 s more of compilation in every fit
    # program that starts from the data (a session script, 24 Dec 2026: the free program of lambert+blinn,
    # 384 × 3 samples, cosine loss, 1.28–1.35 → 0.94–0.96 s; lambert+ggx:fresnel 1.45–1.55 → 1.10–1.17 s)
    lo, hi = jax.lax.fori_loop(0, iterations, step, (lo, hi))
    return jnp.where(jnp.any(valid), hi, jnp.nan)


class FitData(NamedTuple):
    """One material's samples after the checks: invalid rows carry weight 0 and harmless directions.

    ``delta`` (C,) is 1e-3 · the weighted mean |y| per channel (the offset of the cube-root and
    relative losses); ``code`` the data check's RESULTS value; ``too_few`` whether the usable
    values are fewer than the model's parameters.
    """

    wi: jax.Array
    wo: jax.Array
    y: jax.Array
    w: jax.Array
    delta: jax.Array
    code: jax.Array
    n_valid: jax.Array


def prepare(wi, wo, y, w, dtype) -> FitData:
    wi, wo, y, w = (jnp.asarray(a, dtype) for a in (wi, wo, y, w))
    w, dcode = data_code(wi, wo, y, w)
    good = w > 0
    up = jnp.array([0.0, 0.0, 1.0], dtype)
    wi = jnp.where(good[:, None], wi, up)
    wo = jnp.where(good[:, None], wo, up)
    y = jnp.where(good[:, None], y, 0.0)
    mean_y = jnp.sum(jnp.abs(y) * w[:, None], axis=0) / jnp.maximum(jnp.sum(w), 1e-30)
    delta = 1e-3 * mean_y + jnp.finfo(dtype).tiny
    return FitData(wi, wo, y, w, delta, code_of(dcode), jnp.sum(good))
