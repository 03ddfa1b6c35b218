"""Regenerate the approximation tables (degrees 2–6) and charts of docs/approximation.md.

    python benchmarks/make_approx_docs.py        # ~5 min on 2 cores

Writes docs/tables/blinn_deg{2..6}.{json,h,glsl,hlsl,exr}, docs/tables/approx_summary.json,
docs/figures/speed_accuracy.png, docs/figures/speed_accuracy_sass.png and
docs/figures/error_vs_exponent.png. Costs come from docs/tables/lobe_cost.json
(``python benchmarks/bench_lobe_cost.py``; run it first when the C forms change).
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

import jax
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
jax.config.update("jax_enable_x64", True)

import fitkit  # noqa: E402
from fitkit._approx._charts import form_error  # noqa: E402
from fitkit._atomic import write_text  # noqa: E402

DEGREES = (2, 3, 4, 5, 6)
EXPONENTS = np.geomspace(1.0, 1000.0, 64)
CHART_N = (10.0, 100.0, 1000.0)


def main():
    tables_dir, fig_dir = ROOT / "docs" / "tables", ROOT / "docs" / "figures"
    tables_dir.mkdir(parents=True, exist_ok=True)
    fig_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    tables, summary = {}, {"command": "python benchmarks/make_approx_docs.py", "degrees": {}}
    for k in DEGREES:
        tab = fitkit.approximation_table(EXPONENTS, k)
        tables[k] = tab
        for ext in ("json", "h", "glsl", "hlsl", "exr"):
            tab.write(tables_dir / f"blinn_deg{k}.{ext}")
        at = {str(n): float(tab.max_error[np.argmin(abs(tab.exponents - n))]) for n in (1.0, 10.0, 100.0, 1000.0)}
        summary["degrees"][str(k)] = {
            "max_row_error": float(tab.max_error.max()), "max_row_energy_error": float(tab.energy_error.max()),
            "interpolation": tab.metadata["interpolation"], "row_error_near": at,
            "cutoff_at_1000": float(tab.cutoffs[-1]), "L_at_1000": float(-1000.0 * np.log(tab.cutoffs[-1])),
        }
        print(f"degree {k}: max row error {tab.max_error.max():.4%}, "
              f"interp {tab.metadata['interpolation']['max_error']:.4%}  ({time.time() - t0:.0f}s)", flush=True)
    free = {str(k): fitkit.approximate(("blinn", 1000.0), k, match_energy=False).metrics.max_error for k in DEGREES}
    summary["unconstrained_energy_at_1000"] = free
    forms = ["blinn_powf", "schlick", "lyon", "seed_quadratic", "seed_cubic"] + [f"poly{k}" for k in DEGREES]
    errors = {(f, n): form_error(f, n, tables) for f in forms for n in CHART_N}
    summary["chart_errors"] = {f"{f}@{n:g}": e for (f, n), e in errors.items()}
    idx = sorted(set(range(0, 64, 4)) | {63})
    ex = EXPONENTS[idx]
    errs2 = {}
    for f in ["schlick", "lyon", "seed_quadratic", "seed_cubic", "seed_cubic_lstsq"] + [f"poly{k}" for k in DEGREES]:
        for n in ex:
            errs2[(f, float(n))] = form_error(f, float(n), tables)
    summary["error_vs_exponent"] = {f: {f"{n:.4g}": errs2[(f, float(n))] for n in ex}
                                    for f in {f for f, _ in errs2}}
    fitkit.chart_speed_accuracy(fig_dir / "speed_accuracy.png", exponents=CHART_N, errors=errors)
    fitkit.chart_speed_accuracy(fig_dir / "speed_accuracy_sass.png", exponents=CHART_N, errors=errors,
                                cost_key="sass")
    fitkit.chart_error_vs_exponent(fig_dir / "error_vs_exponent.png", exponents=ex, tables=tables, errors=errs2)
    write_text(tables_dir / "approx_summary.json", json.dumps(summary, indent=1, default=float) + "\n")
    print(f"done in {time.time() - t0:.0f}s")


if __name__ == "__main__":
    main()
