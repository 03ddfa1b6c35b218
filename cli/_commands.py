"""Subcommands. Each: (summary, example, add_arguments(parser), run(args, out) -> exit code).

No maths here: every run() parses its arguments, calls one library function and prints.
"""

from __future__ import annotations

import math


def configure_jax() -> None:
    """The CLI chooses float64 for its users (the library itself never flips it)."""
    import jax

    jax.config.update("jax_enable_x64", True)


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


def _albedo_run(args, out):
    import fitkit

    brdf = fitkit.load_brdf(args.brdf)
    report = fitkit.albedo_report(brdf, _csv_floats(args.theta, "--theta"))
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
    p.add_argument("--format", choices=["c", "glsl", "hlsl", "json", "exr"], default=None,
                   help="output format (default: from the output file's extension)")
    p.add_argument("--name", default="fitkit_brdf", help="prefix of the generated symbols (a C identifier)")
    p.add_argument("-o", "--output", required=True, help="output file (.h, .glsl, .hlsl, .json, .exr)")


def _export_run(args, out):
    import fitkit
    import fitkit.export

    model = fitkit.load_brdf(args.model)
    path = fitkit.export.write(model, args.output, args.format, name=args.name)
    out.info(f"wrote {path}")
    out.result({"output": str(path), "format": args.format or path.suffix.lstrip("."), "name": args.name})
    return 0


COMMANDS["export"] = (
    "Export a fitted model as a C header, GLSL/HLSL snippet, EXR coefficient table or JSON model file.",
    "fitkit export model.json --format c --name paint -o paint.h",
    _export_args, _export_run)
