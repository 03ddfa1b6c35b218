"""The energy bound of a GGX lobe with Schlick's Fresnel from a table in α instead of a quadrature in the fit.

A normalized GGX lobe (any masking of ``GGX_MASKINGS``) times Schlick's F = f0 + (1 − f0)(1 − wi·h)⁵ has the
directional albedo

    a(θi; α, f0) = f0 · a₁(θi; α) + (1 − f0) · a₅(θi; α),

a₁ the albedo of GGX alone and a₅ that of GGX · (1 − wi·h)⁵ — linear in f0, so its maximum over incidence is
max_θ [f0 a₁(θ, α) + (1 − f0) a₅(θ, α)], a function of α and f0 whose two curves depend on α alone. The table
holds a₁ and a₅ at ``THETA`` (85 incidence angles: sin-spaced to 75°, every 0.5° to 85.5°, every 0.1° from 86°
to 89.9°, where the albedo of a sharp Fresnel lobe peaks: at 89.6° for α = 1.2e-3) for ``ALPHA`` (96 values, log-spaced over (1e-3, 2), the range the fit's
log-logistic map of α covers), from ``fitkit.albedo``'s dense quadrature (radial order 10, azimuth order 48)
— built by ``python benchmarks/make_albedo_table.py`` into ``ggx_fresnel_albedo.npz`` beside this file.
:func:`table_max_albedo` interpolates the curves linearly in ln α (differentiable in α and f0) and takes the
maximum over the angles.

Why: inside ``fit_batch`` the reduced quadrature of ``_energy.quadrature_max_albedo`` takes 6.7 ms per material
and 40 ms with its gradient, the table 1.2 µs and 5.5 µs (``benchmarks/bench_albedo_bound.py``); the strict phase
evaluates the bound in every residual. With it (and ``_batch.power_of_two_chunk``) the joint-path ``fit_batch`` on 100
materials × 1500 samples went from 0.2–0.3× to 4.3× the scipy loop (``benchmarks/bench_fit_batch_joint.py``). ``tests/test_albedo_table.py``
checks the table against freshly computed curves and its bound against the dense ``fitkit.max_albedo`` at
random (α, f0) between the nodes, for every masking.
"""

from __future__ import annotations

import functools
import math
import pathlib

import jax.numpy as jnp
import numpy as np

from .._albedo import albedo
from .._lobes import GGX, SchlickFresnel

PATH = pathlib.Path(__file__).with_name("ggx_fresnel_albedo.npz")
ALPHA_RANGE = (1e-3, 2.0)
N_ALPHA = 96
THETA = tuple(sorted(
    [float(t) for t in np.arcsin(np.linspace(0.0, math.sin(math.radians(75.0)), 24))]
    + [math.radians(float(d)) for d in np.linspace(75.5, 85.5, 21)]
    + [math.radians(float(d)) for d in np.linspace(86.0, 89.9, 40)]
))


def alpha_nodes() -> np.ndarray:
    return np.exp(np.linspace(math.log(ALPHA_RANGE[0]), math.log(ALPHA_RANGE[1]), N_ALPHA))


def build(masking: str, rows=None) -> np.ndarray:
    """(2, rows, len(THETA)) float64: the curves a₁ (f0 = 1) and a₅ (f0 = 0) by ``fitkit.albedo`` at the
    roughness nodes ``rows`` (default all)."""
    rows = range(N_ALPHA) if rows is None else rows
    theta = jnp.asarray(THETA, jnp.float64)
    nodes = alpha_nodes()
    out = np.zeros((2, len(rows), len(THETA)))
    for k, row in enumerate(rows):
        for j, f0 in enumerate((1.0, 0.0)):
            out[j, k] = np.asarray(albedo(SchlickFresnel(GGX(float(nodes[row]), masking), f0), theta))
    return out


@functools.cache
def _tables() -> dict:
    with np.load(PATH) as z:
        return {name: z[name] for name in z.files}


def table_max_albedo(alpha, f0, masking: str, dtype, xp=jnp):
    """max over ``THETA`` of the tabulated albedo of SchlickFresnel(GGX(α, masking), f0) (traceable).

    ``xp``: the array module, ``jax.numpy`` (default, inside the fit) or ``numpy`` (the export's physics
    check, ``fitkit._energy_report``: no program to compile for one model); the same arithmetic.
    """
    table = xp.asarray(_tables()[masking], dtype)  # (2, A, T)
    lo, hi = math.log(ALPHA_RANGE[0]), math.log(ALPHA_RANGE[1])
    x = (xp.log(xp.clip(alpha, ALPHA_RANGE[0], ALPHA_RANGE[1])) - lo) / (hi - lo) * (N_ALPHA - 1)
    i = xp.clip(xp.floor(x), 0, N_ALPHA - 2).astype(xp.int32)
    t = x - i
    curves = table[:, i] * (1.0 - t) + table[:, i + 1] * t  # (2, T)
    a = f0 * curves[0] + (1.0 - f0) * curves[1]
    # the maximum as the element at its argmax, not ``max(a)``: JAX's derivative of a max reduction is the mean
    # tangent over the elements equal to the max, and compiled by XLA:CPU (either emitter) its forward mode came
    # out 0 at most (α, f0) while op by op, reverse mode and central differences agreed. The strict phase's
    # Levenberg–Marquardt Jacobian of every GGX-with-Fresnel fit runs through this bound (tests/test_albedo_table.py,
    # tests/test_fit_optimum.py). With the index computed once, the tangent is that element's.
    return a[xp.argmax(a)]
