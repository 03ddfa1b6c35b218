"""Shared test helpers: independent (scipy) reference integrals, direction sets, tensor files, report checks."""

import json
import math
import pathlib
import re
import shutil
import subprocess

import numpy as np
from scipy import integrate


def seed_normal_albedo_reference(p, u0=None):
    """2π ∫₀^{π/2} p(cos(α/2)) cos α sin α dα by adaptive quadrature in α (seed eq. 2).

    Independent of fitkit's closed forms: the integrand is in the seed's own variable
    α, and ``points`` splits the interval at the cutoff α = 2·arccos(u0).
    """
    def integrand(a):
        return p(math.cos(a / 2)) * math.cos(a) * math.sin(a)

    points = None
    if u0 is not None and 2 * math.acos(min(max(u0, 0.0), 1.0)) < math.pi / 2:
        points = [2 * math.acos(u0)]
    # Split near the origin too, where sharp lobes live.
    brk = sorted({*(points or []), 1e-3, 1e-2, 0.05, 0.2})
    total, lo = 0.0, 0.0
    for hi in brk + [math.pi / 2]:
        val, _ = integrate.quad(integrand, lo, hi, epsabs=0.0, epsrel=1e-13, limit=400)
        total += val
        lo = hi
    return 2 * math.pi * total


def uniform_hemisphere(rng, n):
    z = rng.uniform(1e-4, 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def direction(theta, phi=0.0):
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])


def albedo_reference(f, theta_i, peak_theta=None):
    """∫ f(wi, wo) cos θo dωo over the hemisphere by nested scipy quadrature in (θo, φo).

    Independent of fitkit's peak-following quadrature (different frame and method).
    φo is split at π, where the in-plane highlight sits; θo at the highlight.
    """
    wi = direction(theta_i)

    def inner(theta_o):
        def g(phi_o):
            return f(wi, direction(theta_o, phi_o)) * math.cos(theta_o) * math.sin(theta_o)
        tot = 0.0
        for a, b in ((0.0, math.pi * 0.9), (math.pi * 0.9, math.pi)):
            v, _ = integrate.quad(g, a, b, epsabs=0.0, epsrel=1e-11, limit=200)
            tot += v
        return 2 * tot

    pts = [peak_theta if peak_theta is not None else theta_i]
    total, lo = 0.0, 0.0
    for hi in sorted(p for p in pts if 0 < p < math.pi / 2) + [math.pi / 2]:
        v, _ = integrate.quad(inner, lo, hi, epsabs=0.0, epsrel=1e-10, limit=200)
        total += v
        lo = hi
    return total


def max_albedo_grid(model, thetas_deg=(*range(0, 89), 89.5, 89.9), n_mu=256, n_phi=512):
    """max over θi of the directional albedo of ``model`` per channel, by a product rule of its own.

    Independent of ``fitkit.max_albedo`` (which follows the peak with an adaptive quadrature): for each
    θi, ∫ f cos θo dωo = ∫₀¹ ∫₀^2π f μ dφ dμ with Gauss–Legendre nodes in μ = cos θo and the trapezoid
    (spectrally accurate for a periodic integrand) in φ. Returns (max per channel, θi of the maximum, degrees).
    """
    import jax.numpy as jnp

    x, wx = np.polynomial.legendre.leggauss(n_mu)
    mu, w_mu = 0.5 * (x + 1.0), 0.5 * wx
    phi = (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)
    s = np.sqrt(1 - mu**2)
    wo = np.stack(np.broadcast_arrays(s[:, None] * np.cos(phi), s[:, None] * np.sin(phi), mu[:, None]), -1)
    wo = wo.reshape(-1, 3)
    weight = np.repeat(w_mu * mu, n_phi) * (2 * np.pi / n_phi)
    best, where = None, None
    for t in thetas_deg:
        wi = np.broadcast_to(direction(math.radians(t)), wo.shape)
        a = np.asarray(model(jnp.asarray(wi), jnp.asarray(wo))).T @ weight
        if best is None:
            best, where = a, np.full(a.shape, t)
        else:
            where = np.where(a > best, t, where)
            best = np.maximum(best, a)
    return best, where


# Independent scalar (math-module) formulas, for references that must not reuse fitkit's code.
def ref_halfway_cos(wi, wo):
    h = wi + wo
    return h[2] / math.sqrt(h @ h)


def ref_blinn(n):
    return lambda wi, wo: max(ref_halfway_cos(wi, wo), 0.0) ** n


def ref_phong(n):
    def f(wi, wo):
        r = np.array([-wi[0], -wi[1], wi[2]])
        return max(float(r @ wo), 0.0) ** n
    return f


def ref_ggx(alpha):
    def f(wi, wo):
        u = ref_halfway_cos(wi, wo)
        a2 = alpha * alpha
        d = a2 / (math.pi * ((a2 - 1) * u * u + 1) ** 2)

        def lam(c):
            return 0.5 * (math.sqrt(1 + a2 * (1 - c * c) / (c * c)) - 1)

        g = 1 / (1 + lam(wi[2]) + lam(wo[2]))
        return d * g / (4 * wi[2] * wo[2])
    return f


