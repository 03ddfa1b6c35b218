"""Fuzzing the doors (issue 16): every format fitkit reads, mutated — bit flips, truncations, insertions, huge
numbers, deep nesting — must load or fail with one line naming the file, within bounded time and memory.

A short budget here (derandomized: the same examples every run); a long one in benchmarks/fuzz_readers.py.
Accepted outcomes: the reader returns (then every value is finite), or raises ``ValueError`` (``FormatError``
is one) or ``OSError`` whose message is one line naming the file. Anything else — an ``IndexError``, a
``RecursionError``, a ``MemoryError``, a NaN let through — fails.
"""

import json
import os
import pathlib
import time
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import data_synth as ds
import fitkit
import fitkit.io

from .helpers import write_tensor_file

#: FITKIT_FUZZ_SCALE multiplies every budget and draws new examples (benchmarks/fuzz_readers.py); the suite's
#: run (scale 1) is derandomized: the same examples every time
SCALE = max(1, int(os.environ.get("FITKIT_FUZZ_SCALE", "1")))
SETTINGS = dict(deadline=None, derandomize=SCALE == 1, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
#: per example: seconds and bytes (tracemalloc counts NumPy's buffers) a reader may use on a mutated file
MAX_SECONDS = 5.0
MAX_BYTES = 500 * 2**20


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    """Valid files of every format (bytes), written by fitkit's own writers."""
    folder = tmp_path_factory.mktemp("seeds")
    s = ds.synthesize("plastic", "cosine:n=40", noise="mult:0.01", seed=1)
    fitkit.io.write_csv(folder / "a.csv", s)
    fitkit.io.write_cornell(folder / "a.brdf", s, wavelengths=(450.0, 550.0, 650.0))
    model = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.PolyLobe([0.0, 0.3, 1.0], 0.9), 0.04)],
                         np.array([[0.3, 0.2, 0.1], [0.1, 0.1, 0.1]]), channels=("r", "g", "b"))
    fitkit.save_model(model, folder / "m.json")
    out = {ext: (folder / f"a{ext}" if ext != ".json" else folder / "m.json").read_bytes()
           for ext in (".csv", ".brdf", ".json")}
    # the database formats fitkit reads but does not write: ASTM and ALTA text of the same samples, and a
    # small RGL tensor file (two incidences, an 8 × 8 table, a 16 × 16 VNDF)
    ti, pi_, to, po = s.angles(degrees=False)
    rows = np.column_stack([ti, pi_, to, po, np.asarray(s.values)])
    out[".astm"] = ("SAMPLE_NAME fuzz\nNUM_POINTS %d\nVARS theta_i,phi_i,theta_s,phi_s,R,G,B\n\n" % len(rows)
                    + "\n".join(",".join(repr(float(x)) for x in r) for r in rows) + "\n").encode()
    out[".alta"] = ("#DIM 4 3\n#PARAM_IN SPHERICAL_TL_PL_TV_PV\n#PARAM_OUT RGB_COLOR\n#VS 0\n"
                    + "\n".join(" ".join(repr(float(x)) for x in r) for r in rows) + "\n").encode()
    rng = np.random.default_rng(0)
    tables = {"theta_i": np.array([0.0, 0.6], np.float32), "phi_i": np.zeros(1, np.float32),
              "ndf": np.ones((2, 16), np.float32), "sigma": np.ones((2, 16), np.float32),
              "vndf": rng.uniform(0.5, 1.0, (1, 2, 16, 16)).astype(np.float32),
              "rgb": rng.uniform(0.0, 1.0, (1, 2, 3, 8, 8)).astype(np.float32),
              "jacobian": np.ones(1, np.uint8), "description": np.frombuffer(b"fuzz", np.uint8)}
    out[".bsdf"] = write_tensor_file(folder / "a.bsdf", tables).read_bytes()
    return out


def mutations(max_ops=4):
    op = st.one_of(
        st.tuples(st.just("flip"), st.floats(0, 1), st.integers(0, 7)),
        st.tuples(st.just("truncate"), st.floats(0, 1)),
        st.tuples(st.just("insert"), st.floats(0, 1), st.binary(min_size=1, max_size=16)),
        st.tuples(st.just("insert"), st.floats(0, 1), st.sampled_from([b"1e308", b"-1e400", b"nan", b"inf", b"\x00",
                                                                       b"99999999999999999999", b"\n", b",", b"["])),
        st.tuples(st.just("duplicate"), st.floats(0, 1), st.floats(0, 1)),
    )
    return st.lists(op, min_size=1, max_size=max_ops)


