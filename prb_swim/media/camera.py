"""Cameras for offscreen video: the GL context, camera presets framed on a motion, and projection.

OpenGL backend. MuJoCo picks its GL platform when ``mujoco`` is first imported, from ``MUJOCO_GL``.
This module sets ``MUJOCO_GL=egl`` unless it is already set (``osmesa`` where only libOSMesa is
installed; neither where the library is missing, since PyOpenGL then fails inside ``import mujoco``
itself), but ``import prb_swim`` imports mujoco first, so the variable takes effect in this process
only when it is set before that (in the shell, or at the top of the program), and otherwise in the
processes it starts. Whatever mujoco picked, :func:`make_renderer` uses it only if it is an offscreen
platform (EGL or OSMesa) and otherwise hands ``mujoco.Renderer`` an EGL context, then an OSMesa one
(the first that works). OSMesa is only tried where ``libOSMesa`` exists: without it PyOpenGL fails
with an AttributeError rather than an ImportError. The platform used is :func:`backend`.

Cameras (:func:`camera_rig`). Presets built as MuJoCo free cameras framed on the whole motion (every
body origin, the tip and the geoms' bounding spheres over all frames): ``side`` (looking along +y:
x to the right, z up), ``front`` (along -x: y to the right, z up), ``top`` (down -z: x to the right,
y up), ``oblique`` (a three-quarter view from above: azimuth 120 deg, elevation -35 deg), ``track``
and ``track-top`` (side and top views whose look-at point follows the head, carriage or rod base),
and ``auto``: for a clamped or hinged rod the view along its bending axis (``oblique`` for a strip,
which that view would show edge-on), ``top`` for mounts that move in the horizontal plane, ``track``
on a slider, ``track-top`` for a vehicle. Any other name is a camera of the model
(``model:NAME`` reaches a model camera whose name is also a preset, such as build.py's ``side``).
The vertical field of view is the model's (``visual.global.fovy`` for free cameras, the camera's own
for model cameras).

Projection (:func:`project`): the camera MuJoCo itself renders with (``mjv_camera2GLCamera``: the
head position, forward and up vectors and the frustum), through the same ``glFrustum`` the renderer
builds (half-width from the viewport's aspect ratio when the camera does not fix it). Pixel
coordinates are (column, row) with the centre of pixel (0, 0) at (0, 0) and rows downwards, i.e. the
coordinates of a centroid computed over pixel indices.

Units: SI (positions and distances in m, angles in deg where named, sizes in pixels).
"""
from __future__ import annotations

import ctypes.util
import os

# MUJOCO_GL=egl (osmesa where only libOSMesa exists) unless set; only where the library is there:
# PyOpenGL fails on a missing platform library with an AttributeError (seen with OSMesa), which
# mujoco does not catch: `import mujoco` itself would break.
if "MUJOCO_GL" not in os.environ:
    if ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"
    elif ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"

import math  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from prb_swim.core.errors import InputError, PrbSwimError  # noqa: E402

__all__ = ["PRESETS", "RenderError", "make_renderer", "backend", "CameraRig", "project", "frame_camera",
           "track_body", "auto_camera", "camera_rig"]

PRESETS = ("auto", "side", "front", "top", "oblique", "track", "track-top")
_VIEW = {  # azimuth, elevation [deg] of MuJoCo's free camera for each preset direction
    "side": (90.0, 0.0), "track": (90.0, 0.0), "front": (180.0, 0.0),
    "top": (90.0, -90.0), "track-top": (90.0, -90.0), "oblique": (120.0, -35.0),
}
_MARGIN = 0.12              # fraction of the framed extent left free on each side


class RenderError(PrbSwimError, RuntimeError):
    """Offscreen rendering is not available (no working EGL or OSMesa context)."""


# ------------------------------------------------------------------------------------------------
# OpenGL context
_BACKEND: dict = {}


