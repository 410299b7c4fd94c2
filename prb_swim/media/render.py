"""Offscreen video of a recorded run: MuJoCo's ``Renderer`` on the CPU, written with OpenCV.

Videos are rendered from a recorded trajectory, never inside the simulation loop: every video frame
sets ``qpos`` from the trajectory at the frame's time (:func:`prb_swim.media.replay.qpos_at`), runs
``mj_forward`` and renders. The pieces live in their own modules and are named here too:

* :mod:`prb_swim.media.camera`: the offscreen GL context (:func:`make_renderer`), camera presets
  framed on the motion (:func:`camera_rig`) and the projection of world points to pixels (:func:`project`);
* :mod:`prb_swim.media.markers`: coloured marker spheres on the rod (:func:`add_marker_geoms`) and
  measured markers to draw (:func:`measured_markers`);
* :mod:`prb_swim.media.replay`: the :class:`Motion` a video replays, from a trajectory, a run CSV or a
  spec (:func:`motion_of_spec`, through the systems registry).

Overlays (drawn with OpenCV after rendering, at the projected positions, sub-pixel): the time
(``time``), the tip trail (``trail``: ``site_tip`` over the frames so far), and measured markers
(``markers``, rings) from a marker CSV (world frame, :mod:`prb_swim.systems.flagellum.drag_lift`) or a
deflection trace (:mod:`prb_swim.fitting.traces`, registered to the simulated tip by the best rigid
motion in the bending plane, see :func:`register_trace`). ``experiment_video`` puts an experiment
video to the right of the simulation (scaled to the same height, frame nearest in time; its last
frame is held if it is shorter).

:func:`render_spec` is ``prb-swim render``'s whole job (motion, markers, video) without the CLI.

Units: SI (times in s, positions in m, sizes in pixels where named ``*_px``).
"""
from __future__ import annotations

import copy
import math
import os
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

try:  # H.264 for browsers (a static FFmpeg shipped in the wheel); mp4v through OpenCV without it
    import imageio_ffmpeg
except ImportError:  # pragma: no cover
    imageio_ffmpeg = None

from prb_swim.core.errors import InputError, require_positive
from prb_swim.core.io import atomic_path
from prb_swim.engine.build import build
from prb_swim.media.camera import (PRESETS, CameraRig, RenderError, auto_camera, backend, camera_rig,
                                   frame_camera, make_renderer, project, track_body)
from prb_swim.media.markers import (MARKER_RGBA, MeasuredMarkers, add_marker_geoms, marker_geom_ids,
                                    measured_markers, register_trace)
from prb_swim.media.replay import (Motion, SpecMotion, as_motion, frame_times, motion_from_run, motion_of_spec,
                                   qpos_at, quat_blocks, tip_positions, vehicle_motion)

__all__ = [
    "OVERLAYS", "RenderStats", "render_video", "render_spec",
    # re-exported from camera, markers and replay (their home modules)
    "PRESETS", "CameraRig", "RenderError", "auto_camera", "backend", "camera_rig", "frame_camera",
    "make_renderer", "project", "track_body", "MARKER_RGBA", "MeasuredMarkers", "add_marker_geoms",
    "marker_geom_ids", "measured_markers", "register_trace", "Motion", "SpecMotion", "as_motion",
    "frame_times", "motion_from_run", "motion_of_spec", "qpos_at", "quat_blocks", "tip_positions",
    "vehicle_motion",
]

OVERLAYS = ("time", "trail", "markers")
TRAIL_BGR = (0, 215, 255)                   # gold
MEASURED_BGR = (255, 255, 0)                # cyan
TEXT_BGR = (255, 255, 255)


