"""fitkit.select_model: the cheapest candidate whose scene error is under the tolerance.

Every campaign here has the same sample count and channel count and the same short ladder,
so each spec's fit and render compile once for the whole file (JAX caches by shape).
"""

import json
import math
import shutil

import numpy as np
import pytest

import data_synth as ds
import fitkit
from fitkit import DEFAULT_LADDER, select_model, spec_cost
# private units tested on purpose: the canonical instance and the compiler-free estimate behind spec_cost, and
# the information criteria of the selection table
from fitkit._scene.cost import canonical_model, estimate_cost
from fitkit._scene.select import information_criteria

N = 300
SIZE = 32
LADDER = ("lambert", "lambert+poly2", "lambert+poly4")
HAVE_CALLGRIND = shutil.which("gcc") is not None and shutil.which("valgrind") is not None


def _subset(samples, n=N, seed=0):
    idx = np.sort(np.random.default_rng(seed).choice(samples.n_samples, size=n, replace=False))
    mask = np.zeros(samples.n_samples, bool)
    mask[idx] = True
    return samples.subset(mask)


def _merl_campaign(material, seed=1):
    # MERL cells are dense near the specular peak (θh ∝ index²), so a random subset keeps it
    return _subset(ds.synthesize(material, "merl:step_h=6,step_d=12,step_phi=24", noise="mult:0.02", seed=seed),
                   seed=seed)


def _check_rule(sel):
    """The selection rule on the ladder actually used: chosen ≤ tol, every cheaper one > tol."""
    chosen = [c for c in sel.candidates if c["chosen"]]
    assert len(chosen) == 1 and chosen[0]["spec"] == sel.chosen
    c = chosen[0]
    assert sel.met_tolerance and c["error"] <= sel.tolerance
    for other in sel.candidates:
        if other["cost"] < c["cost"]:
            assert other["error"] > sel.tolerance, (other["spec"], other["error"])
    return c


@pytest.fixture(scope="module")
def plastic_selection():
    # 300 MERL-cell samples cover few studio pixels (25): a lenient tolerance (measured ΔE 9.6 / 1.5 / 1.9)
    return select_model(_merl_campaign("plastic"), ladder=LADDER, size=SIZE, tolerance=5.0, stop_early=False)


def test_diffuse_material_picks_lambert_alone():
    truth = fitkit.Model([fitkit.Lambert()], np.array([[0.7, 0.5, 0.3]]), channels=("r", "g", "b"))
    s = ds.synthesize(truth, f"cosine:n={N}", noise="mult:0.02", seed=3)
    sel = select_model(s, ladder=LADDER, size=SIZE, stop_early=False)
    assert sel.chosen == "lambert" and sel.complete
    c = _check_rule(sel)
    assert c["delta_e_mean"] < 0.5 and c["ssim"] > 0.99
    # the richer candidates fit no better where the scene can see it
    assert all(abs(o["delta_e_mean"] - c["delta_e_mean"]) < 0.2 for o in sel.candidates)


def test_near_mirror_degree_2_by_mean_and_by_highlight():
    """The near-mirror preset (Blinn n = 5000, 300 MERL-cell samples).

    By the default metric (mean ΔE2000 over the sphere) a degree-2 lobe with a fitted cutoff is
    enough (measured ΔE 28.8 / 0.55 / 0.58 for lambert / poly2 / poly4 against the reference): the
    peak is sub-pixel, so the rule rightly picks it. By the highlight metric (max ΔE) nothing meets
    10 (measured 47.4 / 15.9 / 18.1); the lowest error wins, flagged as not met. The quartic's max ΔE
    is not pinned by the data: its cutoff sits at u ≈ 0.9995, between the samples, and two solvers
    that reach the same training loss to six digits (the bracketed cutoff search and LM) give 18.1
    and 16.8. So the test bounds it and checks that the quartic fits the samples at least as well.
    """
    s = _merl_campaign("near_mirror")
    by_mean = select_model(s, ladder=LADDER, size=SIZE)
    _check_rule(by_mean)
    assert by_mean.chosen == "lambert+poly2"
    by = {c["spec"]: c for c in by_mean.candidates}
    assert by["lambert"]["error"] > 10.0 and by["lambert+poly2"]["error"] < 1.0
    by_max = select_model(s, ladder=LADDER, size=SIZE, metric="delta_e_max", tolerance=10.0)
    by = {c["spec"]: c["error"] for c in by_max.candidates}
    assert not by_max.met_tolerance and by_max.chosen == min(by, key=by.get)
    assert by["lambert"] > 40.0
    assert all(10.0 < by[spec] < 25.0 for spec in ("lambert+poly2", "lambert+poly4")), by
    for name_loss in ("cosine", "cbrt"):  # nested models: the quartic fits the samples at least as well
        loss = {spec: fitkit.fit(spec, s, loss=name_loss).loss for spec in ("lambert+poly2", "lambert+poly4")}
        assert loss["lambert+poly4"] <= loss["lambert+poly2"] * (1 + 1e-9), (name_loss, loss)


