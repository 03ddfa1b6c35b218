"""Subcommands. Each: (summary, example, add_arguments(parser), run(args, out) -> exit code).

No maths here: every run() parses its arguments, calls one library function and prints.

Lazy imports, for start-up time: ``fitkit`` (and with it JAX, ~1.5 s) and ``data_synth`` are imported
inside the run() functions, so that ``fitkit --help``, ``--version`` and the JAX-free commands start in
a fraction of a second.
"""

from __future__ import annotations

import math
import os
import re
import time

from ._output import FitFailed, table

#: The names of fitkit's method families, for the help texts (the CLI does not import fitkit, and with it JAX,
#: to print its help); tests/test_cli.py::test_help_choices_are_the_library_mappings checks each against its
#: mapping (``fitkit._fit._losses.LOSS_METHODS`` …).
CHOICES = {
    "loss": ("l2", "cosine", "cbrt", "log", "relative"),
    "robust": ("huber", "cauchy"),
    "solver": ("levenberg_marquardt", "dogleg", "gauss_newton", "bfgs"),
    "energy": ("strict", "none"),
    "metric": ("delta_e_mean", "delta_e_p95", "delta_e_max", "dssim"),
    "target": ("blinn", "phong"),
    "scene": ("point", "front", "studio", "sun", "overcast", "grazing", "furnace"),
    "export": ("c", "glsl", "hlsl", "mitsuba", "json", "exr"),
    "variant": ("llvm_ad_rgb", "scalar_rgb"),
    "warm": ("coarse", "none"),
    "engine": ("local", "ray"),
}


def _names(family: str) -> str:
    return " | ".join(CHOICES[family])


#: commands that never import JAX (``cache warm`` imports it itself)
NO_JAX = frozenset({"bench", "cache"})


def configure_jax() -> None:
    """The CLI chooses float64 for its users (the library itself never flips it), and XLA's faster-compiling
    CPU emitters (``fitkit._xla``: set before JAX's first computation creates its backend)."""
    from fitkit._xla import use_fast_compile

    use_fast_compile()
    import jax

    jax.config.update("jax_enable_x64", True)
    # A second run of the same command does not recompile (FITKIT_CACHE_DIR or ~/.cache/fitkit/jax).
    if os.environ.get("FITKIT_NO_CACHE") != "1":
        from fitkit import enable_compilation_cache

        try:
            enable_compilation_cache()
        except OSError:  # an unwritable home is no reason to fail: run uncached
            pass


