"""FitOptions: the static options of a fit, validated once at the boundary."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from .._params import check_energy
from .._validate import validate_method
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
    """The options of a fit, shared by :func:`fitkit.fit`, :func:`fitkit.fit_batch`, :func:`fitkit.fit_file`
    and :func:`fitkit.select_model` (``options=``); each keyword of those functions that names a field here
    overrides it (``fit(spec, samples, options=opts, loss="cosine")``).

    Static and hashable: one compiled program serves every fit with equal options.

    Attributes
    ----------
    loss : {"l2", "cosine", "cbrt", "log", "relative"}
        The residual (``fitkit._fit._losses``, docs/fitting.md).
    robust : {None, "huber", "cauchy"}; robust_scale : float, optional
        Outlier weighting of the residuals, at scale ``robust_scale`` (default: from the residuals).
    solver : {"levenberg_marquardt", "dogleg", "gauss_newton", "bfgs"}
        ``"levenberg_marquardt"`` (fitkit's own, ``_lm.py``) is, where a single polynomial lobe leaves one
        nonlinear parameter (its cutoff), the bracketed Gauss–Newton search of ``_bracket.py``: the loss has a
        kink wherever the coefficients' active set changes, and often its minimum at one.
    energy : {"strict", "none"}
        ``"strict"``: max albedo over incidence ≤ 1 per channel. The free optimum is returned when it
        conserves energy (it is then the constrained optimum); otherwise the fit is solved again under the
        constraint from it.
    restarts : int, 0 … 64
        Extra local solves from the next-best starts of the scan over lobe widths (the lowest loss wins).
    precision : {"float64", "float32"}
        float64 needs ``jax_enable_x64`` (the library never flips it).
    max_steps : int, 1 … 100 000; rtol, atol : float, optional (default by precision)
    scales : {"auto", "projected", "joint"}
        ``"projected"``: variable projection (Golub & Pereyra 1973): the solver moves the shape parameters
        only and the per-channel scales are the exact constrained least-squares optimum at every step
        (``fitkit/_fit/_projection.py``); needs a loss linear in the scales (l2, cosine, relative) and no
        robust weighting. ``"joint"``: scales and shapes optimised together. ``"auto"``: projected where
        allowed.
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
        check_fields(dataclasses.asdict(self), "FitOptions")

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


FIELDS = tuple(f.name for f in dataclasses.fields(FitOptions))


def _integer(value, lo, hi, owner, argument):
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{owner}({argument}={value!r}) must be an integer in {lo} … {hi}")


def check_fields(fields: dict, owner: str) -> None:
    """Every option of ``fields`` checked, errors in the caller's name (``fit_batch(loss='l3') …``)."""
    get_loss(fields["loss"], owner)
    get_robust(fields["robust"], owner)
    check_solver(fields["solver"], owner)
    check_energy(fields["energy"], owner)
    validate_method(fields["precision"], PRECISIONS, owner, "precision")
    _integer(fields["restarts"], 0, 64, owner, "restarts")
    _integer(fields["max_steps"], 1, 100_000, owner, "max_steps")
    for name in ("robust_scale", "rtol", "atol"):
        value = fields[name]
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not 0 < value < float("inf")):
            raise ValueError(f"{owner}({name}={value!r}) must be a positive number or None")
    validate_method(fields["scales"], SCALE_METHODS, owner, "scales")
    if fields["scales"] == "projected" and not (fields["loss"] in PROJECTABLE_LOSSES and fields["robust"] is None):
        raise ValueError(f"{owner}(scales='projected') needs a loss linear in the scales "
                         f"({', '.join(PROJECTABLE_LOSSES)}) and robust=None; got loss={fields['loss']!r}, "
                         f"robust={fields['robust']!r}; use scales='joint' or 'auto'")


def fit_options(owner: str, options: FitOptions | None = None, keywords: dict | None = None) -> FitOptions:
    """``options`` (default ``FitOptions()``) with ``keywords`` applied; every field checked in ``owner``'s name."""
    if options is None:
        options = FitOptions()
    elif not isinstance(options, FitOptions):
        raise TypeError(f"{owner}(options=...) must be a fitkit.FitOptions or None, got {type(options).__name__}")
    keywords = dict(keywords or {})
    unknown = sorted(set(keywords) - set(FIELDS))
    if unknown:
        raise TypeError(f"{owner}() got an unexpected keyword argument {unknown[0]!r}; the fit options are "
                        f"{', '.join(FIELDS)} (fitkit.FitOptions)")
    fields = {**dataclasses.asdict(options), **keywords}
    check_fields(fields, owner)
    return FitOptions(**fields)
