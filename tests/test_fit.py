"""Fitting engine: recovery on synthetic data, energy, solvers, losses, bad input, batches, float32."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import fitkit
from fitkit import RESULTS

from .helpers import gonio_directions, max_albedo_grid

N = 900
RHO = np.array([0.5, 0.3, 0.2])


def gonio(rng, n=N, width=0.3, thetas=(10, 20, 30, 40, 50, 60, 70)):
    """Gonioreflectometer-like directions: fixed θi, half of wo uniform, half near the mirror."""
    return gonio_directions(rng, n, width, thetas)


def synth(rng, model, width, noise=0.01, **kw):
    wi, wo = gonio(rng, width=width, **kw)
    v = np.asarray(model(jnp.asarray(wi), jnp.asarray(wo)))
    v = v * (1 + noise * rng.standard_normal(v.shape))
    return fitkit.Samples(wi, wo, v, channels=("r", "g", "b"))


def blinn_truth(n, ks=(0.05, 0.06, 0.07)):
    lobe = fitkit.BlinnPhong(float(n))
    weights = np.stack([RHO, np.asarray(ks) / float(lobe.normal_albedo())])
    return fitkit.Model([fitkit.Lambert(), lobe], weights)


def assert_energy(model):
    value = np.asarray(fitkit.max_albedo(model).value)
    assert np.all(value <= 1 + 1e-6), value
    return value


@pytest.mark.parametrize("n", [5.0, 100.0, 1000.0])
def test_recover_lambert_blinn(n):
    rng = np.random.default_rng(int(n))
    truth = blinn_truth(n)
    s = synth(rng, truth, width=1 / math.sqrt(n))
    r = fitkit.fit("lambert+blinn", s)
    assert r.converged and r.result == 0, r
    assert float(r.model.lobes[1].n) == pytest.approx(n, rel=0.02)
    np.testing.assert_allclose(np.asarray(r.model.weights), np.asarray(truth.weights), rtol=0.02)
    assert r.rel_rmse < 0.02
    dense = assert_energy(r.model)
    np.testing.assert_allclose(r.max_albedo, dense, rtol=1e-8)  # closed form = dense quadrature
    assert np.all(r.stderr > 0) and np.isfinite(r.condition_number) and r.wall_time > 0


def test_recover_lambert_polylobe():
    rng = np.random.default_rng(1)
    # continuous at the cutoff and non-decreasing with b_K = 1, as fitted poly lobes are (fitkit._spec)
    b = np.array([0.0, 0.35, 0.65]) / 0.65
    coeffs = fitkit._spec.bernstein_to_power(2) @ b
    lobe = fitkit.PolyLobe(coeffs, 0.95)
    spec_w = np.array([0.05, 0.04, 0.03]) / float(lobe.normal_albedo())
    truth = fitkit.Model([fitkit.Lambert(), lobe], np.stack([RHO, spec_w]))
    s = synth(rng, truth, width=0.13)
    r = fitkit.fit("lambert+poly2", s)
    assert r.converged, r
    fitted = r.model.lobes[1]
    assert float(fitted.cutoff) == pytest.approx(0.95, rel=0.02)
    nat = dict(zip(r.natural_names, r.natural))
    np.testing.assert_allclose([nat[f"1:poly2.b{k}"] for k in range(3)], b, atol=0.02)
    np.testing.assert_allclose(np.asarray(r.model.weights), truth.weights, rtol=0.02)
    assert fitted.min_on_support() >= 0
    assert_energy(r.model)


def test_lambert_ggx_fitted_by_polynomial_lobe():
    rng = np.random.default_rng(2)
    ggx = fitkit.GGX(0.15)
    truth = fitkit.Model([fitkit.Lambert(), ggx], np.stack([RHO, [0.06, 0.06, 0.06]]))
    s = synth(rng, truth, width=0.15, thetas=(10, 20, 30, 40))
    # Model mismatch has local minima: one start reaches loss 0.298 (projected scales) or 0.284
    # (joint); three starts 0.2737 (projected) and 0.2822 (joint).
    r = fitkit.fit("lambert+poly3", s, restarts=2)
    assert r.converged, r
    assert r.loss < 0.275
    # A cut-off N·H polynomial cannot follow GGX's Smith and 1/(4 cos θi cos θo) factors, so
    # the Lambert term absorbs part of the tails: at the best of three starts 5.2 / 8.5 / 12.8 %
    # off per channel (2 % is not reached).
    np.testing.assert_allclose(np.asarray(r.model.weights[0]), RHO, rtol=0.14)
    assert r.rel_rmse < 0.1
    assert r.model.lobes[1].min_on_support() >= 0
    assert_energy(r.model)


def coat_over_flakes(coat_n, flakes_n):
    """Lambert (0.1 ρ) + broad Blinn flakes (albedo 0.3) + a sharp Blinn coat (albedo 0.05)."""
    coat, flakes = fitkit.BlinnPhong(coat_n), fitkit.BlinnPhong(flakes_n)
    albedo = np.array([[1.0], [float(flakes.normal_albedo())], [float(coat.normal_albedo())]])
    weights = np.stack([RHO * 0.1, np.full(3, 0.3), np.full(3, 0.05)]) / albedo
    return fitkit.Model([fitkit.Lambert(), flakes, coat], weights)


def test_second_lobe_start_under_a_coat():
    """_lobe_starts: a second lobe under a sharp coat starts at the flakes' width, or nested."""
    from fitkit._fit._starts import lobe_starts as _lobe_starts
    from fitkit._geometry import halfway

    rng = np.random.default_rng(3)
    truth = coat_over_flakes(coat_n=5000.0, flakes_n=30.0)
    flakes = truth.lobes[1]
    s = synth(rng, truth, width=0.05, noise=0.0)
    y = jnp.asarray(s.values)
    floor = jnp.quantile(y, 0.1, axis=0)
    u = halfway(s.wi, s.wo)[:, 2]
    valid = jnp.ones(s.n_samples, bool)
    (n1, p1), (n2, p2) = _lobe_starts(y - floor[None], valid, u, 2, floor, separate=True)
    assert 1000 < float(n1) <= 1e4  # the coat
    assert 30 / 4 < float(n2) < 30 * 4, float(n2)  # the flakes, at their own height
    z = jnp.array([0.0, 0.0, 1.0])
    flakes_peak = float(np.asarray(truth.weights)[1, 0] * flakes(z, z))
    assert 0.5 < float(jnp.mean(p2)) / flakes_peak < 2.0, (p2, flakes_peak)
    (m1, q1), (m2, q2) = _lobe_starts(y - floor[None], valid, u, 2, floor, separate=False)
    assert float(m1) == float(n1) and float(m2) == float(m1) / 4  # nested: 4× wider, half the height
    np.testing.assert_allclose(np.asarray(q2), np.asarray(q1) / 2)
    # every sample inside the coat: the separate rule falls back to the nested one
    inside = valid & (u > jnp.cos(jnp.radians(0.5)))
    (k1, _), (k2, _) = _lobe_starts(y - floor[None], inside, u, 2, floor, separate=True)
    assert float(k2) == float(k1) / 4


