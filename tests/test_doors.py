"""The hostile inputs of the untrusted-files issue, rerun through the command line in a child process under
resource limits: each is one line on stderr, exit 1, no output changed, within 2 s and 500 MB.

The child runs every case through ``fitkit_cli.main.main`` in turn (one JAX import for all), under
RLIMIT_CPU (a runaway is killed) and RLIMIT_FSIZE (a header growing without bound is cut at 64 MiB),
and reports its own peak resident memory (``VmHWM``). The full-disk and device-node cases are in
tests/test_atomic.py, the fuzzing in tests/test_fuzz.py.
"""

import json
import os
import subprocess
import sys
import pytest

_CHILD = r"""
import contextlib, io, json, resource, sys, time
resource.setrlimit(resource.RLIMIT_CPU, (120, 120))
resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 2**20, 64 * 2**20))
from fitkit_cli.main import main
out = []
jax_loaded_by = []  # the cases after which JAX is loaded (a case that needs no JAX must not load it)
for name, argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    t = time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as e:
            code = e.code
    out.append([name, code, time.perf_counter() - t, err.getvalue()])
    if "jax" in sys.modules and not jax_loaded_by:
        jax_loaded_by.append(name)
# this process's own peak resident memory (VmHWM restarts at exec; wait4's ru_maxrss would count the
# pytest worker this child was forked from)
peak = next(int(line.split()[1]) * 1024 for line in open("/proc/self/status") if line.startswith("VmHWM:"))
print(json.dumps({"cases": out, "peak_bytes": peak, "jax_loaded_by": jax_loaded_by}))
"""


def _model(lobes, weights):
    return {"schema": "fitkit.model", "version": 1, "channels": ["r"], "normalization": "raw-lobes",
            "lobes": lobes, "weights": weights}


@pytest.fixture
def folder(tmp_path):
    def dump(name, doc):
        (tmp_path / name).write_text(json.dumps(doc))

    dump("lyon.json", _model([{"type": "Lyon", "params": {"n": 10.0, "gamma": 1_000_000_000}}], [[0.5]]))
    dump("poly.json", _model([{"type": "PolyLobe", "params": {"cutoff": 0.5, "coeffs": [0.0] * 100_000}}], [[0.5]]))
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    nested = '{"type": "Scaled", "params": {"scale": 1.0}, "lobe": ' * 2000 + '{"type": "BlinnPhong", "params": ' \
        '{"n": 10.0}}' + "}" * 2000  # written as text: json.dumps itself cannot nest 2000 deep
    (tmp_path / "scaled.json").write_text(json.dumps(_model(["LOBE"], [[0.5]])).replace('"LOBE"', nested))
    dump("bright.json", _model([{"type": "Lambert", "params": {}}], [[3.6]]))
    dump("negative.json", _model([{"type": "Lambert", "params": {}}], [[-0.5]]))
    dump("tiny_alpha.json", _model([{"type": "GGX", "params": {"alpha": 1e-300}}], [[0.5]]))
    rows = "\n".join(f"{t},0,{o},180,0.1" for t in (10, 30, 50) for o in (10, 40, 70))
    (tmp_path / "clean.csv").write_text("theta_i,phi_i,theta_o,phi_o,value\n" + rows + "\n")
    (tmp_path / "utf16.csv").write_text("theta_i,phi_i,theta_o,phi_o,value\n" + rows + "\n", encoding="utf-16")
    (tmp_path / "old.json").write_text("the previous model\n")
    (tmp_path / "adir").mkdir()
    os.mkfifo(tmp_path / "fifo.h")
    (tmp_path / "link.h").symlink_to(tmp_path / "old.json")
    return tmp_path


