"""A safeguarded Gauss–Newton search for one parameter whose loss is piecewise smooth.

The reduced problem of a polynomial lobe (``_core.solve_reduced``) has one nonlinear parameter, its
cutoff, and solves everything linear exactly inside the residual: the non-negative least squares of
the coefficients changes its active set as the cutoff moves, so ½‖r‖² is smooth between those points
and has a kink at each. Its minimum often sits at a kink (a coefficient at its bound of 0, as in the
truths of data_synth): there Levenberg–Marquardt's Gauss–Newton model, built on one side, overshoots
by orders of magnitude, is rejected until the damping has grown ~10⁶×, then creeps toward the kink
(measured on a 128² lambert+poly4 capture's warm-started texels: median 4 steps, 90th percentile 22,
maximum 49, most of them rejected or tiny).

This search keeps a bracket instead. From the best point x (loss L, slope g = Jᵀr, Gauss–Newton
curvature h = JᵀJ) it tries the Gauss–Newton point x − g/h when that lies inside the bracket, else the
point where the tangent lines at x and at the bracket's end meet — exact when the loss is linear on
both sides of a kink — else the bracket's midpoint. A trial that lowers the loss becomes the best
point (the old one bounds the bracket on its side); one that does not bounds the bracket on its own
side. Before a bracket exists a step is at most ``reach`` long, four times longer after each full
step taken. Stops on MINPACK's tests as ``_lm`` does (ftol on the actual and predicted reductions,
xtol on the step, gtol on the scaled slope) or when the bracket is narrower than xtol.

References: Brent (1973), Algorithms for minimization without derivatives, ch. 5 (safeguarded
interpolation in a bracket); Lemaréchal (1980), cutting planes for nonsmooth minimisation;
Moré, Garbow & Hillstrom (1980), MINPACK's convergence tests.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._lm import ROUNDING, linearisation

#: the longest step before a bracket exists (in the parameter's own units), grown 4× after each full step
REACH = 0.25


class _State(NamedTuple):
    x: jax.Array
    loss: jax.Array
    g: jax.Array
    h: jax.Array
    r: jax.Array
    aux: object
    lo: jax.Array
    loss_lo: jax.Array
    g_lo: jax.Array
    hi: jax.Array
    loss_hi: jax.Array
    g_hi: jax.Array
    reach: jax.Array
    steps: jax.Array
    done: jax.Array
    converged: jax.Array
    hint: object  # what every trial's residual is given (``carry0``): the anchor at x0; or None


class Hint(NamedTuple):
    """What an anchored residual gets (``bracketed_gauss_newton(carry0=...)``): at the first evaluation x0,
    ``carry0`` with a zero derivative and ``warm`` False; at every later one the anchor — x0, the residual's
    carry there and the carry's derivative in x — and ``warm`` True."""

    x: jax.Array
    carry: object
    dcarry: object
    warm: jax.Array


def _hinted_linearisation(residual_fn, x0, args, carry0):
    """(linearise(x, hint) -> (r, J, aux, hint at x), zero residual, zero aux, first hint) of an anchored residual
    ``residual_fn(x, args, hint) -> (r, aux, carry)``: r and the carry differentiated together (one forward
    pass, x has one entry). ``both`` is jitted for the reason of ``_lm.linearisation``: the shapes' trace is the
    one the loop body reuses."""
    @jax.jit
    def both(q, hint):
        r, aux, carry = residual_fn(q, args, hint)
        return (r, carry), aux

    def linearise(x, hint):
        (r, carry), (dr, dcarry), aux = jax.jvp(lambda q: both(q, hint), (x,), (jnp.ones_like(x),), has_aux=True)
        return r, dr[:, None], aux, Hint(x[0], carry, dcarry, jnp.asarray(True))

    zeros = jax.tree_util.tree_map(jnp.zeros_like, carry0)
    hint0 = Hint(x0[0], carry0, zeros, jnp.asarray(False))
    (r_shape, _), aux_shape = jax.eval_shape(lambda q: both(q, hint0), x0)
    zero_aux = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), aux_shape)
    return linearise, jnp.zeros(r_shape.shape, x0.dtype), zero_aux, hint0


