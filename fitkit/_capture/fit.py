"""One fit per texel of a spatially varying capture: tiled, warm-started, resumable, written as EXR maps.

``fit_capture(manifest, spec, outdir)``:

1. **Stage** the images (``stage.stage_capture``: one pass, memory-mapped; bounded memory).
2. **Coarse level** (``warm="coarse"``, the default): every ``stride``-th texel in x and y is fitted
   from fitkit's grid of starts (``fit_batch``'s full free phase), kept in ``coarse.npz``.
3. **Tiles** of ``tile`` × ``tile`` texels: each texel is fitted from the solutions of the four coarse
   texels around it (``fit_batch(starts=...)``: the starts are ranked for the texel's own data next to
   its data-driven start, so a texel across a material edge takes the better side), in chunks of
   ``chunk_size``; each tile is written to ``tiles/`` atomically as soon as it is done, so a run that
   is stopped resumes from the tiles written (``redo=True`` starts again). ``warm="none"`` fits every
   texel from the grid. The energy constraint applies per texel as in ``fit_batch``.
4. **Maps**: ``params.exr`` (one channel per natural parameter, named as ``BatchFitResult.natural_names``:
   ``0:lambert.scale[0]``, ``1:ggx:fresnel.alpha``, …), ``stderr.exr`` (their standard errors, same
   channels: where the rig cannot determine a parameter it says so), ``fit.exr`` (``rel_rmse``, ``rmse``,
   ``max_albedo.<channel>``, ``result`` — a ``fitkit.RESULTS`` code, −1 for a masked texel —,
   ``iterations``), ``model.json`` (the model of the median texel: a model file ``fitkit export`` takes),
   ``shader.h`` / ``.glsl`` / ``.hlsl`` (``NAME_eval_params(wi, wo, params)``: the spec as a function of a
   texel's parameters, ``fitkit.export.export_params``; lambert and ggx terms) and ``template.json`` (the
   spec, the channels, which map channel holds each parameter, the shaders).

A resumed run checks ``run.json`` (the capture's digest, the spec, the options, tile and warm-start
settings) and refuses a folder that holds another fit. Measured costs: docs/scale.md.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import pathlib
import shutil
import time

import jax
import numpy as np

from .._atomic import write_bytes, write_text
from .._model_file import save_model
from .._params import natural_names
from .._spec import ModelSpec
from .._validate import validate_method
from .._cachedir import cache_folder
from .._fit._batch import fit_arrays
from .._fit._fit import spec_of
from .._fit._options import FitOptions, fit_options
from .._fit._result import RESULTS, code_of, result_name, result_names
from .._door.names import name_from_path
from ..export._exr import write_exr_table
from ..export._params_code import PARAM_FORMATS, supported
from ..io._capture import Capture, read_capture
from .engines import TileJob, empty_part, fill_part, parse_engine, run_engine
from .stage import capture_digest, stage_capture, tile_arrays

WARM = {"coarse": "start each texel from the coarse level's four nearest solutions",
        "none": "fit every texel from fitkit's grid of starts"}
MASKED = -1  # the result code of a texel that was not fitted (masked out)
#: a condition number of the fit's Jacobian above this: some combination of parameters is not determined by the
#: capture's configurations (a flash beside the camera leaves f0 × the specular scale; measured 2·10¹⁶ there, 8·10²
#: on a dome), and the standard errors in stderr.exr say nothing about it (the pseudo-inverse gives it variance 0)
ILL_CONDITIONED = 1e10
RUN_VERSION = 1
MAX_TILE = 1024


@dataclasses.dataclass(frozen=True)
class CaptureFit:
    """The outcome of :func:`fit_capture`: where the maps are and what the run did."""

    outdir: pathlib.Path
    spec: ModelSpec
    width: int
    height: int
    n_fitted: int
    n_masked: int
    results: dict  # result name → texel count ("masked" for masked texels)
    median_rel_rmse: float
    seconds: float
    texels_per_second: float
    tiles_fitted: int
    tiles_reused: int
    files: dict  # name → path
    ill_conditioned: int = 0  # fitted texels whose condition number exceeds ILL_CONDITIONED

    def __repr__(self) -> str:
        counts = ", ".join(f"{k} {v}" for k, v in self.results.items())
        return (f"CaptureFit({self.spec}, {self.width}×{self.height}: {self.n_fitted} texels fitted, {counts}; "
                f"median rel-RMSE {self.median_rel_rmse:.4g}; {self.seconds:.1f} s, "
                f"{self.texels_per_second:.0f} texels/s"
                + (f"; {self.ill_conditioned} ill-conditioned" if self.ill_conditioned else "")
                + f"; maps in {self.outdir})")


def _positive(owner, name, value, hi):
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= hi:
        raise ValueError(f"{owner}({name}={value!r}) must be an integer in 1 … {hi}")
    return value


def _npz_bytes(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


_FIELDS = ("params", "natural", "stderr", "result", "rel_rmse", "rmse", "condition_number", "max_albedo",
           "iterations")


def _empty(n, P, Pn, C):
    return empty_part(n, P, Pn, C, MASKED)


def _read_part(path, n, P, Pn, C):
    """A tile or coarse file written by this module, checked; None when absent or not as expected."""
    try:
        with np.load(path, allow_pickle=False) as z:
            part = {k: np.asarray(z[k]) for k in _FIELDS}
    except (OSError, ValueError, KeyError):
        return None
    want = _empty(n, P, Pn, C)
    if any(part[k].shape != want[k].shape for k in _FIELDS):
        return None
    return part


def _coarse_axis(n: int, stride: int) -> np.ndarray:
    return np.arange(min(stride // 2, n - 1), n, stride)


def fit_capture(capture, spec, outdir, *, tile: int = 64, warm: str = "coarse", stride: int = 8,
                chunk_size: int = 256, redo: bool = False, engine: str = "local", progress=None,
                options: FitOptions | None = None, **keywords) -> CaptureFit:
    """Fit ``spec`` to every unmasked texel of a capture (module docstring); returns a :class:`CaptureFit`.

    Parameters
    ----------
    capture : path-like or fitkit.io.Capture
        The manifest (``capture.json``, or its folder); see docs/formats.md.
    spec : str or ModelSpec
    outdir : path-like
        Created if absent (its parent must exist); holds the stage, the tiles and the maps.
    tile : int
        Texels per tile side (1 … 1024): the unit of work, of memory and of resumption.
    warm : {"coarse", "none"}
    stride : int
        The coarse level's spacing in texels (``warm="coarse"``).
    chunk_size : int
        Texels per device call (``fit_batch``'s ``chunk_size``; 256 was the fastest measured on 2 CPU cores).
    redo : bool
        Fit again from scratch, even where tiles of the same fit are in ``outdir``.
    engine : {"local", "ray", "ray:ADDRESS"}
        Where the tiles are fitted (``engines``): this process, a local Ray cluster started for the run, or
        the Ray cluster at ADDRESS (``fitkit[ray]``). The maps are the same.
    progress : callable, optional
        ``progress(stage: str, done: int, total: int)`` after each image staged ("stage"), the coarse level
        ("coarse") and each tile ("tiles", in texels).
    options, **keywords
        Fit options, as for :func:`fitkit.fit_batch`.
    """
    t0 = time.perf_counter()
    owner = "fit_capture"
    spec = spec_of(spec, owner)
    opts = fit_options(owner, options, keywords)
    validate_method(warm, WARM, owner, "warm")
    _positive(owner, "tile", tile, MAX_TILE)
    _positive(owner, "stride", stride, MAX_TILE)
    _positive(owner, "chunk_size", chunk_size, 1 << 20)
    parse_engine(engine, owner)
    if not isinstance(capture, Capture):
        capture = read_capture(capture)
    outdir = pathlib.Path(outdir)
    if outdir.is_symlink() or (outdir.exists() and not outdir.is_dir()):
        raise ValueError(f"{outdir}: {owner}(outdir=...) must be a folder (it is created when absent)")
    if not outdir.parent.is_dir():
        raise FileNotFoundError(f"{outdir}: the parent folder {str(outdir.parent)!r} does not exist")
    outdir.mkdir(exist_ok=True)
    H, W, C = capture.height, capture.width, len(capture.channels)
    P = spec.n_shape + len(spec.terms) * C
    names = natural_names(spec, C)
    Pn = len(names)
    run = {"version": RUN_VERSION, "capture": str(capture.path.resolve()), "digest": capture_digest(capture),
           "spec": str(spec), "options": repr(opts), "tile": tile, "warm": warm, "stride": stride}
    tiles_dir = outdir / "tiles"
    run_file = outdir / "run.json"
    if run_file.is_file() and not redo:
        try:
            before = json.loads(run_file.read_text(encoding="utf-8"))
        except ValueError:
            before = None
        if before != run:
            differs = sorted(k for k in run if not isinstance(before, dict) or before.get(k) != run[k])
            raise ValueError(f"{outdir}: holds a fit with another {', '.join(differs) or 'run file'}; "
                             f"pass redo=True (--redo) to replace it, or choose another folder")
    if redo:
        shutil.rmtree(tiles_dir, ignore_errors=True)
        (outdir / "coarse.npz").unlink(missing_ok=True)
    tiles_dir.mkdir(exist_ok=True)
    write_text(run_file, json.dumps(run, indent=1))

    def report(stage_name, done, total):
        if progress is not None:
            progress(stage_name, done, total)

    stage = stage_capture(capture, outdir / "stage", progress=lambda k, K: report("stage", k, K))

    coarse = cy = cx = None
    if warm == "coarse":
        cy, cx = _coarse_axis(H, stride), _coarse_axis(W, stride)
        n = cy.size * cx.size
        part = _read_part(outdir / "coarse.npz", n, P, Pn, C)
        if part is None:
            part = _empty(n, P, Pn, C)
            mask = np.asarray(stage.mask)[np.ix_(cy, cx)].reshape(-1)
            rows = np.flatnonzero(mask)
            if rows.size:
                # the coarse texels are a window of their own: gather them row by row of the coarse grid
                batches = [tile_arrays(stage, capture, int(y), int(y) + 1, 0, W) for y in cy]
                wi = np.concatenate([b[1][np.isin(b[0], cx)] for b in batches])
                wo = np.concatenate([b[2][np.isin(b[0], cx)] for b in batches])
                v = np.concatenate([b[3][np.isin(b[0], cx)] for b in batches])
                w = np.concatenate([b[4][np.isin(b[0], cx)] for b in batches])
                r = fit_arrays(spec, opts, (wi, wo, v, w), capture.channels, chunk_size, fixed_chunk=True)
                fill_part(part, rows, r)
            write_bytes(outdir / "coarse.npz", _npz_bytes(**part))
        report("coarse", 1, 1)
        coarse = np.where(np.isfinite(part["params"]), part["params"], np.nan).reshape(cy.size, cx.size, P)

    boxes = [(y, min(y + tile, H), x, min(x + tile, W)) for y in range(0, H, tile) for x in range(0, W, tile)]
    total = H * W
    cache = cache_folder()
    jobs, done = [], 0
    for box in boxes:
        y0, y1, x0, x1 = box
        path = tiles_dir / f"t{y0:05d}_{x0:05d}.npz"
        if _read_part(path, (y1 - y0) * (x1 - x0), P, Pn, C) is not None:
            done += (y1 - y0) * (x1 - x0)
        else:
            jobs.append(TileJob(capture, str(outdir / "stage"), str(spec), opts, box, chunk_size,
                                bool(jax.config.jax_enable_x64), None if cache is None else str(cache), str(path)))
    reused = len(boxes) - len(jobs)
    if done:
        report("tiles", done, total)
    count = [done]

    def deliver(job, part):  # in this process only: each tile written once, atomically
        write_bytes(pathlib.Path(job.path), _npz_bytes(**part))
        y0, y1, x0, x1 = job.box
        count[0] += (y1 - y0) * (x1 - x0)
        report("tiles", count[0], total)

    run_engine(engine, jobs, None if coarse is None else (coarse, cy, cx), deliver)
    fitted_tiles = len(jobs)

    maps = _empty(H * W, P, Pn, C)
    for y0, y1, x0, x1 in boxes:
        part = _read_part(tiles_dir / f"t{y0:05d}_{x0:05d}.npz", (y1 - y0) * (x1 - x0), P, Pn, C)
        if part is None:  # removed or damaged while the run went on
            raise ValueError(f"{tiles_dir}: tile t{y0:05d}_{x0:05d}.npz is missing or damaged; run again to refit it")
        rows = (np.arange(y0, y1)[:, None] * W + np.arange(x0, x1)[None, :]).reshape(-1)
        for k in _FIELDS:
            maps[k][rows] = part[k]
    files = _write_maps(outdir, capture, spec, names, maps)
    fitted = maps["result"] != MASKED
    counts = {}
    for code, number in zip(*np.unique(maps["result"], return_counts=True)):
        counts["masked" if code == MASKED else result_name(int(code))] = int(number)
    seconds = time.perf_counter() - t0
    n_fitted = int(fitted.sum())
    median = float(np.nanmedian(maps["rel_rmse"][fitted])) if n_fitted else math.nan
    ill = int(np.sum(fitted & ~(maps["condition_number"] <= ILL_CONDITIONED)))
    return CaptureFit(outdir, spec, W, H, n_fitted, int((~fitted).sum()), counts, median, seconds,
                      n_fitted / seconds if seconds > 0 else math.inf, fitted_tiles, reused, files, ill)


def _write_maps(outdir, capture, spec, names, maps) -> dict:
    H, W = capture.height, capture.width
    image = lambda a: np.asarray(a, np.float64).reshape(H, W)  # noqa: E731
    files = {}
    files["params"] = write_exr_table(outdir / "params.exr", {n: image(maps["natural"][:, k])
                                                              for k, n in enumerate(names)},
                                      attributes={"fitkit.spec": str(spec)})
    files["stderr"] = write_exr_table(outdir / "stderr.exr", {n: image(maps["stderr"][:, k])
                                                              for k, n in enumerate(names)},
                                      attributes={"fitkit.spec": str(spec)})
    fit_cols = {"rel_rmse": image(maps["rel_rmse"]), "rmse": image(maps["rmse"])}
    for c, ch in enumerate(capture.channels):
        fit_cols[f"max_albedo.{ch}"] = image(maps["max_albedo"][:, c])
    fit_cols["condition_number"] = image(maps["condition_number"])
    fit_cols["result"] = image(maps["result"])
    fit_cols["iterations"] = image(maps["iterations"])
    files["fit"] = write_exr_table(outdir / "fit.exr", fit_cols, attributes={"fitkit.spec": str(spec)})
    ok = np.flatnonzero(maps["result"] == code_of(RESULTS.successful))
    template = {
        "format": "fitkit-model-template", "version": 1, "spec": str(spec), "channels": list(capture.channels),
        "width": W, "height": H, "maps": {"params": "params.exr", "stderr": "stderr.exr", "fit": "fit.exr"},
        "parameters": [{"name": n, "map": "params.exr", "channel": n} for n in names],
        "result_codes": {str(MASKED): "masked", **{str(code): name for code, name in result_names().items()}},
        "capture": str(capture.path),
    }
    if ok.size:
        med = ok[np.argsort(maps["rel_rmse"][ok], kind="stable")[ok.size // 2]]
        model = spec.model(maps["params"][med], len(capture.channels), channels=capture.channels)
        save_model(model, outdir / "model.json")
        files["model"] = outdir / "model.json"
        template["model"] = "model.json"
        template["model_texel"] = {"x": int(med % W), "y": int(med // W)}
    # the spec as a function of the maps' parameters, for an engine (export/_params_code.py)
    reason = supported(spec) if len(capture.channels) == 3 else (
        f"parameter-driven shaders are written for RGB captures; this one has {len(capture.channels)} channels")
    if reason is None:
        name = name_from_path(outdir)
        template["shaders"] = {}
        for fmt, ext in (("c", ".h"), ("glsl", ".glsl"), ("hlsl", ".hlsl")):
            files[f"shader-{fmt}"] = write_text(outdir / f"shader{ext}", PARAM_FORMATS[fmt](spec, name=name))
            template["shaders"][fmt] = {"file": f"shader{ext}", "function": f"{name}_eval_params"}
    else:
        template["shaders"] = None
        template["shaders_note"] = reason
    write_text(outdir / "template.json", json.dumps(template, indent=1))
    files["template"] = outdir / "template.json"
    return files
