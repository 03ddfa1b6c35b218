"""Render a fitted model's sphere in Mitsuba 3, through the exported BSDF plugin, under a fitkit scene.

The same picture as :func:`fitkit.render_sphere` — an orthographic view of a unit sphere, the camera frame of
:mod:`fitkit._scene.scene` (x right, y up, z towards the viewer) — made by an independent renderer: Mitsuba's
``orthographic`` sensor at +z looking at the origin (up +y: the image's right is +x, its top +y), the
``direct`` integrator (emitter and BSDF sampling combined by MIS; a convex sphere has no interreflection),
directional and point emitters for the scene's lights, and for its environment an ``envmap`` of the
procedural radiance (``fitkit._scene.scene.ENVIRONMENTS``, evaluated in NumPy) at the texel directions of
Mitsuba's latitude–longitude mapping (u = (i + ½)/W for φ = 2πu, v = j/(H − 1) for θ = πv; direction
(sin θ sin φ, cos θ, −sin θ cos φ), +y up; tests/test_mitsuba.py checks the mapping against the emitter's own
lookup). The material is the model exported by ``fitkit.export.export_mitsuba``: the plugin, not fitkit,
shades every ray.

Pixels outside the scene's view range (``fitkit.sphere_alpha``) are set to 0, as in fitkit's render; the
returned mask is fitkit's (pixel centre on the sphere); Mitsuba's own coverage (alpha, box filter) is the
third output.

Mitsuba is an optional dependency (``pip install fitkit[mitsuba]``); its JIT variants need an LLVM that
Dr.Jit supports (``DRJIT_LIBLLVM_PATH``; docs/export.md).
"""

from __future__ import annotations

import glob
import importlib.util
import itertools
import math
import os
import pathlib
import tempfile

import numpy as np

from .._atomic import Staged
from ..export import export_mitsuba, write_exr_table
from .imagemetrics import to_srgb8
from .render import sphere_alpha
from .report_figures import _png
from .scene import ENVIRONMENTS, load_scene

__all__ = ["render_mitsuba", "mitsuba_scene", "write_render", "footprint_view_angles"]

VARIANTS = ("llvm_ad_rgb", "scalar_rgb")
_ENV_SIZE = (1024, 2048)  # (height, width) of the environment bitmap: 0.18° per texel
_count = itertools.count()


def llvm_library() -> str | None:
    """The newest libLLVM ≥ 16 on the system, or None. Dr.Jit's LLVM backend takes the first LLVM it finds, and
    with Debian 12's LLVM 15 Mitsuba's JIT variants abort the process ("LLVM ERROR: Cannot select … fmaximum")."""
    found = sorted(glob.glob("/usr/lib/*/libLLVM.so.1[6-9]*") + glob.glob("/usr/lib/*/libLLVM-1[6-9].so")
                   + glob.glob("/usr/lib/llvm-1[6-9]/lib/libLLVM*.so*"))
    return found[-1] if found else None


def use_supported_llvm() -> None:
    """Point ``DRJIT_LIBLLVM_PATH`` at :func:`llvm_library` unless the user has set it (before Dr.Jit loads)."""
    if "DRJIT_LIBLLVM_PATH" not in os.environ and (lib := llvm_library()):
        os.environ["DRJIT_LIBLLVM_PATH"] = lib


def _mitsuba(variant: str):
    if variant not in VARIANTS:
        raise ValueError(f"render_mitsuba(variant={variant!r}) must be one of {list(VARIANTS)}")
    use_supported_llvm()
    try:
        import mitsuba as mi
    except ImportError:
        raise ImportError("rendering in Mitsuba needs the mitsuba package: pip install 'fitkit[mitsuba]'") from None
    try:
        mi.set_variant(variant)
    except Exception as err:  # noqa: BLE001 — an LLVM Dr.Jit cannot load, a variant not built
        raise ImportError(f"Mitsuba's {variant} variant does not run here: {err}") from None
    return mi


def environment_bitmap(env, size=_ENV_SIZE) -> np.ndarray:
    """(H, W, 3) float32 radiance of a fitkit environment at the texels of Mitsuba's ``envmap`` mapping."""
    h, w = size
    u = (np.arange(w) + 0.5) / w
    v = np.arange(h) / (h - 1)
    phi, theta = np.meshgrid(2.0 * math.pi * u, math.pi * v)
    d = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], axis=-1)
    return np.asarray(ENVIRONMENTS[env.type](env, d, np), dtype=np.float32)


def footprint_view_angles(size: int, sub: int = 8) -> np.ndarray:
    """(size, size, sub²) view angles θo (degrees) at ``sub`` × ``sub`` points spread over each pixel of the
    orthographic sphere, NaN off the disc: the footprint Mitsuba's box filter averages a pixel over. Near the
    rim one pixel spans many degrees (14° at θo ≈ 75° for 32 px), so a pixel's value there is the mean of a
    steep albedo curve over that span, not its value at the pixel centre."""
    c = (np.arange(size)[:, None] + (np.arange(sub)[None, :] + 0.5) / sub) / size * 2.0 - 1.0  # (size, sub)
    x = c[None, :, None, :]  # columns
    y = -c[:, None, :, None]  # rows, +y up
    r2 = x * x + y * y  # (size, size, sub, sub)
    theta = np.degrees(np.arcsin(np.sqrt(np.where(r2 < 1.0, r2, np.nan))))
    return theta.reshape(size, size, sub * sub)