def _context_class(name: str):
    if name == "egl":
        from mujoco.egl import GLContext
    elif name == "osmesa":
        if not ctypes.util.find_library("OSMesa"):
            raise ImportError("libOSMesa is not installed")
        from mujoco.osmesa import GLContext
    else:
        raise ImportError(name)
    return GLContext


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """``mujoco.Renderer(model, height, width)`` on an offscreen GL context (module docstring).

    Raises:
        RenderError: when neither EGL nor OSMesa gives a context.
    """
    from mujoco.rendering.classic import gl_context

    current = getattr(gl_context, "GLContext", None)
    current_name = getattr(current, "__module__", "") or ""
    first = [_BACKEND.get("backend"), "egl" if current_name.startswith("mujoco.egl") else
             "osmesa" if current_name.startswith("mujoco.osmesa") else None, "egl", "osmesa"]
    order = list(dict.fromkeys(b for b in first if b))     # never GLFW: it needs a display
    errors = []
    for name in order:
        try:
            cls = _context_class(name)
        except Exception as exc:  # ImportError, or PyOpenGL's AttributeError without the library
            errors.append(f"{name}: {exc}")
            continue
        saved = gl_context.GLContext
        gl_context.GLContext = cls
        try:
            r = mujoco.Renderer(model, height, width)
        except Exception as exc:
            errors.append(f"{name}: {exc}")
            continue
        finally:
            gl_context.GLContext = saved
        _BACKEND["backend"] = name
        return r
    raise RenderError("offscreen rendering unavailable (" + "; ".join(errors) + "); install EGL (libegl1) "
                      "or OSMesa (libosmesa6) and set MUJOCO_GL=egl or osmesa before starting Python")


def backend() -> str | None:
    """The GL platform the last renderer was created on ("egl" or "osmesa"), or None."""
    return _BACKEND.get("backend")


# ------------------------------------------------------------------------------------------------
# cameras and projection
@dataclass
class CameraRig:
    """A camera for a whole video. ``fixed`` >= 0: the model camera with that id; else a free camera
    at ``lookat`` [m] (plus the ``track_body``'s displacement from ``track_origin`` when it tracks),
    ``distance`` [m], ``azimuth`` and ``elevation`` [deg] (MuJoCo's free-camera convention)."""

    name: str
    fixed: int = -1
    lookat: np.ndarray = field(default_factory=lambda: np.zeros(3))
    distance: float = 1.0
    azimuth: float = 90.0
    elevation: float = 0.0
    track_body: int = -1
    track_origin: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def at(self, data: mujoco.MjData) -> mujoco.MjvCamera:
        """The ``MjvCamera`` for the state in ``data`` (kinematics computed)."""
        cam = mujoco.MjvCamera()
        if self.fixed >= 0:
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = self.fixed
            return cam
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        look = np.array(self.lookat, float)
        if self.track_body >= 0:
            look = look + data.xpos[self.track_body] - self.track_origin
        cam.lookat[:] = look
        cam.distance = self.distance
        cam.azimuth = self.azimuth
        cam.elevation = self.elevation
        return cam


def _camera_arg(model, data, camera) -> mujoco.MjvCamera:
    if isinstance(camera, mujoco.MjvCamera):
        return camera
    if isinstance(camera, CameraRig):
        return camera.at(data)
    cid = camera
    if isinstance(camera, str):
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cid < 0:
            raise InputError(f"camera {camera!r}: the model has no such camera")
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    cam.fixedcamid = int(cid)
    return cam


def project(model: mujoco.MjModel, data: mujoco.MjData, camera, points_world, width: int,
            height: int) -> np.ndarray:
    """Pixel coordinates (N, 2) [px] (column, row; module docstring) of world points (N, 3) [m].

    ``camera``: a :class:`CameraRig`, an ``MjvCamera``, or a model camera's name or id. ``data``
    must hold the kinematics of the state (``mj_forward``). Points behind the camera give NaN.
    """
    cam = _camera_arg(model, data, camera)
    gl = mujoco.mjv_camera2GLCamera(model, data, cam)
    fwd = np.array(gl.forward, float)
    up = np.array(gl.up, float)
    right = np.cross(fwd, up)
    pts = np.atleast_2d(np.asarray(points_world, float))
    rel = pts - np.array(gl.pos, float)
    z = rel @ fwd
    near = float(gl.frustum_near)
    top, bottom = float(gl.frustum_top), float(gl.frustum_bottom)
    hw = float(gl.frustum_width) or 0.5 * width / height * (top - bottom)
    with np.errstate(divide="ignore", invalid="ignore"):
        if gl.orthographic:
            xs, ys = rel @ right, rel @ up
        else:
            xs, ys = near * (rel @ right) / z, near * (rel @ up) / z
        u = (xs - (float(gl.frustum_center) - hw)) / (2.0 * hw) * width - 0.5
        v = (top - ys) / (top - bottom) * height - 0.5
    out = np.column_stack([u, v])
    if not gl.orthographic:
        out[z <= 0] = np.nan
    return out


