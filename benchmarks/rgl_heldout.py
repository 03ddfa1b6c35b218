"""Held-out incidences on the RGL (EPFL) measurements: fitkit specs vs a scipy Cook–Torrance peer, against Mitsuba 3.

    python benchmarks/rgl_heldout.py                        # ../shared/data/rgl, writes nothing
    python benchmarks/rgl_heldout.py DIR --write docs/real_data.md
    python benchmarks/rgl_heldout.py --specs lambert+blinn --losses cosine --directions 500

Protocol: each ``.bsdf`` file is read with ``fitkit.io.read_rgl`` (RGB, negatives clamped):
one sample per table entry at the file's incidences below 90° (seven, θi ≈ 0°, 28°, 40°,
50°, 59°, 69°, 79°). The fit sees the entries of the 1st, 3rd, 5th and 7th incidence
(≈ 0°, 40°, 59°, 79°); the error is measured at the 2nd, 4th and 6th (≈ 28°, 50°, 69°),
never seen by the fit, at ``--directions`` outgoing directions per incidence drawn
uniformly on the hemisphere, against **Mitsuba 3's own evaluation** of the file
(``measured`` plugin, ``scalar_rgb``: eval / cos θo), directions where Mitsuba's tables are
zero-filled (unmeasured) left out. The metric is the cosine-weighted relative RMSE of
``cornell_heldout.py`` (Ngan et al. 2005, §5), sqrt(Σ cos²θi (f − y)² / Σ cos²θi y²).

The peer is ``cornell_heldout.py``'s: NumPy Lambert + Cook–Torrance (GGX, Smith height-
correlated, Schlick), ``scipy.optimize.least_squares`` (trf) on the residual (f − y)·cos θi of
the same training samples, best of three starts, no energy constraint. fitkit fits every
spec and loss with ``fitkit.fit_batch`` under ``energy="strict"``; the spec and loss are
chosen per material by leave-one-incidence-out cross-validation on the four training
incidences (each in turn at zero weight, the error pooled over the left-out ones), and the
oracle bound (chosen on the held-out directions) is labelled as such. The peer goes through the
same folds (``cornell_heldout.peer_cv``: each fold's peer fitted to the fold's training incidences), so
its cross-validation error compares with that of fitkit's choice. Every model's max albedo is the dense
``fitkit.max_albedo``.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import fitkit  # noqa: E402
import fitkit.io  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from cornell_heldout import (  # noqa: E402
    SPECS, LOSSES, compilation, cv_folds, enable_cache, fitkit_fits, fmt_alb, heldout_error, peer_as_fitkit, peer_cv,
    peer_eval, peer_fit, publish, score, table,
)

MATERIALS = ("acrylic_felt_green_rgb", "cc_ibiza_sunset_rgb", "paper_white_rgb", "satin_rosaline_rgb")
TRAIN = (0, 2, 4, 6)
TEST = (1, 3, 5)
DEFAULT_DIR = pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "rgl"


def incidence_index(samples):
    """Index of each sample's incidence among the file's distinct θi (ascending)."""
    theta = np.round(np.arccos(np.clip(np.asarray(samples.wi)[:, 2], -1, 1)), 6)
    levels = np.unique(theta)
    return np.searchsorted(levels, theta), levels


def mitsuba_reference(path, thetas, n, seed):
    """Samples at n uniform directions per incidence, valued by Mitsuba's measured plugin (eval / cos θo)."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    bsdf = mi.load_dict({"type": "measured", "filename": str(path)})
    ctx, si = mi.BSDFContext(), mi.SurfaceInteraction3f()
    rng = np.random.default_rng(seed)
    wis, wos, vals = [], [], []
    for th in thetas:
        z = rng.uniform(0.02, 1.0, n)
        phi = rng.uniform(0.0, 2 * math.pi, n)
        r = np.sqrt(1 - z * z)
        wo = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
        wi = np.array([math.sin(th), 0.0, math.cos(th)])
        si.wi = mi.Vector3f(*wi)
        v = np.array([np.array(bsdf.eval(ctx, si, mi.Vector3f(*w))) / w[2] for w in wo])
        keep = np.any(v != 0.0, axis=1)
        wis.append(np.broadcast_to(wi, (int(keep.sum()), 3)))
        wos.append(wo[keep])
        vals.append(v[keep])
    return fitkit.Samples(np.concatenate(wis), np.concatenate(wos), np.concatenate(vals), channels=("r", "g", "b"),
                          negative="keep", source=f"mitsuba:{path.name}")