def test_synthetic_campaign_rule_and_order(plastic_selection):
    sel = plastic_selection
    _check_rule(sel)
    assert sel.chosen == "lambert+poly2"  # the cheapest with a specular lobe
    by = {c["spec"]: c for c in sel.candidates}
    assert by["lambert"]["error"] > 5.0  # no highlight: clearly visible
    assert by["lambert"]["cost"] < by["lambert+poly2"]["cost"] < by["lambert+poly4"]["cost"]
    # the statistical criteria prefer a specular model too
    assert sel.aic_choice != "lambert" and sel.bic_choice != "lambert"
    assert sel.cost_source == ("callgrind" if HAVE_CALLGRIND else "estimate")


def test_stopping_at_the_first_candidate_within_tolerance_keeps_the_choice(plastic_selection):
    """The default stops at the cheapest candidate within the tolerance: the same choice as the full
    table, the cheaper candidates fitted (each missed it), the richer ones not; progress per candidate."""
    events = []
    sel = select_model(_merl_campaign("plastic"), ladder=LADDER, size=SIZE, tolerance=5.0, progress=events.append)
    assert plastic_selection.complete and not sel.complete
    assert sel.chosen == plastic_selection.chosen == "lambert+poly2"
    assert [c["spec"] for c in sel.candidates] == ["lambert", "lambert+poly2"]
    full = {c["spec"]: c for c in plastic_selection.candidates}
    for c in sel.candidates:  # the same fits: programs and starts do not depend on what follows
        assert c["error"] == pytest.approx(full[c["spec"]]["error"], rel=1e-9, abs=1e-9)
    assert [e["stage"] for e in events] == ["reference", "candidate", "candidate"]
    assert [(e["spec"], e["index"], e["total"], e["under_tolerance"]) for e in events[1:]] == [
        ("lambert", 1, 3, False), ("lambert+poly2", 2, 3, True)]
    assert all(b["elapsed"] >= a["elapsed"] for a, b in zip(events, events[1:]))


def test_json_output_and_model_file(plastic_selection, tmp_path):
    d = json.loads(json.dumps(plastic_selection.to_dict()))
    assert d["chosen"] == plastic_selection.chosen
    assert [c["spec"] for c in d["candidates"]] == list(LADDER)
    for c in d["candidates"]:
        assert {"spec", "cost", "error", "chosen", "ssim", "delta_e_mean", "delta_e_p95", "aic", "bic"} <= set(c)
        assert isinstance(c["cost"], int) and c["cost"] > 0 and math.isfinite(c["error"])
    assert sum(c["chosen"] for c in d["candidates"]) == 1
    table = plastic_selection.table()
    assert table.count("\n") == len(LADDER) + 1 and "| lambert+poly2 |" in table


def test_output_writes_the_chosen_model(tmp_path):
    truth = fitkit.Model([fitkit.Lambert()], np.array([[0.4, 0.4, 0.4]]), channels=("r", "g", "b"))
    s = ds.synthesize(truth, f"cosine:n={N}", seed=5)
    out = tmp_path / "chosen.json"
    sel = select_model(s, ladder=("lambert",), size=SIZE, output=out)
    m = fitkit.load_model(out)
    np.testing.assert_allclose(np.asarray(m.weights), np.asarray(sel.model.weights), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(m.weights)[0], 0.4, rtol=1e-6)


