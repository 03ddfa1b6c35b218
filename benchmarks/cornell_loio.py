"""Leave-one-incidence-out on the five Cornell files: does any fit of the default ladder blow up?

    python benchmarks/cornell_loio.py                      # losses l2, cosine, cbrt
    python benchmarks/cornell_loio.py --loss cosine --write /tmp/loio.md

Every file has eight incidences. For each file and each incidence, that incidence's samples get
zero weight and every spec of ``fitkit.DEFAULT_LADDER`` is fitted to the other seven (one
``fitkit.fit_batch`` per spec and loss: 5 files × 8 folds, the default strict energy); the fitted
model is then evaluated at the held-out directions. Reported per spec and loss: the largest
prediction over the largest measured value of its channel (the file's), where it happened, and the
result codes. tests/test_select_cornell.py checks the most grazing fold of every file (cosine loss)
against the 10× line in the suite.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import fitkit  # noqa: E402
import fitkit.io  # noqa: E402
from fitkit._fit._result import result_name  # noqa: E402

CORNELL = pathlib.Path(__file__).resolve().parents[2] / "shared" / "data" / "cornell"


def folds():
    """[(file, fold index, θi of the fold in degrees, held-out mask, training Samples, per-channel max)]."""
    out = []
    for path in sorted(CORNELL.glob("*.brdf")):
        s = fitkit.io.read(path, rgb=True)
        wi, wo, v = np.asarray(s.wi), np.asarray(s.wo), np.asarray(s.values)
        incidences, fold = np.unique(wi.round(6), axis=0, return_inverse=True)
        fold = fold.ravel()
        top = v.max(axis=0)
        for k in range(len(incidences)):
            held = fold == k
            train = fitkit.Samples(wi, wo, v, np.asarray(s.weights) * ~held, channels=s.channels, negative="keep")
            theta = float(np.degrees(np.arccos(incidences[k, 2])))
            out.append((path.stem, k, theta, held, train, top))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loss", nargs="+", default=["l2", "cosine", "cbrt"])
    ap.add_argument("--specs", default=",".join(fitkit.DEFAULT_LADDER))
    ap.add_argument("--write", default=None)
    args = ap.parse_args(argv)
    if not (CORNELL / "cayman.brdf").is_file():
        sys.exit(f"Cornell data not found at {CORNELL}")
    fitkit.enable_compilation_cache()
    cases = folds()
    batch = [c[4] for c in cases]
    out = [f"Command: `python benchmarks/cornell_loio.py {' '.join(sys.argv[1:])}`\n",
           f"{len(cases)} folds (5 files × 8 incidences); per spec and loss the worst held-out prediction over the "
           "file's largest measured value of that channel.\n",
           "| loss | spec | worst prediction / max measured | where (file, θi) | result codes | seconds |",
           "| --- | --- | ---: | --- | --- | ---: |"]
    overall = 0.0
    for loss in args.loss:
        for spec in args.specs.split(","):
            t = time.perf_counter()
            r = fitkit.fit_batch(spec, batch, loss=loss, chunk_size=len(batch))
            worst, where = 0.0, None
            for b, (name, k, theta, held, train, top) in enumerate(cases):
                wi, wo = np.asarray(train.wi)[held], np.asarray(train.wo)[held]
                f = np.asarray(r.model(b)(jnp.asarray(wi), jnp.asarray(wo)))
                ratio = float(np.max(f / top)) if np.all(np.isfinite(f)) else float("inf")
                if ratio > worst:
                    worst, where = ratio, f"{name}, {theta:.0f}°"
            codes = ", ".join(f"{result_name(c)} {n}" for c, n in zip(*np.unique(r.result, return_counts=True)))
            overall = max(overall, worst)
            out.append(f"| {loss} | `{spec}` | {worst:.3g} | {where} | {codes} | {time.perf_counter() - t:.1f} |")
            print(out[-1], flush=True)
    out.append(f"\nWorst over every loss, spec and fold: {overall:.3g}× the largest measured value.")
    text = "\n".join(out)
    print(text)
    if args.write:
        pathlib.Path(args.write).write_text(text + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
