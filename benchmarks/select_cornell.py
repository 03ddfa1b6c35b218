"""Model selection on the five Cornell materials: the table in docs/select.md.

    python benchmarks/select_cornell.py [--all] [--scene studio] [--tolerance 2.0] [--size 48] [--data DIR]
        [--reference halfdiff|idw|idw_log|halfdiff_log] [--loss cosine] [--trend SPEC|none] [--materials NAME ...]

Prints, per material, every candidate of the default ladder (cost, ΔE2000 mean/p95, SSIM,
AIC, BIC, rel-RMSE, converged) and a summary table of what :func:`fitkit.select_model`
picks, with the AIC and BIC choices beside it.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import fitkit  # noqa: E402
import fitkit.io  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parents[1] / "shared" / "data" / "cornell"
NAMES = ("acryl_blue", "cayman", "garnet_red", "krylon_blue", "mystique")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=pathlib.Path, default=DEFAULT_DATA)
    ap.add_argument("--scene", default="studio")
    ap.add_argument("--tolerance", type=float, default=fitkit.DEFAULT_TOLERANCE)
    ap.add_argument("--size", type=int, default=48)
    ap.add_argument("--reference", default=None, choices=sorted(fitkit.TABULATION_METHODS),
                    help="tabulation method of the reference (default fitkit.DEFAULT_TABULATION)")
    ap.add_argument("--json", type=pathlib.Path, default=None, help="also write all selections to this file")
    ap.add_argument("--loss", default=None,
                    help="loss of every fit, or comma-separated losses (default fitkit.DEFAULT_SELECT_LOSSES)")
    ap.add_argument("--trend", default=fitkit.DEFAULT_TREND,
                    help="trend spec of the reference, or 'none' (default fitkit.DEFAULT_TREND)")
    ap.add_argument("--materials", nargs="+", default=list(NAMES), choices=NAMES)
    ap.add_argument("--all", action="store_true", help="fit every candidate (select_model(stop_early=False))")
    args = ap.parse_args(argv)
    fitkit.enable_compilation_cache()
    if args.reference is not None:  # select_model tabulates with the module default
        from fitkit._scene import tabulate

        tabulate.DEFAULT_TABULATION = args.reference
    rows, out = [], {}
    for name in args.materials:
        t0 = time.perf_counter()
        samples = fitkit.io.read_cornell(args.data / f"{name}.brdf", rgb=True)
        options = {"loss": args.loss.split(",")} if args.loss else {}
        trend = None if args.trend.lower() == "none" else args.trend
        sel = fitkit.select_model(samples, scene=args.scene, tolerance=args.tolerance, size=args.size, trend=trend,
                                  stop_early=not args.all, **options)
        check = ", ".join(f"{k} {v:.3f}" for k, v in sel.reference_check.items())
        print(f"## {name} ({time.perf_counter() - t0:.0f} s, cost from {sel.cost_source}; reference trend "
              f"{sel.trend}; held-out check: {check or '-'})\n\n{sel.table()}\n", flush=True)
        c = next(c for c in sel.candidates if c["chosen"])
        trend_txt = f"{sel.trend} ({sel.trend_loss})" if sel.trend and sel.trend_loss else (sel.trend or "none")
        rows.append(f"| {name} | {sel.chosen} | {c['loss']} | {c['cost']} | {c['delta_e_mean']:.2f} | "
                    f"{c['delta_e_p95']:.2f} | {c['ssim']:.3f} | {'yes' if sel.met_tolerance else 'no'} | {trend_txt} | "
                    f"{sel.aic_choice} | {sel.bic_choice} |")
        out[name] = sel.to_dict()
    losses = args.loss or ",".join(fitkit.DEFAULT_SELECT_LOSSES)
    print(f"reference {args.reference or fitkit.DEFAULT_TABULATION}, trend {args.trend}, losses {losses}, "
          f"scene {args.scene}, tolerance ΔE2000 mean ≤ {args.tolerance}, size {args.size}\n")
    print("| material | chosen | loss | cost | ΔE mean | ΔE p95 | SSIM | met | reference trend (loss) | AIC choice "
          "| BIC choice |")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: | --- | --- | --- | --- |")
    print("\n".join(rows))
    if args.json is not None:
        from fitkit._atomic import write_text

        write_text(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