def test_coat_over_flakes_recovered():
    """A coat over flakes (Blinn n = 3000 over n = 25) is recovered: both exponents, the noise level, energy."""
    rng = np.random.default_rng(4)
    s = synth(rng, coat_over_flakes(coat_n=3000.0, flakes_n=25.0), width=0.05)
    r = fitkit.fit("lambert+blinn+blinn", s, throw=False)
    assert r.converged, r
    n = sorted(float(lobe.n) for lobe in r.model.lobes[1:])
    assert abs(math.log(n[0] / 25.0)) < math.log(1.25) and abs(math.log(n[1] / 3000.0)) < math.log(1.5), n
    assert r.rel_rmse < 0.03, r.rel_rmse
    assert_energy(r.model)


def test_energy_is_a_constraint_of_the_fit():
    """Data with albedo 1.3 (unphysical): strict keeps every channel ≤ 1, 'none' follows the data."""
    rng = np.random.default_rng(3)
    truth = blinn_truth(50.0, ks=(0.3, 0.3, 0.3))
    truth = fitkit.Model(truth.lobes, truth.weights * np.array([[2.6], [1.0]]))
    s = synth(rng, truth, width=0.15)
    strict = fitkit.fit("lambert+blinn", s, throw=False)
    free = fitkit.fit("lambert+blinn", s, energy="none", throw=False)
    assert np.all(assert_energy(strict.model) <= 1 + 1e-6)
    assert np.asarray(fitkit.max_albedo(free.model).value)[0] > 1.2
    assert free.loss < strict.loss


