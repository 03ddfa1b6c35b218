"""Variable projection: the per-channel scales solved exactly inside the fit.

Every fitkit model is linear in its per-channel scales: f_c = Σ_l t_{l,c} ψ_l with
ψ_l = lobe_l / A_l (A_l the albedo bound of ``_energy``) and the energy budget
t_{·,c} ≥ 0, Σ_l t_{l,c} ≤ β < 1 (``_params``). For the losses that are weighted
least squares in f (l2, cosine, relative) the best t for given shapes is a small convex
QP per channel, so the fit can minimise over the shape parameters alone,

    min_θ ½ ‖√W (Ψ(θ) t*(θ) − y)‖²,    t*(θ) = argmin_{t ∈ budget} ½ ‖√W (Ψ(θ) t − y)‖²,

the variable projection method of Golub & Pereyra (1973, "The differentiation of
pseudo-inverses and nonlinear least squares problems whose variables separate", SIAM
J. Numer. Anal. 10(2)); derivatives of t* come from differentiating through the exact
solve (their "full" Jacobian, not Kaufman's 1975 approximation). The outer problem has
only the shape parameters (1 for lambert+blinn instead of 1 + 2C), the scales are
always at their optimum for the current shapes, and the energy budget is met exactly.

The inner QP is solved by enumerating its active sets (Lawson & Hanson 1974, ch. 23):
each face of {t ≥ 0, Σt ≤ β} — a subset S of free scales, with or without Σt = β —
has a closed-form minimiser on its affine hull; the lowest objective among the feasible
ones is the global minimum (any face's minimiser over its hull is at most the objective
of the face's own best point, and each candidate is itself feasible). With L lobes
there are 2^(L+1) − 1 candidates, all solved at once (static shapes, no loop), which
is cheap for the L ≤ 4 lobes fitkit's specs use.
"""

from __future__ import annotations

import itertools

import jax.numpy as jnp
import numpy as np

from ._small import solve

# Losses whose residual is √W (f − y) with W independent of f: the scales enter linearly.
PROJECTABLE_LOSSES = ("l2", "cosine", "relative")
MAX_PROJECTED_LOBES = 6


def budget(dtype, energy):
    """β, the energy budget per channel: just below 1 so the raw softmax form stays finite."""
    if energy != "strict":
        return None
    return 1.0 - 64.0 * float(jnp.finfo(dtype).eps)


def loss_weights(loss, y, cos_i, w, delta):
    """W with residual = √W (f − y) for a projectable loss (see ``_losses``), laid out (Cw, N).

    Samples on the last axis, as :func:`project_scales` takes them. Cw = 1 when the weight
    is the same for every channel (l2, cosine): the Gram matrix and the face factorisations
    are then shared by the channels; Cw = C for ``"relative"``. ``y`` is (N, C).
    """
    if loss == "l2":
        return w[None, :]
    if loss == "cosine":
        return (w * cos_i**2)[None, :]
    if loss == "relative":
        return (w[:, None] / (jnp.abs(y) + delta[None]) ** 2).T
    raise ValueError(f"loss {loss!r} is not linear in the scales; projectable: {', '.join(PROJECTABLE_LOSSES)}")


def _faces(L: int, constrained: bool):
    """(masks (K, L) of free scales, active (K,) flags of Σt = β) for every candidate face."""
    masks, active = [], []
    for bits in itertools.product((0, 1), repeat=L):
        for on in ((False, True) if constrained else (False,)):
            if on and not any(bits):
                continue  # Σt = β with every t = 0 is empty
            masks.append(bits)
            active.append(on)
    return np.asarray(masks, bool), np.asarray(active, bool)


def gram(psi, y, W):
    """(G (Cw, L, L), b (C, L)) with G_clm = Σ_n W_cn ψ_ln ψ_mn and b_cl = Σ_n W_cn ψ_ln y_cn.

    float64: broadcast products summed over the contiguous sample axis — on XLA's CPU backend
    one fused loop, 2.2× faster than ``einsum`` over an (N, L) layout (2000 samples, L = 2,
    C = 3: 0.012 vs 0.026 ms), and every solver step forms it and its tangent. float32:
    ``einsum`` (a dot): the fused reduction accumulates in float32 with an error that grows
    with N, and under ``vmap`` it moved the scales enough that a float32 ``fit_batch`` stopped
    after 2 steps 2 % off in the exponent (2000 samples; with the dot it matches the float64
    fit to 2e-4, tests/test_projection.py).
    """
    L, Cw = psi.shape[0], W.shape[0]
    if psi.dtype == jnp.float32:
        return jnp.einsum("ln,cn,mn->clm", psi, W, psi), jnp.einsum("ln,cn->cl", psi, W * y)
    if Cw == 1:
        M = jnp.sum((psi * W)[:, None, :] * jnp.concatenate([psi, y], axis=0)[None], axis=-1)  # (L, L + C)
        return M[None, :, :L], M[:, L:].T
    G = jnp.sum(W[:, None, None, :] * psi[None, :, None, :] * psi[None, None, :, :], axis=-1)
    b = jnp.sum(psi[None] * (W * y)[:, None, :], axis=-1)
    return G, b