def bracketed_gauss_newton(residual_fn, x0, args, *, rtol, atol, max_steps: int, has_aux: bool = False,
                           carry0=None):
    """Minimise ½‖residual_fn(x, args)‖² over one parameter x (shape (1,)) from ``x0``.

    Same interface and returns as ``_lm.levenberg_marquardt``: (x, converged, steps) or, with
    ``has_aux``, (x, converged, steps, residual, aux) at the returned x, which is never worse than x0.

    ``carry0`` (a pytree; needs ``has_aux``): a residual that solves something inside itself iteratively
    (a polynomial lobe's coefficients, ``_core.solve_reduced``) may start that inner solve, at every trial
    after the first, from its first-order prediction out of x0's: ``residual_fn(x, args, hint)`` returns
    (r, aux, carry) and gets a :class:`Hint`, from which carry + dcarry · (x − hint.x) is that prediction.
    The anchor stays at x0 for the whole search, so the residual remains one function of x (a search whose
    trials were started from the best point's carry instead compared losses of differently converged inner
    solves: on the slowly contracting inner iteration of tests/test_bracket.py it ended 2–4·10⁻⁴ from the
    minimiser after 23–27 steps, against 4–7). The prediction is first order in x − x0: the anchor suits a
    start near the minimiser (a warm start), not a far one.
    """
    if x0.shape != (1,):
        raise ValueError(f"bracketed_gauss_newton(x0=...) must have shape (1,), got {x0.shape}")
    if carry0 is not None and not has_aux:
        raise ValueError("bracketed_gauss_newton(carry0=...) needs has_aux=True")
    dtype = x0.dtype
    eps = jnp.finfo(dtype).eps
    tiny = jnp.finfo(dtype).tiny
    inf = jnp.asarray(jnp.inf, dtype)
    if carry0 is None:
        plain, zero_r, zero_aux = linearisation(residual_fn, x0, args, has_aux)
        hint0 = None

        def linearise(x, hint):
            return (*plain(x), None)
    else:
        linearise, zero_r, zero_aux, hint0 = _hinted_linearisation(residual_fn, x0, args, carry0)
    zero = jnp.asarray(0.0, dtype)
    state = _State(x0[0], inf, zero, zero, zero_r, zero_aux,
                   -inf, inf, zero, inf, inf, zero, jnp.asarray(REACH, dtype), jnp.asarray(-1), jnp.asarray(False),
                   jnp.asarray(False), hint0)

    def propose(s: _State):
        """The next trial point from the best point and the bracket (module docstring)."""
        right = s.g < 0
        end = jnp.where(right, s.hi, s.lo)
        loss_end = jnp.where(right, s.loss_hi, s.loss_lo)
        g_end = jnp.where(right, s.g_hi, s.g_lo)
        bracketed = jnp.isfinite(end)
        newton = s.x - s.g / jnp.maximum(s.h, tiny)
        inside = jnp.where(right, (newton > s.x) & (newton < end), (newton < s.x) & (newton > end))
        # tangent lines at x and at the bracket's end: L + g (t − x) = L_end + g_end (t − end)
        denom = s.g - g_end
        cut = (loss_end - s.loss + s.g * s.x - g_end * end) / jnp.where(denom != 0, denom, 1.0)
        cut_ok = (jnp.isfinite(loss_end) & (denom != 0) & jnp.isfinite(cut)
                  & jnp.where(right, (cut > s.x) & (cut < end), (cut < s.x) & (cut > end)))
        middle = 0.5 * (s.x + end)
        in_bracket = jnp.where(inside, newton, jnp.where(cut_ok, cut, middle))
        # no bracket on that side yet: the Gauss–Newton step, at most ``reach`` long
        free = s.x + jnp.clip(newton - s.x, -s.reach, s.reach)
        full = ~bracketed & (jnp.abs(newton - s.x) >= s.reach)
        return jnp.where(bracketed, in_bracket, free), full

    def step(s: _State) -> _State:
        first = s.steps < 0
        t, full = propose(s)
        t = jnp.where(first, s.x, t)
        r_t, J_t, aux_t, hint_t = linearise(t[None], s.hint)
        loss_t = 0.5 * jnp.sum(r_t * r_t)
        finite = jnp.isfinite(loss_t) & jnp.all(jnp.isfinite(J_t))
        loss_t = jnp.where(finite, loss_t, inf)
        g_t = jnp.where(finite, J_t[:, 0] @ r_t, zero)
        h_t = jnp.where(finite, J_t[:, 0] @ J_t[:, 0], zero)
        # the first evaluation's hint is the anchor of every later one (one function of x for the whole search)
        start = s._replace(loss=loss_t, g=g_t, h=h_t, r=r_t, aux=aux_t, steps=jnp.asarray(0),
                           done=~finite, hint=hint_t)
        better = loss_t < s.loss
        noise = jnp.abs(loss_t - s.loss) <= ROUNDING * eps * s.loss
        # the point that is not the best bounds the bracket on its side of the best
        other, loss_o, g_o = jnp.where(better, s.x, t), jnp.where(better, s.loss, loss_t), jnp.where(better, s.g, g_t)
        x = jnp.where(better, t, s.x)
        on_right = other > x
        lo = jnp.where(~on_right & (other > s.lo), other, s.lo)
        loss_lo = jnp.where(~on_right & (other > s.lo), loss_o, s.loss_lo)
        g_lo = jnp.where(~on_right & (other > s.lo), g_o, s.g_lo)
        hi = jnp.where(on_right & (other < s.hi), other, s.hi)
        loss_hi = jnp.where(on_right & (other < s.hi), loss_o, s.loss_hi)
        g_hi = jnp.where(on_right & (other < s.hi), g_o, s.g_hi)
        predicted = 0.5 * s.g * s.g / jnp.maximum(s.h, tiny)
        size = jnp.abs(t - s.x)
        scale = jnp.sqrt(jnp.maximum(s.h, tiny))
        ftol = better & (jnp.abs(s.loss - loss_t) <= rtol * s.loss) & (predicted <= rtol * s.loss)
        xtol = scale * size <= rtol * (scale * jnp.abs(s.x) + rtol)
        gtol = jnp.abs(s.g) / scale <= atol * jnp.maximum(jnp.sqrt(2.0 * s.loss), 1.0)
        narrow = jnp.isfinite(hi - lo) & (hi - lo <= rtol * (jnp.abs(x) + rtol))
        converged = ftol | xtol | gtol | narrow | (jnp.where(better, loss_t, s.loss) <= tiny) | (noise & ~better)
        later = _State(
            x, jnp.where(better, loss_t, s.loss), jnp.where(better, g_t, s.g), jnp.where(better, h_t, s.h),
            jnp.where(better, r_t, s.r),
            jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), aux_t, s.aux),
            lo, loss_lo, g_lo, hi, loss_hi, g_hi, jnp.where(better & full, 4.0 * s.reach, s.reach), s.steps + 1,
            converged, converged, s.hint)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(first, a, b), start, later)

    def cond(s: _State):
        return ~s.done & (s.steps < max_steps)

    out = jax.lax.while_loop(cond, step, state)
    x = out.x[None]
    if has_aux:
        return x, out.converged, out.steps, out.r, out.aux
    return x, out.converged, out.steps