def run(data_dir, specs, losses, restarts, directions):
    data_dir = pathlib.Path(data_dir)
    names = [m for m in MATERIALS if (data_dir / f"{m}.bsdf").exists()]
    if not names:
        raise SystemExit(f"rgl_heldout: no RGL .bsdf files in {data_dir}")
    splits, folds = {}, {}
    for k, m in enumerate(names):
        s = fitkit.io.read_rgl(data_dir / f"{m}.bsdf")
        idx, levels = incidence_index(s)
        train = s.subset(np.isin(idx, TRAIN))
        test = mitsuba_reference(data_dir / f"{m}.bsdf", levels[list(TEST)], directions, seed=k)
        splits[m] = (train, test)
        folds[m] = cv_folds(train, group=idx[np.isin(idx, TRAIN)], levels=TRAIN)
        print(f"{m}: {train.n_samples} training samples at θi {np.degrees(levels[list(TRAIN)]).round(1).tolist()}°, "
              f"{test.n_samples} held-out directions at {np.degrees(levels[list(TEST)]).round(1).tolist()}°",
              flush=True)
    t0 = time.perf_counter()
    peer = {}
    for m in names:
        train, test = splits[m]
        p = peer_fit(train)
        model = peer_as_fitkit(p)
        wi, wo = np.asarray(test.wi), np.asarray(test.wo)
        f_np = peer_eval(p, wi, wo)
        assert np.allclose(f_np, np.asarray(model(wi, wo)), rtol=1e-10, atol=1e-12), "peer and its twin disagree"
        peer[m] = dict(params=p, err=heldout_error(f_np, test), cv=peer_cv(train, folds[m]),
                       alb=np.asarray(fitkit.max_albedo(model).value))
        print(f"peer {m:24s} held-out {peer[m]['err']:.4f} CV {peer[m]['cv']:.4f} α={p[6]:.4g} f0={p[7]:.4g} "
              f"max albedo {fmt_alb(peer[m]['alb'])}", flush=True)
    t_peer = time.perf_counter() - t0
    t0 = time.perf_counter()
    K = 1 + len(TRAIN)
    trains = [x for m in names for x in [splits[m][0]] + [fs for fs, _ in folds[m]]]
    # one element at a time for the Smith-masked polynomial NDF (its strict phase needs several GB per element
    # at these sample counts), five otherwise
    fits = fitkit_fits(trains, specs, losses, restarts, chunk_size=lambda spec: 1 if "ndfpoly" in spec else 5)
    t_fit = time.perf_counter() - t0
    err, cv, alb, mean_by_loss, loss = score(fits, names, splits, folds, K, specs, losses)
    return dict(names=names, specs=specs, losses=losses, loss=loss, mean_by_loss=mean_by_loss, err=err, cv=cv,
                alb=alb, peer=peer, t_peer=t_peer, t_fit=t_fit, restarts=restarts,
                n_train={m: splits[m][0].n_samples for m in names}, n_test={m: splits[m][1].n_samples for m in names})