def test_fresnel_spec_energy_by_dense_quadrature():
    rng = np.random.default_rng(4)
    lobe = fitkit.SchlickFresnel(fitkit.BlinnPhong(80.0), 0.1)
    truth = fitkit.Model([fitkit.Lambert(), lobe], np.stack([RHO, [2.0, 2.0, 2.0]]))
    s = synth(rng, truth, width=0.12)
    r = fitkit.fit("lambert+blinn:fresnel", s, throw=False)
    assert r.rel_rmse < 0.03, r
    # against a quadrature of the tests' own (a product rule over the hemisphere at 91 incidence angles)
    independent, _ = max_albedo_grid(r.model)
    np.testing.assert_allclose(r.max_albedo, independent, rtol=1e-3)
    assert np.all(independent <= 1 + 1e-3), independent
    assert float(r.model.lobes[1].lobe.n) == pytest.approx(80.0, rel=0.05)


@pytest.fixture(scope="module")
def blinn100():
    return synth(np.random.default_rng(100), blinn_truth(100.0), width=0.1)


@pytest.fixture(scope="module")
def reference(blinn100):
    return fitkit.fit("lambert+blinn", blinn100)


@pytest.mark.parametrize("solver", ["dogleg", "gauss_newton", "bfgs"])
def test_solvers_agree(blinn100, reference, solver):
    r = fitkit.fit("lambert+blinn", blinn100, solver=solver, max_steps=2000)
    assert r.converged, r
    assert r.loss == pytest.approx(reference.loss, rel=1e-4)
    assert float(r.model.lobes[1].n) == pytest.approx(float(reference.model.lobes[1].n), rel=1e-3)


@pytest.mark.parametrize("loss", ["cosine", "cbrt", "log", "relative"])
def test_losses(blinn100, loss):
    r = fitkit.fit("lambert+blinn", blinn100, loss=loss)
    assert r.converged and r.loss_name == loss
    assert float(r.model.lobes[1].n) == pytest.approx(100.0, rel=0.03)


def test_robust_rejects_outliers(blinn100):
    v = np.asarray(blinn100.values).copy()
    v[::25] *= 8.0  # 4% of the rows are gross outliers
    s = fitkit.Samples(blinn100.wi, blinn100.wo, v)
    plain = fitkit.fit("lambert+blinn", s)
    huber = fitkit.fit("lambert+blinn", s, robust="cauchy")
    err = lambda r: abs(float(r.model.weights[0, 0]) - RHO[0])  # noqa: E731
    assert err(huber) < 0.02 * RHO[0] < err(plain)


def test_restarts_and_names(blinn100, reference):
    r = fitkit.fit("lambert+blinn", blinn100, restarts=2)
    assert r.loss <= reference.loss * (1 + 1e-9)
    with pytest.raises(ValueError, match="levenberg_marquardt"):
        fitkit.fit("lambert+blinn", blinn100, solver="newton")
    with pytest.raises(ValueError, match="cbrt"):
        fitkit.fit("lambert+blinn", blinn100, loss="l1")
    with pytest.raises(ValueError, match="strict"):
        fitkit.fit("lambert+blinn", blinn100, energy="clip")


def test_fit_options_object_and_keywords_are_one_fit(blinn100, reference):
    """``options=FitOptions(...)`` is the same fit as the keywords, and a keyword overrides the object."""
    cosine = fitkit.fit("lambert+blinn", blinn100, loss="cosine")
    by_object = fitkit.fit("lambert+blinn", blinn100, options=fitkit.FitOptions(loss="cosine"))
    overridden = fitkit.fit("lambert+blinn", blinn100, options=fitkit.FitOptions(loss="cosine"), loss="l2")
    assert by_object.loss_name == "cosine" and by_object.loss == cosine.loss
    np.testing.assert_array_equal(by_object.params, cosine.params)
    assert overridden.loss_name == "l2" and overridden.loss == reference.loss
    batch = fitkit.fit_batch("lambert+blinn", [blinn100], options=fitkit.FitOptions(loss="cosine"))
    assert batch.loss_name == "cosine" and batch.loss[0] == pytest.approx(cosine.loss, rel=1e-6)


