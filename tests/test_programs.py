"""Sample buckets (fitkit/_fit/_programs.py): a fit's samples are padded with zero-weight rows to a few sizes,
so files of similar size share one compiled program; the padding, and any other zero-weight row, changes no fit."""

import numpy as np
import pytest

import data_synth as ds
import fitkit
# private on purpose: the bucket sizes and the padding the programs are keyed by
from fitkit._fit._programs import bucket, pad_samples


def test_buckets_are_few_and_tight():
    sizes = {bucket(n) for n in range(1, 20_001)}
    # 64, 96, 128, 192, …, 16384, 24576: two per octave
    assert sorted(sizes) == sorted({64 * 2**k for k in range(9)} | {96 * 2**k for k in range(9)})
    for n in range(1, 20_001):
        b = bucket(n)
        assert b >= n and bucket(b) == b  # a padded set is its own bucket: padding twice adds nothing
        assert b == 64 or b <= 1.5 * n  # at most half again as many rows as samples


def test_padding_rows_are_ignored_by_the_data_check_and_the_fit():
    truth = fitkit.Model([fitkit.Lambert(), fitkit.BlinnPhong(40.0)], np.array([[0.5, 0.4, 0.3], [0.3, 0.3, 0.3]]),
                         channels=("r", "g", "b"))
    s = ds.synthesize(truth, "cosine:n=1000", noise="mult:0.01", seed=5)
    wi, wo, y, w = pad_samples(np.asarray(s.wi), np.asarray(s.wo), np.asarray(s.values), np.asarray(s.weights))
    assert y.shape == (1024, 3) and np.all(w[1000:] == 0) and np.all(wi[1000:] == [0.0, 0.0, 1.0])
    # 500 more rows at zero weight, with values far from the data's: the 1536-sample program, the same fit
    rng = np.random.default_rng(0)
    extra = rng.normal(size=(500, 3))
    extra[:, 2] = np.abs(extra[:, 2]) + 0.1
    extra /= np.linalg.norm(extra, axis=1, keepdims=True)
    padded = fitkit.Samples(np.concatenate([s.wi, extra]), np.concatenate([s.wo, extra[::-1]]),
                            np.concatenate([s.values, np.full((500, 3), 1e3)]),
                            np.concatenate([s.weights, np.zeros(500)]), channels=s.channels)
    a, b = fitkit.fit("lambert+blinn", s), fitkit.fit("lambert+blinn", padded)
    assert a.converged and b.converged
    assert b.loss == pytest.approx(a.loss, rel=1e-9)
    np.testing.assert_allclose(b.params, a.params, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(b.max_albedo, a.max_albedo, rtol=1e-9)
    # a data problem in a weighted row is still seen through the padding: all-zero values
    zero = fitkit.Samples(s.wi, s.wo, np.zeros_like(np.asarray(s.values)), s.weights, channels=s.channels)
    with pytest.raises(ValueError, match="zero"):
        fitkit.fit("lambert+blinn", zero)


def test_small_batches_share_one_program_per_power_of_two():
    """A batch smaller than its chunk size is chunked to the smallest power of two that holds it (padded lanes
    repeat an element): batches of 5 to 8 materials run one compiled free program, and each element's fit is
    the same in every batch it is part of."""
    # private on purpose: the batch's free-phase program, whose compiled calls are keyed by shapes
    from fitkit._fit._batch import _free_vmapped

    truth = fitkit.Model([fitkit.Lambert(), fitkit.BlinnPhong(40.0)], np.array([[0.5, 0.4, 0.3], [0.3, 0.3, 0.3]]),
                         channels=("r", "g", "b"))
    items = [ds.synthesize(truth, "cosine:n=200", noise="mult:0.01", seed=k) for k in range(8)]
    before = set(_free_vmapped._calls)
    fits = {B: fitkit.fit_batch("lambert+blinn", items[:B]) for B in (5, 6, 7, 8)}
    new = [key for key in _free_vmapped._calls if key not in before]
    width = [shapes[0][0][0] for _, _, _, shapes, *_ in new]  # a key's shapes: ((shape, dtype), ...) per argument
    assert len(new) <= 1 and width in ([], [8]), new
    for B, r in fits.items():
        assert r.params.shape[0] == B and np.all(r.result == 0)
        np.testing.assert_array_equal(r.params, fits[8].params[:B])
        np.testing.assert_array_equal(r.loss, fits[8].loss[:B])