def project_scales(psi, y, W, beta):
    """t* (L, C): argmin ½ Σ_n W_cn (Σ_l t_lc ψ_ln − y_cn)² over t ≥ 0 (and Σ_l t_lc ≤ β).

    Parameters
    ----------
    psi : (L, N) basis values (lobes divided by their albedo bounds), samples last
    y : (C, N) data
    W : (C, N) or (1, N) residual weights (one row: shared by every channel)
    beta : float or None
        The budget; None: non-negativity only (``energy="none"``).

    Traceable and differentiable (almost everywhere: the active set is piecewise constant).
    """
    G, b = gram(psi, y, W)
    return _project(G, b, beta)


def project_scales_and_objective(psi, y, W, beta):
    """(t* (L, C), q): :func:`project_scales` and q = ½ tᵀ G t − bᵀ t summed over the channels, from the
    Gram matrix the projection forms anyway, so that ½ Σ W (f − y)² = q + ½ Σ W y² without another pass
    over the samples (``_linear.solve_linear``; float64: the difference keeps ~13 digits of a 1 % fit)."""
    G, b = gram(psi, y, W)
    t = _project(G, b, beta)
    Gc = jnp.broadcast_to(G, (y.shape[0],) + G.shape[1:])
    return t, 0.5 * jnp.einsum("lc,clm,mc->", t, Gc, t) - jnp.einsum("cl,lc->", b, t)


def _project(G, b, beta):
    """The active-set enumeration of :func:`project_scales` on its Gram matrix G (Cw, L, L) and b (C, L)."""
    L = G.shape[-1]
    C = b.shape[0]
    Cw = G.shape[0]  # 1 or C
    dtype = G.dtype
    # a relative ridge keeps every face's system regular (a lobe that misses every sample has ψ = 0)
    diag = jnp.diagonal(G, axis1=-2, axis2=-1)
    ridge = 1e-12 * jnp.mean(diag, axis=-1) + jnp.finfo(dtype).tiny ** 0.5
    G = G + ridge[:, None, None] * jnp.eye(L, dtype=dtype)[None]
    masks, active = _faces(L, beta is not None)
    m = jnp.asarray(masks)
    a = jnp.asarray(active)
    K = m.shape[0]
    pair = m[:, :, None] & m[:, None, :]  # (K, L, L)
    eye = jnp.eye(L, dtype=bool)
    # KKT system of each face on its affine hull: rows of fixed scales read t_l = 0, and
    # the last row/column is the multiplier of Σ_S t = β (a dummy 1 when that row is inactive).
    Gk = jnp.where(pair[None], G[:, None], jnp.where(eye[None, None], 1.0, 0.0))  # (Cw, K, L, L)
    col = jnp.where(a[:, None], m, False).astype(dtype)  # (K, L)
    top = jnp.concatenate([Gk, jnp.broadcast_to(col[None, :, :, None], Gk.shape[:-1] + (1,))], axis=-1)
    last = jnp.concatenate([col, jnp.where(a, 0.0, 1.0)[:, None].astype(dtype)], axis=-1)  # (K, L+1)
    A = jnp.concatenate([top, jnp.broadcast_to(last[None, :, None, :], top.shape[:2] + (1, L + 1))], axis=-2)
    rhs_t = jnp.where(m[None], b[:, None], 0.0)  # (C, K, L)
    rhs_s = jnp.broadcast_to(jnp.where(a, beta if beta is not None else 0.0, 0.0).astype(dtype), (C, K))
    rhs = jnp.concatenate([rhs_t, rhs_s[..., None]], axis=-1)  # (C, K, L+1)
    if Cw == 1:  # one factorisation per face, the channels as right-hand sides
        sol = solve(A[0], jnp.transpose(rhs, (1, 2, 0)))  # (K, L+1, C)
        sol = jnp.transpose(sol, (2, 0, 1))
    else:
        sol = solve(A, rhs)
    t = sol[..., :L]  # (C, K, L)
    Gc = jnp.broadcast_to(G, (C, L, L))
    obj = 0.5 * jnp.einsum("ckl,clm,ckm->ck", t, Gc, t) - jnp.einsum("ckl,cl->ck", t, b)
    scale = jnp.maximum(jnp.max(jnp.abs(t), axis=-1), 1.0)
    tol = 1e-9 * scale if dtype == jnp.float64 else 1e-5 * scale
    feasible = jnp.all(t >= -tol[..., None], axis=-1)
    if beta is not None:
        feasible &= jnp.sum(t, axis=-1) <= beta + tol
    feasible &= jnp.all(jnp.isfinite(t), axis=-1)
    obj = jnp.where(feasible, obj, jnp.inf)
    best = jnp.argmin(obj, axis=-1)  # (C,)
    pick = (jnp.arange(K)[None] == best[:, None]).astype(dtype)  # one-hot: differentiable selection
    t_best = jnp.einsum("ck,ckl->cl", pick, jnp.where(feasible[..., None], t, 0.0))
    t_best = jnp.maximum(t_best, 0.0)
    if beta is not None:  # rounding only: the chosen face already satisfies the budget to `tol`
        t_best = t_best * jnp.minimum(1.0, beta / jnp.maximum(jnp.sum(t_best, axis=-1, keepdims=True),
                                                              jnp.finfo(dtype).tiny))
    return t_best.T