def gonio_directions(rng, n, width=0.3, thetas=(10, 20, 30, 40, 50, 60, 70)):
    """Gonioreflectometer-like directions: fixed θi (degrees), half of wo uniform, half with the
    halfway vector within 3·``width`` rad of the normal (around the mirror direction)."""
    ti = np.radians(rng.choice(thetas, n))
    wi = np.stack([np.sin(ti), np.zeros(n), np.cos(ti)], axis=-1)
    m = n // 2
    ct = rng.uniform(0.05, 1.0, m)
    po = rng.uniform(0, 2 * np.pi, m)
    wo1 = np.stack([np.sqrt(1 - ct**2) * np.cos(po), np.sqrt(1 - ct**2) * np.sin(po), ct], axis=-1)
    th = rng.uniform(0, 3 * width, 4 * (n - m))
    ph = rng.uniform(0, 2 * np.pi, th.size)
    h = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)
    wi_r = np.repeat(wi[m:], 4, axis=0)
    wo2 = 2 * np.sum(wi_r * h, axis=-1, keepdims=True) * h - wi_r
    ok = np.flatnonzero(wo2[:, 2] > 0.05)[: n - m]
    assert ok.size == n - m
    return wi, np.concatenate([wo1, wo2[ok]])


def write_tensor_file(path, fields, *, magic=b"tensor_file\x00", version=(1, 0), offsets=None):
    """A Mitsuba/RGL tensor file from named NumPy arrays (Mitsuba's layout, ``src/core/tensor.cpp``).

    Written here, independently of fitkit's reader, to build valid and malformed variants:
    ``offsets`` overrides the data offset of named fields.
    """
    import struct

    codes = {np.dtype("uint8"): 1, np.dtype("int8"): 2, np.dtype("uint16"): 3, np.dtype("int16"): 4,
             np.dtype("uint32"): 5, np.dtype("int32"): 6, np.dtype("uint64"): 7, np.dtype("int64"): 8,
             np.dtype("float16"): 9, np.dtype("float32"): 10, np.dtype("float64"): 11}
    items = [(name, np.ascontiguousarray(arr)) for name, arr in fields.items()]
    header_size = 12 + 2 + 4 + sum(2 + len(n.encode()) + 2 + 1 + 8 + 8 * a.ndim for n, a in items)
    offset, blobs, entries = header_size, [], b""
    for name, arr in items:
        offset = (offset + 7) // 8 * 8
        blobs.append((offset, arr.tobytes()))
        at = (offsets or {}).get(name, offset)
        raw = name.encode()
        entries += struct.pack("<H", len(raw)) + raw + struct.pack("<HBQ", arr.ndim, codes[arr.dtype], at)
        entries += struct.pack(f"<{arr.ndim}Q", *arr.shape)
        offset += arr.nbytes
    out = bytearray(magic + bytes(version) + struct.pack("<I", len(items)) + entries)
    for at, blob in blobs:
        out += b"\x00" * (at - len(out))
        out += blob
    with open(path, "wb") as fh:
        fh.write(bytes(out))
    return path


# -- the HTML report: its files, and the page in a real browser -----------------------------------------------

ARTIFACTS = pathlib.Path(__file__).resolve().parents[1] / "test-artifacts"
CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if pathlib.Path("/usr/bin/chromium").exists() else None)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def check_report_files(index: pathlib.Path):
    """Every image of a report a PNG, every link a file, no temporary left; each colour scale within its data;
    the model named in full. Returns report.json."""
    text = index.read_text(encoding="utf-8")
    srcs = re.findall(r"<img src='([^']+)'", text)
    assert len(srcs) >= 9
    for src in srcs:
        p = index.parent / src
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", src
    for href in re.findall(r"href='([^']+)'", text):
        assert (index.parent / href).is_file(), href
    assert not list(index.parent.glob(".*")), "temporary files left behind"
    numbers = json.loads((index.parent / "report.json").read_text())
    # every colour scale spans its data (computed, not a screenshot): the residual scale within the residuals'
    # range, the θh×θd scale over their 2nd–98th percentiles with most of the image above its bottom colour
    res = numbers["scales"]["residuals"]
    assert 0 < res["scale"] <= res["abs_max_data"] + 1e-12
    hd = numbers["scales"]["halfdiff"]
    lo, hi = hd["log10_range"]
    assert lo <= hd["p2_p98"][0] and hd["p2_p98"][1] <= hi and hd["fraction_at_bottom"] < 0.5
    if "fit" in numbers:  # the model named in full: its spec, then every lobe with its parameters
        assert f"Model: <code>{numbers['fit']['spec']}: " in text
    return numbers


def open_in_chromium(index: pathlib.Path, tmp_path: pathlib.Path, screenshot: pathlib.Path):
    """Load a report in headless Chromium: the page's own check ran, no broken image, no page or console error;
    a screenshot is saved under test-artifacts/."""
    import pytest

    if CHROMIUM is None:
        pytest.skip("headless Chromium not installed (Debian: apt-get install -y chromium)")
    profile = tmp_path / "chromium-profile"
    url = index.resolve().as_uri()
    dom = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
                          "--virtual-time-budget=10000", "--dump-dom", url],
                         capture_output=True, text=True, timeout=60)
    assert dom.returncode == 0, dom.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", dom.stdout)
    assert body, dom.stdout[:500]
    attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', body.group(1)))
    assert attrs.get("data-checked") == "yes", attrs
    assert int(attrs["data-images"]) >= 9
    assert attrs["data-broken-images"] == "", f"broken images: {attrs['data-broken-images']}"
    assert attrs["data-errors"] == "", f"page errors: {attrs['data-errors']}"
    console_errors = [ln for ln in dom.stderr.splitlines() if "CONSOLE" in ln and ("Error" in ln or "Uncaught" in ln)]
    assert not console_errors, console_errors
    ARTIFACTS.mkdir(exist_ok=True)
    shot = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--hide-scrollbars",
                           f"--screenshot={screenshot}", "--window-size=1280,2000", "--virtual-time-budget=10000", url],
                          capture_output=True, text=True, timeout=60)
    assert shot.returncode == 0 and screenshot.is_file() and screenshot.stat().st_size > 10_000, shot.stderr[-2000:]
