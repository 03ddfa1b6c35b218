"""The end of both phases of a fit: error measures, standard errors, the energy estimate and the
vanished-lobe check, in the common parameter layout of ``fitkit._params``."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

from .._lobes import BlinnPhong
from .._model import Model
from .._params import (
    lobes_of,
    naturals_of,
    normalizers,
)
from ._data import FitData
from ._energy import albedo_estimate_and_bound
from ._losses import get_robust
from ._options import FitOptions
from ._result import RESULTS, code_of
from ._scan import PROBE_WIDTHS, loss_residual, proxy_weights

#: energy share below which a specular lobe counts as vanished (see :func:`diagnostics`)
VANISHED_SHARE = 1e-4
#: a vanished lobe is flagged when a lobe at one of the probe widths would explain this share of the loss
VANISHED_GAIN = 0.05


def _probe_gain(opts, data, f):
    """Whether a Blinn–Phong lobe at one of ``PROBE_WIDTHS``, scaled by its least-squares weight per channel,
    would explain ≥ ``VANISHED_GAIN`` of the loss of the model values ``f``."""
    W = proxy_weights(opts.loss, data)  # (Cw, N)
    resid = (data.y - f).T  # (C, N)
    loss = 0.5 * jnp.sum(W * resid**2)

    # the probes' parameter-free stage (halfway cosine and its logarithm) once, not once per width
    geometry = BlinnPhong.geometry(data.wi, data.wo)
    above = (data.wi[:, 2] > 0) & (data.wo[:, 2] > 0)

    def gain(n):
        psi = BlinnPhong(n).shade(geometry) * above
        num = jnp.maximum(jnp.sum(W * psi[None] * resid, axis=-1), 0.0)  # (C,)
        den = jnp.maximum(jnp.sum(W * psi[None] ** 2, axis=-1), jnp.finfo(f.dtype).tiny)
        return jnp.sum(0.5 * num**2 / den)

    best = jnp.max(jax.vmap(gain)(jnp.asarray(PROBE_WIDTHS, f.dtype)))
    return best > VANISHED_GAIN * loss


def _where_dead(probe):
    """``probe`` run only where it can matter: ``f(dead, *arrays) = dead & probe(*arrays)``.

    One material: a ``lax.cond`` on ``dead``. Under ``vmap`` a cond on a batched predicate would run the probe
    for every element and select; the batching rule instead runs the vmapped probe once for the whole batch if any
    element has a dead lobe, and not at all otherwise (the common case: on one-channel Lambert + Blinn–Phong
    fits, 2000 samples, the probe was a third of the diagnostics program).
    """
    @custom_vmap
    def run(dead, *arrays):
        return jax.lax.cond(dead, lambda a: probe(*a), lambda a: jnp.asarray(False), arrays)

    @run.def_vmap
    def _(axis_size, in_batched, dead, *arrays):
        dead = dead if in_batched[0] else jnp.broadcast_to(dead, (axis_size,))
        axes = tuple(0 if b else None for b in in_batched[1:])
        found = jax.lax.cond(jnp.any(dead), lambda a: jax.vmap(probe, in_axes=axes)(*a),
                             lambda a: jnp.zeros((axis_size,), bool), arrays)
        return dead & found, True

    return run


def _vanished(spec, opts, data, f, weights, estimates):
    """True when a specular lobe carries no energy while a lobe at one of ``PROBE_WIDTHS`` would explain
    ≥ ``VANISHED_GAIN`` of the remaining loss (probed with Blinn–Phong lobes, whatever the family)."""
    share = jnp.max(weights * estimates[:, None], axis=1)  # (L,)
    specular = jnp.asarray([t.specular for t in spec.terms])
    dead = jnp.any(specular & (share < VANISHED_SHARE))
    leaves, tree = jax.tree_util.tree_flatten(data)

    def probe(f, *leaves):
        return _probe_gain(opts, jax.tree_util.tree_unflatten(tree, leaves), f)

    return _where_dead(probe)(dead, f, *leaves)


def diagnostics(spec, opts: FitOptions, data: FitData, raw, loss, solver_code, steps, scale):
    """Error measures, standard errors, energy estimate and result code of a raw vector (common layout)."""
    dtype = data.y.dtype
    C = data.y.shape[-1]
    P = spec.n_params(C)
    ratio = get_robust(opts.robust)
    M = data.y.size

    k = spec.n_shape
    L = len(spec.terms)
    N = data.y.shape[0]
    theta, r_scales = raw[:k], raw[k:]

    def model(theta):
        naturals = naturals_of(spec, theta)
        lobes = lobes_of(spec, naturals)
        weights = jnp.exp(r_scales.reshape(L, C)) / normalizers(spec, naturals, dtype)[:, None]
        return naturals, lobes, weights

    def diag(theta):
        naturals, lobes, weights = model(theta)
        f = Model(lobes, weights)(data.wi, data.wo)
        r = loss_residual(opts, f, data, ratio, scale).reshape(-1)
        return jnp.concatenate([r, *naturals, weights.reshape(-1)])

    naturals, lobes, weights = model(theta)
    values = jnp.stack([lobe(data.wi, data.wo) for lobe in lobes], axis=-1)  # (N, L)
    f = 0.0  # Model.__call__'s sum, in its order, from the lobe values the scales' block needs anyway
    for l in range(L):
        f = f + values[:, l:l + 1] * weights[l][None]
    natural = jnp.concatenate(naturals + [weights.reshape(-1)])
    # JᵀJ and the Jacobian G of the natural parameters, the shapes' columns from jacfwd, the scales' in closed
    # form: with weight_lc = exp(r_lc)/N_l, f_nc = Σ_l weight_lc ψ_l(n) and a residual elementwise in f (every
    # loss and robust weighting), ∂r_nc'/∂r_lc = δ_cc' ρ'_nc weight_lc ψ_l(n), ρ' = ∂r/∂f (one jvp). The scales'
    # block of JᵀJ is then C Gram matrices of the lobe values (L × L), not M × LC Jacobian entries, of which all
    # but one channel's are zero. Measured on lambert+ggx:fresnel, RGB, 20 × 1536 vmapped, per material: the
    # diagnostics 0.383 ms with one jacfwd of the whole vector (every column's tangent through every lobe),
    # 0.318–0.325 with the scales' columns as a jacfwd of their own, 0.154 in closed form; lambert+blinn, RGB,
    # 2000 samples: 0.314 → 0.139 against the scales' own jacfwd.
    _, dr = jax.jvp(lambda q: loss_residual(opts, q, data, ratio, scale), (f,), (jnp.ones_like(f),))  # (N, C)
    gram_c = jnp.einsum("nc,nl,nm->clm", dr * dr, values, values)  # (C, L, L)
    wt = weights.T  # (C, L)
    A_ss = jnp.einsum("clm,cd->lcmd", wt[:, :, None] * wt[:, None, :] * gram_c,
                      jnp.eye(C, dtype=dtype)).reshape(L * C, L * C)
    n_nat = natural.shape[0] - L * C
    G_ss = jnp.concatenate([jnp.zeros((n_nat, L * C), dtype), jnp.diag(weights.reshape(-1))])
    if k:
        J_h = jax.jacfwd(diag)(theta)  # (M + naturals, k)
        J_hr = J_h[:M].reshape(N, C, k)
        A_hh = jnp.einsum("nca,ncb->ab", J_hr, J_hr)
        A_hs = (jnp.einsum("nca,nc,nl->alc", J_hr, dr, values) * weights[None]).reshape(k, L * C)
        JtJ = jnp.concatenate([jnp.concatenate([A_hh, A_hs], axis=1),
                               jnp.concatenate([A_hs.T, A_ss], axis=1)], axis=0)
        G = jnp.concatenate([J_h[M:], G_ss], axis=1)
    else:
        JtJ, G = A_ss, G_ss
    good = data.w > 0
    w = data.w
    y = data.y
    err = (f - y) * good[:, None]
    sw = jnp.sum(w)
    rmse = jnp.sqrt(jnp.sum(w[:, None] * err**2) / jnp.maximum(C * sw, 1e-30))
    c2 = data.wi[:, 2] ** 2
    rel_rmse = jnp.sqrt(jnp.sum((w * c2)[:, None] * err**2) / jnp.maximum(jnp.sum((w * c2)[:, None] * y**2), 1e-300))
    # one eigendecomposition gives the condition number and the pseudo-inverse (as pinv(hermitian=True))
    ev, V = jnp.linalg.eigh(JtJ)
    big = jnp.max(jnp.abs(ev))
    cond = big / jnp.maximum(jnp.min(jnp.abs(ev)), jnp.finfo(dtype).tiny)
    dof = jnp.maximum(data.n_valid * C - P, 1)
    sigma2 = 2.0 * loss / dof
    keep = jnp.abs(ev) > jnp.finfo(dtype).eps * P * big
    inv = jnp.where(keep, 1.0 / jnp.where(keep, ev, 1.0), 0.0)
    cov = sigma2 * (V * inv[None]) @ V.T
    stderr = jnp.sqrt(jnp.maximum(jnp.diag(G @ cov @ G.T), 0.0))
    pairs = [albedo_estimate_and_bound(t, lobe, dtype, nat) for t, lobe, nat in zip(spec.terms, lobes, naturals)]
    estimates = jnp.stack([e for e, _ in pairs])
    bounds = jnp.stack([b for _, b in pairs])
    max_alb = jnp.sum(estimates[:, None] * weights, axis=0)
    energy = jnp.sum(bounds[:, None] * weights, axis=0)  # ≤ 1 per channel: the strict constraint holds
    vanished = _vanished(spec, opts, data, f, weights, estimates) if spec.n_specular else jnp.asarray(False)

    too_few = data.n_valid * C < P
    # a width at the end of its range counts only for a lobe that carries energy: at zero weight a
    # lobe's shape has no effect and no gradient (whether that zero is right is the vanished check's)
    share = jnp.max(weights * estimates[:, None], axis=1)
    bound = jnp.any(jnp.stack([jnp.asarray(t.at_bound(raw[sl])) & (share[k] >= VANISHED_SHARE)
                               for k, (t, sl) in enumerate(zip(spec.terms, spec.shape_slices()))]))
    nonfinite = ~jnp.all(jnp.isfinite(raw)) | ~jnp.isfinite(loss)
    code_v = jnp.asarray(code_of(RESULTS.successful))
    code_v = jnp.where(vanished, code_of(RESULTS.lobe_vanished), code_v)
    code_v = jnp.where(bound, code_of(RESULTS.parameter_at_bound), code_v)
    code_v = jnp.where(solver_code != 0, solver_code, code_v)
    code_v = jnp.where(nonfinite, code_of(RESULTS.nonfinite), code_v)
    code_v = jnp.where(too_few, code_of(RESULTS.too_few_samples), code_v)
    code_v = jnp.where(data.code != 0, data.code, code_v)
    return dict(params=raw, result=code_v, iterations=steps, loss=loss, rmse=rmse, rel_rmse=rel_rmse,
                max_albedo=max_alb, energy=energy, stderr=stderr, natural=natural, condition_number=cond)


# -- the two programs -------------------------------------------------------------------------------