def mutate(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for o in ops:
        at = int(o[1] * len(b)) if b else 0
        if o[0] == "flip" and b:
            b[min(at, len(b) - 1)] ^= 1 << o[2]
        elif o[0] == "truncate":
            del b[at:]
        elif o[0] == "insert":
            b[at:at] = o[2]
        elif o[0] == "duplicate" and b:  # a repeated run of lines or records
            end = min(len(b), at + 1 + int(o[2] * 200))
            b[at:at] = b[at:end]
    return bytes(b)


def check_outcome(path: pathlib.Path, load):
    """Run ``load(path)`` under the time and memory bounds; the outcome must be an accepted one."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        result = load(path)
    except (ValueError, OSError) as err:
        message = str(err)
        assert path.name in message, f"{type(err).__name__} does not name the file: {message!r}"
        assert "\n" not in message.strip(), f"not one line: {message!r}"
        result = None
    finally:
        elapsed = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert elapsed < MAX_SECONDS, f"{path.name}: {elapsed:.1f} s"
    assert peak < MAX_BYTES, f"{path.name}: {peak / 2**20:.0f} MB"
    return result


def _samples_are_finite(s):
    for a in (s.wi, s.wo, s.values, s.weights):
        assert np.all(np.isfinite(np.asarray(a)))


@pytest.mark.parametrize("ext", [".csv", ".brdf", ".astm", ".alta", ".bsdf"])
@settings(max_examples=120 * SCALE, **SETTINGS)
@given(ops=mutations())
def test_mutated_measurement_files(tmp_path, seeds, ext, ops):
    path = tmp_path / f"fuzzed{ext}"
    path.write_bytes(mutate(seeds[ext], ops))
    s = check_outcome(path, fitkit.io.read)
    if s is not None:
        _samples_are_finite(s)


@settings(max_examples=150 * SCALE, **SETTINGS)
@given(ops=mutations())
def test_mutated_model_files(tmp_path, seeds, ops):
    path = tmp_path / "fuzzed.json"
    path.write_bytes(mutate(seeds[".json"], ops))
    model = check_outcome(path, fitkit.load_model)
    if model is not None:
        assert np.all(np.isfinite(np.asarray(model.weights))) and np.all(np.asarray(model.weights) >= 0)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**30, 10**30) | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=20)


@settings(max_examples=120 * SCALE, **SETTINGS)
@given(value=json_values, where=st.sampled_from(["root", "lobe", "params", "weights"]))
def test_model_files_with_arbitrary_json_in_place(tmp_path, seeds, value, where):
    """Valid model files with one part replaced by arbitrary JSON (wrong types, huge integers, nesting)."""
    d = json.loads(seeds[".json"])
    if where == "root":
        d = value
    elif where == "lobe":
        d["lobes"][1] = value
    elif where == "params":
        d["lobes"][1]["params"] = value
    else:
        d["weights"] = value
    path = tmp_path / "fuzzed.json"
    path.write_text(json.dumps(d))
    check_outcome(path, fitkit.load_model)


@pytest.mark.parametrize("depth", [50, 2000, 100_000])
def test_deep_nesting(tmp_path, seeds, depth):
    """Nested Scaled wrappers and plain nested lists: one line, whatever the depth."""
    d = json.loads(seeds[".json"])
    lobe = json.dumps(d["lobes"][0])
    d["lobes"][0] = "DEEP"
    deep = '{"type": "Scaled", "params": {"scale": 1.0}, "lobe": ' * depth + lobe + "}" * depth
    text = json.dumps(d).replace('"DEEP"', deep) if depth <= 5000 else "[" * depth + "]" * depth
    path = tmp_path / "deep.json"
    path.write_text(text)
    assert check_outcome(path, fitkit.load_model) is None


def test_mutated_merl_headers_and_sizes(tmp_path):
    """MERL binaries (34 MB, so few examples): header bit flips, truncations, trailing bytes, one flipped value."""
    seed = tmp_path / "seed.binary"
    fitkit.io.write_merl(seed, fitkit.Lambert())
    data = seed.read_bytes()
    rng = np.random.default_rng(0)
    cases = [data[:12 + 8 * int(rng.integers(0, 1000))], data + b"\x00" * 8, data[:7]]
    for bit in (0, 13, 30, 63, 90):
        b = bytearray(data)
        b[bit // 8] ^= 1 << (bit % 8)
        cases.append(bytes(b))
    b = bytearray(data)
    b[12 + 8 * 1000 + 7] ^= 0x7F  # a stored double's exponent: a huge or non-finite value
    cases.append(bytes(b))
    for k, case in enumerate(cases):
        path = tmp_path / f"fuzzed{k}.binary"
        path.write_bytes(case)
        s = check_outcome(path, lambda p: fitkit.io.read(p))
        if s is not None:
            _samples_are_finite(s)