def _view_axes(azimuth: float, elevation: float):
    """(forward, up, right) world unit vectors of MuJoCo's free camera."""
    a, e = math.radians(azimuth), math.radians(elevation)
    fwd = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    up = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
    return fwd, up, np.cross(fwd, up)


def frame_camera(points, azimuth: float, elevation: float, fovy_deg: float, aspect: float,
                 margin: float = _MARGIN):
    """(lookat (3,), distance) of a free camera looking from (azimuth, elevation) that shows all
    ``points`` (P, 3) [m] with ``margin`` of the framed extent free on each side."""
    pts = np.asarray(points, float).reshape(-1, 3)
    fwd, up, right = _view_axes(azimuth, elevation)
    pr, pu, pf = pts @ right, pts @ up, pts @ fwd
    cr, cu, cf = 0.5 * (pr.max() + pr.min()), 0.5 * (pu.max() + pu.min()), 0.5 * (pf.max() + pf.min())
    hw = 0.5 * float(np.ptp(pr))
    hh = 0.5 * float(np.ptp(pu))
    depth = 0.5 * float(np.ptp(pf))
    half = max(hh, hw / aspect, 1e-6) * (1.0 + 2.0 * margin)
    dist = half / math.tan(math.radians(fovy_deg) / 2.0) + depth
    look = cr * right + cu * up + cf * fwd
    return look, float(dist)


def track_body(model: mujoco.MjModel) -> int:
    """Id of the body a tracking camera follows: the head, carriage, shell or rod base (else body 1)."""
    for name in ("head", "carriage", "shell", "rod_base"):
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if b >= 0:
            return b
    return 1 if model.nbody > 1 else 0


def auto_camera(rm) -> str:
    """The default preset for a model (module docstring)."""
    spec = getattr(rm, "spec", None)
    mount = getattr(getattr(spec, "mount", None), "type", None)
    if mount is None:                        # a vehicle or a bare model: follow it from above
        return "track-top"
    if mount == "slider":
        return "track"
    segs = getattr(spec, "segments", [])
    if segs and any(s.section.shape == "rectangle" for s in segs):
        return "oblique"                     # a strip seen along its bending axis is edge-on
    if mount in ("gantry", "hull", "arm", "free"):
        return "top"
    if segs and all(s.bending == "planar" for s in segs):
        m = rm.model
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        j = m.joint(rm.joint_names[0]).id
        ax = np.abs(d.xaxis[j])
        return ("front", "side", "top")[int(np.argmax(ax))]
    return "side"


def camera_rig(model: mujoco.MjModel, name: str, points, width: int, height: int, *, track_points=None,
               rm=None) -> CameraRig:
    """The :class:`CameraRig` ``name`` (a preset or a model camera) framed on ``points`` (P, 3) [m]
    (for tracking presets: ``track_points``, the same points relative to the tracked body)."""
    if name == "auto":
        name = auto_camera(rm) if rm is not None else "side"
    if name.startswith("model:") or name not in PRESETS:
        cname = name[len("model:"):] if name.startswith("model:") else name
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, cname)
        if cid < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise InputError(f"--camera: {name!r} is neither a preset ({', '.join(PRESETS)}) nor a camera of the "
                             f"model ({', '.join(names) or 'none'})")
        return CameraRig(name=name, fixed=cid)
    az, el = _VIEW[name]
    fovy = float(model.vis.global_.fovy)
    tracking = name.startswith("track")
    pts = track_points if (tracking and track_points is not None) else points
    look, dist = frame_camera(pts, az, el, fovy, width / height)
    rig = CameraRig(name=name, lookat=look, distance=dist, azimuth=az, elevation=el)
    if tracking:
        rig.track_body = track_body(model)
    return rig

