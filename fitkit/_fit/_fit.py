"""fitkit.fit: one energy-conserving lobe fit.

The fit of one material is two pure programs of arrays (``_core``): the free phase, and the
strict phase run only when the free optimum breaks the energy constraint, each followed by the
diagnostics program the phases share. All are jitted with the spec and options static; :func:`fit`
runs them for one material, ``fit_batch`` vmaps them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time

import jax
import numpy as np

from .._albedo import max_albedo as dense_max_albedo
from .._model import Model
from .._model_file import spec_of_model
from .._params import natural_names
from .._samples import Samples
from .._spec import ModelSpec, parse_spec
from ._core import diagnostic_options, fit_diagnostics_core, fit_free_core, fit_strict_core
from ._data import data_code
from ._energy import MARGIN
from ._options import FitOptions, fit_options
from ._programs import Program, pad_samples
from ._result import RESULTS, FitResult, code_of, result_message

_ENERGY_TOL = 1e-6

def _dense_energy(spec, opts, params, channels: int):
    """The dense ``fitkit.max_albedo`` of the model of ``params`` (per channel), as a program of arrays."""
    return dense_max_albedo(spec.model(params, channels)).value


FREE = Program("fit-free", fit_free_core, n_arrays=4)
STRICT = Program("fit-strict", fit_strict_core, n_arrays=5)
#: the end of every phase, one material and vmapped (``run_program`` calls the one that matches the phase)
DIAGNOSE = Program("fit-diagnostics", fit_diagnostics_core, n_arrays=9)
DIAGNOSE_VMAPPED = Program("fit-batch-diagnostics", fit_diagnostics_core, vmapped=True, n_arrays=9)
DENSE_ENERGY = Program("dense-energy", lambda spec, opts, params: _dense_energy(spec, opts, params, opts[1]),
                       n_arrays=1)
_data_code_jit = jax.jit(lambda wi, wo, y, w: code_of(data_code(wi, wo, y, w)[1]))


def _hash_samples(samples: Samples) -> str:
    h = hashlib.sha256()
    for a in (samples.wi, samples.wo, samples.values, samples.weights):
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())
    return "sha256:" + h.hexdigest()


def spec_of(spec_or_model, owner: str = "fit") -> ModelSpec:
    if isinstance(spec_or_model, (str, ModelSpec)):
        return parse_spec(spec_or_model)
    if isinstance(spec_or_model, Model):
        return spec_of_model(spec_or_model)
    raise TypeError(f"{owner}(spec_or_model=...) must be a spec string, a ModelSpec or a fitkit.Model, "
                    f"got {type(spec_or_model).__name__}")


def submit_program(program, spec, opts, arrays, *extra, device=None):
    """Call a fit phase on samples padded to their bucket, then the diagnostics program on its solution (left
    on the device in between); float32 fits run in float32 mode (scoped) when x64 is on. Returns the outputs
    as device arrays without waiting for them (JAX dispatches asynchronously): on ``device`` when given (the
    inputs are placed there, and the programs run there), else on JAX's default device.

    optimistix mixes float64 constants into float32 solves when x64 is on (its trust-region step
    size), which breaks float32 dogleg (docs/stability.md); fitkit's own solver is run the same way.
    """
    arrays = pad_samples(*(np.asarray(a) for a in arrays))
    diagnose = DIAGNOSE_VMAPPED if program.vmapped else DIAGNOSE

    def both(arrays, extra):
        if device is not None:
            arrays, extra = jax.device_put((arrays, extra), device)
        sol = program(spec, opts, *arrays, *extra)
        return diagnose(spec, diagnostic_options(opts), *arrays, sol["raw"], sol["loss"], sol["code"], sol["steps"],
                        sol["scale"])

    if opts.precision == "float32" and jax.config.jax_enable_x64:
        with jax.enable_x64(False):
            return both(tuple(np.asarray(a, np.float32) for a in arrays), tuple(np.asarray(a, np.float32) for a in extra))
    return both(arrays, tuple(np.asarray(a) for a in extra))


def run_program(program, spec, opts, arrays, *extra):
    """:func:`submit_program` on the default device, its outputs as NumPy arrays."""
    return {k: np.asarray(v) for k, v in submit_program(program, spec, opts, arrays, *extra).items()}


def dense_energy(spec, params, channels: int) -> np.ndarray:
    """Per-channel dense max albedo of the model of ``params`` (one compiled program per spec and C)."""
    return np.asarray(DENSE_ENERGY(spec, ("dense", channels), np.asarray(params, np.float64)))


def free_options(opts: FitOptions) -> FitOptions:
    """The options of the free phase: the same program serves ``energy="strict"`` and ``"none"``."""
    return dataclasses.replace(opts, energy="none")


def closed_form(spec) -> bool:
    return all(t.closed_form_max for t in spec.terms)


def fit(spec_or_model, samples: Samples, *, options: FitOptions | None = None, throw: bool = True,
        check_energy="auto", **keywords) -> FitResult:
    """Fit a sum of lobes to BRDF samples under the energy constraint.

    Parameters
    ----------
    spec_or_model : str, ModelSpec or Model
        ``"lambert+blinn"`` etc. (grammar in docs/fitting.md); a Model whose lobe types
        map to a spec (its values are not used as a start: the start is data-driven).
    samples : fitkit.Samples
    options : fitkit.FitOptions, optional
        Loss, robust weighting, solver, energy mode, restarts, precision, step limits and how the
        scales are solved (:class:`fitkit.FitOptions`, defaults: l2 loss, ``energy="strict"``).
        ``energy="strict"`` returns the free optimum when it conserves energy (it is then the
        constrained optimum); otherwise the fit is solved again under the constraint from it, and
        ``constraint_active`` is True.
    **keywords
        Any field of :class:`fitkit.FitOptions` (``loss="cosine"``, ``energy="none"``, …), overriding
        ``options``.
    throw : bool
        Raise ``ValueError`` for bad data and ``RuntimeError`` for a failed fit; with
        ``throw=False`` the result carries the code and ``converged=False``.
    check_energy : {"auto", True, False}
        Specs whose lobes all have a closed-form maximum albedo use it (exact). For the others the
        fit estimates the maximum with a reduced quadrature (within 0.1 % of the dense one for
        GGX α ≥ 0.01, docs/fitting.md); ``"auto"`` (default) measures it with the dense
        ``fitkit.max_albedo`` (≈ 0.3 s, and a compiled program) only where the estimate is within
        ``MARGIN`` = 2 % of the bound, where the decision to run the strict phase and the
        ``energy_violation`` flag (above 1 + 1e-6) depend on it; ``True`` always, ``False`` never.
        ``FitResult.max_albedo_method`` says which figure ``max_albedo`` is.

    Returns
    -------
    FitResult

    References
    ----------
    Ngan, Durand & Matusik (2005), Experimental analysis of BRDF models, EGSR.
    Moré (1978), The Levenberg–Marquardt algorithm: implementation and theory.
    Golub & Pereyra (1973), The differentiation of pseudo-inverses and nonlinear least squares
    problems whose variables separate.
    """
    t0 = time.perf_counter()
    spec = spec_of(spec_or_model)
    opts = fit_options("fit", options, keywords)
    if not isinstance(samples, Samples):
        raise TypeError(f"fit(samples=...) must be a fitkit.Samples, got {type(samples).__name__}")
    if samples.values.ndim != 2:
        raise ValueError(f"fit(samples=...): expected one material (values of shape (N, C)), got shape "
                         f"{samples.values.shape}; use fitkit.fit_batch for a batch")
    if opts.precision == "float64" and not jax.config.jax_enable_x64:
        raise ValueError("fit(precision='float64') needs jax.config.update('jax_enable_x64', True); "
                         "or pass precision='float32'")
    src = samples.provenance.source
    # padded to the sample bucket once: the data check (zero-weight rows change none of its codes) and the
    # phases' programs then compile per bucket, not per sample count
    arrays = pad_samples(*(np.asarray(a) for a in (samples.wi, samples.wo, samples.values, samples.weights)))
    if throw:
        code = int(_data_code_jit(*arrays))
        if code != 0:
            raise ValueError(f"fit(samples={src!r}): {result_message(code)}")
    C = samples.n_channels
    if check_energy not in ("auto", True, False):
        raise ValueError(f"fit(check_energy={check_energy!r}) must be 'auto', True or False")
    out = run_program(FREE, spec, free_options(opts), arrays)
    closed = closed_form(spec)

    def measured(out):
        """(model, max albedo, how it was measured, whether that figure is exact enough to decide on)."""
        model = spec.model(out["params"], C, channels=samples.channels)
        if closed:
            return model, out["max_albedo"], "closed form", True
        near = np.any(np.asarray(out["max_albedo"]) * MARGIN > 1.0)
        dense = check_energy is True or (check_energy == "auto" and near)
        if dense and np.all(np.isfinite(out["params"])):
            return model, dense_energy(spec, out["params"], C), "dense quadrature", True
        return model, out["max_albedo"], "reduced quadrature", not near

    model, max_alb, method, decisive = measured(out)
    active = False
    if opts.energy == "strict" and np.all(np.isfinite(out["params"])):
        infeasible = np.any(max_alb > 1.0) if decisive else np.any(out["energy"] > 1.0)
        if infeasible:
            out = run_program(STRICT, spec, opts, arrays, out["params"])
            model, max_alb, method, _ = measured(out)
            active = True
    code = int(out["result"])
    if code == 0 and opts.energy == "strict" and method != "reduced quadrature" and np.any(max_alb > 1.0 + _ENERGY_TOL):
        code = int(code_of(RESULTS.energy_violation))
    result = FitResult(
        model=model, spec=spec, params=out["params"], converged=code == 0, result=code,
        iterations=int(out["iterations"]), loss=float(out["loss"]), rmse=float(out["rmse"]),
        rel_rmse=float(out["rel_rmse"]), max_albedo=max_alb, stderr=out["stderr"], natural=out["natural"],
        natural_names=natural_names(spec, C), condition_number=float(out["condition_number"]),
        wall_time=time.perf_counter() - t0, energy=opts.energy, loss_name=opts.loss, source=src,
        source_hash=_hash_samples(samples), constraint_active=active, max_albedo_method=method,
    )
    if throw and code != 0:
        raise RuntimeError(f"fit('{spec}', samples={src!r}) did not converge: {result.message} "
                           "(pass throw=False to get the result with its code)")
    return result
