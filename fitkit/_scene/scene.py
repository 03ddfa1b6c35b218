"""Scenes for rendering a fitted material: lights, a procedural environment, a view range, an exposure.

A scene is what a material is judged under (issue 8): the report renders spheres under
scenes, and model selection compares a fitted model with the data under the scene's
lighting. Everything is defined in the *camera frame* of an orthographic view of a unit
sphere: x to the right, y up, z towards the viewer; the camera looks along −z.

* Lights: directional (``direction`` towards the light, ``irradiance`` RGB, W/m²) and
  point (``position`` in units of the sphere's radius, ``intensity`` RGB, W/sr, 1/d²
  fall-off).
* Environment (optional): a procedural radiance map over the sphere of directions,
  generated in code (no image files): ``constant`` (a white furnace when the radiance
  is 1), ``sky`` (zenith/horizon gradient over a ground), ``overcast`` (the CIE
  standard overcast sky, Moon & Spencer 1942), ``studio`` (soft boxes over a dim
  background). "Up" for the environment is +y.
* View range: the sphere's visible normals are limited to view angles
  θo ∈ [min_angle, max_angle] (degrees between normal and view direction); other pixels
  are masked out (alpha 0). A grazing scene keeps θo near 90°.
* Exposure: a scale applied before tone mapping (for PNGs and image metrics), never to
  the linear render.

Presets: :data:`SCENES` (selected by name through :func:`load_scene`). The JSON format
is documented in ``docs/report.md``.

References
----------
Moon, P. & Spencer, D. E. (1942). Illumination from a non-uniform sky. Illuminating
Engineering 37, 707–726 (the CIE overcast sky L(θ) = Lz (1 + 2 cos θ)/3; CIE S 011/E:2003).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import numpy as np

from .._validate import validate_method

__all__ = ["SCENES", "ENVIRONMENTS", "Light", "Environment", "SoftBox", "Scene", "load_scene", "scene_to_dict"]

_LIGHT_TYPES = ("directional", "point")
_MAX_ENV_SAMPLES = 1 << 16


@dataclasses.dataclass(frozen=True)
class Light:
    """One light in the camera frame.

    ``type="directional"``: ``vector`` is the (normalised) direction towards the light and
    ``rgb`` the irradiance on a surface facing it. ``type="point"``: ``vector`` is the
    position (sphere radius 1 at the origin; must lie outside the sphere) and ``rgb`` the
    radiant intensity; irradiance falls off as 1/d².
    """

    type: str
    vector: tuple
    rgb: tuple


@dataclasses.dataclass(frozen=True)
class SoftBox:
    """A round soft box of a studio environment: centre direction, angular radius (rad), radiance."""

    direction: tuple
    radius: float
    rgb: tuple


@dataclasses.dataclass(frozen=True)
class Environment:
    """A procedural environment (radiance over all directions, camera frame, +y up).

    Fields not used by ``type`` keep their defaults. ``samples`` is the number of fixed,
    deterministic integration directions per pixel (see :func:`fitkit.render_sphere`).
    """

    type: str
    radiance: tuple = (1.0, 1.0, 1.0)       # constant
    zenith: tuple = (0.25, 0.45, 0.9)       # sky, overcast
    horizon: tuple = (0.9, 0.9, 0.95)       # sky
    ground: tuple = (0.12, 0.1, 0.08)       # sky, overcast, studio (floor)
    background: tuple = (0.03, 0.03, 0.03)  # studio
    softboxes: tuple = ()                   # studio
    samples: int = 512


@dataclasses.dataclass(frozen=True)
class Scene:
    """Lights and/or an environment, a view range (degrees), an exposure. Hashable (a jit static)."""

    name: str
    lights: tuple = ()
    environment: Environment | None = None
    min_angle: float = 0.0
    max_angle: float = 90.0
    exposure: float = 1.0
    description: str = ""


# -- presets ------------------------------------------------------------------------------


def _unit(v):
    v = np.asarray(v, dtype=float)
    return tuple(float(x) for x in v / np.linalg.norm(v))


def _dir(elevation_deg: float, azimuth_deg: float):
    """Direction from elevation above the horizontal (x-z) plane and azimuth from +z toward +x."""
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    return _unit((math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a)))


def _studio_env(samples=512):
    return Environment(
        "studio", background=(0.03, 0.03, 0.035), ground=(0.015, 0.015, 0.015),
        softboxes=(SoftBox(_dir(35.0, -40.0), math.radians(16.0), (6.0, 6.0, 6.0)),
                   SoftBox(_dir(20.0, 60.0), math.radians(10.0), (2.0, 2.1, 2.3)),
                   SoftBox(_dir(10.0, 160.0), math.radians(12.0), (3.0, 3.0, 3.0))),
        samples=samples,
    )


SCENES: dict[str, Scene] = {
    "point": Scene("point", lights=(Light("point", (2.0, 2.5, 4.0), (20.0, 20.0, 20.0)),),
                   description="one white point light above right of the camera (d ≈ 5 radii)"),
    "front": Scene("front", lights=(Light("directional", (0.0, 0.0, 1.0), (1.0, 1.0, 1.0)),),
                   description="one directional light from the camera: the retro-reflection configuration"),
    "studio": Scene("studio", environment=_studio_env(),
                    description="three round soft boxes (key, fill, rim) over a dim background"),
    "sun": Scene("sun", lights=(Light("directional", _dir(40.0, -30.0), (3.0, 2.85, 2.6)),),
                 environment=Environment("sky"), exposure=0.7,
                 description="a warm sun at 40° elevation over a blue sky and a brown ground"),
    "overcast": Scene("overcast", environment=Environment("overcast", zenith=(1.0, 1.0, 1.0),
                                                          ground=(0.15, 0.15, 0.15)),
                      description="CIE standard overcast sky (Moon & Spencer 1942), grey ground"),
    "grazing": Scene("grazing", lights=(Light("directional", _dir(0.0, -80.0), (2.0, 2.0, 2.0)),),
                     min_angle=60.0, max_angle=90.0, exposure=1.0,
                     description="a light from the side (80° from the view), normals seen at 60–90° only"),
    "furnace": Scene("furnace", environment=Environment("constant", radiance=(1.0, 1.0, 1.0), samples=1024),
                     description="white furnace: constant radiance 1; a pixel shows the directional albedo at θo"),
}
"""Named scenes, selected by :func:`load_scene`."""


# -- environments -------------------------------------------------------------------------


def _rgb_of(c, w, jnp):
    """An RGB triple shaped (1, ..., 1, 3) to broadcast against directions ``w`` (..., 3)."""
    return jnp.reshape(jnp.asarray(c, w.dtype), (1,) * (w.ndim - 1) + (3,))


def _env_constant(env, w, jnp):
    return jnp.broadcast_to(jnp.asarray(env.radiance, w.dtype), w.shape[:-1] + (3,))


def _env_sky(env, w, jnp):
    y = w[..., 1:2]
    up = jnp.sqrt(jnp.clip(y, 0.0, 1.0))
    zen, hor, gnd = (_rgb_of(c, w, jnp) for c in (env.zenith, env.horizon, env.ground))
    sky = hor + (zen - hor) * up
    return jnp.where(y > 0, sky, gnd * jnp.ones_like(y))


def _env_overcast(env, w, jnp):
    y = w[..., 1:2]
    zen, gnd = _rgb_of(env.zenith, w, jnp), _rgb_of(env.ground, w, jnp)
    sky = zen * (1.0 + 2.0 * jnp.clip(y, 0.0, 1.0)) / 3.0  # Moon & Spencer (1942)
    return jnp.where(y > 0, sky, gnd * jnp.ones_like(y))


def _env_studio(env, w, jnp):
    y = w[..., 1:2]
    bg, gnd = _rgb_of(env.background, w, jnp), _rgb_of(env.ground, w, jnp)
    out = jnp.where(y > 0, bg * (0.5 + 0.5 * jnp.clip(y, 0.0, 1.0)), gnd * jnp.ones_like(y))
    for box in env.softboxes:
        c = (w @ jnp.asarray(box.direction, w.dtype))[..., None]
        edge = 0.15 * box.radius  # a soft edge: smoothstep over the outer 15% of the radius
        lo, hi = math.cos(box.radius + edge), math.cos(box.radius - edge)
        t = jnp.clip((c - lo) / (hi - lo), 0.0, 1.0)
        out = out + _rgb_of(box.rgb, w, jnp) * (t * t * (3.0 - 2.0 * t))
    return out


ENVIRONMENTS = {"constant": _env_constant, "sky": _env_sky, "overcast": _env_overcast, "studio": _env_studio}
"""Environment types: name → radiance(env, directions (..., 3), jnp) → RGB (..., 3)."""

_ENV_FIELDS = {
    "constant": ("radiance",),
    "sky": ("zenith", "horizon", "ground"),
    "overcast": ("zenith", "ground"),
    "studio": ("background", "ground", "softboxes"),
}


def environment_radiance(env: Environment, w):
    """RGB radiance of ``env`` towards directions ``w`` (..., 3) (JAX, jit-safe)."""
    import jax.numpy as jnp

    validate_method(env.type, ENVIRONMENTS, "Environment", "type")
    return ENVIRONMENTS[env.type](env, w, jnp)


# -- JSON ---------------------------------------------------------------------------------


class _Fail(ValueError):
    pass


def _err(where, field, expected, found):
    return _Fail(f"{where}: field '{field}': expected {expected}, found {found}")


def _number(where, field, v, lo=-math.inf, hi=math.inf, *, strict_lo=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _err(where, field, "a finite number", repr(v))
    if v < lo or v > hi or (strict_lo and v == lo):
        rng = f"({lo}, {hi}]" if strict_lo else f"[{lo}, {hi}]"
        raise _err(where, field, f"a number in {rng}", repr(v))
    return float(v)


def _rgb(where, field, v):
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [v, v, v]
    if not isinstance(v, list) or len(v) != 3:
        raise _err(where, field, "a non-negative number or a list of 3 (r, g, b)", repr(v))
    return tuple(_number(where, f"{field}[{k}]", x, 0.0) for k, x in enumerate(v))


def _vec3(where, field, v, *, unit=False):
    if not isinstance(v, list) or len(v) != 3:
        raise _err(where, field, "a list of 3 numbers (x, y, z; camera frame, y up, z to the viewer)", repr(v))
    x = np.array([_number(where, f"{field}[{k}]", c) for k, c in enumerate(v)])
    n = float(np.linalg.norm(x))
    if unit:
        if n == 0.0:
            raise _err(where, field, "a non-zero direction", repr(v))
        x = x / n
    return tuple(float(c) for c in x)


def _keys(where, field, d, allowed, required=()):
    if not isinstance(d, dict):
        raise _err(where, field, "a JSON object", type(d).__name__)
    for k in d:
        if k not in allowed:
            raise _err(where, f"{field}.{k}" if field else k, f"one of the keys {sorted(allowed)}", "an unknown key")
    for k in required:
        if k not in d:
            raise _err(where, f"{field}.{k}" if field else k, "a value (required)", "nothing")


def _light(where, field, d):
    _keys(where, field, d, ("type", "direction", "position", "irradiance", "intensity"), ("type",))
    kind = d["type"]
    if kind not in _LIGHT_TYPES:
        raise _err(where, f"{field}.type", f"one of {list(_LIGHT_TYPES)}", repr(kind))
    if kind == "directional":
        _keys(where, field, d, ("type", "direction", "irradiance"), ("direction",))
        return Light(kind, _vec3(where, f"{field}.direction", d["direction"], unit=True),
                     _rgb(where, f"{field}.irradiance", d.get("irradiance", 1.0)))
    _keys(where, field, d, ("type", "position", "intensity"), ("position",))
    pos = _vec3(where, f"{field}.position", d["position"])
    if np.linalg.norm(pos) <= 1.0:
        raise _err(where, f"{field}.position", "a point outside the unit sphere (|p| > 1)", repr(d["position"]))
    return Light(kind, pos, _rgb(where, f"{field}.intensity", d.get("intensity", 1.0)))


def _environment(where, field, d):
    _keys(where, field, d, ("type", "samples", "radiance", "zenith", "horizon", "ground", "background",
                            "softboxes"), ("type",))
    kind = d["type"]
    if kind not in ENVIRONMENTS:
        raise _err(where, f"{field}.type", f"one of {sorted(ENVIRONMENTS)}", repr(kind))
    allowed = ("type", "samples") + _ENV_FIELDS[kind]
    _keys(where, field, d, allowed)
    kw = {}
    if "samples" in d:
        s = d["samples"]
        if isinstance(s, bool) or not isinstance(s, int) or not 16 <= s <= _MAX_ENV_SAMPLES:
            raise _err(where, f"{field}.samples", f"an integer in [16, {_MAX_ENV_SAMPLES}]", repr(s))
        kw["samples"] = s
    for key in ("radiance", "zenith", "horizon", "ground", "background"):
        if key in d:
            kw[key] = _rgb(where, f"{field}.{key}", d[key])
    if "softboxes" in d:
        boxes = d["softboxes"]
        if not isinstance(boxes, list):
            raise _err(where, f"{field}.softboxes", "a list of soft boxes", type(boxes).__name__)
        out = []
        for k, b in enumerate(boxes):
            f = f"{field}.softboxes[{k}]"
            _keys(where, f, b, ("direction", "radius", "radiance"), ("direction", "radius"))
            out.append(SoftBox(_vec3(where, f"{f}.direction", b["direction"], unit=True),
                               math.radians(_number(where, f"{f}.radius", b["radius"], 0.0, 90.0, strict_lo=True)),
                               _rgb(where, f"{f}.radiance", b.get("radiance", 1.0))))
        kw["softboxes"] = tuple(out)
    return Environment(kind, **kw)


def scene_from_dict(d, *, where: str = "<dict>") -> Scene:
    """Build a :class:`Scene` from its JSON object; errors name ``where`` and the field."""
    _keys(where, "", d, ("name", "description", "lights", "environment", "view", "exposure"))
    name = d.get("name", pathlib.Path(where).stem)
    if not isinstance(name, str):
        raise _err(where, "name", "a string", repr(name))
    desc = d.get("description", "")
    if not isinstance(desc, str):
        raise _err(where, "description", "a string", repr(desc))
    lights = d.get("lights", [])
    if not isinstance(lights, list):
        raise _err(where, "lights", "a list of lights", type(lights).__name__)
    lights = tuple(_light(where, f"lights[{k}]", x) for k, x in enumerate(lights))
    env = d.get("environment")
    env = None if env is None else _environment(where, "environment", env)
    if not lights and env is None:
        raise _err(where, "lights", "at least one light or an 'environment'", "neither")
    view = d.get("view", {})
    _keys(where, "view", view, ("min_angle", "max_angle"))
    lo = _number(where, "view.min_angle", view.get("min_angle", 0.0), 0.0, 90.0)
    hi = _number(where, "view.max_angle", view.get("max_angle", 90.0), 0.0, 90.0)
    if hi <= lo:
        raise _err(where, "view.max_angle", f"an angle above view.min_angle = {lo}", repr(hi))
    exposure = _number(where, "exposure", d.get("exposure", 1.0), 0.0, math.inf, strict_lo=True)
    return Scene(name, lights, env, lo, hi, exposure, desc)


def scene_to_dict(scene: Scene) -> dict:
    """The JSON object of a scene (``scene_from_dict`` reads it back)."""
    out = {"name": scene.name, "description": scene.description, "lights": [], "exposure": scene.exposure,
           "view": {"min_angle": scene.min_angle, "max_angle": scene.max_angle}}
    for light in scene.lights:
        if light.type == "directional":
            out["lights"].append({"type": "directional", "direction": list(light.vector), "irradiance": list(light.rgb)})
        else:
            out["lights"].append({"type": "point", "position": list(light.vector), "intensity": list(light.rgb)})
    env = scene.environment
    if env is not None:
        e = {"type": env.type, "samples": env.samples}
        for key in _ENV_FIELDS[env.type]:
            if key == "softboxes":
                e[key] = [{"direction": list(b.direction), "radius": math.degrees(b.radius), "radiance": list(b.rgb)}
                          for b in env.softboxes]
            else:
                e[key] = list(getattr(env, key))
        out["environment"] = e
    return out


def load_scene(scene) -> Scene:
    """A scene from a preset name, a JSON file, or a :class:`Scene` (returned as is).

    Parameters
    ----------
    scene : str, path-like or Scene
        A key of :data:`SCENES` (``"studio"``, ``"sun"``, ``"overcast"``, ``"grazing"``,
        ``"point"``, ``"front"``, ``"furnace"``) or the path of a JSON scene file
        (format in ``docs/report.md``).

    Raises
    ------
    ValueError
        Naming the file and the field for a malformed scene file; listing the presets
        for a name that is neither a preset nor an existing file.
    FileNotFoundError
        For a ``.json`` path that does not exist.
    """
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, str) and scene in SCENES:
        return SCENES[scene]
    if not isinstance(scene, (str, pathlib.PurePath)):
        raise TypeError(f"load_scene(scene=...) must be a preset name, a JSON path or a Scene, got {type(scene).__name__}")
    path = pathlib.Path(scene)
    if not path.is_file():
        if path.suffix.lower() == ".json":
            raise FileNotFoundError(f"{path}: no such scene file")
        raise ValueError(f"load_scene(scene={str(scene)!r}) must be one of the presets {sorted(SCENES)} "
                         "or the path of a JSON scene file")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not a JSON scene file ({err})") from None
    try:
        return scene_from_dict(d, where=str(path))
    except _Fail as err:
        raise ValueError(str(err)) from None
