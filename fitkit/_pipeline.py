"""End-to-end jobs behind the command line: read → fit → save → export → report, in one call each."""

from __future__ import annotations

import pathlib
import time

import numpy as np

from ._atomic import Staged
from ._door.names import name_from_path
from ._door.paths import check_fit_outputs
from ._energy_report import record_dense
from ._fit import FitOptions, fit
from ._fit._options import fit_options
from ._model_file import save_model
from ._samples import Samples
from ._scene.report import stage_report
from ._spec import parse_spec
from .export import write
from .io._detect import read_samples


def _summary(result) -> dict:
    return {
        "spec": str(result.spec),
        "loss": result.loss_name,
        "converged": bool(result.converged),
        "result": result.result_name,
        "message": result.message,
        "rel_rmse": float(result.rel_rmse),
        "rmse": float(result.rmse),
        "max_albedo": np.asarray(result.max_albedo).tolist(),
        "iterations": int(result.iterations),
        "wall_time": float(result.wall_time),
        "channels": list(result.model.channels),
        "quality_warning": result.quality_warning,
    }


def fit_file(data, spec: str, output, *, options: FitOptions | None = None, rgb: bool = False, export=None,
             export_name: str | None = None, report=None, on_start=None, **keywords) -> dict:
    """Fit ``spec`` to the samples in ``data``, save the model to ``output`` and optionally export and report.

    ``data``: a file (any format :func:`fitkit.read_samples` reads, with ``rgb``), or Samples already read.

    ``options`` and ``keywords``: the fit's options (:class:`fitkit.FitOptions`, as for :func:`fitkit.fit`),
    checked before anything is read.

    ``on_start``: called with no argument once every option and output has been checked and the data read,
    before the fit (the CLI prints its "fitting …" line there, so that a bad option or a malformed file is
    the only line it prints).

    Every output is written atomically; nothing is written when reading or fitting fails, except that a
    fit which ran but did not converge is still saved (with its result code) so it can be inspected.
    Returns the summary dict that ``fitkit fit --json`` prints, with ``outputs`` (paths written).
    """
    parse_spec(spec)  # a bad spec fails before any work
    opts = fit_options("fit_file", options, keywords)
    targets = check_fit_outputs(output, export, export_name, report)  # before the fit: a bad one costs nothing
    output = pathlib.Path(output)
    t0 = time.perf_counter()
    samples = data if isinstance(data, Samples) else read_samples(data, rgb=rgb)
    t_read = time.perf_counter() - t0
    if on_start is not None:
        on_start()
    t0 = time.perf_counter()
    result = fit(spec, samples, options=opts, throw=False)
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    if result.max_albedo_method == "dense quadrature":  # measured: a later export of this model need not redo it
        record_dense(result.model, result.max_albedo)

    # every output of the command as one transaction: staged beside its target, renamed into place together
    # at the end; an error or Ctrl-C (during the report, say) leaves every previous output as it was
    with Staged() as stage:
        save_model(result, stage.file(output))
        outputs = {"model": str(output)}
        for fmt, path in targets:
            # energy="none" asked for an unconstrained model: its exports are written, marked, with a warning
            write(result.model, stage.file(path), fmt, name=export_name or name_from_path(path),
                  allow_unphysical=opts.energy != "strict", shown_path=path)
            outputs[f"export:{fmt}"] = str(path)
        if report is not None:
            outputs["report"] = str(stage_report(stage, result.model, samples, report, fit_result=result))
    summary = _summary(result)
    # where the command's time went (the fit's own wall_time includes compiling its programs)
    times = {"read": t_read, "fit": t_fit, "write": time.perf_counter() - t0}
    summary.update({"data": samples.provenance.source if isinstance(data, Samples) else str(data),
                    "n_samples": int(samples.n_samples), "read_time": t_read, "outputs": outputs, "times": times})
    return summary