#: Refused at the door (``fitkit._door``), before JAX is loaded
DOOR_CASES = [  # (name, argv); every one must exit 1 with one line on stderr
    ("1 Lyon γ = 10⁹ export", ["export", "lyon.json", "-o", "x.h"]),
    ("1 Lyon γ = 10⁹ albedo", ["albedo", "lyon.json"]),
    ("1 polynomial of 10⁵ coefficients", ["export", "poly.json", "-o", "y.h"]),
    ("1 spec of 10 000 terms", ["fit", "clean.csv", "-m", "+".join(["blinn"] * 10_000), "-o", "old.json"]),
    ("3 output onto a FIFO", ["export", "blinn(20)", "-o", "fifo.h"]),
    ("3 output onto a symbolic link", ["export", "blinn(20)", "-o", "link.h"]),
    ("4 JSON nested 10⁵ deep", ["export", "deep.json", "-o", "z.h"]),
    ("4 2000 nested Scaled lobes", ["albedo", "scaled.json"]),
    ("5 --export into a missing folder", ["fit", "clean.csv", "-m", "lambert", "-o", "old.json", "--export",
                                          "c:nope/x.h"]),
    ("5 --name that is not an identifier", ["fit", "clean.csv", "-m", "lambert", "-o", "old.json", "--export",
                                            "c:e.h", "--name", "a b"]),
    ("5 --report in a missing folder", ["fit", "clean.csv", "-m", "lambert", "-o", "old.json", "--report",
                                        "nope/r"]),
    ("6 a negative weight (export)", ["export", "negative.json", "-o", "n.h"]),
    ("6 a negative weight (albedo)", ["albedo", "negative.json"]),
    ("6 GGX α = 1e-300", ["export", "tiny_alpha.json", "-o", "t.h"]),
    ("7 a folder as the data file", ["fit", "adir", "-m", "lambert", "-o", "u.json"]),
    ("7 a 5000-character symbol name", ["export", "blinn(20)", "-o", "g.glsl", "--name", "a" * 5000]),
    ("7 a Unicode digit in a spec", ["export", "poly\u0663", "-o", "p.h"]),
]
#: Refused once the lobes are built (the physics check) or the data read (the readers load JAX)
BUILT_CASES = [
    ("warm-up: a lobe string of a negative exponent (loads JAX)", ["export", "blinn(-3)", "-o", "w.h"]),
    ("6 max albedo 3.6", ["export", "bright.json", "-o", "b.h"]),
    ("7 UTF-16 text named .csv", ["fit", "utf16.csv", "-m", "lambert", "-o", "u.json"]),
]
CASES = DOOR_CASES + BUILT_CASES


def _snapshot(folder):
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink():
            out[p.name] = ("link", os.readlink(p))
        elif p.is_fifo():
            out[p.name] = ("fifo",)
        elif p.is_file():
            out[p.name] = ("file", p.read_bytes())
        else:
            out[p.name] = ("dir",)
    return out


def test_each_hostile_input_is_one_line_within_bounds(folder, tmp_path_factory):
    before = _snapshot(folder)
    logs = tmp_path_factory.mktemp("logs")
    with open(logs / "out", "w") as out, open(logs / "err", "w") as err:
        child = subprocess.Popen([sys.executable, "-c", _CHILD, json.dumps(CASES)], cwd=folder, text=True,
                                 stdout=out, stderr=err, env=os.environ.copy())
        child.wait()
    assert child.returncode == 0, (logs / "err").read_text()[-3000:]
    report = json.loads((logs / "out").read_text().strip().splitlines()[-1])
    results = report["cases"]
    assert [r[0] for r in results] == [c[0] for c in CASES]
    problems = []
    for name, code, seconds, text in results:
        lines = text.strip().splitlines()
        if code != 1 or len(lines) != 1 or len(lines[0]) > 400:
            problems.append(f"{name}: exit {code}, stderr {text[:300]!r}")
        elif not name.startswith("warm-up") and seconds > 2.0:
            problems.append(f"{name}: {seconds:.2f} s")
    assert not problems, "\n".join(problems)
    # the door cases answered without loading JAX: the first case after which it is loaded is the warm-up
    assert report["jax_loaded_by"] == [BUILT_CASES[0][0]], report["jax_loaded_by"]
    assert _snapshot(folder) == before  # no output written, replaced or removed
    assert report["peak_bytes"] <= 500 * 2**20, f"peak resident memory {report['peak_bytes'] / 2**20:.0f} MB"
