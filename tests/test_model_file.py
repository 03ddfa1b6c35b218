"""Versioned JSON model files: round trip, validation messages, atomic writes."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import fitkit


def model():
    lobes = [fitkit.Lambert(), fitkit.PolyLobe([0.0, 0.4, 1.0], 0.9),
             fitkit.SchlickFresnel(fitkit.BlinnPhong(50.0), 0.04), fitkit.GGX(0.3), fitkit.Lyon(30.0),
             fitkit.Beckmann(0.2, masking="vcavity")]
    return fitkit.Model(lobes, np.array([[0.5, 0.3, 0.2], [0.1, 0.1, 0.1], [0.2, 0.2, 0.3], [0.05] * 3, [0.01] * 3,
                                         [0.02] * 3]),
                        channels=("r", "g", "b"))


def test_round_trip(tmp_path):
    m = model()
    path = tmp_path / "m.json"
    fitkit.save_model(m, path)
    back = fitkit.load_model(path)
    wi = jnp.array([[0.3, 0.1, 0.948], [0.0, 0.0, 1.0]])
    wi = wi / jnp.linalg.norm(wi, axis=1, keepdims=True)
    wo = jnp.array([[-0.2, 0.0, 0.9798], [0.6, 0.0, 0.8]])
    np.testing.assert_array_equal(np.asarray(back(wi, wo)), np.asarray(m(wi, wo)))
    d = json.loads(path.read_text())
    assert d["schema"] == "fitkit.model" and d["version"] == 1
    assert d["spec"] == "lambert+poly2+blinn:fresnel+ggx+lyon+beckmann:vcavity" and d["channels"] == ["r", "g", "b"]
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]  # no temporary left behind


def test_fit_result_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    wi = np.tile([np.sin(0.5), 0, np.cos(0.5)], (200, 1))
    wi[::2] = [np.sin(0.2), 0, np.cos(0.2)]
    ct = rng.uniform(0.1, 1, 200)
    wo = np.stack([np.sqrt(1 - ct**2), np.zeros(200), ct], axis=-1)
    truth = fitkit.Model([fitkit.Lambert(), fitkit.BlinnPhong(20.0)], np.array([[0.4], [0.1]]))
    s = fitkit.Samples(wi, wo, np.asarray(truth(jnp.asarray(wi), jnp.asarray(wo))), source="synthetic")
    r = fitkit.fit("lambert+blinn", s)
    path = tmp_path / "fit.json"
    r.save(path)
    d = json.loads(path.read_text())
    assert d["diagnostics"]["converged"] is True and d["source_hash"].startswith("sha256:")
    assert d["source"] == "synthetic" and len(d["diagnostics"]["stderr"]) == len(r.natural)
    back = fitkit.load_model(path)
    np.testing.assert_allclose(np.asarray(back.weights), np.asarray(r.model.weights))
    assert fitkit.model_from_dict(fitkit.model_to_dict(r)).channels == r.model.channels


def _nested(lobe, depth):
    for _ in range(depth):
        lobe = {"type": "Scaled", "params": {"scale": 1.0}, "lobe": lobe}
    return lobe


@pytest.mark.parametrize("edit,field", [
    (lambda d: d.update(schema="other"), "schema"),
    (lambda d: d.update(version=99), "version"),
    (lambda d: d.pop("lobes"), "lobes"),
    (lambda d: d["lobes"][1].update(type="Nope"), "lobes[1].type"),
    (lambda d: d["lobes"][1]["params"].pop("cutoff"), "lobes[1].params"),
    (lambda d: d["lobes"][1]["params"].update(cutoff=1.5), "lobes[1]"),
    (lambda d: d["weights"][0].pop(), "weights[0]"),
    (lambda d: d["weights"][2].__setitem__(1, "x"), "weights[2][1]"),
    (lambda d: d.update(channels=[]), "channels"),
    (lambda d: d.update(spec="lamb"), "spec"),
    # untrusted input: sizes and ranges checked before anything is built (each bounds the work of a later step)
    (lambda d: d["lobes"][4]["params"].update(gamma=10**9), "lobes[4].params.gamma"),
    (lambda d: d["lobes"][2]["lobe"]["params"].update(n=1e308), "lobes[2].lobe.params.n"),
    (lambda d: d["lobes"][3]["params"].update(alpha=1e-300), "lobes[3].params.alpha"),
    (lambda d: d["lobes"][1]["params"].update(coeffs=[0.5] * 100_000), "lobes[1].params.coeffs"),
    (lambda d: d["weights"][0].__setitem__(1, -0.2), "weights[0][1]"),
    (lambda d: d.update(lobes=d["lobes"] * 20, weights=d["weights"] * 20), "lobes"),
    (lambda d: d["lobes"].__setitem__(0, _nested(d["lobes"][0], 4)), "lobes[0].lobe.lobe.lobe.lobe"),
])
def test_bad_files_name_file_and_field(tmp_path, edit, field):
    d = fitkit.model_to_dict(model())
    edit(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError) as info:
        fitkit.load_model(path)
    assert str(path) in str(info.value) and f"field '{field}'" in str(info.value)


def test_not_json_and_nan(tmp_path):
    path = tmp_path / "x.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not a valid JSON model file"):
        fitkit.load_model(path)
    d = json.dumps(fitkit.model_to_dict(model())).replace("0.5", "NaN", 1)
    path.write_text(d)
    with pytest.raises(ValueError, match=str(path)):
        fitkit.load_model(path)


def test_deep_and_huge_files_fail_in_one_line(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match="nested too deeply") as info:
        fitkit.load_model(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    path.write_text(" " * (2 << 20) + "{}")
    with pytest.raises(ValueError, match="at most 1048576 bytes"):
        fitkit.load_model(path)


def test_the_door_knows_every_lobe_type_and_its_fields():
    """The door's file forms (checked before JAX is loaded) name exactly the lobe types the loader builds, and
    each form's fields are the constructor's: every type written and read back from a canonical instance."""
    from fitkit._door.model_file import FILE_FORMS
    from fitkit._families import FAMILIES

    assert set(FILE_FORMS) == {f.cls.__name__ for f in FAMILIES.values()} | {"SchlickFresnel", "Scaled"}
    for fam in FAMILIES.values():
        degree = 3 if fam.has_degree else None
        lobe = fam.lobe(jnp.asarray(fam.canonical(degree)), degree)
        for wrapped in (lobe, fitkit.SchlickFresnel(lobe, 0.04), fitkit.Scaled(lobe, 2.0)):
            model = fitkit.Model([wrapped], np.ones((1, 1)))
            back = fitkit.model_from_dict(fitkit.model_to_dict(model))
            assert fitkit.model_to_dict(back)["lobes"] == fitkit.model_to_dict(model)["lobes"], fam.name
