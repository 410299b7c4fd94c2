"""Offscreen video of a recorded run: MuJoCo's ``Renderer`` on the CPU, written with OpenCV.

Videos are rendered from a recorded trajectory, never inside the simulation loop: every video frame
sets ``qpos`` from the trajectory at the frame's time (the sample itself when one falls on it, else
linear interpolation with quaternions renormalised), runs ``mj_forward`` and renders.

OpenGL backend. MuJoCo picks its GL platform when ``mujoco`` is first imported, from ``MUJOCO_GL``.
This module sets ``MUJOCO_GL=egl`` unless it is already set (``osmesa`` where only libOSMesa is
installed; neither where the library is missing, since PyOpenGL then fails inside ``import mujoco``
itself), but ``import prb_swim`` imports mujoco first, so the variable takes effect in this process
only when it is set before that (in the shell, or at the top of the program), and otherwise in the
processes it starts. Whatever mujoco picked, :func:`make_renderer` uses it only if it is an offscreen
platform (EGL or OSMesa) and otherwise hands ``mujoco.Renderer`` an EGL context, then an OSMesa one
(the first that works). OSMesa is only tried where ``libOSMesa`` exists: without it PyOpenGL fails
with an AttributeError rather than an ImportError. The platform used is reported in
:class:`RenderStats`.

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

Coloured markers (:func:`add_marker_geoms`): spheres named ``marker_01 ...`` on the link bodies at
given arc lengths, with an emissive material (flat colour, no shading, so a thresholded blob is the
sphere's silhouette), ``contype = conaffinity = 0`` and no mass (the model's inertias are explicit),
so the physics is unchanged; the model is recompiled with the same ``nq``, and a trajectory of the
original model replays on it.

Overlays (drawn with OpenCV after rendering, at the projected positions, sub-pixel): the time
(``time``), the tip trail (``trail``: ``site_tip`` over the frames so far), and measured markers
(``markers``, rings) from a marker CSV (world frame, :mod:`prb_swim.systems.flagellum.drag_lift`) or a deflection trace
(:mod:`prb_swim.fitting.traces`, registered to the simulated tip by the best rigid motion in the bending
plane, see :func:`register_trace`). ``experiment_video`` puts an experiment video to the right of
the simulation (scaled to the same height, frame nearest in time; its last frame is held if it is
shorter).

Units: SI (times in s, positions in m, sizes in pixels where named ``*_px``).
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

import dataclasses  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from prb_swim.core.errors import InputError, PrbSwimError, require_positive  # noqa: E402

PRESETS = ("auto", "side", "front", "top", "oblique", "track", "track-top")
OVERLAYS = ("time", "trail", "markers")
MARKER_RGBA = (1.0, 0.0, 0.0, 1.0)          # pure red: hue 0, full saturation
TRAIL_BGR = (0, 215, 255)                   # gold
MEASURED_BGR = (255, 255, 0)                # cyan
TEXT_BGR = (255, 255, 255)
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


def _track_body(model: mujoco.MjModel) -> int:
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
        rig.track_body = _track_body(model)
    return rig


# ------------------------------------------------------------------------------------------------
# coloured marker spheres
def marker_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the geoms named ``marker_NN`` (in name order)."""
    ids = []
    for g in range(model.ngeom):
        nm = model.geom(g).name
        if nm.startswith("marker_") and nm[7:].isdigit():
            ids.append((int(nm[7:]), g))
    return np.array([g for _, g in sorted(ids)], int)


def _local_radius(rm, s: float) -> float:
    """Half the section's largest dimension at arc length ``s`` [m] (circle radius, rectangle
    half-width)."""
    geo = rm.geometry
    k = int(np.clip(np.searchsorted(geo.segment_start, s, side="right") - 1, 0, len(rm.spec.segments) - 1))
    seg = rm.spec.segments[k]
    sec = seg.section
    if sec.shape == "circle":
        u = float(np.clip((s - geo.segment_start[k]) / seg.length, 0.0, 1.0))
        return float(sec.diameter(u)) / 2.0
    return 0.5 * max(sec.width, sec.thickness)