DOC_HEAD = """# Real measurements: RGL (EPFL) files, held-out incidences, against Mitsuba 3

Produced by `python benchmarks/rgl_heldout.py --write docs/real_data.md` (the data are read from
`../shared/data/rgl`, never copied into the repository; protocol and peer in the script's docstring). In short:
each file is read by `fitkit.io.read_rgl` (one sample per table entry, checked against Mitsuba 3's `measured`
plugin in `tests/test_io_databases.py`); the fit sees the entries at the 1st, 3rd, 5th and 7th incidence
(≈ 0°, 40°, 59°, 79°); the error is the cosine-weighted relative RMSE sqrt(Σ cos²θi (f − y)² / Σ cos²θi y²)
at DIRECTIONS uniformly random outgoing directions per held-out incidence (≈ 28°, 50°, 69°), the reference
y being **Mitsuba 3's evaluation** of the file there (directions where its tables are zero-filled left out).
The peer is a NumPy Lambert + Cook–Torrance (GGX, Smith, Schlick) fitted by `scipy.optimize.least_squares`
on the same training samples and metric, with no energy constraint; fitkit fits under `energy="strict"` and
chooses spec and loss per material by leave-one-incidence-out cross-validation on the four training incidences.

"""

DOC_TAIL = """
## Reading the table

- Unlike the Cornell files (a few hundred samples on four incidences), the RGL tables hold ~900 entries per
  incidence, concentrated by the VNDF warp where the reflectance is: training and held-out incidences
  interleave, so the held-out error measures interpolation across incidence, not extrapolation.
- The metric is measured at uniform directions, not at the table entries: it weighs the whole hemisphere,
  where the table entries weigh the highlight; both see the same reference (Mitsuba interpolates the tables).
- The *oracle bound* row picks spec and loss on the held-out directions themselves: what the best choice
  could reach, not a result a user gets.
- The peer's own model goes through the same cross-validation (each fold's peer fitted by the same script to
  the fold's training incidences); the line under the table counts the materials where fitkit's choice has
  the lower cross-validation error, which is what a user choosing on the training incidences, with the peer
  as one more candidate, would compare.
- Where the peer's error is below fitkit's choice, read the energy table: the peer is unconstrained and can
  buy error with a max albedo above 1 (a model that reflects more light than it receives); fitkit's models
  all stay within the budget. docs/real_data_energy.md (`benchmarks/rgl_energy_gap.py`) fits the peer's own
  model and objective with fitkit with and without the energy constraint on the same split: unconstrained,
  fitkit lands on the peer's optimum on every file; where that optimum is above the budget the constrained
  fit is the best model of the form within it, and its held-out error is what conserving energy costs there.
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data_dir", nargs="?", default=str(DEFAULT_DIR))
    ap.add_argument("--specs", nargs="+", default=list(SPECS))
    ap.add_argument("--losses", nargs="+", default=list(LOSSES))
    ap.add_argument("--restarts", type=int, default=0)
    ap.add_argument("--directions", type=int, default=2000, help="random held-out directions per incidence")
    ap.add_argument("--write", default=None, help="write the markdown document here (atomically)")
    args = ap.parse_args(argv)
    cached = enable_cache()
    t = time.perf_counter()
    r = run(args.data_dir, args.specs, args.losses, args.restarts, args.directions)
    text = table(r).replace("held-out angles", "held-out directions").replace("training angles",
                                                                              "training incidences")
    wall = time.perf_counter() - t
    tail = ("\n\nTraining samples / held-out directions per material: "
            + ", ".join(f"{m} {r['n_train'][m]}/{r['n_test'][m]}" for m in r["names"])
            + f". Wall time: peer {r['t_peer']:.1f} s, fitkit fit_batch {r['t_fit']:.1f} s ({len(r['specs'])} specs × "
            f"{len(r['losses'])} losses × {len(r['names'])} materials × (1 + 4 CV folds), {compilation(cached)}), "
            f"total {wall:.0f} s on a shared 2-core CPU.\n")
    publish(text + tail, args.write, DOC_HEAD.replace("DIRECTIONS", str(args.directions)), DOC_TAIL)
    return r


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
