"""What the energy constraint costs on the RGL files: the peer's own model and objective, fitted by fitkit with and without it.

    python benchmarks/rgl_energy_gap.py                       # ../shared/data/rgl, writes nothing
    python benchmarks/rgl_energy_gap.py --write docs/real_data_energy.md
    python benchmarks/rgl_energy_gap.py DIR --specs lambert+ggx:fresnel --directions 500

The split, the held-out reference (Mitsuba 3's evaluation at random directions of the held-out incidences), the
metric and the scipy peer are ``rgl_heldout.py``'s. For each file and spec, fitkit fits the training samples with
the peer's objective (``loss="cosine"``: the residual (f − y)·cos θi) twice: ``energy="none"`` and the default
``energy="strict"``. ``lambert+ggx:fresnel`` is the peer's model (Lambert + GGX, Smith height-correlated,
Schlick), so its unconstrained fit should land on the peer's optimum; the strict one is the best model of that
form whose max albedo is ≤ 1 per channel. Where the peer's max albedo is above 1, the difference between the two
fitkit rows is what conserving energy costs on that file's held-out error. Prints one row per file, spec and
energy mode: held-out error, dense max albedo per channel, result (and whether the constraint is active).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import fitkit  # noqa: E402
import fitkit.io  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from cornell_heldout import fmt_alb, heldout_error, peer_as_fitkit, peer_eval, peer_fit, publish  # noqa: E402
from rgl_heldout import DEFAULT_DIR, MATERIALS, TEST, TRAIN, incidence_index, mitsuba_reference  # noqa: E402

SPECS = ("lambert+ggx:fresnel", "lambert+ggx:fresnel+ggx", "lambert+blinn:fresnel")


def run(data_dir, specs, directions):
    data_dir = pathlib.Path(data_dir)
    names = [m for m in MATERIALS if (data_dir / f"{m}.bsdf").exists()]
    if not names:
        raise SystemExit(f"rgl_energy_gap: no RGL .bsdf files in {data_dir}")
    rows = []
    print(f"{'material':24s} {'model':34s} {'energy':7s} {'held-out':>8s}  max albedo (r/g/b)   result")
    for k, m in enumerate(MATERIALS):
        if m not in names:
            continue
        s = fitkit.io.read_rgl(data_dir / f"{m}.bsdf")
        idx, levels = incidence_index(s)
        train = s.subset(np.isin(idx, TRAIN))
        # the same held-out directions as rgl_heldout.py (its seed is the material's index among those present)
        test = mitsuba_reference(data_dir / f"{m}.bsdf", levels[list(TEST)], directions, seed=names.index(m))
        wi, wo = np.asarray(test.wi), np.asarray(test.wo)
        p = peer_fit(train)
        alb = np.asarray(fitkit.max_albedo(peer_as_fitkit(p)).value)
        rows.append((m, "peer scipy Lambert + Cook–Torrance", "none", heldout_error(peer_eval(p, wi, wo), test), alb, "-"))
        for spec in specs:
            for energy in ("none", "strict"):
                r = fitkit.fit(spec, train, loss="cosine", energy=energy, throw=False)
                err = heldout_error(np.asarray(r.model(wi, wo)), test)
                code = r.result_name + (", constraint active" if r.constraint_active else "")
                rows.append((m, f"fitkit {spec}", energy, err, np.asarray(fitkit.max_albedo(r.model).value), code))
        for row in rows[-(1 + 2 * len(specs)):]:
            print(f"{row[0]:24s} {row[1]:34s} {row[2]:7s} {row[3]:8.4f}  {fmt_alb(row[4]):19s}  {row[5]}", flush=True)
    return rows


DOC_HEAD = """# Real measurements: what the energy constraint costs on the RGL files

Produced by `python benchmarks/rgl_energy_gap.py --write docs/real_data_energy.md`: the split, the held-out
reference (Mitsuba 3's evaluation at DIRECTIONS random outgoing directions per held-out incidence), the metric
and the scipy peer of docs/real_data.md. fitkit fits each spec with the peer's objective (`loss="cosine"`, the
residual (f − y)·cos θi) twice: without the energy constraint (`energy="none"`) and with it (`energy="strict"`,
the default). `lambert+ggx:fresnel` is the peer's own model (Lambert + GGX, Smith height-correlated, Schlick).

"""

DOC_TAIL = """
## Reading the table

- `lambert+ggx:fresnel` without the constraint lands on the peer's optimum on every file (the same held-out
  error and max albedo): the two fitters solve the same problem.
- Where that optimum breaks energy (a max albedo above 1), the strict fit is the best model of the form whose
  max albedo is ≤ 1 per channel, and the result says the constraint is active. Its held-out error can be higher
  than the peer's (the budget costs accuracy at the held-out incidences too) or lower (the energy the
  unconstrained optimum adds above the budget does not match the held-out incidences either).
- A model that conserves energy cannot reach a held-out error that only a model above the budget reaches: where
  the strict rows of every spec are above the peer's, the peer's figure is out of reach for any fit that
  conserves energy with these forms.
"""


def table(rows):
    out = ["| material | model | energy | held-out error | max albedo (r/g/b) | result |", "|---|---|---|---|---|---|"]
    for m, model, energy, err, alb, code in rows:
        over = " (above 1)" if np.max(alb) > 1.0 + 1e-6 else ""
        out.append(f"| {m} | {model} | `{energy}` | {err:.4f} | {fmt_alb(alb)}{over} | {code} |")
    return "\n".join(out) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data_dir", nargs="?", default=str(DEFAULT_DIR))
    ap.add_argument("--specs", nargs="+", default=list(SPECS))
    ap.add_argument("--directions", type=int, default=2000, help="random held-out directions per incidence")
    ap.add_argument("--write", default=None, help="write the markdown document here (atomically)")
    args = ap.parse_args(argv)
    fitkit.enable_compilation_cache()
    rows = run(args.data_dir, args.specs, args.directions)
    publish(table(rows), args.write, DOC_HEAD.replace("DIRECTIONS", str(args.directions)), DOC_TAIL)
    return rows


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