def add_marker_geoms(rm, fractions=None, *, arc_lengths=None, radius=None, rgba=MARKER_RGBA,
                     offset=(0.0, 0.0, 0.0)):
    """A copy of the RodModel ``rm`` with coloured marker spheres on its rod.

    Args:
        fractions: (K,) positions as fractions of the rod length (0 = base, 1 = tip); or
        arc_lengths: (K,) [m] from the rod base.
        radius: sphere radius [m] (default: the larger of 2 % of the rod length and 1.25 x a circular
            section's local radius, so a marker stands out of a round rod all round).
        rgba: colour (default pure red). offset: (3,) [m] added in the link's frame (x along the rod;
            e.g. ``(0, width / 2, 0)`` puts a marker on a strip's edge).

    Returns:
        a RodModel whose ``model``/``mjspec`` carry geoms ``marker_01 ...`` (base to tip), with the same
        ``nq`` and dynamics (no contacts, no mass: inertias are explicit).
    """
    from prb_swim.systems.flagellum.drag_lift import body_of_arc_length

    L = float(rm.geometry.length)
    if arc_lengths is None:
        if fractions is None:
            raise InputError("markers: give fractions or arc lengths")
        s = np.asarray(fractions, float).ravel() * L
    else:
        s = np.asarray(arc_lengths, float).ravel()
    if s.size == 0 or not np.all(np.isfinite(s)) or np.any(s < 0) or np.any(s > L * (1 + 1e-9)):
        raise InputError(f"markers: positions must lie on the rod (0 to {L:g} m), got {np.round(s, 6).tolist()}")
    s = np.minimum(s, L)
    bodies, along = body_of_arc_length(rm.geometry, s)
    ms = rm.mjspec.copy()
    mat = "marker_material"
    k = 0
    while any(m.name == mat for m in ms.materials):
        k += 1
        mat = f"marker_material_{k}"
    ms.add_material(name=mat, rgba=list(rgba), emission=1.0, specular=0.0, shininess=0.0, reflectance=0.0)
    off = np.asarray(offset, float)
    for i, (b, x, si) in enumerate(zip(bodies, along, s), 1):
        if radius is not None:
            r = float(radius)
        else:
            r = max(0.02 * L, 1.25 * _local_radius(rm, si)) if _circle_at(rm, si) else 0.02 * L
        body = ms.body(rm.body_names[int(b)])
        body.add_geom(name=f"marker_{i:02d}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0.0, 0.0],
                      pos=[float(x) + off[0], off[1], off[2]], material=mat, contype=0, conaffinity=0,
                      density=0.0, group=2)
    model = _compile(ms)
    if model.nq != rm.model.nq:  # pragma: no cover - geoms cannot add joints
        raise RuntimeError("adding marker geoms changed nq")
    _copy_runtime_fields(rm.model, model)
    return dataclasses.replace(rm, model=model, mjspec=ms)


def _circle_at(rm, s: float) -> bool:
    geo = rm.geometry
    k = int(np.clip(np.searchsorted(geo.segment_start, s, side="right") - 1, 0, len(rm.spec.segments) - 1))
    return rm.spec.segments[k].section.shape == "circle"


def _compile(ms: mujoco.MjSpec) -> mujoco.MjModel:
    previous = mujoco.get_mjcb_passive()     # as build.py: no foreign passive callback while compiling
    mujoco.set_mjcb_passive(None)
    try:
        return ms.compile()
    finally:
        mujoco.set_mjcb_passive(previous)


def _copy_runtime_fields(src: mujoco.MjModel, dst: mujoco.MjModel) -> None:
    """Fields build.py sets on the compiled model after compiling (length-constraint data)."""
    if src.neq == dst.neq:
        dst.eq_data[:] = src.eq_data
    if src.ntendon == dst.ntendon:
        dst.tendon_invweight0[:] = src.tendon_invweight0


# ------------------------------------------------------------------------------------------------
# replay
@dataclass
class Motion:
    """What a video replays: ``t`` (T,) [s] and ``qpos`` (T, nq) of the model rendered."""

    t: np.ndarray
    qpos: np.ndarray
    notes: list = field(default_factory=list)


def frame_times(t, fps: float, *, duration=None, start: float = 0.0, slowdown: float = 1.0) -> np.ndarray:
    """Simulated times [s] of the video frames: from ``t[0] + start`` every 1 / (fps x slowdown) s
    to the end of the record (or ``duration`` s of simulated time)."""
    t = np.asarray(t, float)
    t0 = float(t[0]) + float(start)
    t_end = float(t[-1]) if duration is None else min(float(t[-1]), t0 + float(duration))
    if t_end < t0 - 1e-12:
        raise InputError(f"--start: {start:g} s lies beyond the end of the record ({t[-1] - t[0]:g} s)")
    step = 1.0 / (fps * slowdown)
    n = int(math.floor((t_end - t0) / step + 1e-6)) + 1
    return t0 + np.arange(n) * step


def _quat_blocks(model: mujoco.MjModel) -> list:
    out = []
    for j in range(model.njnt):
        a = int(model.jnt_qposadr[j])
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            out.append(slice(a + 3, a + 7))
        elif model.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            out.append(slice(a, a + 4))
    return out


def qpos_at(model: mujoco.MjModel, t, qpos, tk: float, quats=None) -> np.ndarray:
    """qpos at time ``tk`` [s]: the sample at ``tk`` if there is one (within 1e-9 s), else linear
    interpolation between the neighbours with quaternions renormalised (clamped at the ends)."""
    i = int(np.searchsorted(t, tk))
    if i < len(t) and abs(t[i] - tk) <= 1e-9:
        return np.array(qpos[i], float)
    if i > 0 and abs(t[i - 1] - tk) <= 1e-9:
        return np.array(qpos[i - 1], float)
    if i <= 0:
        return np.array(qpos[0], float)
    if i >= len(t):
        return np.array(qpos[-1], float)
    w = (tk - t[i - 1]) / (t[i] - t[i - 1])
    q = (1.0 - w) * qpos[i - 1] + w * qpos[i]
    for sl in (quats if quats is not None else _quat_blocks(model)):
        q[sl] /= np.linalg.norm(q[sl])
    return q