def mitsuba_scene(scene, bsdf: dict, *, size: int, spp: int, seed: int = 0) -> dict:
    """The Mitsuba scene dictionary (``mitsuba.load_dict``) of a fitkit scene with the sphere's ``bsdf``."""
    import mitsuba as mi

    scene = load_scene(scene)
    d = {
        "type": "scene",
        "integrator": {"type": "direct", "hide_emitters": True},
        "sensor": {
            "type": "orthographic",
            "to_world": mi.ScalarTransform4f().look_at(origin=[0.0, 0.0, 5.0], target=[0.0, 0.0, 0.0],
                                                       up=[0.0, 1.0, 0.0]),
            "film": {"type": "hdrfilm", "width": size, "height": size, "rfilter": {"type": "box"},
                     "pixel_format": "rgba"},
            "sampler": {"type": "independent", "sample_count": spp, "seed": seed},
        },
        "sphere": {"type": "sphere", "bsdf": bsdf},
    }
    for k, light in enumerate(scene.lights):
        rgb = {"type": "rgb", "value": list(light.rgb)}
        if light.type == "directional":
            d[f"light{k}"] = {"type": "directional", "direction": [-c for c in light.vector], "irradiance": rgb}
        else:
            d[f"light{k}"] = {"type": "point", "position": list(light.vector), "intensity": rgb}
    if scene.environment is not None:
        d["environment"] = {"type": "envmap", "bitmap": mi.Bitmap(environment_bitmap(scene.environment))}
    return d


def load_plugin(model, folder, name: str):
    """Export ``model`` as the plugin module ``folder/name.py``, import it and register the plugin ``name`` in
    the current Mitsuba variant; returns the module."""
    path = pathlib.Path(folder) / f"{name}.py"
    path.write_text(export_mitsuba(model, name=name), encoding="utf-8")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.register(name)
    return module


def render_mitsuba(model, scene="studio", *, size: int = 128, spp: int = 256, variant: str = "llvm_ad_rgb",
                   seed: int = 0):
    """Linear RGB radiance of the sphere of ``model`` under ``scene``, rendered by Mitsuba 3.

    Parameters
    ----------
    model : fitkit.Model or lobe
        RGB or one channel (replicated), as for ``fitkit.export``.
    scene : str, path or Scene
        As for :func:`fitkit.render_sphere`.
    size, spp : int
        Image width and height; samples per pixel.
    variant : {"llvm_ad_rgb", "scalar_rgb"}
        Mitsuba's variant (``scalar_rgb`` runs the plugin once per ray in Python: slow).

    Returns
    -------
    image : ndarray (size, size, 3) float32
        Linear radiance; 0 outside fitkit's mask.
    mask : ndarray (size, size) bool
        ``fitkit.sphere_alpha(size, scene)``.
    coverage : ndarray (size, size) float32
        Mitsuba's alpha (the fraction of the pixel the sphere covers).

    Raises
    ------
    ImportError
        Mitsuba is not installed, or the variant cannot start here.
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 8 <= size <= 4096:
        raise ValueError(f"render_mitsuba(size={size!r}) must be an integer in [8, 4096]")
    if isinstance(spp, bool) or not isinstance(spp, (int, np.integer)) or not 1 <= spp <= 1 << 16:
        raise ValueError(f"render_mitsuba(spp={spp!r}) must be an integer in [1, 65536]")
    scene = load_scene(scene)
    mi = _mitsuba(variant)
    name = f"fitkit_render_{next(_count)}"
    with tempfile.TemporaryDirectory(prefix="fitkit-mitsuba-") as tmp:
        load_plugin(model, tmp, name)
    sc = mi.load_dict(mitsuba_scene(scene, {"type": name}, size=int(size), spp=int(spp), seed=seed))
    out = np.array(mi.render(sc), dtype=np.float32)
    mask = sphere_alpha(int(size), scene)
    image = np.where(mask[..., None], out[..., :3], 0.0).astype(np.float32)
    return image, mask, out[..., 3]


def write_render(path, image, alpha, *, exposure: float = 1.0) -> tuple[pathlib.Path, pathlib.Path]:
    """The render as a linear EXR (R, G, B, A = ``alpha``) at ``path`` and a PNG preview beside it (same stem;
    the scene's exposure, Reinhard tone mapping, sRGB), written as one transaction (both or neither)."""
    path = pathlib.Path(path)
    if path.suffix.lower() != ".exr":
        raise ValueError(f"{path}: a render is written as OpenEXR; the output must end in .exr")
    png = path.with_suffix(".png")
    image = np.asarray(image, np.float32)
    cols = {"R": image[..., 0], "G": image[..., 1], "B": image[..., 2], "A": np.asarray(alpha, np.float32)}
    with Staged() as stage:
        write_exr_table(stage.file(path), cols,
                        attributes={"fitkit.content": "linear sRGB radiance, orthographic unit sphere (Mitsuba 3)"})
        _png(stage.file(png), to_srgb8(image, exposure, alpha=np.asarray(alpha, bool)))
    return path, png