@pytest.mark.skipif(not HAVE_CALLGRIND, reason="gcc or valgrind not on PATH")
def test_costs_callgrind_and_estimate():
    specs = ("lambert", "lambert+poly2", "lambert+poly4", "lambert+poly4:fresnel", "lambert+ggx:fresnel")
    measured = [spec_cost(s) for s in specs]
    assert measured == sorted(measured) and measured[0] < 10
    # the estimate is calibrated on these counts: within 25% (and 4 instructions)
    for s, m in zip(specs, measured):
        assert abs(estimate_cost(s) - m) <= max(0.25 * m, 4), (s, m, estimate_cost(s))
    # a polynomial's cost grows with its degree (the canonical model evaluates it everywhere)
    assert spec_cost("lambert+poly2") < spec_cost("lambert+poly4") < spec_cost("lambert+poly8")


def test_canonical_model_is_valid_and_ladder_parses():
    for s in DEFAULT_LADDER:
        m = canonical_model(s)
        assert np.asarray(m.weights).shape == (len(fitkit.parse_spec(s)), 3)
        assert str(fitkit.parse_spec(s)) == s
    assert [estimate_cost(s) for s in ("lambert", "lambert+poly4", "lambert+poly4:fresnel")] == sorted(
        estimate_cost(s) for s in ("lambert", "lambert+poly4", "lambert+poly4:fresnel"))


def test_information_criteria_by_hand():
    truth = fitkit.Model([fitkit.Lambert()], np.array([[0.5]]))
    wi = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8], [0.8, 0.0, 0.6]])
    wo = np.array([[0.0, 0.0, 1.0], [-0.6, 0.0, 0.8], [0.0, 0.8, 0.6], [0.0, 0.0, 1.0]])
    y = np.full((4, 1), 0.5 / math.pi) + np.array([[0.01], [-0.02], [0.03], [0.0]])
    s = fitkit.Samples(wi, wo, y)
    rss, aic, bic = information_criteria(truth, s, 1)
    assert rss == pytest.approx(0.01**2 + 0.02**2 + 0.03**2, rel=1e-9)
    assert aic == pytest.approx(4 * math.log(rss / 4) + 2, rel=1e-9)
    assert bic == pytest.approx(4 * math.log(rss / 4) + math.log(4), rel=1e-9)


@pytest.mark.parametrize("kwargs, match", [
    ({"metric": "psnr"}, "delta_e_mean, delta_e_p95, delta_e_max, dssim"),
    ({"tolerance": -1.0}, "tolerance"),
    ({"tolerance": "x"}, "tolerance"),
    ({"ladder": ("lambert", "Lambert")}, "duplicate"),
    ({"ladder": ("lambert", "poly")}, "valid lobe names"),
    ({"ladder": ()}, "ladder"),
    ({"cost": "guess"}, "auto, callgrind, estimate"),
    ({"loss": "psnr"}, r"^select_model\(loss='psnr'\) must be one of: l2, cosine"),
    ({"loss": ("cosine", "cosine")}, "distinct loss names"),
    ({"loss": ()}, "non-empty sequence"),
])
def test_bad_arguments_name_the_argument(kwargs, match):
    s = fitkit.Samples(np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 1.0]]), np.array([[0.1]]))
    with pytest.raises((ValueError, TypeError), match=match):
        select_model(s, **kwargs)


def test_each_candidate_keeps_its_best_loss():
    """loss=(a, b): per candidate, the lower scene error of the single-loss selections (same reference)."""
    s = _merl_campaign("plastic")
    single = {name: select_model(s, ladder=LADDER, size=SIZE, tolerance=5.0, trend=None, loss=name, stop_early=False)
              for name in ("cosine", "cbrt")}
    both = select_model(s, ladder=LADDER, size=SIZE, tolerance=5.0, trend=None, loss=("cosine", "cbrt"),
                        stop_early=False)
    for k, c in enumerate(both.candidates):
        errors = {name: sel.candidates[k]["error"] for name, sel in single.items()}
        assert c["error"] == min(errors.values())
        assert c["loss"] == min(errors, key=errors.get)
        assert single[c["loss"]].candidates[k]["error"] == c["error"]
    _check_rule(both)
    assert both.trend is None and both.trend_loss is None
    doc = json.loads(json.dumps(both.to_dict()))
    assert [c["loss"] for c in doc["candidates"]] == [c["loss"] for c in both.candidates]