# ------------------------------------------------------------------------------------------------
# measured markers
@dataclass
class MeasuredMarkers:
    """Measured points to draw: ``t`` (T,) [s] on the simulation's clock, ``pos`` (T, K, 3) [m] world."""

    t: np.ndarray
    pos: np.ndarray
    source: str = ""
    notes: list = field(default_factory=list)


def register_trace(trace_t, trace_xy, sim_t, sim_tip):
    """Map a 2-D deflection trace (tracker frame) onto the simulated tip.

    The simulated tip positions (S, 3) [m] at ``sim_t`` are interpolated to the trace times; their
    best-fit plane (principal axes) is the bending plane; the rigid motion (rotation, translation,
    and a mirror if it fits better) mapping the trace's (T, 2) points onto the simulated tip in that
    plane is found by least squares (Kabsch). Returns ((T, 3) world points [m], rms [m]).
    """
    tt = np.asarray(trace_t, float)
    xy = np.asarray(trace_xy, float)[:, :2]
    sim_t = np.asarray(sim_t, float)
    tip = np.asarray(sim_tip, float)
    sel = (tt >= sim_t[0] - 1e-9) & (tt <= sim_t[-1] + 1e-9)
    if sel.sum() < 3:
        raise InputError("the trace does not overlap the simulated times (needs 3 common samples)")
    ref = np.column_stack([np.interp(tt[sel], sim_t, tip[:, c]) for c in range(3)])
    c3 = ref.mean(axis=0)
    _, _, vt = np.linalg.svd(ref - c3, full_matrices=False)
    e1, e2 = vt[0], vt[1]
    tgt = np.column_stack([(ref - c3) @ e1, (ref - c3) @ e2])
    src = xy[sel]
    cs = src.mean(axis=0)
    best = None
    for mirror in (1.0, -1.0):
        s = (src - cs) * np.array([1.0, mirror])
        u, _, wt = np.linalg.svd(s.T @ tgt)
        dfix = np.sign(np.linalg.det(u @ wt)) or 1.0
        R = u @ np.diag([1.0, dfix]) @ wt
        err = float(np.sqrt(np.mean(np.sum((s @ R - tgt) ** 2, axis=1))))
        if best is None or err < best[0]:
            best = (err, mirror, R)
    err, mirror, R = best
    plane = ((xy - cs) * np.array([1.0, mirror])) @ R
    world = c3 + plane[:, :1] * e1 + plane[:, 1:2] * e2
    return world, err


def measured_markers(path: str, *, sim_t=None, sim_tip=None) -> MeasuredMarkers:
    """Measured markers from a marker CSV (world frame, :func:`prb_swim.systems.flagellum.drag_lift.read_markers`) or a
    deflection trace (registered to the simulated tip, :func:`register_trace`; needs ``sim_t``,
    ``sim_tip``)."""
    from prb_swim.core.io import read_text

    text = read_text(path, "trace or marker file")
    header = next((ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")), "")
    cols = [c.strip().lower() for c in header.split(",")]
    if "m1_x" in cols and "m1_z" in cols:
        from prb_swim.systems.flagellum.drag_lift import read_markers

        md = read_markers(path)
        return MeasuredMarkers(t=md.t, pos=md.pos, source=path)
    from prb_swim.fitting.traces import read_trace

    tr = read_trace(path, min_rows=3)
    if sim_t is None or sim_tip is None:
        raise InputError(f"{path}: a deflection trace is drawn registered to the simulated tip; no simulated tip given")
    world, err = register_trace(tr.t, tr.pos[:, :2], sim_t, sim_tip)
    return MeasuredMarkers(t=tr.t, pos=world[:, None, :], source=path,
                           notes=[f"trace registered to the simulated tip in the bending plane: "
                                  f"rms {err * 1e3:.3g} mm"])


# ------------------------------------------------------------------------------------------------
# the video
@dataclass
class RenderStats:
    """What :func:`render_video` did. ``render_fps``: frames per second of wall time over the whole
    frame loop (set state, render, overlays, encode). ``times`` (F,) [s] simulated time of each frame;
    ``marker_px`` (F, K, 2) [px] projected centres of the coloured marker geoms (None without);
    ``tip_px`` (F, 2) [px] projected ``site_tip`` (None without)."""

    path: str
    frames: int
    width: int
    height: int
    fps: float
    duration: float
    wall_time: float
    render_fps: float
    backend: str
    camera: CameraRig
    times: np.ndarray
    marker_px: np.ndarray | None = None
    tip_px: np.ndarray | None = None
    notes: list = field(default_factory=list)

    def summary(self) -> str:
        return (f"{self.frames} frames {self.width}x{self.height} at {self.fps:g} fps ({self.duration:.4g} s "
                f"simulated), rendered at {self.render_fps:.1f} frames/s ({self.backend}, wall {self.wall_time:.2f} s)")


def _as_model(rm_or_spec, overrides=()):
    if isinstance(rm_or_spec, mujoco.MjModel):
        return None, rm_or_spec
    if hasattr(rm_or_spec, "model"):
        return rm_or_spec, rm_or_spec.model
    from prb_swim.engine.build import build

    rm = build(rm_or_spec, overrides)
    return rm, rm.model


def _motion(traj) -> Motion:
    if isinstance(traj, Motion):
        return traj
    t = np.asarray(traj.t, float)
    q = np.asarray(traj.qpos, float)
    if q.ndim != 2 or len(q) != len(t) or len(t) < 1:
        raise InputError("trajectory: needs t (T,) and qpos (T, nq)")
    return Motion(t=t, qpos=q)


class _Experiment:
    """Frames of an experiment video by time (sequential reads; the last frame is held)."""

    def __init__(self, path: str, height: int):
        import cv2

        if not os.path.isfile(path):
            raise InputError(f"{path}: no such experiment video")
        self.cap = cv2.VideoCapture(path)
        ok, frame = self.cap.read() if self.cap.isOpened() else (False, None)
        if not ok:
            raise InputError(f"{path}: not a readable video (corrupt or unsupported)")
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS)) or 0.0
        if not (self.fps > 0 and math.isfinite(self.fps)):
            raise InputError(f"{path}: the video does not state its frame rate")
        self.path, self.height = path, height
        self.index, self.frame, self.ended = 0, frame, False
        h, w = frame.shape[:2]
        self.width = max(1, int(round(w * height / h)))

    def at(self, tau: float):
        import cv2

        want = int(round(tau * self.fps))
        while not self.ended and self.index < want:
            ok, frame = self.cap.read()
            if not ok:
                self.ended = True
                break
            self.index += 1
            self.frame = frame
        return cv2.resize(self.frame, (self.width, self.height), interpolation=cv2.INTER_AREA)

    def close(self):
        self.cap.release()


