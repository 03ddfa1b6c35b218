"""Solvers selected by name, and one call that runs any of them.

Levenberg–Marquardt (Moré 1978) is fitkit's own small-problem implementation (``_lm``), and for one
parameter whose loss is piecewise smooth (a polynomial lobe's cutoff) the bracketed search of ``_bracket``;
Powell's dogleg (Nocedal & Wright 2006, §4.1) and Gauss–Newton run through optimistix's public
``optx.least_squares`` on the residual vector, BFGS (Nocedal & Wright 2006, §6.1) through
``optx.minimise`` on ½‖r‖². This module is the only one that calls optimistix's solvers.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optimistix as optx

from .._validate import validate_method
from ._bracket import Hint, bracketed_gauss_newton
from ._lm import levenberg_marquardt

#: solver name → (optimistix class or None for fitkit's own, problem kind)
SOLVER_METHODS = {
    "levenberg_marquardt": (None, "least_squares"),
    "dogleg": (optx.Dogleg, "least_squares"),
    "gauss_newton": (optx.GaussNewton, "least_squares"),
    "bfgs": (optx.BFGS, "minimise"),
}


def check_solver(name, owner: str = "fit"):
    validate_method(name, SOLVER_METHODS, owner, "solver")


class Solved(NamedTuple):
    """The outcome of :func:`solve`: the solution, an optimistix result code and the number of steps.

    With ``has_aux``: ``residual`` and ``aux`` at ``value`` where the solver keeps them (fitkit's
    Levenberg–Marquardt), else None — optimistix's Gauss–Newton family returns the aux of the
    previous accepted step (measured: losses off by up to 1e-9 relative), so the caller evaluates
    the residual at ``value`` itself.
    """

    value: jax.Array
    result: optx.RESULTS
    num_steps: jax.Array
    residual: jax.Array | None = None
    aux: object = None


def solve(name, residual_fn, y0, args, *, rtol, atol, max_steps, has_aux: bool = False,
          piecewise: bool = False, carry0=None, split: int | None = None) -> Solved:
    """Minimise ½‖residual_fn(y, args)‖² from ``y0`` with solver ``name`` (never raises inside jit).

    With ``has_aux``, ``residual_fn`` returns (residual, aux) (see :class:`Solved`). ``piecewise``: the loss is
    piecewise smooth in y (an exact inner solve changes its active set); for one parameter, fitkit's
    Levenberg–Marquardt is then the bracketed search of ``_bracket``. ``carry0`` (with ``has_aux``): the
    residual is anchored, ``residual_fn(y, args, hint) -> (residual, aux, carry)`` (``_bracket.Hint``); the
    bracketed search passes it the anchor at ``y0`` after its first evaluation, every other solver a cold
    hint (``carry0``, ``warm`` False) at every evaluation.

    ``split`` (fitkit's Levenberg–Marquardt): ``residual_fn`` also takes the pair (y[:split], y[split:]), and the
    Jacobian is taken block by block (``_lm.linearisation``); the other solvers get the vector.
    """
    check_solver(name)
    cls, kind = SOLVER_METHODS[name]
    if y0.shape[0] == 0:
        return Solved(y0, optx.RESULTS.successful, jnp.asarray(0))
    bracketed = cls is None and piecewise and y0.shape[0] == 1
    if carry0 is not None and not bracketed:
        hinted = residual_fn
        cold = Hint(y0[0], carry0, jax.tree_util.tree_map(jnp.zeros_like, carry0), jnp.asarray(False))

        def residual_fn(y, a):
            return hinted(y, a, cold)[:2]
    if cls is None:
        if bracketed:
            out = bracketed_gauss_newton(residual_fn, y0, args, rtol=rtol, atol=atol, max_steps=max_steps,
                                         has_aux=has_aux, carry0=carry0)
        else:
            out = levenberg_marquardt(residual_fn, y0, args, rtol=rtol, atol=atol, max_steps=max_steps,
                                      has_aux=has_aux, split=split)
        x, converged, steps = out[:3]
        result = optx.RESULTS.where(converged, optx.RESULTS.successful, optx.RESULTS.nonlinear_max_steps_reached)
        return Solved(x, result, steps, *out[3:])
    if has_aux:
        plain = residual_fn

        def residual_fn(y, a):
            return plain(y, a)[0]
    solver = cls(rtol=rtol, atol=atol)
    if kind == "least_squares":
        sol = optx.least_squares(residual_fn, solver, y0, args, max_steps=max_steps, throw=False)
    else:
        def objective(y, a):
            r = residual_fn(y, a)
            return 0.5 * jnp.sum(r * r)

        sol = optx.minimise(objective, solver, y0, args, max_steps=max_steps, throw=False)
    return Solved(sol.value, sol.result, sol.stats["num_steps"])
