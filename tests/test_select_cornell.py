"""fitkit.select_model on the Cornell measurements (a file of its own: the suite's two workers take one
file each, and these fits are as long as the rest of tests/test_select.py)."""

import numpy as np

import data_synth as ds
import fitkit
import fitkit.io
from fitkit import DEFAULT_TREND, reference_trend, select_model

from .test_select import LADDER, N, SIZE, _check_rule, _subset


def test_cornell_material(cornell_dir):
    s = _subset(fitkit.io.read_cornell(cornell_dir / "acryl_blue.brdf", rgb=True))
    # the interpolation-only reference (trend=None), the cosine loss alone: with the cube-root loss
    # in the set Lambert alone reaches ΔE 2.17 here (the highlight covers few pixels), which a
    # tolerance of 3 would accept — see docs/select.md
    sel = select_model(s, ladder=LADDER, size=SIZE, tolerance=3.0, trend=None, loss="cosine")
    c = _check_rule(sel)
    assert sel.n_covered > 100 and sel.trend is None
    assert sel.chosen == "lambert+poly2"  # measured ΔE 6.6 / 1.15 / 1.18 on this subset
    assert c["max_albedo"] <= 1.0 + 1e-6


def test_reference_trend_check(cornell_dir):
    # every 5th record held out: the trend reference predicts them far better on this subset
    # (measured relative RMS 0.18 vs 1.41), so select_model keeps it
    s = _subset(fitkit.io.read_cornell(cornell_dir / "acryl_blue.brdf", rgb=True))
    model, name, errors = reference_trend(s, DEFAULT_TREND)
    assert name == DEFAULT_TREND and model is not None
    assert errors["trend"] < 0.3 < 1.0 < errors["interpolation"]
    # a pure Lambert material: a trend cannot beat interpolating noise-free data by much, but must not be worse
    truth = fitkit.Model([fitkit.Lambert()], np.array([[0.7, 0.5, 0.3]]), channels=("r", "g", "b"))
    flat = ds.synthesize(truth, f"cosine:n={N}", noise="mult:0.02", seed=3)
    _, _, e = reference_trend(flat, "lambert")
    assert e["trend"] <= e["interpolation"] + 1e-9


def test_cornell_garnet_meets_default_tolerance(cornell_dir):
    # the full measurement, the default tolerance (ΔE2000 mean ≤ 2), the cosine loss of docs/cornell_heldout.md;
    # a shortened ladder whose order matches the default one (measured at size 48 with the trend reference:
    # ΔE 6.6 / 3.9 / 1.57)
    s = fitkit.io.read_cornell(cornell_dir / "garnet_red.brdf", rgb=True)
    sel = select_model(s, ladder=("lambert", "lambert+poly4+poly2", "lambert+ggx:fresnel"), size=SIZE,
                       loss="cosine")
    c = _check_rule(sel)
    assert sel.chosen == "lambert+ggx:fresnel" and sel.tolerance == 2.0
    assert c["max_albedo"] <= 1.0 + 1e-6


def test_cornell_cayman_needs_the_coat_rung(cornell_dir):
    """Cayman metallic: a clear coat over flakes. Every one-lobe and two-polynomial-lobe rung misses the
    default tolerance; the coat rung (GGX with Fresnel over a polynomial lobe) meets it. The cube-root loss
    alone (the kept one of every row at size 48, docs/select.md) halves the fits: measured 2.89 / 3.48 / 1.69
    for poly4+poly2 / ggx:fresnel / ggx:fresnel+poly2 at 32 px (default losses, 48 px: 2.62 / 3.46 / 1.63)."""
    s = fitkit.io.read_cornell(cornell_dir / "cayman.brdf", rgb=True)
    sel = select_model(s, ladder=("lambert+poly4+poly2", "lambert+ggx:fresnel", "lambert+ggx:fresnel+poly2"),
                       size=SIZE, loss="cbrt")
    c = _check_rule(sel)
    assert sel.chosen == "lambert+ggx:fresnel+poly2" and sel.tolerance == 2.0
    assert c["max_albedo"] <= 1.0 + 1e-6
    coat_over_flakes = np.asarray(sel.model.weights)[1:]
    assert np.all(coat_over_flakes[:, 1:] > 0), coat_over_flakes  # both lobes carry green and blue energy


def test_leave_one_incidence_out_never_predicts_a_blow_up(cornell_dir):
    """Each file's most grazing incidence held out (zero weight), every spec of the default ladder fitted to
    the other seven (cosine loss; the default ladder at the Cornell files' 1536-sample bucket): no prediction at
    a held-out direction exceeds 10× the largest measured value of its channel. Every fold and three losses:
    benchmarks/cornell_loio.py (worst measured 3.0×, lambert+ggx:fresnel+poly2 on acryl_blue)."""
    worst = 0.0
    for path in sorted(cornell_dir.glob("*.brdf")):
        s = fitkit.io.read_cornell(path, rgb=True)
        wi, wo, v = np.asarray(s.wi), np.asarray(s.wo), np.asarray(s.values)
        incidences, fold = np.unique(wi.round(6), axis=0, return_inverse=True)
        fold = fold.ravel()
        held = fold == np.argmin(incidences[:, 2])
        train = fitkit.Samples(wi, wo, v, np.asarray(s.weights) * ~held, channels=s.channels, negative="keep")
        top = v.max(axis=0)
        for spec in fitkit.DEFAULT_LADDER:
            r = fitkit.fit(spec, train, loss="cosine", throw=False)
            f = np.asarray(r.model(wi[held], wo[held]))
            assert np.all(np.isfinite(f)), (path.name, spec)
            ratio = float(np.max(f / top))
            worst = max(worst, ratio)
            assert ratio <= 10.0, (path.name, spec, ratio)
    assert worst > 0.1  # the held-out fold has a highlight the models predict