@dataclass
class RenderStats:
    """What :func:`render_video` did. ``render_fps``: frames per second of wall time over the whole
    frame loop (set state, render, overlays, encode). ``times`` (F,) [s] simulated time of each frame;
    ``marker_px`` (F, K, 2) [px] projected centres of the coloured marker geoms (None without);
    ``tip_px`` (F, 2) [px] projected ``site_tip`` (None without). From :func:`render_spec` also:
    ``system`` (the registry's name of the spec's system) and ``prepare_time`` [s] of wall time spent
    simulating (or reading the run) before rendering."""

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
    system: str = ""
    prepare_time: float = 0.0
    codec: str = ""

    def summary(self) -> str:
        return (f"{self.frames} frames {self.width}x{self.height} at {self.fps:g} fps ({self.duration:.4g} s "
                f"simulated), rendered at {self.render_fps:.1f} frames/s ({self.backend}, wall {self.wall_time:.2f} s)")


#: Video codecs tried in order -> what they are. H.264 plays in every browser: it is written by the
#: FFmpeg that imageio-ffmpeg ships (libx264, yuv420p, CRF 12, faststart) and, failing that, by
#: OpenCV's "avc1" where its build has an encoder (the pip wheels do not); MPEG-4 Part 2 ("mp4v"),
#: which OpenCV always writes but many browsers do not play, is the last resort, with a note.
CODECS = {"libx264": "H.264", "avc1": "H.264", "mp4v": "MPEG-4 Part 2"}
_CODEC_OK: dict = {}     # codec -> whether this process could open a writer with it (probe once)


class _FfmpegWriter:
    """``write(bgr_frame)`` / ``release()`` over imageio-ffmpeg's H.264 pipe (the OpenCV writer's API)."""

    def __init__(self, path: str, fps: float, size: tuple):
        self._gen = imageio_ffmpeg.write_frames(
            path, size, fps=float(fps), codec="libx264", pix_fmt_in="bgr24", pix_fmt_out="yuv420p",
            quality=None, macro_block_size=1, ffmpeg_log_level="error",
            output_params=["-crf", "12", "-preset", "veryfast", "-movflags", "+faststart"])
        self._gen.send(None)

    def write(self, frame) -> None:
        self._gen.send(np.ascontiguousarray(frame))

    def release(self) -> None:
        if self._gen is not None:
            self._gen.close()
            self._gen = None


def video_writer(cv2, path: str, fps: float, size: tuple, codecs=None):
    """An opened video writer on ``path`` (``size`` = (width, height) [px]) with the first codec of
    :data:`CODECS` that works here, as ``(writer, codec, note)``; ``note`` is "" for H.264, else one line
    saying the video is mp4v and why. Raises InputError if no codec opens. (yuv420p H.264 needs even
    sizes: an odd width or height goes to OpenCV.)"""
    if codecs is not None and not set(codecs) <= set(CODECS):
        raise InputError(f"codec: one of {', '.join(CODECS)}, got {codecs!r}")
    for codec in (CODECS if codecs is None else codecs):
        if _CODEC_OK.get(codec) is False:
            continue
        if codec == "libx264":
            if imageio_ffmpeg is None or size[0] % 2 or size[1] % 2:
                continue
            try:
                writer = _FfmpegWriter(path, fps, size)
            except (OSError, RuntimeError):
                _CODEC_OK[codec] = False
                continue
            _CODEC_OK[codec] = True
            return writer, codec, ""
        writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*codec), float(fps), size)
        _CODEC_OK[codec] = bool(writer.isOpened())
        if _CODEC_OK[codec]:
            note = "" if codec == "avc1" else (
                "video codec mp4v (MPEG-4 Part 2): no H.264 encoder here (imageio-ffmpeg missing and OpenCV "
                "without avc1), so browsers may not play the file; re-encode with ffmpeg -c:v libx264 for the web")
            return writer, codec, note
        writer.release()
    raise InputError(f"{path}: no H.264 or mp4v video writer can be opened here")


def _as_model(rm_or_spec, overrides=()):
    if isinstance(rm_or_spec, mujoco.MjModel):
        return None, rm_or_spec
    if hasattr(rm_or_spec, "model"):
        return rm_or_spec, rm_or_spec.model
    rm = build(rm_or_spec, overrides)
    return rm, rm.model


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