def _csv_floats(text: str, what: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{what}: expected comma-separated numbers, got {text!r}") from None


# --- albedo -------------------------------------------------------------------------------------------------

def _albedo_args(p):
    p.add_argument("brdf", help="a lobe string such as 'blinn(100)' or 'ggx(0.3):fresnel(0.04)', "
                                "or a fitted model file (.json)")
    p.add_argument("--theta", default="0,30,60,80", help="incidence angles in degrees (comma-separated)")


def _albedo_check(args):
    from fitkit._door.model_file import check_brdf_argument

    _csv_floats(args.theta, "--theta")
    check_brdf_argument(args.brdf)


def _albedo_run(args, out):
    import fitkit

    brdf = fitkit.load_brdf(args.brdf)
    theta = _csv_floats(args.theta, "--theta")
    out.info(f"integrating the directional albedo of {args.brdf} over incidence ...")
    report = fitkit.albedo_report(brdf, theta)
    lines = [f"{args.brdf}"]
    if report["normal_albedo"] is not None:
        lines.append(f"  normal albedo (closed form): {_fmt(report['normal_albedo'])}")
    for t, a in zip(report["theta_deg"], report["albedo"]):
        lines.append(f"  albedo at θi = {t:g}°: {_fmt(a)}")
    lines.append(f"  max albedo {_fmt(report['max_albedo'])} at θi = {_fmt(report['max_theta_deg'])}°"
                 f"  -> {'conserves energy' if report['conserves_energy'] else 'VIOLATES energy conservation'}")
    out.info("\n".join(lines))
    out.result(report)
    return 0


def _option_error(check, text, option: str):
    """``check(text)``, its error naming the command-line option, not the library function
    (``-m/--model 'foo': unknown term 'foo'; valid lobe names: …``)."""
    try:
        return check(text)
    except ValueError as err:
        shown = repr(text) if len(text) <= 80 else f"'{text[:60]}…' ({len(text)} characters)"
        raise ValueError(f"{option} {shown}: {_LIBRARY_PREFIX.sub('', str(err))}") from None


def check_specs(texts, option: str):
    """Every spec in ``texts`` parsed before any work; an error names the command-line option."""
    import fitkit

    for text in texts:
        _option_error(fitkit.parse_spec, text, option)


#: the formats ``fitkit.io.read`` detects (kept here as text: ``--help`` does not import JAX;
#: tests/test_cli_databases.py checks it names every format of ``fitkit.io.FORMATS``)
_READ_FORMATS = "CSV/TSV, Cornell .brdf, MERL .binary, RGL .bsdf, ASTM E1392 .astm, ALTA text (.dat, .alta)"
_LIBRARY_PREFIX = re.compile(r"^parse_spec\(spec=.*?\): ")


def _fmt4(v):
    if isinstance(v, (list, tuple)):
        return "/".join(_fmt4(x) for x in v)
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _fmt(v):
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return f"{v:.9g}" if isinstance(v, float) and math.isfinite(v) else str(v)


COMMANDS = {
    "albedo": ("Directional albedo, its maximum over incidence and the closed-form normal albedo of a lobe or model.",
               "fitkit albedo 'blinn(100)' --theta 0,45,80 --json",
               _albedo_args, _albedo_run),
}


# --- export -------------------------------------------------------------------------------------------------

def _export_args(p):
    p.add_argument("model", help="a fitted model file (.json), or a lobe string such as 'blinn(100)'")
    p.add_argument("--format", choices=CHOICES["export"], default=None,
                   help="output format (default: from the output file's extension)")
    p.add_argument("--name", default=None,
                   help="prefix of the generated symbols, a C identifier (default: the output file's stem)")
    p.add_argument("-o", "--output", required=True,
                   help="output file (.h, .glsl, .hlsl, .py: a Mitsuba 3 BSDF plugin, .json, .exr)")
    p.add_argument("--allow-unphysical", action="store_true",
                   help="export a model whose max albedo exceeds 1 (or with a negative or non-finite part) anyway, "
                        "with a warning and the output marked NOT PHYSICAL")


def _export_check(args):
    from fitkit._door.model_file import check_brdf_argument
    from fitkit._door.paths import EXPORT_FORMATS, EXTENSIONS, check_export_output

    suffix = os.path.splitext(args.output)[1].lower()
    if args.format is None and suffix not in EXTENSIONS:
        raise ValueError(f"{args.output}: cannot infer the export format from extension {suffix!r}; use one of "
                         f"{', '.join(sorted(EXTENSIONS))} or --format {{{','.join(EXPORT_FORMATS)}}}")
    check_export_output(args.output, args.format, args.name)
    check_brdf_argument(args.model)


def _export_run(args, out):
    import fitkit
    import fitkit.export

    def measuring():  # seconds to tens of seconds: say what the wait is for
        out.info(f"checking the energy of {args.model}: measuring its max albedo over incidence by dense quadrature "
                 "(no closed form or bound decides it for this model) ...")

    model = fitkit.load_brdf(args.model)
    path = fitkit.export.write(model, args.output, args.format, name=args.name,
                               allow_unphysical=args.allow_unphysical, on_measure=measuring)
    out.info(f"wrote {path}")
    out.result({"output": str(path), "format": args.format or path.suffix.lstrip("."), "name": args.name})
    return 0


COMMANDS["export"] = (
    "Export a fitted model as a C header, GLSL/HLSL snippet, Mitsuba 3 BSDF plugin, EXR coefficient table or JSON "
    "model file.",
    "fitkit export model.json --format c --name paint -o paint.h",
    _export_args, _export_run)


# --- render -------------------------------------------------------------------------------------------------

def _render_args(p):
    p.add_argument("model", help="a fitted model file (.json), or a lobe string such as 'ggx(0.3):fresnel(0.04)'")
    p.add_argument("--scene", default="studio", help=f"a preset ({_names('scene')}) or a JSON scene file")
    p.add_argument("--size", type=int, default=128, help="image width and height in pixels (8-4096)")
    p.add_argument("--spp", type=int, default=256, help="samples per pixel (1-65536)")
    p.add_argument("--variant", default="llvm_ad_rgb", choices=CHOICES["variant"],
                   help="Mitsuba variant (scalar_rgb runs the plugin in Python once per ray: slow)")
    p.add_argument("-o", "--output", required=True, help="linear OpenEXR render (.exr); a PNG preview is written "
                                                         "beside it with the same stem")


def _render_check(args):
    from fitkit._door.model_file import check_brdf_argument
    from fitkit._door.paths import check_output_file

    if not args.output.lower().endswith(".exr"):
        raise ValueError(f"-o/--output {args.output!r}: a render is written as OpenEXR; expected a path ending in .exr")
    if not 8 <= args.size <= 4096:
        raise ValueError(f"--size {args.size}: expected an integer in [8, 4096]")
    if not 1 <= args.spp <= 1 << 16:
        raise ValueError(f"--spp {args.spp}: expected an integer in [1, 65536]")
    if args.scene not in CHOICES["scene"] and not os.path.isfile(args.scene):
        raise ValueError(f"--scene {args.scene!r}: expected one of {', '.join(CHOICES['scene'])} or an existing "
                         "JSON scene file")
    check_output_file(args.output)
    check_output_file(os.path.splitext(args.output)[0] + ".png", "the PNG preview beside -o/--output")
    check_brdf_argument(args.model)


def _render_run(args, out):
    import fitkit

    model = fitkit.load_brdf(args.model)
    scene = fitkit.load_scene(args.scene)
    try:
        image, mask, _ = fitkit.render_mitsuba(model, scene, size=args.size, spp=args.spp, variant=args.variant)
    except ImportError as err:  # no mitsuba, or its variant cannot start: one line, like any input error
        raise ValueError(str(err)) from None
    exr, png = fitkit.write_render(args.output, image, mask, exposure=scene.exposure)
    out.info(f"wrote {exr} and {png} (Mitsuba {args.variant}, scene {scene.name}, {args.size} px, {args.spp} spp)")
    out.result({"output": str(exr), "preview": str(png), "scene": scene.name, "size": args.size, "spp": args.spp,
                "variant": args.variant})
    return 0


COMMANDS["render"] = (
    "Render a model's sphere under a scene in Mitsuba 3, through the exported BSDF plugin (EXR and PNG).",
    "fitkit render model.json --scene studio -o sphere.exr",
    _render_args, _render_run)


# --- fit ----------------------------------------------------------------------------------------------------

def _fit_option_args(p):
    """The fit's options, shared by ``fit`` and ``fit-many``."""
    p.add_argument("--loss", default="l2", help=_names("loss"))
    p.add_argument("--robust", default=None, help=f"{_names('robust')} (outlier weighting)")
    p.add_argument("--solver", default="levenberg_marquardt", help=_names("solver"))
    p.add_argument("--restarts", type=int, default=0, help="extra starting points (multi-start)")
    p.add_argument("--energy", default="strict", help=f"{_names('energy')} (strict: max albedo ≤ 1 per channel)")
    p.add_argument("--rgb", action="store_true", help="convert spectral data to RGB (colour-science, D65) first")


def _fit_options(args) -> dict:
    return dict(loss=args.loss, robust=args.robust, solver=args.solver, restarts=args.restarts, energy=args.energy)


def _fit_args(p):
    p.add_argument("data", help=f"measured or synthetic samples: {_READ_FORMATS}")
    p.add_argument("-m", "--model", dest="spec", required=True, help="model spec, e.g. 'lambert+poly4' "
                   "or 'lambert+ndfpoly4:fresnel' (grammar: docs/fitting.md)")
    p.add_argument("-o", "--output", required=True, help="fitted model file (.json)")
    _fit_option_args(p)
    p.add_argument("--export", action="append", metavar="FORMAT:PATH",
                   help="also export, e.g. c:paint.h or glsl:paint.glsl (repeatable)")
    p.add_argument("--name", default=None, help="symbol prefix for --export (default: each file's stem)")
    p.add_argument("--report", metavar="DIR", default=None, help="also write the HTML fit report into DIR")


def _fit_check(args):
    from fitkit._door.paths import check_fit_outputs, existing_data_file
    from fitkit._door.spec_text import check_spec_text

    _option_error(check_spec_text, args.spec, "-m/--model")
    existing_data_file(args.data)
    check_fit_outputs(args.output, args.export, args.name, args.report)


def _fit_run(args, out):
    import fitkit

    check_specs([args.spec], "-m/--model")
    # read before the fit machinery is imported: a malformed data file answers without loading it
    t0 = time.perf_counter()
    samples = fitkit.read_samples(args.data, rgb=args.rgb)
    t_read = time.perf_counter() - t0
    summary = fitkit.fit_file(samples, args.spec, args.output, rgb=args.rgb, **_fit_options(args),
                              export=args.export, export_name=args.name, report=args.report,
                              on_start=lambda: out.info(f"fitting {args.spec} to {args.data} ..."))
    summary.update({"data": args.data, "read_time": t_read, "times": {**summary["times"], "read": t_read}})
    out.info(table([[summary["spec"], summary["loss"], f"{summary['rel_rmse']:.4g}",
                     _fmt([round(a, 6) for a in summary["max_albedo"]]), summary["iterations"],
                     f"{summary['wall_time']:.2f}s", summary["result"]]],
                   ["spec", "loss", "rel-RMSE", "max albedo", "iterations", "time", "result"]))
    for kind, path in summary["outputs"].items():
        out.info(f"wrote {kind}: {path}")
    t = summary["times"]
    out.info(f"took {sum(t.values()):.2f}s: read {t['read']:.2f}s, fit {t['fit']:.2f}s, "
             f"writing the outputs{' and the report' if args.report else ''} {t['write']:.2f}s")
    if summary["quality_warning"]:
        out.info(f"warning: {summary['quality_warning']}")
    out.result(summary)
    if not summary["converged"]:
        raise FitFailed(f"the fit did not converge: {summary['message']} (model saved to {args.output})")
    return 0


COMMANDS["fit"] = (
    "Fit an energy-conserving model to a data file; save it, optionally export a header and write a report.",
    "fitkit fit ../shared/data/cornell/cayman.brdf --rgb -m lambert+ndfpoly4:fresnel -o cayman.json --export c:cayman.h",
    _fit_args, _fit_run)


# --- fit-many -----------------------------------------------------------------------------------------------

def _fit_many_args(p):
    p.add_argument("data", nargs="+", help=f"the data files ({_READ_FORMATS})")
    p.add_argument("-m", "--model", dest="spec", required=True, help="model spec, e.g. 'lambert+ggx:fresnel'")
    p.add_argument("-o", "--output", required=True,
                   help="output folder (created; its parent must exist): one model per file, results.csv/.jsonl")
    _fit_option_args(p)
    p.add_argument("--redo", action="store_true",
                   help="fit every file again (default: files already fitted with the same spec and options are skipped)")


def _check_output_folder(output: str):
    """-o/--output names a folder that is created when absent: not a file or a link, its parent existing."""
    out = os.path.abspath(output)
    if os.path.lexists(out) and (os.path.islink(out) or not os.path.isdir(out)):
        raise ValueError(f"{output}: -o/--output must be a folder (it is created when absent)")
    if not os.path.isdir(os.path.dirname(out)):
        raise FileNotFoundError(f"{output}: the parent folder '{os.path.dirname(out)}' does not exist")


def _fit_many_check(args):
    from fitkit._door.spec_text import check_spec_text

    _option_error(check_spec_text, args.spec, "-m/--model")
    _check_output_folder(args.output)


def _fit_many_run(args, out):
    import fitkit

    check_specs([args.spec], "-m/--model")
    total = len(args.data)
    count = [0]

    def progress(row):
        count[0] += 1
        if row.get("skipped"):
            out.info(f"fit-many: [{count[0]}/{total}] {row['file']}: already fitted ({row['result']}), skipped")
        elif row["result"] == "error":
            out.info(f"fit-many: [{count[0]}/{total}] {row['file']}: error: {row['message']}")
        else:
            out.info(f"fit-many: [{count[0]}/{total}] {row['file']}: rel-RMSE {row['rel_rmse']:.4g}, "
                     f"{row['result']} ({row['time_s']:.1f} s)" + (" — explains little" if row.get("warning") else ""))

    rows = fitkit.fit_many(args.data, args.spec, args.output, rgb=args.rgb, redo=args.redo, on_file=progress,
                           **_fit_options(args))
    def largest(values):  # the max albedo over channels; "-" for a failed file or a non-finite value
        finite = [a for a in values or [] if a is not None]
        return _fmt4(max(finite)) if finite else "-"

    out.info(table([[os.path.basename(r["file"]), r["result"],
                     "-" if r["rel_rmse"] is None else f"{r['rel_rmse']:.4g}", largest(r["max_albedo"]),
                     f"{r['time_s']:.1f}s"] for r in rows],
                   ["file", "result", "rel-RMSE", "max albedo", "time"]))
    out.info(f"wrote {os.path.join(args.output, 'results.csv')} and results.jsonl")
    out.result(rows)
    failed = [r for r in rows if r["result"] == "error"]
    if failed:
        raise ValueError(f"{len(failed)} of {len(rows)} files could not be fitted (see the table; first: "
                         f"{failed[0]['message']})")
    if not all(r["converged"] for r in rows):
        raise FitFailed(f"{sum(not r['converged'] for r in rows)} of {len(rows)} fits did not converge (see the table)")
    return 0


COMMANDS["fit-many"] = (
    "Fit one spec to many files (a material library): one model per file and a results table; failures isolated, "
    "resumable.",
    "fitkit fit-many ../shared/data/cornell/*.brdf --rgb -m lambert+ggx:fresnel --loss cosine -o library",
    _fit_many_args, _fit_many_run)


# --- fit-capture --------------------------------------------------------------------------------------------

def _fit_capture_args(p):
    p.add_argument("capture", help="capture manifest (capture.json, or its folder; docs/formats.md)")
    p.add_argument("-m", "--model", dest="spec", required=True, help="model spec, e.g. 'lambert+ggx:fresnel'")
    p.add_argument("-o", "--output", required=True,
                   help="output folder (created; its parent must exist): params.exr, fit.exr, model.json, "
                        "template.json, and the tiles of a resumable run")
    _fit_option_args(p)
    p.add_argument("--tile", type=int, default=64, help="texels per tile side (the unit of work and of resumption)")
    p.add_argument("--warm", default="coarse", choices=CHOICES["warm"],
                   help="coarse: start each texel from a coarse level's solutions (default); none: every texel "
                        "from the grid of starts")
    p.add_argument("--stride", type=int, default=8, help="the coarse level's spacing in texels")
    p.add_argument("--engine", default="local", metavar=f"{'|'.join(CHOICES['engine'])}[:ADDRESS]",
                   help="where the tiles are fitted: this process (default), a local Ray cluster started for the run "
                        "(ray), or the Ray cluster at ADDRESS (ray:auto, ray:HOST:PORT); needs fitkit[ray]")
    p.add_argument("--redo", action="store_true", help="fit again from scratch (default: resume from the tiles written)")


def _fit_capture_check(args):
    from fitkit._door.spec_text import check_spec_text

    _option_error(check_spec_text, args.spec, "-m/--model")
    _check_output_folder(args.output)
    for name in ("tile", "stride"):
        if not 1 <= getattr(args, name) <= 1024:
            raise ValueError(f"--{name} {getattr(args, name)}: expected an integer in 1 … 1024")
    name, _, address = args.engine.partition(":")
    if name not in CHOICES["engine"] or (name == "local" and _) or (_ and not address):
        raise ValueError(f"--engine {args.engine!r}: expected local, ray or ray:ADDRESS")
    if name == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise ValueError(f"--engine {args.engine}: Ray is not installed (pip install 'fitkit[ray]')")
    import fitkit.io  # the manifest and every image header checked before JAX is loaded

    fitkit.io.read_capture(args.capture)


def _fit_capture_run(args, out):
    import fitkit

    check_specs([args.spec], "-m/--model")
    t0 = time.perf_counter()
    bar = out.progress("fit-capture", unit="texel")  # texels/s and the ETA

    def progress(stage, done, total):
        if stage == "stage" and done == total:
            out.info(f"fit-capture: staged {total} images ({time.perf_counter() - t0:.1f} s)")
        elif stage == "coarse":
            out.info(f"fit-capture: coarse level fitted ({time.perf_counter() - t0:.1f} s)")
        elif stage == "tiles" and bar is not None:
            bar(done, total)

    result = fitkit.fit_capture(args.capture, args.spec, args.output, tile=args.tile, warm=args.warm,
                                stride=args.stride, redo=args.redo, engine=args.engine, progress=progress,
                                **_fit_options(args))
    out.info(table([[str(result.spec), f"{result.width}×{result.height}", result.n_fitted, result.n_masked,
                     f"{result.median_rel_rmse:.4g}", f"{result.seconds:.1f}s", f"{result.texels_per_second:.0f}"]],
                   ["spec", "size", "fitted", "masked", "median rel-RMSE", "time", "texels/s"]))
    out.info("results: " + ", ".join(f"{k} {v}" for k, v in result.results.items()))
    if result.ill_conditioned:
        out.info(f"warning: {result.ill_conditioned} of {result.n_fitted} texels have a condition number above 1e10: "
                 "the capture's configurations do not determine every parameter there (fit.exr condition_number; "
                 "docs/scale.md)")
    for kind, path in result.files.items():
        out.info(f"wrote {kind}: {path}")
    out.result({"spec": str(result.spec), "width": result.width, "height": result.height,
                "n_fitted": result.n_fitted, "n_masked": result.n_masked, "results": result.results,
                "median_rel_rmse": result.median_rel_rmse, "seconds": result.seconds,
                "texels_per_second": result.texels_per_second, "tiles_fitted": result.tiles_fitted,
                "tiles_reused": result.tiles_reused, "ill_conditioned": result.ill_conditioned,
                "files": {k: str(v) for k, v in result.files.items()}})
    failed = result.n_fitted - result.results.get("successful", 0)
    if failed:
        raise FitFailed(f"{failed} of {result.n_fitted} texels did not converge (their codes are in fit.exr's "
                        "result channel)")
    return 0


COMMANDS["fit-capture"] = (
    "Fit one model per texel of a spatially varying capture (EXR images + JSON manifest): EXR parameter maps, "
    "tiled and resumable.",
    "fitkit fit-capture capture/capture.json -m lambert+ggx:fresnel -o maps",
    _fit_capture_args, _fit_capture_run)


# --- synth --------------------------------------------------------------------------------------------------

def _synth_args(p):
    p.add_argument("--material", required=True, help="preset (plastic, painted_metal, near_mirror, rough_clay, "
                                                     "car_paint, ggx_fresnel) or a model file (.json)")
    p.add_argument("--geometry", default="hemisphere", help="NAME[:key=val,...], e.g. inplane or hemisphere:n=5000")
    p.add_argument("--noise", default=None, help="e.g. 'mult:sigma=0.01,poisson:counts=1e4' (docs/synth.md)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--spectral", action="store_true", help="31 spectral bands (400-700 nm) instead of RGB")
    p.add_argument("-o", "--output", required=True, help="output file: .csv, .tsv, .brdf (Cornell), .binary (MERL)")


def _synth_run(args, out):
    import data_synth
    import fitkit

    material = fitkit.load_model(args.material) if args.material.endswith(".json") else args.material
    samples = data_synth.synthesize(material, args.geometry, noise=args.noise, seed=args.seed,
                                    spectral=args.spectral)
    path = data_synth.write_campaign(samples, args.output)
    out.info(f"wrote {samples.n_samples} samples × {samples.n_channels} channels to {path}")
    out.result({"output": str(path), "n_samples": int(samples.n_samples), "channels": list(samples.channels)})
    return 0


COMMANDS["synth"] = (
    "Synthesise a gonioreflectometer campaign with known truth (geometry, noise, spectral output).",
    "fitkit synth --material plastic --geometry inplane --noise mult:sigma=0.02 --seed 1 -o plastic.csv",
    _synth_args, _synth_run)


def _synth_capture_args(p):
    p.add_argument("-o", "--output", required=True, help="capture folder (created): capture.json, the images, "
                                                        "mask.exr, truth.exr")
    p.add_argument("--size", default="256x256", help="WIDTHxHEIGHT in texels (each 1 … 8192)")
    p.add_argument("--spec", default="lambert+ggx:fresnel", help="the truth's spec: lambert+ggx:fresnel, "
                   "lambert+ggx or lambert+polyN")
    p.add_argument("--rig", default="dome", help="dome[:lights=8,views=8] or handheld[:n=64]")
    p.add_argument("--noise", type=float, default=0.01, help="relative σ of multiplicative noise")
    p.add_argument("--saturation", type=float, default=None, help="clip pixels at this value (recorded)")
    p.add_argument("--masked", type=float, default=0.02, help="fraction of texels masked out")
    p.add_argument("--seed", type=int, default=0)


def _synth_capture_run(args, out):
    import data_synth

    width, _, height = args.size.lower().partition("x")
    if not (width.isdigit() and height.isdigit()):
        raise ValueError(f"--size {args.size!r}: expected WIDTHxHEIGHT, e.g. 256x256")
    path = data_synth.synthesize_capture(args.output, width=int(width), height=int(height), spec=args.spec,
                                         rig=args.rig, noise=args.noise, saturation=args.saturation,
                                         masked=args.masked, seed=args.seed)
    out.info(f"wrote the capture {path} ({width}×{height} texels; truth maps in truth.exr)")
    out.result({"manifest": str(path)})
    return 0


COMMANDS["synth-capture"] = (
    "Synthesise a spatially varying capture with known truth maps (EXR images + manifest; docs/synth.md).",
    "fitkit synth-capture -o capture --size 512x512 --rig dome:lights=8,views=8 --noise 0.01",
    _synth_capture_args, _synth_capture_run)


# --- demo ---------------------------------------------------------------------------------------------------

def _demo_args(p):
    p.add_argument("-o", "--output", default="fitkit-demo", help="output folder (created if missing)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="fewer samples (for a smoke test)")


def _demo_run(args, out):
    import data_synth

    out.info(f"synthesising a plastic campaign, fitting it, writing into {args.output}/ ...")
    res = data_synth.run_demo(args.output, seed=args.seed, quick=args.quick)
    fit = res["result"]
    paths = {k: str(res[k]) for k in ("campaign", "model", "header", "report") if res.get(k) is not None}
    out.info(f"fitted {fit.spec}: rel-RMSE {fit.rel_rmse:.4g}, max albedo {_fmt(list(map(float, fit.max_albedo)))}")
    rows = res["truth_vs_fit"]
    out.info("known truth beside the fit (each lobe's shape and albedo at normal incidence):\n" + table(
        [[r["quantity"], _fmt4(r["truth"]), _fmt4(r["fit"]), _fmt4(r["relative_error"])] for r in rows],
        ["quantity", "truth", "fit", "relative error"]))
    for kind, path in paths.items():
        out.info(f"wrote {kind}: {path}")
    out.result({"outputs": paths, "spec": str(fit.spec), "rel_rmse": float(fit.rel_rmse),
                "converged": bool(fit.converged), "truth": res["truth_params"], "truth_vs_fit": rows,
                "max_albedo": [float(a) for a in fit.max_albedo]})
    return 0


COMMANDS["demo"] = (
    "Synthesise a campaign with known truth, fit it, and write the model, a C header and the report.",
    "fitkit demo -o fitkit-demo",
    _demo_args, _demo_run)


# --- approx -------------------------------------------------------------------------------------------------

def _range(text: str, what: str):
    lo, sep, hi = text.partition(":")
    if not sep:
        raise ValueError(f"{what}: expected LO:HI, e.g. 1:1000, got {text!r}")
    return tuple(_csv_floats(f"{lo},{hi}", what))


def _approx_args(p):
    p.add_argument("--exponents", default="1:1000", help="LO:HI, log-spaced (default 1:1000)")
    p.add_argument("--count", type=int, default=64, help="rows (exponents) in the table")
    p.add_argument("--degree", default="3", help="polynomial degree, or a comma-separated list (2,3,4)")
    p.add_argument("--target", default="blinn", help=_names("target"))
    p.add_argument("--c1", action="store_true", help="C¹ continuity at the cutoff (default: C⁰)")
    p.add_argument("--formats", default="json,c,glsl,hlsl,exr", help="formats when -o is a prefix")
    p.add_argument("-o", "--output", required=True,
                   help="a file (.json/.h/.glsl/.hlsl/.exr) or a prefix: PREFIX.json, PREFIX.h, ...")


def _approx_run(args, out):
    import fitkit

    degrees = [int(d) for d in _csv_floats(args.degree, "--degree")]
    paths = fitkit.write_approximation_tables(
        args.output, exponents=_range(args.exponents, "--exponents"), count=args.count,
        degree=degrees[0] if len(degrees) == 1 else degrees, formats=tuple(args.formats.split(",")),
        target=args.target, c1=args.c1, progress=out.progress("fitting rows"))
    for p in paths:
        out.info(f"wrote {p}")
    out.result({"outputs": [str(p) for p in paths]})
    return 0


COMMANDS["approx"] = (
    "Coefficient tables of energy-exact minimax polynomial approximations of cosⁿ lobes, for engines.",
    "fitkit approx --exponents 1:1000 --count 64 --degree 3 -o blinn_deg3",
    _approx_args, _approx_run)


# --- chart --------------------------------------------------------------------------------------------------

def _chart_args(p):
    p.add_argument("kind", choices=["speed-accuracy", "error-vs-exponent", "solvers"],
                   help="speed-accuracy: cost vs error per lobe form; error-vs-exponent: where each form "
                        "breaks down; solvers: fit time vs fit error per solver")
    p.add_argument("--cost", default="callgrind", help="speed-accuracy cost axis: callgrind | sass | flops")
    p.add_argument("--points", type=int, default=16, help="error-vs-exponent: exponents from 1 to 1000 (log-spaced)")
    # one vocabulary with `approx --degree`: a degree or a comma-separated list (--degrees still accepted)
    p.add_argument("--degree", "--degrees", dest="degrees", default="2,3,4,5,6",
                   help="polynomial degree, or a comma-separated list (2,3,4) to chart")
    p.add_argument("--data", default=None, help="solvers chart: a data file to fit (default: a synthetic campaign)")
    p.add_argument("-m", "--model", dest="spec", default="lambert+blinn", help="solvers chart: model spec")
    p.add_argument("-o", "--output", required=True, help="PNG file")


def _degrees(text):
    return tuple(int(d) for d in _csv_floats(text, "--degree"))


def _chart_run(args, out):
    import fitkit

    if args.kind == "speed-accuracy":
        path = fitkit.chart_speed_accuracy(args.output, cost_key=args.cost, degrees=_degrees(args.degrees))
    elif args.kind == "error-vs-exponent":
        path = fitkit.chart_error_vs_exponent(args.output, points=args.points, degrees=_degrees(args.degrees))
    else:
        if args.data:
            samples = fitkit.read_samples(args.data)
        else:
            import data_synth

            samples = data_synth.synthesize("plastic", "hemisphere:n=2000", noise="mult:0.02", seed=0)
        path = fitkit.chart_solvers(args.output, samples, spec=args.spec)
    out.info(f"wrote {path}")
    out.result({"output": str(path)})
    return 0


COMMANDS["chart"] = (
    "Charts: speed against accuracy of lobe forms, error against exponent, fit time against error per solver.",
    "fitkit chart speed-accuracy -o speed_accuracy.png",
    _chart_args, _chart_run)


# --- bench --------------------------------------------------------------------------------------------------

BENCHMARKS = {
    "fit-batch": ("bench_fit_batch.py", "fit_batch against a scipy least_squares loop, same problems, same process"),
    "lobe-cost": ("bench_lobe_cost.py", "instructions per evaluation (callgrind), JAX throughput, GPU SASS counts"),
    "stability": ("stability.py", "the stability study: where each method fails (writes docs/stability.md)"),
    "cornell": ("cornell_heldout.py", "held-out error on the Cornell measurements against a scipy peer"),
    "approx-docs": ("make_approx_docs.py", "regenerate the approximation tables and charts in docs/"),
}


def _bench_args(p):
    p.add_argument("name", choices=sorted(BENCHMARKS), help="; ".join(f"{k}: {v[1]}" for k, v in BENCHMARKS.items()))
    p.add_argument("args", nargs="*", help="arguments passed to the benchmark script (after --)")


def _bench_run(args, out):
    import pathlib
    import runpy
    import sys

    import fitkit

    script = pathlib.Path(fitkit.__file__).resolve().parents[1] / "benchmarks" / BENCHMARKS[args.name][0]
    if not script.is_file():
        raise FileNotFoundError(f"{script}: benchmark scripts ship with the source tree; "
                                "run fitkit bench from a clone installed with 'pip install -e .'")
    out.info(f"running {script.name} {' '.join(args.args)}")
    saved = sys.argv
    sys.argv = [str(script), *args.args]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0)
    finally:
        sys.argv = saved
    return 0


COMMANDS["bench"] = (
    "Run a benchmark from benchmarks/ (each prints ratios against a baseline run in the same process).",
    "fitkit bench fit-batch -- --B 200 --N 500",
    _bench_args, _bench_run)


# --- report -------------------------------------------------------------------------------------------------

def _report_args(p):
    p.add_argument("model", help="a fitted model file (.json)")
    p.add_argument("--data", required=True, help=f"the samples to compare with ({_READ_FORMATS})")
    p.add_argument("--rgb", action="store_true", help="convert spectral data to RGB first (implied when the model "
                   "is RGB, as 'fitkit fit --rgb' writes it)")
    p.add_argument("--scene", default="studio", help=f"scene preset ({', '.join(CHOICES['scene'])}) or a scene "
                                                     "JSON file")
    p.add_argument("--title", default=None)
    p.add_argument("--size", type=int, default=128, help="sphere render size in pixels")
    p.add_argument("-o", "--output", required=True, help="output folder (created; its parent must exist)")


def _report_check(args):
    from fitkit._door.model_file import check_model_file
    from fitkit._door.paths import check_report_folder, existing_data_file

    check_model_file(args.model)
    existing_data_file(args.data)
    check_report_folder(args.output, "-o/--output")


def _report_run(args, out):
    import fitkit

    model = fitkit.load_model(args.model)
    # an RGB model compared with spectral data: the data converted as the model's were (no need to repeat --rgb)
    page = fitkit.write_report(model, fitkit.read_samples(args.data, rgb=args.rgb, like=model),
                               args.output, scene=args.scene, title=args.title, size=args.size)
    out.info(f"wrote {page}")
    out.result({"output": str(page), "numbers": str(page.with_name("report.json"))})
    return 0


COMMANDS["report"] = (
    "Write the HTML fit report: slices, residuals, albedo, θh×θd images, rendered spheres, SSIM and ΔE2000.",
    "fitkit report cayman.json --data ../shared/data/cornell/cayman.brdf --rgb -o cayman-report",
    _report_args, _report_run)


# --- select -------------------------------------------------------------------------------------------------

def _select_args(p):
    p.add_argument("data", help=f"the samples ({_READ_FORMATS})")
    p.add_argument("--rgb", action="store_true", help="convert spectral data to RGB first")
    p.add_argument("--scene", default="studio", help="scene preset or scene JSON file (docs/report.md)")
    p.add_argument("--tolerance", type=float, default=2.0, help="largest acceptable scene error (default 2 ΔE2000)")
    p.add_argument("--metric", default="delta_e_mean", help=_names("metric"))
    p.add_argument("--ladder", default=None, help="comma-separated candidate specs, cheapest first (default: docs/select.md)")
    p.add_argument("--loss", default=None,
                   help="loss of every fit, or comma-separated losses (each candidate keeps its best; default cosine,cbrt)")
    p.add_argument("--size", type=int, default=64, help="render size in pixels")
    p.add_argument("--trend", default=None,
                   help="spec of the reference's trend (default lambert+ggx:fresnel+ggx), or 'none' to interpolate alone")
    p.add_argument("--all", action="store_true",
                   help="fit every candidate (the full table); by default it stops at the first within the tolerance")
    p.add_argument("-o", "--output", default=None, help="write the chosen model here (.json)")


def _select_check(args):
    from fitkit._door.paths import check_output_file, existing_data_file
    from fitkit._door.spec_text import check_spec_text

    existing_data_file(args.data)
    for spec in [s.strip() for s in args.ladder.split(",")] if args.ladder else []:
        _option_error(check_spec_text, spec, "--ladder")
    if args.trend is not None and args.trend.lower() != "none":
        _option_error(check_spec_text, args.trend, "--trend")
    if args.output is not None:
        check_output_file(args.output)


def _select_run(args, out):
    import fitkit

    options = {"loss": [x.strip() for x in args.loss.split(",")]} if args.loss else {}
    if args.trend is not None:
        options["trend"] = None if args.trend.lower() == "none" else args.trend
    ladder = [s.strip() for s in args.ladder.split(",")] if args.ladder else None
    check_specs(ladder or [], "--ladder")
    def progress(event):
        if event["stage"] == "reference":
            out.info(f"select: reference rendered ({event['elapsed']:.1f} s)")
        else:
            mark = "within" if event["under_tolerance"] else "above"
            out.info(f"select: [{event['index']}/{event['total']}] {event['spec']}: {args.metric} "
                     f"{event['error']:.3g}, {mark} {args.tolerance:g} ({event['elapsed']:.1f} s)")

    samples = fitkit.read_samples(args.data, rgb=args.rgb)
    out.info(f"select: read {samples.n_samples} samples from {args.data}")
    sel = fitkit.select_model(samples, scene=args.scene, tolerance=args.tolerance, metric=args.metric,
                              ladder=ladder, size=args.size, output=args.output, stop_early=not args.all,
                              progress=progress, **options)
    doc = sel.to_dict()
    rows = [[("* " if c.get("chosen") else "  ") + c["spec"], c["cost"], _fmt(float(c["error"])),
             _fmt(round(float(c.get("ssim", float("nan"))), 4)), _fmt(round(float(c.get("bic", float("nan"))), 1)),
             "yes" if c.get("converged") else "no"] for c in doc["candidates"]]
    out.info(table(rows, ["spec", "cost", args.metric, "ssim", "BIC", "converged"]))
    out.info(f"chosen: {doc['chosen']}" + ("" if doc.get("met_tolerance", True) else
                                           f" (no candidate within {args.tolerance}: lowest error)"))
    if args.output:
        out.info(f"wrote {args.output}")
    out.result(doc)
    return 0


COMMANDS["select"] = (
    "Pick the cheapest model whose rendered error under a scene stays within a tolerance (and report AIC/BIC).",
    "fitkit select ../shared/data/cornell/garnet_red.brdf --rgb --scene studio --tolerance 2 -o chosen.json",
    _select_args, _select_run)


# --- cache --------------------------------------------------------------------------------------------------

# what fitkit writes to its cache folder: JAX's compiled executables (``*-cache``, ``*-atime``) at the top,
# exported programs, colorimetric matrices, callgrind counts and measured max albedos in sub-folders
_CACHE_KINDS = {"programs": ("programs", "*.jaxexport"), "colour": ("colour", "*.json"), "cost": ("cost", "*.json"),
                "physics": ("physics", "*.json")}


def _cache_args(p):
    p.add_argument("action", choices=("warm", "info", "clear"),
                   help="warm: compile the default ladder's fit programs now; info: what is stored; clear: remove it")
    p.add_argument("--ladder", default=None,
                   help="warm: comma-separated specs (default: the select ladder and its reference trend)")
    p.add_argument("--loss", default="l2,cosine,cbrt", help="warm: comma-separated losses (default l2,cosine,cbrt)")
    p.add_argument("--samples", type=int, default=718, help="warm: sample count of the data to come (default 718)")
    p.add_argument("--channels", type=int, default=3, help="warm: channels of the data to come (default 3: RGB)")


def _cache_files(folder):
    groups = {"compiled": sorted(p for pattern in ("*-cache", "*-atime") for p in folder.glob(pattern) if p.is_file())}
    for name, (sub, pattern) in _CACHE_KINDS.items():
        groups[name] = sorted(p for p in (folder / sub).glob(pattern) if p.is_file())
    return groups


def _cache_run(args, out):
    from fitkit._cachedir import default_cache_folder

    folder = default_cache_folder()
    if args.action == "info":
        groups = _cache_files(folder) if folder.is_dir() else {k: [] for k in ("compiled", *_CACHE_KINDS)}
        doc = {"folder": str(folder), "exists": folder.is_dir(), "enabled": os.environ.get("FITKIT_NO_CACHE") != "1",
               "entries": {k: len(v) for k, v in groups.items()},
               "bytes": sum(p.stat().st_size for v in groups.values() for p in v)}
        out.info(f"{folder}: " + ", ".join(f"{n} {k}" for k, n in doc["entries"].items())
                 + f"; {doc['bytes'] / 2**20:.1f} MiB" + ("" if doc["enabled"] else " (FITKIT_NO_CACHE=1: not used)"))
        out.result(doc)
        return 0
    if args.action == "clear":
        removed = 0
        if folder.is_dir():
            for files in _cache_files(folder).values():
                for p in files:
                    p.unlink(missing_ok=True)
                    removed += 1
        out.info(f"removed {removed} cache entries from {folder}")
        out.result({"folder": str(folder), "removed": removed})
        return 0
    if os.environ.get("FITKIT_NO_CACHE") == "1":
        raise ValueError("cache warm: FITKIT_NO_CACHE=1 turns the persistent cache off; unset it to warm the cache")
    configure_jax()
    from fitkit._fit._warm import warm_cache
    from fitkit._scene.reference import DEFAULT_TREND
    from fitkit._scene.select import DEFAULT_LADDER

    specs = [s.strip() for s in args.ladder.split(",")] if args.ladder else list(DEFAULT_LADDER) + [DEFAULT_TREND]
    losses = [x.strip() for x in args.loss.split(",") if x.strip()]
    for s in specs:
        check_specs([s], "--ladder")  # every spec checked before the first compile

    def progress(item):
        out.info(f"cache warm: {item['spec']} ({item['loss']}): {item['seconds']:.1f} s")

    done = warm_cache(specs, n_samples=args.samples, n_channels=args.channels, losses=losses, progress=progress)
    out.info(f"cache warm: {len(done)} programs in {folder}")
    out.result({"folder": str(folder), "programs": done})
    return 0


COMMANDS["cache"] = (
    "Fill (warm), describe (info) or empty (clear) the persistent compilation cache ($FITKIT_CACHE_DIR).",
    "fitkit cache warm --samples 718",
    _cache_args, _cache_run)


#: The checks a command runs before JAX is loaded (``fitkit._door``: standard library only): a refused file,
#: spec, name or output answers within a fraction of a second. The library runs the same checks again for its
#: own callers when the command calls it (milliseconds).
CHECKS = {"albedo": _albedo_check, "export": _export_check, "fit": _fit_check, "fit-many": _fit_many_check,
          "fit-capture": _fit_capture_check,
          "render": _render_check, "report": _report_check, "select": _select_check}
