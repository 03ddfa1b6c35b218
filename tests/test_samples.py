"""Samples: validation at the boundary, policies for negative and invalid values."""

import numpy as np
import pytest

import fitkit


def _data(n=10, c=3, seed=0):
    rng = np.random.default_rng(seed)
    ti = rng.uniform(0, 1.2, n)
    to = rng.uniform(0, 1.2, n)
    pi_ = np.zeros(n)
    po = rng.uniform(0, 2 * np.pi, n)
    return ti, pi_, to, po, rng.uniform(0.1, 1.0, (n, c))


class TestConstruction:
    def test_from_angles_radians_and_degrees_agree(self):
        ti, pi_, to, po, v = _data()
        a = fitkit.Samples.from_angles(ti, pi_, to, po, v)
        b = fitkit.Samples.from_angles(np.rad2deg(ti), pi_, np.rad2deg(to), np.rad2deg(po), v, degrees=True)
        np.testing.assert_allclose(np.asarray(a.wi), np.asarray(b.wi), rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(np.asarray(a.wo), np.asarray(b.wo), rtol=1e-14, atol=1e-15)
        assert a.n_samples == 10 and a.n_channels == 3

    def test_angles_round_trip(self):
        ti, pi_, to, po, v = _data()
        s = fitkit.Samples.from_angles(ti, pi_, to, po, v)
        ti2, _, to2, _ = s.angles()
        np.testing.assert_allclose(ti2, ti, atol=1e-12)
        np.testing.assert_allclose(to2, to, atol=1e-12)

    def test_one_dimensional_values_become_one_channel(self):
        ti, pi_, to, po, v = _data()
        s = fitkit.Samples.from_angles(ti, pi_, to, po, v[:, 0], channels=["y"])
        assert s.values.shape == (10, 1) and s.channels == ("y",)

    def test_float64_by_default_float32_on_request(self):
        ti, pi_, to, po, v = _data()
        assert fitkit.Samples.from_angles(ti, pi_, to, po, v).values.dtype == np.float64
        s32 = fitkit.Samples.from_angles(ti, pi_, to, po, v, dtype=np.float32)
        assert s32.values.dtype == np.float32


class TestValidation:
    def test_empty(self):
        with pytest.raises(ValueError, match="at least one sample"):
            fitkit.Samples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 1)))

    def test_shape_mismatch_names_field(self):
        with pytest.raises(ValueError, match="'wi'"):
            fitkit.Samples(np.zeros((4, 2)), np.zeros((4, 3)), np.zeros(4))
        with pytest.raises(ValueError, match="rows to match"):
            fitkit.Samples(np.tile([0, 0, 1.0], (4, 1)), np.tile([0, 0, 1.0], (5, 1)), np.zeros(4))

    def test_nan_row_is_named(self):
        ti, pi_, to, po, v = _data()
        v[3, 1] = np.nan
        with pytest.raises(ValueError, match="row 3"):
            fitkit.Samples.from_angles(ti, pi_, to, po, v, source="scan.csv")

    def test_nan_row_dropped_and_counted(self):
        ti, pi_, to, po, v = _data()
        v[3, 1] = np.nan
        s = fitkit.Samples.from_angles(ti, pi_, to, po, v, invalid="drop")
        assert s.n_samples == 9 and s.provenance.n_dropped == 1

    def test_below_horizon(self):
        ti, pi_, to, po, v = _data()
        to[2] = 2.0
        with pytest.raises(ValueError, match="above the horizon"):
            fitkit.Samples.from_angles(ti, pi_, to, po, v)

    def test_non_unit_direction(self):
        wi = np.tile([0.0, 0.0, 2.0], (3, 1))
        with pytest.raises(ValueError, match="unit vectors"):
            fitkit.Samples(wi, wi, np.ones(3))

    def test_source_in_message(self):
        with pytest.raises(ValueError, match="^my_scan.csv: "):
            fitkit.Samples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 1)), source="my_scan.csv")

    @pytest.mark.parametrize("kw", [{"negative": "ignore"}, {"invalid": "skip"}])
    def test_bad_policy(self, kw):
        ti, pi_, to, po, v = _data()
        with pytest.raises(ValueError, match="must be one of"):
            fitkit.Samples.from_angles(ti, pi_, to, po, v, **kw)

    def test_negative_weights(self):
        ti, pi_, to, po, v = _data()
        w = np.ones(10)
        w[4] = -1
        with pytest.raises(ValueError, match="'weights'"):
            fitkit.Samples.from_angles(ti, pi_, to, po, v, w)


class TestNegativePolicy:
    def _neg(self):
        ti, pi_, to, po, v = _data()
        v[1, 0] = -0.01
        v[5, 2] = -0.02
        return ti, pi_, to, po, v

    def test_clamp_is_default_and_counted(self):
        s = fitkit.Samples.from_angles(*self._neg())
        assert s.provenance.n_negative == 2 and s.n_samples == 10
        assert float(np.asarray(s.values).min()) >= 0.0

    def test_drop(self):
        s = fitkit.Samples.from_angles(*self._neg(), negative="drop")
        assert s.n_samples == 8 and s.provenance.n_dropped == 2

    def test_error(self):
        with pytest.raises(ValueError, match="non-negative"):
            fitkit.Samples.from_angles(*self._neg(), negative="error")

    def test_keep(self):
        s = fitkit.Samples.from_angles(*self._neg(), negative="keep")
        assert float(np.asarray(s.values).min()) == pytest.approx(-0.02)

    def test_subset(self):
        s = fitkit.Samples.from_angles(*_data())
        sub = s.subset(np.arange(10) % 2 == 0)
        assert sub.n_samples == 5
        np.testing.assert_array_equal(np.asarray(sub.values), np.asarray(s.values)[::2])
