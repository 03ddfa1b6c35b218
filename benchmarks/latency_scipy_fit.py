"""The scipy script a practitioner would write instead of ``fitkit fit`` (the baseline of bench_latency.py).

    python benchmarks/latency_scipy_fit.py ../shared/data/cornell/garnet_red.brdf

Reads a Cornell spectral file with NumPy, converts it to linear sRGB with colour-science (D65,
CIE 1931 2°, the same conversion as ``fitkit.io``), fits Lambert + Cook–Torrance (GGX NDF,
height-correlated Smith, Schlick Fresnel; per-channel kd, ks, shared α, f0) with
``scipy.optimize.least_squares`` (trust-region reflective, box bounds, the cosine-weighted
residual (f − y) cos θi of ``fitkit fit --loss cosine``) from one start, and prints the fitted
parameters and the cosine-weighted relative RMSE. Process start, imports and reading included.
"""

import math
import sys
import time

import colour
import numpy as np
import scipy.optimize

t0 = time.perf_counter()
path = sys.argv[1]
tokens = " ".join(line.split("#")[0] for line in open(path, encoding="utf-8")).split()
nw = int(tokens[0])
wl = np.asarray(tokens[1:1 + nw], float)
rec = np.asarray(tokens[1 + nw:], float).reshape(-1, 4 + nw)
ti, pi, to, po = rec[:, 0], rec[:, 1], rec[:, 2], rec[:, 3]
spec = rec[:, 4:]
cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
sd = colour.SDS_ILLUMINANTS["D65"]
step = np.gradient(wl)
W = np.asarray(cmfs[wl]) * (np.asarray(sd[wl]) * step)[:, None]
space = colour.RGB_COLOURSPACES["sRGB"]
white = W.sum(0)
adapt = colour.adaptation.matrix_chromatic_adaptation_VonKries(white, colour.xy_to_XYZ(space.whitepoint) * white[1],
                                                               transform="CAT02")
T = W @ (np.asarray(space.matrix_XYZ_to_RGB) @ adapt).T
T /= T.sum(0)
y = np.maximum(spec @ T, 0.0)
wi = np.stack([np.sin(ti) * np.cos(pi), np.sin(ti) * np.sin(pi), np.cos(ti)], -1)
wo = np.stack([np.sin(to) * np.cos(po), np.sin(to) * np.sin(po), np.cos(to)], -1)
h = wi + wo
h /= np.linalg.norm(h, axis=1, keepdims=True)
ci, co, u = wi[:, 2], wo[:, 2], h[:, 2]
vh = np.clip(np.sum(wi * h, 1), 0, 1)


def model(p):
    kd, ks, a, f0 = p[0:3], p[3:6], p[6], p[7]
    a2 = a * a
    D = a2 / (math.pi * (u * u * (a2 - 1) + 1) ** 2)
    lam = lambda c: 0.5 * (np.sqrt(1 + a2 * (1 - c * c) / (c * c)) - 1)  # noqa: E731
    G = 1 / (1 + lam(ci) + lam(co))
    F = f0 + (1 - f0) * (1 - vh) ** 5
    return kd[None] / math.pi + ks[None] * (D * G * F / (4 * ci * co))[:, None]


res = scipy.optimize.least_squares(lambda p: ((model(p) - y) * ci[:, None]).ravel(),
                                   np.r_[np.maximum(math.pi * np.percentile(y, 10, 0), 1e-4), [0.5] * 3, 0.1, 0.05],
                                   bounds=(np.r_[[0.0] * 6, 1e-3, 0.0], np.r_[[np.inf] * 6, 1.0, 1.0]),
                                   method="trf", x_scale="jac")
f = model(res.x)
rel = math.sqrt(np.sum(ci[:, None] ** 2 * (f - y) ** 2) / np.sum(ci[:, None] ** 2 * y**2))
print(f"alpha {res.x[6]:.4f} f0 {res.x[7]:.4f} rel-RMSE {rel:.4f} fit {time.perf_counter() - t0:.2f}s")
