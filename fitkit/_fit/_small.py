"""Small dense linear systems, solved by elimination written as array operations.

Every system a fit solves is small — a face of the scales' QP (``_projection``: L + 1 unknowns), a passive
set of the coefficients' NNLS (``_linear``: the Bernstein increments, 3–9), a Levenberg–Marquardt step
(``_lm``: the shape parameters) — and is solved once per lane of a vmapped batch. ``jnp.linalg.solve`` and
``jnp.linalg.cholesky`` lower to LAPACK calls that XLA:CPU runs one system after another: 256 systems of
5 × 5 took 166 µs that way and 35–38 µs as the elimination below, whose every step is one elementwise
operation over the whole batch (session script, this 2-core machine, 24 Dec 2026); warm-started texels of
a 128² ``lambert+poly4`` capture went from 21.5–27.5 s to 10.7–12.4 s, with the same result codes. Gauss–Jordan
(n steps, each over the whole augmented matrix) rather than LU with a back substitution: the same speed, and a
cold ``fitkit fit -m lambert+poly4`` 8.2 s against 8.7 s (``benchmarks/bench_latency.py``), XLA compiling
the smaller program sooner.

The matrices are symmetric positive definite (NNLS passive systems and the LM matrix JᵀJ + λD², with
identity rows and columns for fixed coordinates), or the KKT matrix of an equality-constrained face,
[[G, a], [aᵀ, 0]] with G positive definite. Elimination without pivoting is stable for the first (Golub &
Van Loan, *Matrix Computations*, 4th ed., 2013, §4.2), and Gauss–Jordan's forward error is bounded like
Gaussian elimination's where that is (Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., 2002,
§14.4); for the second, eliminating G's rows first leaves the Schur complement −aᵀG⁻¹a < 0 as the last pivot
(the range-space method, Nocedal & Wright, *Numerical Optimization*, 2nd ed., 2006, §16.2).
``tests/test_small.py`` checks both kinds against NumPy's pivoted LU. A non-finite entry gives a non-finite
solution, as LAPACK's does. Systems of more than :data:`MAX_ELIMINATED` unknowns go to ``jnp.linalg.solve``.
"""

from __future__ import annotations

import jax.numpy as jnp

#: the most unknowns solved by the elimination below; larger systems go to LAPACK (``jnp.linalg.solve``)
MAX_ELIMINATED = 12


def solve(A, b):
    """x with A x = b for A (..., n, n) and b (..., n) or (..., n, k), leading axes broadcast (traceable,
    differentiable). For the matrices of the module docstring only: there is no pivoting."""
    n = A.shape[-1]
    if n > MAX_ELIMINATED:
        return jnp.linalg.solve(A, b)
    vector = b.ndim == A.ndim - 1
    B = b[..., None] if vector else b
    lead = jnp.broadcast_shapes(A.shape[:-2], B.shape[:-2])
    M = jnp.concatenate([jnp.broadcast_to(A, lead + A.shape[-2:]), jnp.broadcast_to(B, lead + B.shape[-2:])],
                        axis=-1)
    rows = jnp.arange(n)
    # Gauss–Jordan on the augmented matrix [A | B]: row k scaled to a unit pivot, its multiple taken from every
    # other row; after n steps the left block is the identity and the right one the solution
    for k in range(n):
        row = M[..., k:k + 1, :] / M[..., k:k + 1, k:k + 1]
        M = jnp.where((rows == k)[:, None], row, M - M[..., :, k:k + 1] * row)
    X = M[..., :, n:]
    return X[..., 0] if vector else X