def _motion_points(model, data, motion: Motion, times, track_body: int):
    """(all points (P, 3), points relative to the tracked body (P, 3)) over the frames: body origins,
    the geoms' bounding spheres (+- rbound along each axis) and sites."""
    quats = _quat_blocks(model)
    every = max(1, len(times) // 200)
    pts, rel = [], []
    vis = (model.geom_rbound > 0) & (model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE) & (model.geom_group <= 2)
    r = model.geom_rbound[vis][:, None]
    box = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    for tk in list(times[::every]) + [times[-1]]:
        data.qpos[:] = qpos_at(model, motion.t, motion.qpos, tk, quats)
        mujoco.mj_kinematics(model, data)
        p = [data.xpos[1:], data.site_xpos]
        if vis.any():
            gp = data.geom_xpos[vis]
            p.append((gp[:, None, :] + r[:, :, None] * box[None]).reshape(-1, 3))
        p = np.concatenate(p)
        pts.append(p)
        rel.append(p - data.xpos[track_body])
    return np.concatenate(pts), np.concatenate(rel)


def render_video(rm_or_spec, traj, out_mp4: str, *, fps: float = 30.0, width: int = 640, height: int = 480,
                 camera="auto", overlays=("time", "trail", "markers"), markers=None, experiment_video=None,
                 duration=None, start: float = 0.0, slowdown: float = 1.0, trail_seconds=None,
                 shadows: bool = False, show_sites: bool = False, show_body: bool = True,
                 overrides=()) -> RenderStats:
    """Render a recorded run to an MP4 file (OpenCV, fourcc mp4v), atomically.

    Args:
        rm_or_spec: the model the trajectory belongs to (a RodModel, a VehicleModel, anything with
            ``.model``, an ``MjModel``, or a spec path built with ``overrides``); a model with marker
            geoms (:func:`add_marker_geoms`) renders them.
        traj: a :class:`~prb_swim.engine.simulate.Trajectory` or :class:`Motion` (``t`` [s], ``qpos``).
        fps: video frames per second; ``slowdown``: video seconds per simulated second (> 1: slow motion).
        width, height: of the simulation image [px] (the experiment, if any, is added to the right).
        camera: a preset (module docstring), a model camera name, or a :class:`CameraRig`.
        overlays: any of "time", "trail", "markers".
        markers: measured markers to draw (:class:`MeasuredMarkers` or anything with ``t`` (T,) and
            ``pos`` (T, K, 3) [m] world, e.g. :class:`prb_swim.systems.flagellum.drag_lift.Markers`).
        experiment_video: path of a video shown side by side (frame nearest to the video time).
        duration, start: simulated seconds to show and where to start (from the record's first time).
        trail_seconds: length of the tip trail [s] of simulated time (None: from the first frame).
        shadows: render shadows (about 3-10x slower on a CPU).
        show_sites: draw the model's sites (off by default: ``site_base`` is red, like the markers).
        show_body: draw the model's own geoms (group 1: rod, head); False shows the marker spheres
            (group 2) alone, as markers painted round the body that it never hides.

    Returns:
        :class:`RenderStats`.

    Raises:
        InputError: bad arguments or files (naming them); RenderError: no offscreen GL context.
    """
    import cv2

    from prb_swim.core.io import atomic_path

    for nm, v in (("fps", fps), ("slowdown", slowdown)):
        require_positive(nm, v)
    require_positive("duration", duration)
    if trail_seconds is not None:
        require_positive("trail", trail_seconds)
    if not (isinstance(width, (int, np.integer)) and isinstance(height, (int, np.integer)) and width >= 16
            and height >= 16):
        raise InputError(f"--width/--height: must be whole numbers of pixels >= 16, got {width} x {height}")
    if not (start >= 0 and math.isfinite(start)):
        raise InputError(f"--start: must be >= 0 s, got {start}")
    bad = [o for o in overlays if o not in OVERLAYS]
    if bad:
        raise InputError(f"overlays: unknown {', '.join(bad)} (choose from {', '.join(OVERLAYS)})")
    out_mp4 = os.fspath(out_mp4)
    if not out_mp4.lower().endswith(".mp4"):
        raise InputError(f"{out_mp4}: the output video must be an .mp4 file")
    rm, model0 = _as_model(rm_or_spec, overrides)
    motion = _motion(traj)
    if motion.qpos.shape[1] != model0.nq:
        raise InputError(f"trajectory: qpos has {motion.qpos.shape[1]} columns, the model has nq = {model0.nq}")
    import copy

    model = copy.deepcopy(model0)
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
    model.vis.headlight.ambient[:] = np.maximum(model.vis.headlight.ambient, 0.25)   # brighter than the
    model.vis.headlight.diffuse[:] = np.maximum(model.vis.headlight.diffuse, 0.6)    # default 0.1 / 0.4
    times = frame_times(motion.t, fps, duration=duration, start=start, slowdown=slowdown)
    data = mujoco.MjData(model)
    quats = _quat_blocks(model)
    if isinstance(camera, CameraRig):
        rig = camera
    else:
        tb = _track_body(model)
        pts, rel = _motion_points(model, data, motion, times, tb)
        rig = camera_rig(model, str(camera), pts, width, height, track_points=rel, rm=rm)
        if rig.track_body >= 0:
            data.qpos[:] = qpos_at(model, motion.t, motion.qpos, times[0], quats)
            mujoco.mj_kinematics(model, data)
            rig.track_origin = data.xpos[rig.track_body].copy()
            rig.lookat = rig.lookat + rig.track_origin
        if rig.fixed < 0:
            # keep the far clipping plane beyond the framed scene
            need = 2.0 * (rig.distance + float(np.ptp(pts, axis=0).max())) / float(model.vis.map.zfar)
            model.stat.extent = max(float(model.stat.extent), need)
    mids = marker_geom_ids(model)
    tip_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "site_tip")
    meas = None
    if markers is not None and "markers" in overlays:
        meas = markers if isinstance(markers, MeasuredMarkers) else MeasuredMarkers(
            t=np.asarray(markers.t, float), pos=np.asarray(markers.pos, float))
        if meas.pos.ndim != 3 or meas.pos.shape[2] != 3 or len(meas.pos) != len(meas.t):
            raise InputError("markers: need t (T,) and pos (T, K, 3) [m]")
    exp = _Experiment(os.fspath(experiment_video), height) if experiment_video is not None else None
    total_w = width + (exp.width if exp is not None else 0)
    F = len(times)
    marker_px = np.full((F, len(mids), 2), np.nan) if len(mids) else None
    tip_px = np.full((F, 2), np.nan) if tip_site >= 0 else None
    tip_world = np.full((F, 3), np.nan)
    font = max(0.35, height / 640.0)
    ring = max(4.0, height / 60.0)
    renderer = make_renderer(model, height, width)
    opt = mujoco.MjvOption()
    if not show_sites:
        opt.sitegroup[:] = 0          # build.py's red site_base would read as a red marker
    if not show_body:
        opt.geomgroup[1] = 0
    notes = list(motion.notes) + (list(meas.notes) if meas is not None else [])
    wall0 = time.perf_counter()
    try:
        with atomic_path(out_mp4, suffix=".mp4") as tmp:
            writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (int(total_w), int(height)))
            if not writer.isOpened():
                raise InputError(f"{out_mp4}: OpenCV cannot open an mp4v video writer here")
            try:
                for k, tk in enumerate(times):
                    data.qpos[:] = qpos_at(model, motion.t, motion.qpos, tk, quats)
                    data.qvel[:] = 0.0
                    mujoco.mj_forward(model, data)
                    cam = rig.at(data)
                    renderer.update_scene(data, camera=cam, scene_option=opt)
                    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
                    rgb = renderer.render()
                    frame = np.ascontiguousarray(rgb[:, :, ::-1])
                    if len(mids):
                        marker_px[k] = project(model, data, cam, data.geom_xpos[mids], width, height)
                    if tip_site >= 0:
                        tip_world[k] = data.site_xpos[tip_site]
                        tip_px[k] = project(model, data, cam, tip_world[k:k + 1], width, height)[0]
                    if "trail" in overlays and tip_site >= 0 and k > 0:
                        lo = 0 if trail_seconds is None else int(np.searchsorted(times, tk - trail_seconds - 1e-12))
                        pix = project(model, data, cam, tip_world[lo:k + 1], width, height)
                        pix = pix[np.all(np.isfinite(pix), axis=1)]
                        if len(pix) >= 2:
                            cv2.polylines(frame, [np.round(pix * 16).astype(np.int32)], False, TRAIL_BGR,
                                          1, cv2.LINE_AA, shift=4)
                    if meas is not None:
                        _draw_measured(cv2, frame, model, data, cam, meas, tk, width, height, ring)
                    if "time" in overlays:
                        cv2.putText(frame, f"t = {tk:.3f} s", (8, int(8 + 22 * font)), cv2.FONT_HERSHEY_SIMPLEX,
                                    font, TEXT_BGR, 1, cv2.LINE_AA)
                    if exp is not None:
                        frame = np.hstack([frame, exp.at((tk - times[0]) * slowdown)])
                    writer.write(frame)
            finally:
                writer.release()
    finally:
        renderer.close()
        if exp is not None:
            if exp.ended:
                notes.append(f"{exp.path}: shorter than the simulation; its last frame is held")
            exp.close()
    wall = time.perf_counter() - wall0
    return RenderStats(path=out_mp4, frames=F, width=int(total_w), height=int(height), fps=float(fps),
                       duration=float(times[-1] - times[0]), wall_time=wall, render_fps=F / max(wall, 1e-9),
                       backend=backend() or "?", camera=rig, times=times, marker_px=marker_px, tip_px=tip_px,
                       notes=notes)