@pytest.mark.parametrize("owner", ["fit", "fit_batch", "fit_file", "select_model", "reference_trend"])
def test_option_errors_name_the_function_called(blinn100, tmp_path, owner):
    """One message form for a bad option, naming the function the user called (not the one below it)."""
    call = {
        "fit": lambda **kw: fitkit.fit("lambert", blinn100, **kw),
        "fit_batch": lambda **kw: fitkit.fit_batch("lambert", [blinn100], **kw),
        "fit_file": lambda **kw: fitkit.fit_file(tmp_path / "absent.csv", "lambert", tmp_path / "m.json", **kw),
        "select_model": lambda **kw: fitkit.select_model(blinn100, **kw),
        "reference_trend": lambda **kw: fitkit.reference_trend(blinn100, "lambert", **kw),
    }[owner]
    with pytest.raises(ValueError, match=rf"^{owner}\(solver='newton'\) must be one of: levenberg_marquardt, dogleg"):
        call(solver="newton")
    with pytest.raises(ValueError, match=rf"^{owner}\(restarts=-1\) must be an integer in 0 … 64$"):
        call(options=fitkit.FitOptions(), restarts=-1)
    with pytest.raises(TypeError, match=rf"^{owner}\(\) got an unexpected keyword argument 'step_limit'"):
        call(step_limit=3)
    with pytest.raises(TypeError, match=rf"^{owner}\(options=...\) must be a fitkit.FitOptions"):
        call(options={"loss": "l2"})
    assert not (tmp_path / "m.json").exists()


def test_fit_file_takes_a_file_or_samples_already_read(blinn100, tmp_path):
    """``fit_file(Samples)`` (the command line reads first, before the fit machinery is imported) fits and
    saves what ``fit_file(path)`` does."""
    fitkit.io.write_csv(tmp_path / "b.csv", blinn100)
    by_path = fitkit.fit_file(tmp_path / "b.csv", "lambert", tmp_path / "a.json")
    samples = fitkit.read_samples(tmp_path / "b.csv")
    by_samples = fitkit.fit_file(samples, "lambert", tmp_path / "b.json")
    assert by_samples["data"] == str(tmp_path / "b.csv") and by_path["data"] == str(tmp_path / "b.csv")
    assert by_samples["rel_rmse"] == by_path["rel_rmse"] and by_samples["n_samples"] == by_path["n_samples"]
    assert fitkit.load_model(tmp_path / "a.json").weights.tolist() == \
        fitkit.load_model(tmp_path / "b.json").weights.tolist()


def test_float32(blinn100):
    s32 = fitkit.Samples(blinn100.wi, blinn100.wo, blinn100.values, dtype=jnp.float32)
    r = fitkit.fit("lambert+blinn", s32, precision="float32")
    assert r.converged, r
    assert r.params.dtype == np.float32
    assert float(r.model.lobes[1].n) == pytest.approx(100.0, rel=0.02)
    np.testing.assert_allclose(np.asarray(r.model.weights[0]), RHO, rtol=0.02)


# --- bad input --------------------------------------------------------------------------------


