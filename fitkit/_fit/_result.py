"""Result codes and the FitResult / BatchFitResult containers.

This module holds every use of optimistix's and equinox's internals: ``RESULTS`` extends
``optimistix.RESULTS`` (an ``equinox.Enumeration``), whose integer codes live in the
private ``_value`` of each item and whose tables are ``_name_to_item`` and
``_index_to_message``. The rest of fitkit goes through :func:`code_of`, :func:`solution_code`,
:func:`result_name` and :func:`result_message`; ``pyproject.toml`` pins the versions these
were tested with, and ``tests/test_fit.py::test_optimistix_internals_are_the_tested_ones``
fails loudly on another.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import optimistix as optx

from .._model_file import save_model


class RESULTS(optx.RESULTS):  # pyright: ignore
    """optimistix's result codes plus fitkit's data and parameter checks."""

    nonfinite_data = "The samples contain non-finite values (NaN or inf) in values or directions."
    all_zero_data = "All sample values are zero (or all weights are zero): there is nothing to fit."
    single_incidence = (
        "All samples share a single incidence angle (θi spread < 0.5°): the incidence "
        "dependence, and so the energy bound, is not constrained by the data."
    )
    too_few_samples = "Fewer usable samples × channels than model parameters."
    parameter_at_bound = (
        "A shape parameter ran to the end of its range (an exponent running off to "
        "infinity or zero, or a cutoff at its maximum): the spec does not suit the data."
    )
    energy_violation = "The dense quadrature check found a channel with max albedo above 1 + 1e-6."
    lobe_vanished = (
        "A specular lobe carries no energy while the residual has a peak a lobe could explain: the "
        "spec's lobe cannot follow the data's highlight (try another family, or more lobes)."
    )


#: the optimistix and equinox versions whose internals this module was written against (pyproject.toml pins them)
TESTED = {"optimistix": ("0.1.",), "equinox": ("0.13.",)}


def code_of(item):
    """The integer code of a ``RESULTS`` item (an array inside ``jit``, where items are traced)."""
    return item._value


def solution_code(result):
    """fitkit's integer code of an optimistix solution's ``result``."""
    return RESULTS.promote(result)._value


def result_names() -> dict[int, str]:
    """Every result code and its name."""
    return {int(item._value): name for name, item in RESULTS._name_to_item.items()}


def result_name(code: int) -> str:
    return result_names().get(int(code), f"<code {code}>")


def result_message(code: int) -> str:
    return RESULTS._index_to_message[int(code)] or "successful"


#: a fit whose cosine-weighted relative RMSE reaches this explains little of the data (1 is the error of a
#: model that predicts zero everywhere; at 0.5 the residual still carries a quarter of the signal's energy)
POOR_REL_RMSE = 0.5


def quality_warning(rel_rmse: float, code: int) -> str | None:
    """A one-line warning when a converged fit is still not a good one (converged is not the same as good)."""
    if code == int(RESULTS.lobe_vanished._value):  # noqa: this module's own use of the internals
        return ("a specular lobe carries no energy while the data have a peak: the spec cannot follow the "
                "highlight (try another family, or more lobes)")
    if not np.isfinite(rel_rmse) or rel_rmse >= POOR_REL_RMSE:
        return (f"the model explains little of the data (rel-RMSE {rel_rmse:.3g} ≥ {POOR_REL_RMSE}; 1 is the error "
                "of predicting zero): try a spec with a lobe that can follow the highlight (fitkit select)")
    return None


@dataclasses.dataclass(frozen=True)
class FitResult:
    """The outcome of :func:`fitkit.fit` (concrete values, not traced).

    Attributes
    ----------
    model : fitkit.Model
        The fitted model; ``model.weights`` (L, C) are the per-channel coefficients.
    spec : fitkit.ModelSpec
    params : ndarray (P,)
        Flat unconstrained parameter vector (``spec.model(params, C)`` rebuilds the model).
    converged : bool
        True when the solver succeeded and no check failed (``result == 0``).
    result : int
        Code of :class:`fitkit.RESULTS`; ``message`` is its text, ``result_name`` its name.
    iterations : int
    loss : float
        ½ Σ w r² of the chosen loss at the solution (the quantity minimised).
    rmse : float
        sqrt(Σ w (f − y)² / (C Σ w)), 1/sr.
    rel_rmse : float
        Cosine-weighted relative RMSE sqrt(Σ w cos²θi (f − y)² / Σ w cos²θi y²).
    max_albedo : ndarray (C,)
        Max directional albedo over incidence per channel (dense ``fitkit.max_albedo``
        in :func:`fit`; closed form or reduced quadrature in :func:`fit_batch`).
    stderr : ndarray
        Standard errors of ``natural`` from σ² (JᵀJ)⁻¹ by the delta method.
    natural : ndarray, natural_names : tuple of str
        The constrained parameters (exponents, Bernstein coefficients, cutoffs, f0,
        scales) and their names.
    condition_number : float
        Of JᵀJ (in the unconstrained parameters).
    wall_time : float
        Seconds, including compilation on a first call.
    constraint_active : bool
        True when the free optimum broke the energy constraint and the strict solve ran
        (``energy="strict"``): the model sits on the energy bound.
    max_albedo_method : str
        How ``max_albedo`` was measured: ``"closed form"`` (exact), ``"reduced quadrature"`` (the
        fit's in-program estimate) or ``"dense quadrature"`` (``fitkit.max_albedo``).
    """

    model: Any
    spec: Any
    params: np.ndarray
    converged: bool
    result: int
    iterations: int
    loss: float
    rmse: float
    rel_rmse: float
    max_albedo: np.ndarray
    stderr: np.ndarray
    natural: np.ndarray
    natural_names: tuple
    condition_number: float
    wall_time: float
    energy: str = "strict"
    loss_name: str = "l2"
    source: str = "<memory>"
    source_hash: str = ""
    constraint_active: bool = False
    max_albedo_method: str = "closed form"

    @property
    def message(self) -> str:
        return result_message(self.result)

    @property
    def result_name(self) -> str:
        return result_name(self.result)

    @property
    def quality_warning(self) -> str | None:
        """None for a good fit; else why a fit, converged or not, explains little (:func:`quality_warning`)."""
        return quality_warning(float(self.rel_rmse), int(self.result))

    @property
    def coefficients(self) -> np.ndarray:
        """Per-lobe, per-channel scales (L, C)."""
        return np.asarray(self.model.weights)

    def model_file_record(self) -> dict:
        """What the model file stores of this fit: the model, its spec and source, and the diagnostics."""
        return {
            "model": self.model, "spec": str(self.spec), "source": self.source, "source_hash": self.source_hash,
            "diagnostics": {
                "converged": self.converged, "result": self.result_name, "message": self.message,
                "iterations": self.iterations, "loss": self.loss, "loss_name": self.loss_name, "rmse": self.rmse,
                "rel_rmse": self.rel_rmse, "max_albedo": [float(v) for v in np.asarray(self.max_albedo)],
                "condition_number": self.condition_number, "energy": self.energy,
                "natural_names": list(self.natural_names), "natural": [float(v) for v in self.natural],
                "stderr": [float(v) for v in self.stderr], "wall_time": self.wall_time,
            },
        }

    def save(self, path) -> None:
        """Write the versioned JSON model file (``fitkit.load_model`` reads it back)."""
        save_model(self, path)

    def __repr__(self) -> str:
        return (f"FitResult(spec='{self.spec}', converged={self.converged}, result={self.result_name}, "
                f"iterations={self.iterations}, loss={self.loss:.6g}, rel_rmse={self.rel_rmse:.4g}, "
                f"max_albedo={np.round(self.max_albedo, 6).tolist()}, wall_time={self.wall_time:.3g}s)")


@dataclasses.dataclass(frozen=True)
class BatchFitResult:
    """The outcome of :func:`fitkit.fit_batch`: one entry per material along axis 0.

    ``result`` holds a :class:`fitkit.RESULTS` code per element; ``messages()`` gives
    their text. ``fit_result(i)`` / ``model(i)`` give one element.
    """

    spec: Any
    channels: tuple
    params: np.ndarray
    result: np.ndarray
    iterations: np.ndarray
    loss: np.ndarray
    rmse: np.ndarray
    rel_rmse: np.ndarray
    max_albedo: np.ndarray
    stderr: np.ndarray
    natural: np.ndarray
    natural_names: tuple
    condition_number: np.ndarray
    wall_time: float
    energy: str = "strict"
    loss_name: str = "l2"
    constraint_active: np.ndarray | None = None

    @property
    def converged(self) -> np.ndarray:
        return self.result == 0

    def __len__(self) -> int:
        return self.params.shape[0]

    def messages(self) -> list[str]:
        return [result_message(c) for c in self.result]

    def quality_warnings(self) -> list[str | None]:
        """Per material: None for a good fit, else the one-line warning of :func:`quality_warning`."""
        return [quality_warning(float(e), int(c)) for e, c in zip(self.rel_rmse, self.result)]

    def __repr__(self) -> str:
        codes = ", ".join(f"{result_name(c)} {n}" for c, n in zip(*np.unique(self.result, return_counts=True)))
        return (f"BatchFitResult(spec='{self.spec}', materials={len(self)}, results={{{codes}}}, "
                f"rel_rmse median {np.median(self.rel_rmse):.4g} (max {np.max(self.rel_rmse):.4g}), "
                f"max_albedo max {np.max(self.max_albedo):.6g}, wall_time={self.wall_time:.3g}s)")

    def model(self, i: int):
        return self.spec.model(self.params[i], len(self.channels), channels=self.channels)

    def fit_result(self, i: int) -> FitResult:
        return FitResult(
            model=self.model(i), spec=self.spec, params=self.params[i], converged=bool(self.result[i] == 0),
            result=int(self.result[i]), iterations=int(self.iterations[i]), loss=float(self.loss[i]),
            rmse=float(self.rmse[i]), rel_rmse=float(self.rel_rmse[i]), max_albedo=self.max_albedo[i],
            stderr=self.stderr[i], natural=self.natural[i], natural_names=self.natural_names,
            condition_number=float(self.condition_number[i]), wall_time=self.wall_time / max(len(self), 1),
            energy=self.energy, loss_name=self.loss_name,
            constraint_active=bool(self.constraint_active[i]) if self.constraint_active is not None else False,
        )