def _draw_measured(cv2, frame, model, data, cam, meas: MeasuredMarkers, tk, width, height, ring):
    """Rings at the measured markers of the sample nearest ``tk`` (within half a sample interval)."""
    i = int(np.argmin(np.abs(meas.t - tk)))
    dt = float(np.median(np.diff(meas.t))) if len(meas.t) > 1 else math.inf
    if abs(meas.t[i] - tk) > 0.5 * dt + 1e-9:
        return
    pix = project(model, data, cam, meas.pos[i], width, height)
    for p in pix:
        if np.all(np.isfinite(p)):
            c = tuple(int(v) for v in np.round(p * 16))   # OpenCV: pixel centres at integers, as project()
            cv2.circle(frame, c, int(round(ring * 16)), MEASURED_BGR, 1, cv2.LINE_AA, shift=4)


# ------------------------------------------------------------------------------------------------
# runs from files, and other systems
def motion_from_run(rm, path: str) -> Motion:
    """The :class:`Motion` of a ``prb-swim simulate`` CSV replayed on ``rm`` (rebuilt from the spec
    and overrides the run was made with).

    The rod joints and the motor come from their columns. Mount joints are recovered from the
    recorded head (carriage) and base positions: slides from the head's displacement along their
    axes, the arm's angle and a hull's heading from the turn of the head (resp. of base - head) about
    the vertical, a free joint's position from the head and its attitude as the smallest turn taking
    the initial base - head direction to the recorded one (its roll about that line is not recorded).
    The recovered tip is checked against the ``tip_*`` columns.
    """
    from prb_swim.engine.simulate import read_csv

    cols = read_csv(path)
    if "t" not in cols:
        raise InputError(f"{path}: no 't' column (a prb-swim simulate CSV starts with t)")
    t = cols["t"]
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise InputError(f"{path}: column 't' must increase strictly")
    m = rm.model
    missing = [n for n in rm.joint_names if n not in cols]
    if missing:
        raise InputError(f"{path}: no column {missing[0]!r} for the model's joint (was the run made with this spec "
                         f"and the same --set overrides? the model has {len(rm.joint_names)} rod joints)")
    T = len(t)
    q = np.tile(m.qpos0, (T, 1))
    for n in rm.joint_names:
        q[:, m.joint(n).qposadr[0]] = cols[n]
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    notes = []
    exact = True

    def jid(name):
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

    if jid("motor") >= 0:
        if "motor_angle" not in cols:
            raise InputError(f"{path}: no column 'motor_angle' (the model has a motor)")
        q[:, m.joint("motor").qposadr[0]] = cols["motor_angle"]
    need_head = any(jid(n) >= 0 for n in ("slide", "slide_x", "slide_y", "yaw", "arm", "root"))
    if need_head:
        for c in ("head_x", "head_y", "head_z", "base_x", "base_y", "base_z"):
            if c not in cols:
                raise InputError(f"{path}: no column {c!r} (needed to place the moving mount)")
        head = np.column_stack([cols["head_x"], cols["head_y"], cols["head_z"]])
        base = np.column_stack([cols["base_x"], cols["base_y"], cols["base_z"]])
        hb = _track_body(m)
        head0 = d.xpos[hb].copy()
        base0 = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "site_base")].copy()
        for n in ("slide", "slide_x", "slide_y"):
            j = jid(n)
            if j >= 0:
                q[:, m.jnt_qposadr[j]] = (head - head0) @ d.xaxis[j]
        j = jid("arm")
        if j >= 0:
            pivot = d.xanchor[j]
            q[:, m.jnt_qposadr[j]] = _turn_about_z(head0 - pivot, head - pivot)
        v0 = base0 - head0
        v = base - head
        j = jid("yaw")
        if j >= 0:
            if np.linalg.norm(v0[:2]) > 1e-9:
                q[:, m.jnt_qposadr[j]] = _turn_about_z(v0, v)
            else:
                notes.append("the hull's heading is not recorded (no head): shown at its initial heading")
                exact = False
        j = jid("root")
        if j >= 0:
            a = m.jnt_qposadr[j]
            q[:, a:a + 3] = head
            if np.linalg.norm(v0) > 1e-9:
                q0 = m.qpos0[a + 3:a + 7]
                for i in range(T):
                    q[i, a + 3:a + 7] = _quat_mul(_min_turn(v0, v[i]), q0)
            notes.append("free mount: the roll about the head-base line is not recorded (smallest turn shown)")
            exact = False
    # check the replay against the recorded tip
    if all(c in cols for c in ("tip_x", "tip_y", "tip_z")):
        st = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "site_tip")
        tip = np.column_stack([cols["tip_x"], cols["tip_y"], cols["tip_z"]])
        worst = 0.0
        for i in np.unique(np.linspace(0, T - 1, min(T, 50)).astype(int)):
            d.qpos[:] = q[i]
            mujoco.mj_kinematics(m, d)
            worst = max(worst, float(np.linalg.norm(d.site_xpos[st] - tip[i])))
        tol = 1e-4 * float(rm.geometry.length) + 1e-7
        if worst > tol:
            msg = (f"{path}: the replayed tip is {worst * 1e3:.3g} mm off the recorded one (was the run made with "
                   f"this spec and the same --set overrides?)")
            if exact:
                raise InputError(msg)
            notes.append(msg)
    return Motion(t=t, qpos=q, notes=notes)