def test_bad_input_errors(blinn100):
    wi, wo = np.asarray(blinn100.wi), np.asarray(blinn100.wo)
    v = np.asarray(blinn100.values).copy()
    v[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite value at row 3"):
        fitkit.Samples(wi, wo, v)
    dropped = fitkit.Samples(wi, wo, v, invalid="drop")
    assert dropped.provenance.n_dropped == 1 and dropped.n_samples == N - 1
    with pytest.raises(ValueError, match="at least one sample"):
        fitkit.Samples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    zero = fitkit.Samples(wi, wo, np.zeros_like(v))
    with pytest.raises(ValueError, match="All sample values are zero"):
        fitkit.fit("lambert+blinn", zero)
    r = fitkit.fit("lambert+blinn", zero, throw=False)
    assert not r.converged and r.result_name == "all_zero_data"


def test_single_incidence_angle():
    rng = np.random.default_rng(5)
    s = synth(rng, blinn_truth(100.0), width=0.1, thetas=(30,))
    with pytest.raises(ValueError, match="single incidence angle"):
        fitkit.fit("lambert+blinn", s)
    r = fitkit.fit("lambert+blinn", s, throw=False)
    assert not r.converged and r.result == RESULTS.single_incidence._value


def test_exponent_running_off():
    """A mirror-like spike (n = 10⁷) drives the exponent to its bound: flagged, not silent."""
    rng = np.random.default_rng(6)
    s = synth(rng, blinn_truth(1e7, ks=(0.5, 0.5, 0.5)), width=3e-4, noise=0.0)
    with pytest.raises(RuntimeError, match="ran to the end of its range"):
        fitkit.fit("lambert+blinn", s)
    r = fitkit.fit("lambert+blinn", s, throw=False)
    assert not r.converged and r.result_name == "parameter_at_bound"


# --- batches --------------------------------------------------------------------------------


def test_fit_batch_strict_phase_for_the_elements_beyond_the_budget(blinn100):
    """An element whose free optimum breaks energy conservation is solved again under the constraint, in the
    batch as in fit(): the same loss, on the bound; the feasible elements keep their free optimum."""
    rng = np.random.default_rng(11)
    bright = synth(rng, blinn_truth(80.0, ks=(0.9, 0.95, 1.0)), width=0.1)  # RHO + ks > 1: infeasible
    items = [blinn100, bright, blinn100]
    res = fitkit.fit_batch("lambert+blinn", items, chunk_size=2)
    assert res.constraint_active.tolist() == [False, True, False]
    assert res.result.tolist() == [0, 0, 0]
    for i, s in enumerate(items):
        single = fitkit.fit("lambert+blinn", s)
        assert single.constraint_active == bool(res.constraint_active[i])
        assert res.loss[i] == pytest.approx(single.loss, rel=1e-8)
    assert np.max(res.max_albedo[1]) == pytest.approx(1.0, abs=1e-3) and np.all(res.max_albedo[1] <= 1 + 1e-9)


def test_fit_batch_matches_single_and_survives_poison(blinn100):
    rng = np.random.default_rng(7)
    items = [synth(rng, blinn_truth(n), width=0.1) for n in (60.0, 150.0)]
    items.insert(1, blinn100)
    batch = fitkit.Samples.stack(items)
    wi, wo, v, w = (np.asarray(a).copy() for a in (batch.wi, batch.wo, batch.values, batch.weights))
    poisoned = v[0].copy()
    poisoned[10] = np.nan
    v = np.concatenate([v, poisoned[None]])
    big = fitkit.Samples.stack(items + items[:1])
    object.__setattr__(big, "values", jnp.asarray(v))  # a NaN element, as raw texel data can hold
    res = fitkit.fit_batch("lambert+blinn", big, chunk_size=3)
    assert res.result.tolist() == [0, 0, 0, RESULTS.nonfinite_data._value]
    assert res.converged.tolist() == [True, True, True, False]
    assert "non-finite" in res.messages()[3]
    for i, s in enumerate(items):
        single = fitkit.fit("lambert+blinn", s)
        np.testing.assert_allclose(res.natural[i], single.natural, rtol=1e-6)
        assert res.loss[i] == pytest.approx(single.loss, rel=1e-8)
        np.testing.assert_allclose(res.max_albedo[i], single.max_albedo, rtol=1e-10)
    one = res.fit_result(1)
    assert one.converged and float(one.model.lobes[1].n) == pytest.approx(100.0, rel=0.02)


def test_optimistix_internals_are_the_tested_ones():
    """fitkit/_fit/_result.py is the one module that touches optimistix's and equinox's internals; on a version
    it was not written against this fails first, naming what to check (pyproject.toml pins the range)."""
    import equinox
    import optimistix

    from fitkit._fit import _result

    for package, module in (("optimistix", optimistix), ("equinox", equinox)):
        assert module.__version__.startswith(_result.TESTED[package]), (
            f"{package} {module.__version__} is not the tested {_result.TESTED[package]}: check the internals "
            "fitkit/_fit/_result.py uses (Enumeration._value, _name_to_item, _index_to_message, RESULTS.promote), "
            "then widen TESTED and the pin in pyproject.toml")
    item = _result.RESULTS.energy_violation
    assert int(_result.code_of(item)) > int(_result.code_of(_result.RESULTS.successful)) == 0
    assert _result.result_name(int(_result.code_of(item))) == "energy_violation"
    assert "max albedo above 1" in _result.result_message(int(_result.code_of(item)))
    promoted = _result.solution_code(optimistix.RESULTS.nonlinear_max_steps_reached)
    assert _result.result_name(int(promoted)) == "nonlinear_max_steps_reached"


#: the materials of test_xla_emitters_and_devices_agree (run here and in its child process)
_CHILD_DATA = """
import json
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import data_synth as ds
import fitkit
from fitkit._fit import _batch

truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.2), 0.04)],
                     np.array([[0.5, 0.4, 0.3], [3.0, 3.0, 3.0]]), channels=("r", "g", "b"))
s = ds.synthesize(truth, "cosine:n=600", noise="mult:0.01", seed=1)
blinn = fitkit.BlinnPhong(80.0)
bright = fitkit.Model([fitkit.Lambert(), blinn], np.array([[0.5, 0.4, 0.3], [0.9, 0.95, 1.0]]) / [[1.0], [float(blinn.normal_albedo())]],
                       channels=("r", "g", "b"))
items = [s, ds.synthesize(bright, "cosine:n=600", noise="mult:0.01", seed=2), s.subset(np.arange(s.n_samples) % 2 == 0)]
"""
_CHILD_FITS = _CHILD_DATA + """
r = fitkit.fit("lambert+ggx:fresnel", s, loss="cosine", throw=False)
used, submit = set(), _batch.submit_program
def recorded(*args, device=None, **kw):
    used.add(str(device))
    return submit(*args, device=device, **kw)
_batch.submit_program = recorded
out = {"params": np.asarray(r.params).tolist(), "loss": r.loss, "active": r.constraint_active,
       "devices": [str(d) for d in jax.devices()], "used": {}}
for name, devices in (("all", None), ("one", jax.devices()[:1]), ("second", jax.devices()[1:])):
    used.clear()
    b = fitkit.fit_batch("lambert+blinn", items, chunk_size=1, devices=devices)
    out["used"][name] = sorted(used)
    out[name] = {k: np.asarray(getattr(b, k)).tolist() for k in ("params", "loss", "result", "iterations",
                                                                 "constraint_active")}
print(json.dumps(out))
"""


def test_xla_emitters_and_devices_agree():
    """The suite and the command line run XLA:CPU with its LLVM IR emitters (fitkit/_xla.py); a library user's
    process has XLA's default fusion emitters. The same fits (a strict Fresnel GGX fit, a batch whose middle
    element is solved again under the constraint) in a process with the default emitters and two CPU host
    devices: the batch spread over both devices equals, bit for bit, the batch on one; and both match this
    process's fits (the option, one device)."""
    import json
    import os
    import subprocess
    import sys

    from fitkit import _xla
    from fitkit._fit import _batch

    assert _xla.FAST_COMPILE in os.environ.get("XLA_FLAGS", "").split()  # this process: the suite's option
    assert len(_batch.batch_devices()) == 1
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    proc = subprocess.run([sys.executable, "-c", _CHILD_FITS], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    child = json.loads(proc.stdout.strip().splitlines()[-1])
    # both host devices took chunks of the batch spread over them; None: the default device, uncommitted; a
    # device named alone is the one used
    assert len(child["devices"]) == 2, child
    assert child["used"] == {"all": child["devices"], "one": ["None"], "second": child["devices"][1:]}, child
    assert child["all"] == child["one"] == child["second"]
    assert child["all"]["constraint_active"] == [False, True, False]
    # the same fits here: the LLVM IR emitters, one device
    ns: dict = {}
    exec(_CHILD_DATA, ns)
    r = fitkit.fit("lambert+ggx:fresnel", ns["s"], loss="cosine", throw=False)
    b = fitkit.fit_batch("lambert+blinn", ns["items"], chunk_size=1)
    assert child["active"] and r.constraint_active  # the strict phase ran in both
    assert r.loss == pytest.approx(child["loss"], rel=1e-9)
    np.testing.assert_allclose(r.params, child["params"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(b.loss, child["one"]["loss"], rtol=1e-9)
    np.testing.assert_allclose(b.params, child["one"]["params"], rtol=1e-6, atol=1e-9)
