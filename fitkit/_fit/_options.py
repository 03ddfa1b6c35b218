"""FitOptions: the static options of a fit, validated once at the boundary."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from .._params import check_energy
from ._losses import get_loss, get_robust
from ._projection import MAX_PROJECTED_LOBES, PROJECTABLE_LOSSES
from ._solvers import check_solver

PRECISIONS = {"float64": jnp.float64, "float32": jnp.float32}
# "projected": scales solved exactly for the current shapes at every step (Golub & Pereyra 1973);
# "joint": scales optimised with the shapes; "auto": projected where the loss allows it.
SCALE_METHODS = ("auto", "projected", "joint")
_TOL = {"float64": (1e-8, 1e-10), "float32": (1e-5, 1e-7)}


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Static (hashable) options of a fit; validated once at the boundary.

    ``restarts``: extra local solves, from the next-best starts of the scan (``fitkit._fit._core``).
    """

    loss: str = "l2"
    robust: str | None = None
    robust_scale: float | None = None
    solver: str = "levenberg_marquardt"
    energy: str = "strict"
    restarts: int = 0
    precision: str = "float64"
    max_steps: int = 256
    rtol: float | None = None
    atol: float | None = None
    scales: str = "auto"

    def __post_init__(self):
        get_loss(self.loss)
        get_robust(self.robust)
        check_solver(self.solver)
        check_energy(self.energy)
        if self.precision not in PRECISIONS:
            raise ValueError(f"fit(precision={self.precision!r}) must be one of {tuple(PRECISIONS)}")
        if isinstance(self.restarts, bool) or not isinstance(self.restarts, int) or not 0 <= self.restarts <= 64:
            raise ValueError(f"fit(restarts={self.restarts!r}) must be an integer in 0 … 64")
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) or not 1 <= self.max_steps <= 100_000:
            raise ValueError(f"fit(max_steps={self.max_steps!r}) must be an integer in 1 … 100000")
        if self.robust_scale is not None and not self.robust_scale > 0:
            raise ValueError(f"fit(robust_scale={self.robust_scale!r}) must be positive")
        if self.scales not in SCALE_METHODS:
            raise ValueError(f"fit(scales={self.scales!r}) must be one of {SCALE_METHODS}")
        if self.scales == "projected" and not self.projectable:
            raise ValueError(f"fit(scales='projected') needs a loss linear in the scales "
                             f"({', '.join(PROJECTABLE_LOSSES)}) and robust=None; got loss={self.loss!r}, "
                             f"robust={self.robust!r}; use scales='joint' or 'auto'")

    @property
    def projectable(self) -> bool:
        return self.loss in PROJECTABLE_LOSSES and self.robust is None

    def projected(self, spec) -> bool:
        """True when the local solve moves the shapes only, the scales solved exactly per step (``_projection``)."""
        if self.scales == "joint":
            return False
        if len(spec.terms) > MAX_PROJECTED_LOBES:
            if self.scales == "projected":
                raise ValueError(f"fit(scales='projected') supports at most {MAX_PROJECTED_LOBES} lobes, "
                                 f"got {len(spec.terms)} in '{spec}'")
            return False
        return self.projectable

    @property
    def dtype(self):
        return PRECISIONS[self.precision]

    @property
    def tolerances(self):
        rtol, atol = _TOL[self.precision]
        return (self.rtol or rtol, self.atol or atol)