def _turn_about_z(r0, r) -> np.ndarray:
    r = np.atleast_2d(r)
    ang = np.arctan2(r0[0] * r[:, 1] - r0[1] * r[:, 0], r0[0] * r[:, 0] + r0[1] * r[:, 1])
    return np.unwrap(ang)


def _min_turn(a, b) -> np.ndarray:
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    c = np.cross(a, b)
    w = 1.0 + float(a @ b)
    if w < 1e-12:
        perp = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        q = np.concatenate([[0.0], perp / np.linalg.norm(perp)])
    else:
        q = np.concatenate([[w], c])
    return q / np.linalg.norm(q)


def _quat_mul(a, b) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def vehicle_motion(vm, *, mode: str = "straight", duration: float = 2.0, fraction: float = 1.0,
                   sample_rate: float = 30.0) -> tuple:
    """(model, :class:`Motion`) of the four-flagella vehicle (:mod:`prb_swim.systems.flagellum.vehicle`) run in ``mode``
    for ``duration`` s, with the full state sampled at ``sample_rate`` Hz (the vehicle's own run
    records the shell and the motors only)."""
    from prb_swim.engine import hydro
    from prb_swim.core.errors import SimulationDiverged
    from prb_swim.systems.flagellum.vehicle import prepare_run

    m, forces, q0, _running, targets, _bal = prepare_run(vm, mode, fraction)
    d = mujoco.MjData(m)
    d.qpos[[mod.motor_qadr for mod in vm.modules]] = q0
    d.ctrl[[mod.actuator for mod in vm.modules]] = targets
    dt = m.opt.timestep
    every = max(1, int(round(1.0 / (sample_rate * dt))))
    n = int(round(duration / dt)) // every
    t, q = [0.0], [d.qpos.copy()]
    with hydro.installed(forces):
        mujoco.mj_forward(m, d)
        for _ in range(n):
            mujoco.mj_step(m, d, every)
            if not np.all(np.isfinite(d.qpos)):
                raise SimulationDiverged(float(d.time), "NaN in the state", "try a smaller simulation.timestep")
            t.append(float(d.time))
            q.append(d.qpos.copy())
    return m, Motion(t=np.array(t), qpos=np.array(q))


