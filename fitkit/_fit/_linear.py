"""Everything linear solved exactly: non-negative least squares and the polynomial coefficients.

A fitkit model is linear in its per-channel scales, and a polynomial lobe (``polyN``,
``ndfpolyN``, ``cosquad``, ``coscubic``, with or without Fresnel) is linear in its Bernstein
coefficients once its cutoff (and f0) are fixed: with the lobe written as

    ψ(b) = Σₖ bₖ βₖ / Σₖ bₖ nₖ          (``AbstractFamily.linear_basis``: βₖ the basis values,
                                         nₖ the normalizer of each basis polynomial)

the channel-c contribution t_c ψ(b) equals Σₖ X_{k,c} βₖ with X_{k,c} = t_c bₖ / (n·b): linear in
X, with X = b ⊗ (t / n·b) of rank one because the shape is shared by the channels (Ngan et al.
2005). The constraints are linear too: X ≥ 0, and for the non-decreasing ``polyN`` coefficients
b = T v with v ≥ 0 (T the lower-triangular matrix of ones).

:func:`solve_linear` finds, for fixed nonlinear parameters, the scales of every lobe and the
coefficients of every polynomial lobe by block-coordinate descent, each block solved exactly:

1. the scales of all lobes for the current coefficients — the convex QP of ``_projection``;
2. the coefficients of all polynomial lobes for the current scales — one non-negative least
   squares problem in the increments v (:func:`nnls`, Lawson & Hanson 1974, ch. 23).

Each step cannot increase the objective, and with one channel (or one polynomial lobe and the
scales of the others) the two blocks together are the convex problem in X, so the fixed point is
its global minimum; with several channels the rank-one coupling makes the problem biconvex and the
iteration stops at a block-wise minimum. tests/test_linear.py compares it with an independent QP
(scipy's ``lsq_linear``) and with the per-channel relaxation, a lower bound.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ._projection import project_scales, project_scales_and_objective
from ._small import solve


def nnls(G, g, *, max_iter: int | None = None, support=None):
    """argmin_{x ≥ 0} ½ xᵀ G x − gᵀ x for a symmetric positive semi-definite G (P, P) (traceable).

    ``support`` (P,) bool, optional: a guess of the solution's positive set (the previous round's, in
    :func:`solve_linear`). When the passive-set solution on it is positive the iterations start there instead
    of from x = 0; else they start from 0 as without it. The minimiser is the same either way (the problem is
    strictly convex with the ridge of :func:`_regularised`) and so are its bits when the final positive set is:
    x is the passive-set solve on it. Differentiable: the derivative is that of the final passive-set solve
    (:func:`_nnls_jvp`), not of the active-set iterations.
    """
    P = G.shape[-1]
    support = jnp.zeros((P,), bool) if support is None else jnp.asarray(support, bool)
    return _nnls(3 * P if max_iter is None else max_iter, G, g, support)


def _regularised(G):
    P = G.shape[-1]
    dtype = G.dtype
    scale = jnp.maximum(jnp.max(jnp.abs(jnp.diagonal(G))), jnp.finfo(dtype).tiny)
    return G + (1e-12 * scale + jnp.finfo(dtype).tiny) * jnp.eye(P, dtype=dtype)


def _passive_system(G, mask):
    """G on the passive set ``mask``, the identity on the fixed coordinates (static shapes)."""
    P = G.shape[-1]
    eye = jnp.eye(P, dtype=bool)
    return jnp.where(mask[:, None] & mask[None, :], G, jnp.where(eye, 1.0, 0.0).astype(G.dtype))


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _nnls(max_iter, G, g, support):
    """The iterations of :func:`nnls`.

    Lawson & Hanson's active-set method (1974, ch. 23, algorithm NNLS) on the normal equations:
    the passive set grows by the coordinate of steepest descent; a passive solution with a
    non-positive entry is moved back to the boundary along the segment, and the coordinates that
    reach zero leave the set. Every system is solved on the full P × P matrix with the fixed
    coordinates' rows replaced by the identity (static shapes). Terminates in finitely many steps;
    ``max_iter`` (default 3P) bounds both loops for jit. A relative ridge of 1e-12 keeps a column
    that misses every sample (βₖ = 0) regular.
    """
    P = G.shape[-1]
    dtype = G.dtype
    G = _regularised(G)
    tol = 1e-12 * jnp.maximum(jnp.max(jnp.abs(g)), jnp.finfo(dtype).tiny) * P

    def passive_solution(mask):
        z = solve(_passive_system(G, mask), jnp.where(mask, g, 0.0))
        return jnp.where(mask, z, 0.0)

    def inner(state):
        x, mask, _, k = state
        z = passive_solution(mask)
        bad = mask & (z <= 0)
        any_bad = jnp.any(bad)
        ratio = jnp.where(bad, x / jnp.where(bad, x - z, 1.0), jnp.inf)
        alpha = jnp.clip(jnp.min(ratio), 0.0, 1.0)
        x_new = jnp.where(any_bad, x + alpha * (z - x), z)
        mask_new = jnp.where(any_bad, mask & (x_new > tol), mask)
        x_new = jnp.where(mask_new, x_new, 0.0)
        return x_new, mask_new, any_bad, k + 1

    def outer(state):
        x0, mask0, _, it = state
        grad = g - G @ x0
        cand = ~mask0 & (grad > tol)
        done = ~jnp.any(cand)
        j = jnp.argmax(jnp.where(cand, grad, -jnp.inf))
        enter = (jnp.arange(P) == j) & ~done
        x, mask, _, _ = jax.lax.while_loop(lambda s: s[2] & (s[3] < max_iter), inner,
                                           (x0, mask0 | enter, ~done, jnp.asarray(0)))
        # In exact arithmetic the entering coordinate stays in the passive set (Lawson & Hanson 1974, ch. 23);
        # when it leaves at once its gradient was rounding, and x0 (the passive-set solve before it) is the
        # minimiser to that rounding: stop there instead of adding it again, and again, until max_iter
        stuck = jnp.any(enter & ~mask)
        return (jnp.where(stuck, x0, x), jnp.where(stuck, mask0, mask), done | stuck, it + 1)

    # a warm start: the passive-set solution on the guessed support when it is positive there (a feasible point
    # with that passive set, where Lawson & Hanson's outer loop may begin); else x = 0 and an empty set
    z0 = passive_solution(support)
    warm = jnp.any(support) & jnp.all(jnp.where(support, z0 > tol, True))
    x0 = jnp.where(warm, z0, 0.0)
    state = (x0, support & warm, jnp.asarray(False), jnp.asarray(0))
    x, _, _, _ = jax.lax.while_loop(lambda s: ~s[2] & (s[3] < max_iter), outer, state)
    return x


@_nnls.defjvp
def _nnls_jvp(max_iter, primals, tangents):
    """The tangent of the passive-set solve the iterations end in: x_S = G_SS⁻¹ g_S on the passive set
    S = {x > 0}, so dx_S = G_SS⁻¹ (dg − dG x)_S and dx = 0 off S — what differentiating through the
    loops gives at their last step (up to the 1e-12 ridge's own derivative), without carrying tangents
    through the active-set iterations."""
    G, g, support = primals
    dG, dg, _ = tangents
    x = _nnls(max_iter, G, g, support)
    mask = x > 0
    rhs = jnp.where(mask, dg - dG @ x, 0.0)
    dx = solve(_passive_system(_regularised(G), mask), rhs)
    return x, jnp.where(mask, dx, 0.0)


def _objective(t, psi, y, W):
    f = jnp.sum(t[:, :, None] * psi[:, None, :], axis=0)  # (C, N)
    return 0.5 * jnp.sum(W * (f - y) ** 2)


def solve_linear(layout, y, W, beta, *, iterations: int = 6, y_energy=None):
    """Scales t (L, C) and polynomial coefficients for fixed nonlinear parameters (module docstring).

    Parameters
    ----------
    layout : LinearLayout
        The spec's terms at fixed nonlinear parameters: ``psi(coeffs)`` gives the basis (L, N) of every
        lobe for a list of coefficient vectors (one per polynomial term), ``rows`` each polynomial
        term's (β (K+1, N), n (K+1,), monotone flag) and ``coeffs0`` the starting coefficients.
    y : (C, N) data; W : (Cw, N) residual weights; beta : the energy budget or None.
    iterations : int or int array
        Block-coordinate rounds (each: all scales, then all coefficients); traced where it depends on the
        solver's state (``_core.solve_reduced``: fewer rounds from a warm start).
    y_energy : scalar, optional
        ½ Σ W y², the same for every call on the same data (``_scan.scan`` computes it once for its
        candidates): the objective then comes from the final projection's Gram matrix
        (``_projection.project_scales_and_objective``) instead of a pass over the samples. float64 only;
        float32 keeps the pass (the difference would keep ~3 digits of a 1 % fit).

    Returns
    -------
    (coeffs, t, objective): the coefficient vectors (each normalised to max 1), the scales and
    ½ Σ W (f − y)².
    """
    coeffs = list(layout.coeffs0)
    poly = layout.poly_index
    C = y.shape[0]
    gram_objective = y_energy is not None and y.dtype == jnp.float64

    def final(psi):
        if gram_objective:
            t, q = project_scales_and_objective(psi, y, W, beta)
            return t, q + y_energy
        t = project_scales(psi, y, W, beta)
        return t, _objective(t, psi, y, W)

    if not poly:
        t, obj = final(layout.psi(coeffs))
        return coeffs, t, obj

    def round_(_, carry):
        coeffs, support = list(carry[0]), carry[1]
        psi = layout.psi(coeffs)
        t = project_scales(psi, y, W, beta)
        # the other lobes' contribution, with the current scales
        other = jnp.sum(jnp.where(layout.is_poly[:, None, None], 0.0, t[:, :, None] * psi[:, None, :]), axis=0)
        target = y - other  # (C, N)
        # design of the increments: Φ_c rows t_{l,c} (Tᵀ β_l)
        blocks = []
        for j, l in enumerate(poly):
            beta_rows, _, monotone = layout.rows[j]
            Tb = jnp.cumsum(beta_rows[::-1], axis=0)[::-1] if monotone else beta_rows  # Tᵀβ: Σ_{k≥j} β_k
            blocks.append(t[l][:, None, None] * Tb[None])  # (C, K+1, N)
        Phi = jnp.concatenate(blocks, axis=1)  # (C, P, N)
        Wb = jnp.broadcast_to(W, (C, W.shape[-1]))
        G = jnp.einsum("cpn,cn,cqn->pq", Phi, Wb, Phi)
        g = jnp.einsum("cpn,cn,cn->p", Phi, Wb, target)
        v = nnls(G, g, support=support)  # from the previous round's positive set (the same minimiser, found sooner)
        out, start = [], 0
        for j, l in enumerate(poly):
            beta_rows, moments, monotone = layout.rows[j]
            K1 = beta_rows.shape[0]
            vj = v[start:start + K1]
            start += K1
            q = jnp.cumsum(vj) if monotone else vj
            top = jnp.max(q)
            ok = jnp.isfinite(top) & (top > 0)
            out.append(jnp.where(ok, q / jnp.where(ok, top, 1.0), coeffs[j]))
        return tuple(out), v > 0

    P = sum(beta_rows.shape[0] for beta_rows, _, _ in layout.rows)  # the increments of every polynomial lobe
    carry = (tuple(coeffs), jnp.zeros((P,), bool))
    coeffs = list(jax.lax.fori_loop(0, iterations, round_, carry)[0])
    t, obj = final(layout.psi(coeffs))
    return coeffs, t, obj
