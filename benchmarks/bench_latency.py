"""Latency of the commands a user runs, against the scipy script they would write instead.

    python benchmarks/bench_latency.py                      # garnet_red, every command, cold and warm
    python benchmarks/bench_latency.py --only fit,help --write docs/latency.md

Each command runs as a subprocess, as a user runs it: ``cold`` with an empty compilation cache
(a fresh ``FITKIT_CACHE_DIR``), ``warm`` after one earlier run of the same command with the same
cache. ``benchmarks/latency_scipy_fit.py`` (read the Cornell file, colour-science's spectral →
sRGB conversion, a Lambert + Cook–Torrance ``scipy.optimize.least_squares`` fit) runs in the same
session, interleaved with the commands (its median is the baseline of every ratio). The breakdown
comes from JAX's own compile events (``jax.monitoring``), written by the CLI when
``FITKIT_TIMINGS`` is set (cli/main.py): JAX import, tracing, lowering, XLA compilation and
compilation-cache reads; "other" is the rest of the process (Python start-up, fitkit's imports,
reading, the computation itself, writing).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "cornell"
LADDER = ("lambert", "lambert+schlick", "lambert+poly2", "lambert+poly3", "lambert+poly4", "lambert+poly4:fresnel",
          "lambert+poly4+poly2", "lambert+ggx:fresnel", "lambert+ggx:fresnel+poly2")


def _run(cmd, env, cwd):
    timings = pathlib.Path(cwd) / "timings.json"
    timings.unlink(missing_ok=True)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env={**env, "FITKIT_TIMINGS": str(timings)}, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 2):
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.strip()[-600:]}")
    parts = json.loads(timings.read_text()) if timings.exists() else {}
    return wall, parts, proc


def commands(data, work, only):
    model = str(work / "model.json")
    fitkit = [shutil.which("fitkit") or "fitkit"]
    out = {"help": fitkit + ["--help"]}
    for spec in LADDER:
        out[f"fit {spec}"] = fitkit + ["fit", data, "--rgb", "-m", spec, "--loss", "cosine", "-o", str(work / "f.json")]
    out["albedo"] = fitkit + ["albedo", model]
    out["export c"] = fitkit + ["export", model, "-o", str(work / "m.h")]
    out["export exr"] = fitkit + ["export", model, "-o", str(work / "m.exr")]
    out["report"] = fitkit + ["report", model, "--data", data, "--rgb", "-o", str(work / "report")]
    out["demo"] = fitkit + ["demo", "-o", str(work / "demo")]
    out["select"] = fitkit + ["select", data, "--rgb", "--scene", "studio", "--tolerance", "2"]
    if only:
        keep = [k for k in out if any(k == o or k.startswith(o + " ") for o in only)]
        out = {k: out[k] for k in keep}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA / "garnet_red.brdf"))
    ap.add_argument("--only", default="", help="comma-separated command names or prefixes (help, fit, select, ...)")
    ap.add_argument("--write", default=None, help="write the table as markdown to this file")
    args = ap.parse_args(argv)
    only = [o.strip() for o in args.only.split(",") if o.strip()]
    work = pathlib.Path(tempfile.mkdtemp(prefix="fitkit-latency-"))
    env = {k: v for k, v in os.environ.items() if k not in ("FITKIT_NO_CACHE", "FITKIT_CACHE_DIR")}
    env["PYTHONUNBUFFERED"] = "1"
    scipy_cmd = [sys.executable, str(ROOT / "benchmarks" / "latency_scipy_fit.py"), args.data]
    scipy_walls = []
    rows = []
    try:
        # the model file the albedo/export/report commands read
        seed_env = {**env, "FITKIT_CACHE_DIR": str(work / "seed-cache")}
        _run([shutil.which("fitkit") or "fitkit", "fit", args.data, "--rgb", "-m", "lambert+ggx:fresnel",
              "--loss", "cosine", "-o", str(work / "model.json")], seed_env, work)
        for name, cmd in commands(args.data, work, only).items():
            scipy_walls.append(_run(scipy_cmd, env, work)[0])
            cache = work / f"cache-{len(rows)}"
            e = {**env, "FITKIT_CACHE_DIR": str(cache)}
            cold, cold_parts, _ = _run(cmd, e, work)
            warm, warm_parts, proc = _run(cmd, e, work)
            scipy_walls.append(_run(scipy_cmd, env, work)[0])
            rows.append((name, cold, cold_parts, warm, warm_parts))
            print(f"{name}: cold {cold:.2f} s, warm {warm:.2f} s", flush=True)
            shutil.rmtree(cache, ignore_errors=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    base = statistics.median(scipy_walls)
    lines = [f"scipy script (`benchmarks/latency_scipy_fit.py`): median {base:.2f} s over {len(scipy_walls)} runs "
             f"(min {min(scipy_walls):.2f}, max {max(scipy_walls):.2f})", "",
             "| command | cold s | cold × scipy | warm s | warm × scipy | warm: jax import / trace / lower / compile / "
             "cache read / other (s) |",
             "| --- | ---: | ---: | ---: | ---: | --- |"]
    for name, cold, _, warm, wp in rows:
        parts = [wp.get(k, 0.0) for k in ("jax_import", "trace", "lower", "compile", "cache_read")]
        other = warm - sum(parts)
        lines.append(f"| `fitkit {name}` | {cold:.2f} | {cold / base:.1f} | {warm:.2f} | {warm / base:.1f} | "
                     + " / ".join(f"{p:.2f}" for p in parts + [other]) + " |")
    text = "\n".join(lines)
    print(text)
    if args.write:
        pathlib.Path(args.write).write_text(text + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