# ------------------------------------------------------------------------------------------------
# CLI
def add_render_arguments(parser) -> None:
    """Arguments of ``prb-swim render`` on an argparse (sub)parser."""
    parser.add_argument("spec", nargs="?", help="model spec (TOML): a rod spec, a vehicle or a microswimmer spec")
    parser.add_argument("--spec", dest="spec_opt", metavar="SPEC", help="the spec a --run was made with")
    parser.add_argument("--run", help="render this prb-swim simulate CSV instead of simulating (needs the spec)")
    parser.add_argument("--out", required=True, help="output video (.mp4, mp4v)")
    parser.add_argument("--duration", type=float, help="simulated seconds (default: the spec's, or the whole run)")
    parser.add_argument("--start", type=float, default=0.0, help="first video frame at this simulated time [s]")
    parser.add_argument("--fps", type=float, default=30.0, help="video frames per second (default 30)")
    parser.add_argument("--slowdown", type=float, default=1.0,
                        help="video seconds per simulated second (default 1; 10 = ten times slower)")
    parser.add_argument("--width", type=int, default=640, help="image width [px] (default 640)")
    parser.add_argument("--height", type=int, default=480, help="image height [px] (default 480)")
    parser.add_argument("--camera", default="auto",
                        help=f"{', '.join(PRESETS)} (default auto), or a model camera name (model:NAME)")
    parser.add_argument("--markers", type=int, default=0, metavar="N",
                        help="draw N red marker spheres evenly along the rod (the last at the tip)")
    parser.add_argument("--marker-radius", type=float, help="marker sphere radius [m] (default from the rod)")
    parser.add_argument("--trace", help="measured markers drawn over the body: a marker CSV (world frame) or a "
                                        "deflection trace (registered to the simulated tip)")
    parser.add_argument("--side-by-side", metavar="VIDEO", help="an experiment video shown next to the simulation")
    parser.add_argument("--overlays", default="time,trail,markers",
                        help="comma-separated overlays: time, trail, markers, or none (default all)")
    parser.add_argument("--trail", type=float, help="tip-trail length [s] (default: since the first frame)")
    parser.add_argument("--shadows", action="store_true", help="render shadows (slow on a CPU)")
    parser.add_argument("--mode", default="straight", help="vehicle only: straight, steer or hold")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a spec value by its dotted key (repeatable)")


