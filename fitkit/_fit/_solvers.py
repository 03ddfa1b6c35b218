"""Optimistix solvers selected by name, and one call that runs any of them.

Levenberg–Marquardt (Moré 1978), Powell's dogleg (Nocedal & Wright 2006, §4.1) and
Gauss–Newton run through ``optx.least_squares`` on the residual vector; BFGS
(Nocedal & Wright 2006, §6.1) through ``optx.minimise`` on ½‖r‖².
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import lineax as lx
import optimistix as optx

SOLVER_METHODS = {
    # LM solves the damped normal equations (JᵀJ + λD)δ = −Jᵀr by Cholesky: λ > 0 keeps them positive
    # definite, and the P × P factorisation is cheaper than optimistix's default QR of the (M + P) × P
    # augmented system (measured: 64 fits × 2000 samples, lambert+blinn, warm 0.91 s vs 1.45 s, same loss
    # and iterations). Gauss–Newton (no damping) keeps QR.
    "levenberg_marquardt": (functools.partial(optx.LevenbergMarquardt, linear_solver=lx.Normal(lx.Cholesky())),
                            "least_squares"),
    "dogleg": (optx.Dogleg, "least_squares"),
    "gauss_newton": (optx.GaussNewton, "least_squares"),
    "bfgs": (optx.BFGS, "minimise"),
}


def check_solver(name):
    if name not in SOLVER_METHODS:
        raise ValueError(f"fit(solver={name!r}) must be one of {tuple(SOLVER_METHODS)}")


def solve(name, residual_fn, y0, args, *, rtol, atol, max_steps):
    """Run solver ``name``; returns the optimistix Solution (``throw=False``)."""
    check_solver(name)
    cls, kind = SOLVER_METHODS[name]
    solver = cls(rtol=rtol, atol=atol)
    if kind == "least_squares":
        return optx.least_squares(residual_fn, solver, y0, args, max_steps=max_steps, throw=False)

    def objective(y, a):
        r = residual_fn(y, a)
        return 0.5 * jnp.sum(r * r)

    return optx.minimise(objective, solver, y0, args, max_steps=max_steps, throw=False)
