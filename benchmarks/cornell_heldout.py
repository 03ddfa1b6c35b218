"""Held-out incidence angles on the five Cornell measurements: fitkit specs vs a scipy Cook–Torrance peer.

    python benchmarks/cornell_heldout.py                       # ../shared/data/cornell, writes nothing
    python benchmarks/cornell_heldout.py DIR --write docs/cornell_heldout.md
    python benchmarks/cornell_heldout.py --specs lambert+blinn --losses cosine
    FITKIT_CACHE_DIR=$(mktemp -d) python benchmarks/cornell_heldout.py   # compilation from an empty cache

Protocol (issue 3): each file is read with ``fitkit.io.read_cornell(path, rgb=True)``
(linear sRGB, D65, negatives clamped); the fit uses the samples at θi ∈ {10°, 30°, 50°,
70°} and the error is measured on θi ∈ {20°, 40°, 60°, 80°}, never seen by the fit, as
the cosine-weighted relative RMSE of Ngan et al. (2005, §5)

    e = sqrt(Σ cos²θi (f − y)² / Σ cos²θi y²)      (all samples and channels).

The peer is the hand-written script a practitioner would use: NumPy Lambert +
Cook–Torrance (GGX D, Smith height-correlated G, Schlick F; Cook & Torrance 1982,
Walter et al. 2007, Heitz 2014, Schlick 1994) with per-channel kd, ks, and shared α, f0,
fitted by ``scipy.optimize.least_squares`` (trust-region reflective, box bounds kd, ks ≥ 0,
α ∈ [1e-3, 1], f0 ∈ [0, 1]) on the residual (f − y)·cos θi, i.e. directly on the metric,
from three starts (α = 0.03, 0.1, 0.3; the lowest training cost wins). It knows nothing
about energy; its max albedo per channel is measured afterwards with fitkit's dense
quadrature on the equivalent fitkit model (the script checks that both evaluate the same
BRDF to 1e-10).

fitkit fits every spec on the five materials at once with ``fitkit.fit_batch`` (one
compilation per spec and loss) under ``energy="strict"``, for each loss of ``--losses``.
Every choice is made on the training angles alone, by leave-one-incidence-out
cross-validation: each training incidence in turn gets zero weight, the other three are
fitted (the same batch and program: 5 materials × (1 + 4 folds)), and the CV error is the
same metric pooled over the four left-out incidences. The loss of the per-spec table is
the one with the lowest mean CV error; the "cross-validated choice" rows pick, per
material, the spec and loss of lowest CV error within a pool (every spec; the polynomial
specs; the GGX specs) and report that model's held-out error. The *oracle bound* picks on
the held-out angles themselves and is labelled so. The peer goes through the same folds (``peer_cv``: its
pooled CV error), so the table shows whether the same choice with the peer as one more candidate would have
kept fitkit's model. Every fitted model's max albedo is re-measured with the dense ``fitkit.max_albedo``.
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
import scipy.optimize  # noqa: E402

import fitkit  # noqa: E402
import fitkit.io  # noqa: E402
from fitkit._atomic import write_text  # noqa: E402
from fitkit._fit._result import result_name  # noqa: E402

MATERIALS = ("acryl_blue", "cayman", "garnet_red", "krylon_blue", "mystique")
TRAIN_DEG = (10, 30, 50, 70)
TEST_DEG = (20, 40, 60, 80)
SPECS = ("lambert+blinn", "lambert+poly4", "lambert+blinn:fresnel", "lambert+ndfpoly4:fresnel",
         "lambert+ggx:fresnel", "lambert+ggx:fresnel+ggx")
LOSSES = ("cosine", "log")
#: the pools of the cross-validated choice rows (issue 14: the best polynomial spec against the best GGX spec)
POOLS = (("all specs", None), ("the polynomial specs", ("poly", "ndfpoly")), ("the GGX specs", ("ggx",)))
DEFAULT_DIR = pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "cornell"


def split(samples):
    """(train, test) Samples by incidence angle (degrees rounded to the nearest integer)."""
    deg = np.round(np.degrees(np.arccos(np.clip(np.asarray(samples.wi)[:, 2], -1, 1))))
    return samples.subset(np.isin(deg, TRAIN_DEG)), samples.subset(np.isin(deg, TEST_DEG))


def cv_folds(train, group=None, levels=TRAIN_DEG):
    """[(fold's training Samples with one group at zero weight, left-out mask)] per level of ``group``.

    ``group`` (N,): each training sample's group, default its incidence in degrees rounded to an integer.
    """
    if group is None:
        group = np.round(np.degrees(np.arccos(np.clip(np.asarray(train.wi)[:, 2], -1, 1))))
    out = []
    for d in levels:
        held = group == d
        w = np.asarray(train.weights) * ~held
        out.append((fitkit.Samples(train.wi, train.wo, train.values, w, channels=train.channels, negative="keep"),
                    held))
    return out


def in_pool(spec, families):
    if families is None:
        return True
    lobes = [t.split(":")[0] for t in spec.split("+")[1:]]
    return bool(lobes) and all(any(lobe.rstrip("0123456789") == f for f in families) for lobe in lobes)


def heldout_error(f, samples):
    """Cosine-weighted relative RMSE of predictions f (N, C) on samples."""
    y = np.asarray(samples.values)
    c2 = np.asarray(samples.wi)[:, 2:3] ** 2
    return float(np.sqrt(np.sum(c2 * (f - y) ** 2) / np.sum(c2 * y**2)))


# -- the peer: NumPy Lambert + Cook–Torrance (GGX, Smith, Schlick) ---------------------------------
def peer_eval(p, wi, wo):
    kd, ks, alpha, f0 = p[0:3], p[3:6], p[6], p[7]
    h = wi + wo
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    ci, co, u = wi[:, 2], wo[:, 2], h[:, 2]
    a2 = alpha * alpha
    D = a2 / (math.pi * (u * u * (a2 - 1.0) + 1.0) ** 2)

    def lam(c):
        t2 = (1.0 - c * c) / (c * c)
        return 0.5 * (-1.0 + np.sqrt(1.0 + a2 * t2))

    G = 1.0 / (1.0 + lam(ci) + lam(co))
    F = f0 + (1.0 - f0) * (1.0 - np.clip(np.sum(wi * h, axis=-1), 0.0, 1.0)) ** 5
    spec = D * G * F / (4.0 * ci * co)
    return kd[None] / math.pi + ks[None] * spec[:, None]


def peer_fit(train):
    wi, wo, y = (np.asarray(a) for a in (train.wi, train.wo, train.values))
    cw = wi[:, 2:3]

    def res(p):
        return ((peer_eval(p, wi, wo) - y) * cw).ravel()

    lo = np.r_[[0.0] * 6, 1e-3, 0.0]
    hi = np.r_[[np.inf] * 6, 1.0, 1.0]
    kd0 = np.maximum(math.pi * np.percentile(y, 10, axis=0), 1e-4)
    best = None
    for a0 in (0.03, 0.1, 0.3):
        p0 = np.r_[kd0, [0.5] * 3, a0, 0.05]
        r = scipy.optimize.least_squares(res, p0, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=2000)
        if best is None or r.cost < best.cost:
            best = r
    return best.x


def peer_cv(train, folds):
    """The peer's pooled cross-validation error on ``folds`` (:func:`cv_folds`): the same protocol as fitkit's.

    Each fold's peer is fitted to the training samples outside the left-out group (the peer has no weights).
    """
    num = den = 0.0
    for _, held in folds:
        p = peer_fit(train.subset(~held))
        wi, wo, y = (np.asarray(a)[held] for a in (train.wi, train.wo, train.values))
        c2 = wi[:, 2:3] ** 2
        num += float(np.sum(c2 * (peer_eval(p, wi, wo) - y) ** 2))
        den += float(np.sum(c2 * y**2))
    return math.sqrt(num / den)


def peer_as_fitkit(p):
    lobe = fitkit.SchlickFresnel(fitkit.GGX(float(p[6])), float(p[7]))
    return fitkit.Model([fitkit.Lambert(), lobe], np.stack([p[0:3], p[3:6]]))


# -- fitkit ------------------------------------------------------------------------------------
def fitkit_fits(trains, specs, losses, restarts, chunk_size=5):
    """{(spec, loss): BatchFitResult} over the stacked training sets (``chunk_size`` elements vmapped at once)."""
    batch = fitkit.Samples.stack(trains)
    out = {}
    for spec in specs:
        for loss in losses:
            t = time.perf_counter()
            # chunks of 5 (one material's fit and its four folds): the strict phase of lambert+ndfpoly4:fresnel
            # under the log loss needs ≈ 1.2 GB per element, and 25 at once ran out of memory
            chunk = chunk_size(spec) if callable(chunk_size) else chunk_size
            out[spec, loss] = fitkit.fit_batch(spec, batch, loss=loss, restarts=restarts, chunk_size=chunk)
            print(f"  fit_batch {spec:30s} loss={loss:7s} {time.perf_counter() - t:6.1f} s, "
                  f"codes {out[spec, loss].result.tolist()}", flush=True)
    return out


def fmt_alb(a):
    return "/".join(f"{v:.3f}" for v in np.asarray(a))


def score(fits, names, splits, folds, K, specs, losses):
    """Held-out error, pooled CV error and dense max albedo of every fit; the loss of lowest mean CV error.

    ``fits[spec, loss]`` holds, per material i, its training fit at index K·i and its folds after it.
    """
    err, cv, alb = {}, {}, {}
    for (spec, loss), res in fits.items():
        for i, m in enumerate(names):
            train, test = splits[m]
            model = res.model(K * i)
            f = np.asarray(model(np.asarray(test.wi), np.asarray(test.wo)))
            err[spec, loss, m] = (heldout_error(f, test) if np.all(np.isfinite(f)) else np.inf, int(res.result[K * i]))
            num = den = 0.0
            for k, (_, held) in enumerate(folds[m]):
                wi, wo = np.asarray(train.wi)[held], np.asarray(train.wo)[held]
                y, c2 = np.asarray(train.values)[held], wi[:, 2:3] ** 2
                f = np.asarray(res.model(K * i + 1 + k)(wi, wo))
                num += float(np.sum(c2 * (f - y) ** 2)) if np.all(np.isfinite(f)) else np.inf
                den += float(np.sum(c2 * y**2))
            cv[spec, loss, m] = math.sqrt(num / den)
            alb[spec, loss, m] = np.asarray(fitkit.max_albedo(model).value)
    mean_by_loss = {lo: float(np.mean([min(cv[s, lo, m], 10.0) for s in specs for m in names])) for lo in losses}
    loss = min(mean_by_loss, key=mean_by_loss.get)
    print("mean CV error by loss:", {k: round(v, 4) for k, v in mean_by_loss.items()}, "->", loss)
    return err, cv, alb, mean_by_loss, loss


def run(data_dir, specs, losses, restarts):
    data_dir = pathlib.Path(data_dir)
    names = [m for m in MATERIALS if (data_dir / f"{m}.brdf").exists()]
    if not names:
        raise SystemExit(f"cornell_heldout: no Cornell .brdf files in {data_dir}")
    samples = {m: fitkit.io.read_cornell(data_dir / f"{m}.brdf", rgb=True) for m in names}
    splits = {m: split(s) for m, s in samples.items()}
    folds = {m: cv_folds(splits[m][0]) for m in names}
    t0 = time.perf_counter()
    peer = {}
    for m in names:
        train, test = splits[m]
        p = peer_fit(train)
        model = peer_as_fitkit(p)
        wi, wo = np.asarray(test.wi), np.asarray(test.wo)
        f_np = peer_eval(p, wi, wo)
        f_fk = np.asarray(model(wi, wo))
        assert np.allclose(f_np, f_fk, rtol=1e-10, atol=1e-12), "peer and its fitkit twin disagree"
        peer[m] = dict(params=p, err=heldout_error(f_np, test), cv=peer_cv(train, folds[m]),
                       alb=np.asarray(fitkit.max_albedo(model).value))
        print(f"peer {m:12s} held-out {peer[m]['err']:.4f} CV {peer[m]['cv']:.4f} α={p[6]:.4g} f0={p[7]:.4g} "
              f"max albedo {fmt_alb(peer[m]['alb'])}", flush=True)
    t_peer = time.perf_counter() - t0
    t0 = time.perf_counter()
    K = 1 + len(TRAIN_DEG)
    trains = [x for m in names for x in [splits[m][0]] + [fs for fs, _ in folds[m]]]
    fits = fitkit_fits(trains, specs, losses, restarts)
    t_fit = time.perf_counter() - t0
    err, cv, alb, mean_by_loss, loss = score(fits, names, splits, folds, K, specs, losses)
    return dict(names=names, specs=specs, losses=losses, loss=loss, mean_by_loss=mean_by_loss, err=err, cv=cv,
                alb=alb, peer=peer, t_peer=t_peer, t_fit=t_fit, restarts=restarts,
                n_train={m: splits[m][0].n_samples for m in names}, n_test={m: splits[m][1].n_samples for m in names})


def cv_choice(r, m, pool):
    """(spec, loss) of lowest cross-validation error for material ``m`` among the specs of ``pool``."""
    return min(((s, lo) for s in pool for lo in r["losses"]), key=lambda k: r["cv"][k[0], k[1], m])


def table(r):
    names, loss = r["names"], r["loss"]
    lines = ["| spec | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for spec in r["specs"]:
        cells = []
        for m in names:
            e, code = r["err"][spec, loss, m]
            cells.append(f"{e:.4f}" + ("" if code == 0 else f" ({result_name(code)})"))
        lines.append(f"| fitkit `{spec}` | " + " | ".join(cells) + " |")
    lines.append("| **peer** scipy Lambert + Cook–Torrance | " + " | ".join(f"**{r['peer'][m]['err']:.4f}**"
                                                                    for m in names) + " |")
    peer_cv_known = all("cv" in r["peer"][m] for m in names)
    if peer_cv_known:
        lines.append("| peer's cross-validation error (training angles, the same folds) | "
                     + " | ".join(f"({r['peer'][m]['cv']:.4f})" for m in names) + " |")
    chosen = {}
    for label, families in POOLS:
        pool = [s for s in r["specs"] if in_pool(s, families)]
        if not pool:
            continue
        best = []
        for m in names:
            spec, lo = cv_choice(r, m, pool)
            e = r["err"][spec, lo, m][0]
            chosen[label, m] = e
            # compared at the 4 digits printed: a model that is the peer's own (lambert+ggx:fresnel, cosine loss)
            # reads "= peer", not "> peer" by a difference in the 6th digit
            pe = r["peer"][m]["err"]
            mark = "= peer to 4 digits" if round(e, 4) == round(pe, 4) else ("≤ peer" if e <= pe else "> peer")
            best.append(f"**{e:.4f}** `{spec}` {lo} ({mark})")
        lines.append(f"| fitkit, cross-validated choice among {label} (chosen on the training angles) | "
                     + " | ".join(best) + " |")
    best = []
    for m in names:
        spec, lo = min(((s, lo) for s in r["specs"] for lo in r["losses"]), key=lambda k: r["err"][k[0], k[1], m][0])
        best.append(f"{r['err'][spec, lo, m][0]:.4f} `{spec}` {lo}")
    lines.append("| *oracle bound*: the best spec and loss chosen on the held-out angles (not a result a user gets) | "
                 + " | ".join(best) + " |")
    if peer_cv_known:  # what a user choosing on the training angles would do with the peer as one more candidate
        below = [m for m in names if r["cv"][(*cv_choice(r, m, r["specs"]), m)] < r["peer"][m]["cv"]]
        lines += ["", f"fitkit's cross-validated choice has a lower cross-validation error than the peer's own model "
                  f"on {len(below)} of {len(names)} materials ({', '.join(below) or 'none'}): with the peer as one "
                  "more candidate, the same choice on the training angles keeps fitkit's model there."]
    poly, ggx = POOLS[1][0], POOLS[2][0]  # by the pools' own labels (a renamed label silently dropped this line)
    if all((poly, m) in chosen and (ggx, m) in chosen for m in names):
        within = [m for m in names if chosen[poly, m] <= 1.1 * chosen[ggx, m]]
        lines += ["", f"Cross-validated polynomial choice within 10 % of (or better than) the cross-validated GGX choice "
                  f"on {len(within)} of {len(names)} materials ({', '.join(within) or 'none'})."]
    lines += ["", "Max albedo per channel (r/g/b, dense `fitkit.max_albedo`) of fitkit's cross-validated choice and the peer:", "",
              "| material | fitkit best | peer | peer conserves energy |", "|---|---|---|---|"]
    for m in names:
        spec, lo = cv_choice(r, m, r["specs"])
        pa = r["peer"][m]["alb"]
        lines.append(f"| {m} | {fmt_alb(r['alb'][spec, lo, m])} | {fmt_alb(pa)} | "
                     f"{'yes' if np.all(pa <= 1 + 1e-6) else '**no** (max ' + f'{pa.max():.3f})'} |")
    lines += ["", "Mean cross-validation error (training angles) over all specs and materials, by loss: "
              + ", ".join(f"`{k}` {v:.4f}" for k, v in r["mean_by_loss"].items()) + f" → `{loss}` used above.", ""]
    lines += ["Held-out error (and in brackets the cross-validation error on the training angles) for every loss:", "",
              "| spec | loss | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for spec in r["specs"]:
        for lo in r["losses"]:
            lines.append(f"| `{spec}` | {lo} | " + " | ".join(f"{r['err'][spec, lo, m][0]:.4f}"
                                                           + ("" if r['err'][spec, lo, m][1] == 0 else "*")
                                                           + f" ({r['cv'][spec, lo, m]:.4f})"
                                                           for m in names) + " |")
    lines += ["", "`*`: result code ≠ 0 (not converged, e.g. `parameter_at_bound` or max_steps); the error is still "
              "that of the returned model.",
              "", "Energy of all fitkit models: max over materials, specs and losses of the dense max "
              f"albedo = {max(float(a.max()) for a in r['alb'].values()):.6f}."]
    return "\n".join(lines)


DOC_HEAD = """# Cornell measurements: held-out incidence angles

Produced by `python benchmarks/cornell_heldout.py --write docs/cornell_heldout.md` (the data are read
from `../shared/data/cornell`, never copied into the repository). Protocol and the peer are described in the
script's docstring; in short: train on θi ∈ {10°, 30°, 50°, 70°}, report the cosine-weighted relative RMSE
sqrt(Σ cos²θi (f − y)² / Σ cos²θi y²) on the unseen θi ∈ {20°, 40°, 60°, 80°}, RGB (linear sRGB, D65).
The peer is a NumPy Lambert + Cook–Torrance (GGX, Smith height-correlated, Schlick) fitted by
`scipy.optimize.least_squares` directly on that metric (residual (f − y)·cos θi), best of three starts, with
no energy constraint. fitkit fits with `fitkit.fit_batch(spec, batch, loss=..., restarts=RESTARTS)`,
`energy="strict"`, the batch holding each material's training set and its four cross-validation folds
(each training incidence in turn at zero weight); every choice below is made on those folds.

"""


DOC_TAIL = """
## Reading the table

- The metric is dominated by the held-out 80° incidence, where the high-gloss paints (cayman, mystique)
  reach ~650 1/sr near the mirror direction: 80° lies outside the training range (10°–70°), so the error
  measures how well a model *extrapolates* the Fresnel growth of the peak. Fresnel-free lobes (`blinn`,
  `poly4`) cannot, and stay near 1 except on acryl_blue, whose highlight the Fresnel models overshoot at 80°.
- With `loss="cosine"` fitkit's `lambert+ggx:fresnel` is the peer's model minimising the peer's objective,
  and lands on the same numbers (to 4 digits); the energy constraint is not active on these data.
- `loss="log"` (log(1 + f) − log(1 + y), robust to the 10⁵ dynamic range) fits the shape of the whole
  peak, not only its brightest samples; it wins on some materials (krylon_blue) and loses on others, so the
  loss is a per-material choice, made here by cross-validation on the training angles. The *oracle
  bound* row picks spec and loss on the held-out angles themselves: it is what the best choice could
  reach, not a result a user gets without held-out data.
- The cross-validation on the training angles is leave-one-incidence-out over 10°, 30°, 50°, 70°: two of
  its four folds (10°, 70°) extrapolate, and a model that extrapolates a mirror-like peak badly gets a
  large CV error (the bracketed figures) even where it interpolates well. The choice it makes is what a
  user without held-out data can make; that it differs from the oracle's on most materials is the
  honest gap between the two rows.
- The peer's own model goes through the same cross-validation (each fold's peer fitted by the same script to
  the fold's training incidences). On the materials named under the table its cross-validation error is
  above that of fitkit's choice: a user who chose by cross-validation with the peer as one more candidate
  would still take fitkit's choice there. Where that choice's held-out error is above the peer's ("> peer"),
  the held-out angles favour the peer's model, which is among fitkit's own (`lambert+ggx:fresnel`, cosine
  loss: the same figures to 4 digits), and the training angles do not.
- `*` / codes: a fit that ends on `max_steps` (256) or with a shape parameter at its bound (a cutoff at
  0.9999 for a mirror-like peak) is marked; the returned model is still the best point found and
  conserves energy.
"""


def publish(text, path, head, tail):
    """Print the study's tables; with ``--write``, the document (head, tables, tail) written atomically."""
    print(text)
    if path:
        write_text(path, head + text + tail)


def enable_cache() -> int:
    """Turn on fitkit's compilation cache; the number of files it holds already (programs of an earlier run)."""
    folder = fitkit.enable_compilation_cache()
    return sum(1 for f in folder.rglob("*") if f.is_file())


def compilation(cached: int) -> str:
    """What the wall time includes: every compilation only when the cache was empty at the start."""
    if cached == 0:
        return "including compilation from an empty compilation cache"
    return (f"including compilation of the programs the compilation cache did not hold: it held {cached} files at the "
            "start")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data_dir", nargs="?", default=str(DEFAULT_DIR))
    ap.add_argument("--specs", nargs="+", default=list(SPECS))
    ap.add_argument("--losses", nargs="+", default=list(LOSSES))
    ap.add_argument("--restarts", type=int, default=0)
    ap.add_argument("--write", default=None, help="write the markdown document here (atomically)")
    args = ap.parse_args(argv)
    cached = enable_cache()
    t = time.perf_counter()
    r = run(args.data_dir, args.specs, args.losses, args.restarts)
    text = table(r)
    wall = time.perf_counter() - t
    tail = ("\n\nTraining / held-out samples per material: "
            + ", ".join(f"{m} {r['n_train'][m]}/{r['n_test'][m]}" for m in r["names"])
            + f". Wall time: peer {r['t_peer']:.1f} s (5 materials × (1 + 4 CV folds) × 3 starts), fitkit fit_batch "
            f"{r['t_fit']:.1f} s ({len(r['specs'])} specs × {len(r['losses'])} losses × 5 materials × (1 + 4 CV folds), "
            + f"{compilation(cached)}), total {wall:.0f} s on a shared 2-core CPU.\n")
    publish(text + tail, args.write, DOC_HEAD.replace("RESTARTS", str(args.restarts)), DOC_TAIL)
    return r


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