def render_cli(args) -> int:
    """``prb-swim render``: simulate (or read --run), render, print the closing note."""
    from prb_swim.systems.microswimmer import swimmer as microswimmer
    from prb_swim.systems.flagellum import vehicle
    from prb_swim.core.io import check_output_dirs

    check_output_dirs(args.out)
    if not str(args.out).lower().endswith(".mp4"):
        raise InputError(f"{args.out}: the output video must be an .mp4 file")
    for nm in ("duration", "fps", "slowdown", "trail", "marker_radius"):
        require_positive(nm.replace("_", "-"), getattr(args, nm, None))
    if args.markers < 0:
        raise InputError(f"--markers: must be >= 0, got {args.markers}")
    spec_path = args.spec or args.spec_opt
    if args.spec and args.spec_opt and args.spec != args.spec_opt:
        raise InputError("give the spec once (positional or --spec)")
    if spec_path is None:
        raise InputError("render needs a spec (prb-swim render SPEC ... or --run RUN.csv --spec SPEC)")
    if not os.path.isfile(spec_path):
        raise InputError(f"{spec_path}: no such spec file")
    ov = [o.strip() for o in args.overlays.split(",") if o.strip()]
    overlays = () if ov == ["none"] else tuple(ov)
    bad = [o for o in overlays if o not in OVERLAYS]
    if bad:
        raise InputError(f"--overlays: unknown {', '.join(bad)} (choose from {', '.join(OVERLAYS)} or none)")
    if args.side_by_side is not None and not os.path.isfile(args.side_by_side):
        raise InputError(f"{args.side_by_side}: no such experiment video")
    rate = args.fps * args.slowdown
    t_sim = time.perf_counter()
    kind = "rod"
    if vehicle.is_vehicle_spec(spec_path):
        if args.run:
            raise InputError("--run: vehicle runs record the shell and motors only; render the spec instead")
        kind = "vehicle"
        vm = vehicle.build_vehicle(spec_path, args.set)
        model, motion = vehicle_motion(vm, mode=args.mode, duration=args.duration or 2.0, sample_rate=rate)
        rm = dataclasses.replace(vm, model=model)
    elif microswimmer.is_swimmer_spec(spec_path):
        if args.run:
            raise InputError("--run: render a microswimmer from its spec")
        kind = "microswimmer"
        sw = microswimmer.load_swimmer(spec_path, args.set)
        run = microswimmer.run_point(sw, "slider")
        rm = microswimmer.build_model(sw, mount="slider")
        motion = _motion(run.traj)
        motion.notes.append("microswimmer: MuJoCo units are mm, mg and s")
    else:
        from prb_swim.engine.build import build

        rm = build(spec_path, args.set)
        if args.run:
            motion = motion_from_run(rm, args.run)
        else:
            from prb_swim.engine.simulate import simulate

            duration = args.duration if args.duration is not None else rm.spec.simulation.duration
            traj = simulate(rm, args.start + duration, sample_rate=rate)
            motion = _motion(traj)
    t_sim = time.perf_counter() - t_sim
    if args.markers:
        if kind != "rod":
            raise InputError("--markers: marker spheres go on rod specs")
        rm = add_marker_geoms(rm, np.arange(1, args.markers + 1) / args.markers, radius=args.marker_radius)
    meas = None
    if args.trace:
        d = mujoco.MjData(rm.model)
        st = mujoco.mj_name2id(rm.model, mujoco.mjtObj.mjOBJ_SITE, "site_tip")
        tips = []
        for qk in motion.qpos:
            d.qpos[:] = qk
            mujoco.mj_kinematics(rm.model, d)
            tips.append(d.site_xpos[st].copy())
        meas = measured_markers(args.trace, sim_t=motion.t, sim_tip=np.array(tips))
    stats = render_video(rm, motion, args.out, fps=args.fps, width=args.width, height=args.height,
                         camera=args.camera, overlays=overlays, markers=meas, experiment_video=args.side_by_side,
                         duration=args.duration, start=args.start, slowdown=args.slowdown,
                         trail_seconds=args.trail, shadows=args.shadows)
    src = args.run if args.run else f"{spec_path} (simulated in {t_sim:.2f} s)"
    print(f"render: {src}, camera {stats.camera.name}")
    for note in stats.notes:
        print(f"  note: {note}")
    print(f"  wrote {args.out}: {stats.summary()}")
    return 0