def _motion_points(model, data, motion: Motion, times, tracked: int):
    """(all points (P, 3), points relative to the tracked body (P, 3)) over the frames: body origins,
    the geoms' bounding spheres (+- rbound along each axis) and sites."""
    quats = quat_blocks(model)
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
        rel.append(p - data.xpos[tracked])
    return np.concatenate(pts), np.concatenate(rel)


def render_video(rm_or_spec, traj, out_mp4: str, *, fps: float = 30.0, width: int = 640, height: int = 480,
                 camera="auto", overlays=("time", "trail", "markers"), markers=None, experiment_video=None,
                 duration=None, start: float = 0.0, slowdown: float = 1.0, trail_seconds=None,
                 shadows: bool = False, show_sites: bool = False, show_body: bool = True,
                 overrides=(), codec: str | None = None) -> RenderStats:
    """Render a recorded run to an MP4 file (H.264 where it can, else mp4v), atomically.

    ``codec`` (one of :data:`CODECS`) asks for one codec only; by default the first that works.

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
    motion = as_motion(traj)
    if motion.qpos.shape[1] != model0.nq:
        raise InputError(f"trajectory: qpos has {motion.qpos.shape[1]} columns, the model has nq = {model0.nq}")
    model = copy.deepcopy(model0)
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
    model.vis.headlight.ambient[:] = np.maximum(model.vis.headlight.ambient, 0.25)   # brighter than the
    model.vis.headlight.diffuse[:] = np.maximum(model.vis.headlight.diffuse, 0.6)    # default 0.1 / 0.4
    times = frame_times(motion.t, fps, duration=duration, start=start, slowdown=slowdown)
    data = mujoco.MjData(model)
    quats = quat_blocks(model)
    if isinstance(camera, CameraRig):
        rig = camera
    else:
        tb = track_body(model)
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
            writer, codec, codec_note = video_writer(cv2, tmp, float(fps), (int(total_w), int(height)),
                                                    None if codec is None else (codec,))
            if codec_note:
                notes.append(codec_note)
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
                       notes=notes, codec=codec)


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



def render_spec(spec_path, out_mp4: str, *, overrides=(), run=None, markers: int = 0, marker_radius=None,
                trace=None, mode: str = "straight", fps: float = 30.0, slowdown: float = 1.0, duration=None,
                start: float = 0.0, **video) -> RenderStats:
    """Video of the spec at ``spec_path``: simulated (or ``run``, a ``prb-swim simulate`` CSV, replayed),
    with ``markers`` red spheres evenly along the rod (the last at the tip; radius ``marker_radius``
    [m]) and the measured markers of ``trace`` (a marker CSV or a deflection trace) drawn over it.

    The motion is made by :func:`prb_swim.media.replay.motion_of_spec` (the spec's system from the
    registry; ``mode``: the vehicle's run mode) sampled at ``fps x slowdown`` Hz; ``duration``,
    ``start`` [s] and the other keyword arguments (``width``, ``height``, ``camera``, ``overlays``,
    ``experiment_video``, ``trail_seconds``, ``shadows``) are :func:`render_video`'s.
    """
    if markers < 0:
        raise InputError(f"--markers: must be >= 0, got {markers}")
    t0 = time.perf_counter()
    made = motion_of_spec(spec_path, overrides, run=run, duration=duration, start=start,
                          sample_rate=fps * slowdown, mode=mode)
    prepare = time.perf_counter() - t0
    rm, motion = made.model, made.motion
    if markers:
        if made.system != "rod":
            raise InputError("--markers: marker spheres go on rod specs")
        rm = add_marker_geoms(rm, np.arange(1, markers + 1) / markers, radius=marker_radius)
    meas = None
    if trace:
        meas = measured_markers(trace, sim_t=motion.t, sim_tip=tip_positions(rm.model, motion))
    stats = render_video(rm, motion, out_mp4, fps=fps, markers=meas, duration=duration, start=start,
                         slowdown=slowdown, **video)
    stats.system, stats.prepare_time = made.system, prepare
    return stats
