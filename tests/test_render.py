"""Offscreen rendering (prb_swim.media.render): the projection against MuJoCo's own pixels and against a
pinhole camera from first principles, marker geoms that leave the physics alone, replay of runs
(including a CSV of a moving mount), overlays landing on the projected site, non-blank frames,
the side-by-side mode, trace registration, the GL fallback and the CLI's bad-input contract."""
from __future__ import annotations

import math
import os
import subprocess
import sys

import cv2
import mujoco
import numpy as np
import pytest
import scipy.ndimage

from prb_swim.cli.main import main
from prb_swim.core.errors import InputError
from prb_swim.engine.build import build
from prb_swim.engine.simulate import curvature_angles, simulate
from prb_swim.fitting.traces import write_trace
from prb_swim.media import render, track
from prb_swim.systems.flagellum.drag_lift import Markers, write_markers

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STRIP = os.path.join(ROOT, "models", "deflection_strip.toml")
FLAP = os.path.join(ROOT, "models", "flapping_strip.toml")
CANTILEVER = os.path.join(ROOT, "models", "cantilever_strip.toml")
W, H = 320, 240


def _red_blobs(rgb):
    """Centroids (column, row) of the red blobs of an RGB image, weighted by the red channel,
    computed with scipy (independently of the tracker and of OpenCV)."""
    r, g, b = (rgb[..., i].astype(float) for i in range(3))
    mask = (r > 40) & (g < 0.25 * r) & (b < 0.25 * r)
    lab, n = scipy.ndimage.label(mask, structure=np.ones((3, 3)))
    cms = scipy.ndimage.center_of_mass(r * mask, lab, range(1, n + 1))
    return np.array([(c[1], c[0]) for c in cms]).reshape(-1, 2)


@pytest.fixture(scope="module")
def bent_strip():
    """5-link strip bent by 6 1/m (tip ~85 mm sideways) with red spheres at 1/4, 1/2, 3/4, 1."""
    rm = build(STRIP, ["rod.links=5"])
    rmk = render.add_marker_geoms(rm, [0.25, 0.5, 0.75, 1.0], radius=0.004)
    d = mujoco.MjData(rmk.model)
    d.qpos[rm.joint_qpos()] = curvature_angles(rm, 6.0)
    mujoco.mj_forward(rmk.model, d)
    return rm, rmk, d


def test_project_matches_the_rendered_spheres(bent_strip):
    """Each red sphere's centroid in MuJoCo's own image lies within 2 px of project() of its centre
    (measured: < 0.2 px) for the presets, an oblique free camera and the model's fixed camera."""
    _, rmk, d = bent_strip
    m = rmk.model
    mids = render.marker_geom_ids(m)
    pts = d.geom_xpos[mids]
    cams = [render.camera_rig(m, name, pts, W, H) for name in ("top", "side", "oblique")]
    cams.append(render.CameraRig(name="free", lookat=np.array([0.08, 0.03, 0.0]), distance=0.35,
                                 azimuth=35.0, elevation=-50.0))
    cams.append(render.camera_rig(m, "model:side", pts, W, H))
    r = render.make_renderer(m, H, W)
    opt = mujoco.MjvOption()
    opt.sitegroup[:] = 0
    opt.geomgroup[1] = 0                      # the strip itself would hide spheres seen edge-on
    worst = 0.0
    try:
        for cam in cams:
            mj = cam.at(d)
            r.update_scene(d, camera=mj, scene_option=opt)
            found = _red_blobs(r.render())
            want = render.project(m, d, mj, pts, W, H)
            assert len(found) == len(want), cam.name
            dist = np.linalg.norm(want[:, None, :] - found[None, :, :], axis=2).min(axis=1)
            assert np.all(dist < 2.0), (cam.name, dist)
            worst = max(worst, float(dist.max()))
    finally:
        r.close()
    assert worst < 0.5
    print(f"\nrendered sphere centroid vs project(): worst {worst:.3f} px over {len(cams)} cameras")


def test_project_is_a_pinhole_camera(bent_strip):
    """Against a pinhole model written from the camera's definition alone: the fixed camera from
    cam_xpos, cam_xmat (looking along its -z, y up) and cam_fovy; the free camera from MuJoCo's
    look-at convention (position lookat - distance x forward)."""
    _, rmk, d = bent_strip
    m = rmk.model
    pts = d.xpos[1:]
    f = (H / 2) / math.tan(math.radians(m.cam_fovy[0]) / 2)
    R = d.cam_xmat[0].reshape(3, 3)
    pc = (pts - d.cam_xpos[0]) @ R                 # camera frame coordinates
    want = np.column_stack([W / 2 - 0.5 + f * pc[:, 0] / -pc[:, 2], H / 2 - 0.5 - f * pc[:, 1] / -pc[:, 2]])
    got = render.project(m, d, "side", pts, W, H)
    assert np.max(np.abs(got - want)) < 1e-4             # MuJoCo's GL camera is single precision
    az, el = math.radians(35.0), math.radians(-50.0)
    fwd = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
    right = np.cross(fwd, up)
    look, dist = np.array([0.08, 0.03, 0.0]), 0.35
    rel = pts - (look - dist * fwd)
    f = (H / 2) / math.tan(math.radians(m.vis.global_.fovy) / 2)
    want = np.column_stack([W / 2 - 0.5 + f * (rel @ right) / (rel @ fwd), H / 2 - 0.5 - f * (rel @ up) / (rel @ fwd)])
    cam = render.CameraRig(name="free", lookat=look, distance=dist, azimuth=35.0, elevation=-50.0)
    assert np.max(np.abs(render.project(m, d, cam, pts, W, H) - want)) < 1e-4
    behind = look - 2 * dist * fwd                 # behind the camera: NaN
    assert np.isnan(render.project(m, d, cam, behind[None], W, H)).all()


def test_marker_geoms_leave_the_dynamics_unchanged():
    """Same nq, masses and inertias, and the same trajectory to the last bit (the flapping strip in
    water: our fluid callback, added mass, a motor)."""
    rm = build(FLAP, ["rod.links=4"])
    rmk = render.add_marker_geoms(rm, [0.5, 1.0])
    assert rmk.model.nq == rm.model.nq and rmk.model.ngeom == rm.model.ngeom + 2
    np.testing.assert_array_equal(rmk.model.body_mass, rm.model.body_mass)
    np.testing.assert_array_equal(rmk.model.body_inertia, rm.model.body_inertia)
    a = simulate(rm, 0.05, sample_rate=200)
    b = simulate(rmk, 0.05, sample_rate=200)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    np.testing.assert_array_equal(a.base_force, b.base_force)
    with pytest.raises(InputError, match="on the rod"):
        render.add_marker_geoms(rm, [1.5])


def test_replay_samples_and_interpolates():
    """qpos at a sample is the sample; between samples linear, with quaternions renormalised."""
    m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>")
    q0 = np.array([0, 0, 0, 1, 0, 0, 0.0])
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    q1 = np.array([1.0, 2.0, 0, c, 0, 0, s])       # 90 deg about z
    t = np.array([0.0, 1.0])
    qs = np.array([q0, q1])
    assert np.array_equal(render.qpos_at(m, t, qs, 1.0), q1)
    mid = render.qpos_at(m, t, qs, 0.5)
    assert np.allclose(mid[:3], [0.5, 1.0, 0.0])
    assert np.linalg.norm(mid[3:]) == pytest.approx(1.0, abs=1e-12)
    assert 2 * math.atan2(mid[6], mid[3]) == pytest.approx(math.pi / 4, abs=1e-12)   # half the turn
    ft = render.frame_times([0.0, 1.0], 10.0, slowdown=2.0)
    assert len(ft) == 21 and ft[1] == pytest.approx(0.05)
    assert len(render.frame_times([0.0, 1.0], 10.0, start=0.5, duration=0.2)) == 3


@pytest.mark.parametrize("mount", ["gantry", "arm"])
def test_replay_of_a_run_csv_with_a_moving_mount(tmp_path, mount):
    """A simulate CSV (rod joints, motor, head and base positions) replays the recorded link
    positions to 1e-7 m on the rebuilt model, mount joints recovered from the head's motion; a
    spec with other links is refused, naming the column."""
    ov = ["rod.links=3", f"mount.type=\"{mount}\""] + (["mount.radius=0.2"] if mount == "arm" else [])
    rm = build(FLAP, ov)
    traj = simulate(rm, 0.3, sample_rate=100)
    path = tmp_path / "run.csv"
    traj.to_csv(str(path))
    motion = render.motion_from_run(rm, str(path))
    m = rm.model
    d = mujoco.MjData(m)
    ids = [rm.body_id(n) for n in rm.body_names]
    moved = np.ptp(traj.head_pos, axis=0).max()
    assert moved > 1e-5                            # the mount does move
    for i, q in enumerate(motion.qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        assert np.max(np.abs(d.xpos[ids] - traj.link_pos[i])) < 1e-7
    other = build(FLAP, ["rod.links=4"] + ov[1:])
    with pytest.raises(InputError, match="hinge_03"):
        render.motion_from_run(other, str(path))


def _decoded(path):
    cap = cv2.VideoCapture(str(path))
    while True:
        ok, frame = cap.read()
        if not ok:
            return
        yield frame


def test_frames_are_not_blank_and_overlays_land_on_the_site(tmp_path):
    """A flapping strip with its tip drawn as a measured marker (a marker CSV in the world frame):
    every decoded frame shows the body, the gold trail ends at the projected site_tip (projected
    here, not taken from the renderer), and the cyan ring's centroid lies within 2 px of it (on a
    black background, the body hidden, so that blending with the body's colour cannot shift it)."""
    rm = build(FLAP, ["rod.links=4"])
    traj = simulate(rm, 0.5, sample_rate=40)
    csv = tmp_path / "tip.csv"
    write_markers(str(csv), Markers(path=str(csv), t=traj.t, pos=traj.tip_pos[:, None, :],
                                    arc_lengths=np.array([0.17])))
    meas = render.measured_markers(str(csv))
    out = tmp_path / "flap.mp4"
    stats = render.render_video(rm, traj, str(out), fps=40, width=W, height=H, camera="oblique", markers=meas)
    assert stats.frames == len(traj.t) and os.path.getsize(out) > 0
    assert stats.codec in render.CODECS
    assert (stats.codec in H264) == (not any("mp4v" in n for n in stats.notes))
    rings = tmp_path / "rings.mp4"
    render.render_video(rm, traj, str(rings), fps=40, width=W, height=H, camera=stats.camera, markers=meas,
                        overlays=("markers",), show_body=False)
    m = rm.model
    d = mujoco.MjData(m)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "site_tip")
    want = []
    for q in traj.qpos:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        want.append(render.project(m, d, stats.camera.at(d), d.site_xpos[site][None], W, H)[0])
    trail_end, k = [], 0
    for k, frame in enumerate(_decoded(out)):
        assert frame.shape == (H, W, 3)
        assert (frame.max(axis=2) > 30).mean() > 0.005 and frame.std() > 3.0      # not blank
        if k > 2:
            hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
            gold = (np.abs(hsv[..., 0].astype(int) - 27) <= 8) & (hsv[..., 1] > 80) & (hsv[..., 2] > 50)
            gr, gc = np.nonzero(gold)
            trail_end.append(np.hypot(gc - want[k][0], gr - want[k][1]).min() if len(gr) else np.inf)
    assert k + 1 == stats.frames
    # a 1-px line loses its colour to the codec's chroma subsampling where it is short
    assert np.mean(np.array(trail_end) < 2.5) > 0.75, trail_end
    errs = []
    for k, frame in enumerate(_decoded(rings)):
        w = frame.astype(float).sum(axis=2)
        rows, cols = np.mgrid[:H, :W]
        near = (np.hypot(cols - want[k][0], rows - want[k][1]) < 12) & (w > 60)
        assert near.sum() > 10
        wn = w * near
        errs.append(np.hypot((wn * cols).sum() / wn.sum() - want[k][0], (wn * rows).sum() / wn.sum() - want[k][1]))
    assert len(errs) == stats.frames
    assert max(errs) < 2.0 and np.mean(errs) < 0.3, errs
    print(f"\nring overlay vs projected site_tip: mean {np.mean(errs):.3f} px, max {max(errs):.3f} px")


class _FakeWriter:
    def __init__(self, ok):
        self.ok, self.released = ok, False

    def isOpened(self):
        return self.ok

    def release(self):
        self.released = True


class _FakeCv2:
    """Stands in for cv2: only the fourccs in ``works`` open a writer."""

    def __init__(self, works):
        self.works, self.tried = works, []

    @staticmethod
    def VideoWriter_fourcc(*chars):
        return "".join(chars)

    def VideoWriter(self, path, fourcc, fps, size):
        self.tried.append(fourcc)
        return _FakeWriter(fourcc in self.works)


H264 = {c for c, what in render.CODECS.items() if what == "H.264"}


@pytest.mark.parametrize("works,codec,noted", [({"avc1", "mp4v"}, "avc1", False), ({"mp4v"}, "mp4v", True)])
def test_video_writer_prefers_h264_and_notes_the_fallback(monkeypatch, works, codec, noted):
    """Without imageio-ffmpeg: OpenCV's avc1, else mp4v with a note."""
    monkeypatch.setattr(render, "_CODEC_OK", {})
    monkeypatch.setattr(render, "imageio_ffmpeg", None)
    fake = _FakeCv2(works)
    writer, got, note = render.video_writer(fake, "x.mp4", 30.0, (64, 48))
    assert got == codec and writer.isOpened() and bool(note) == noted
    assert fake.tried[0] == "avc1"
    render.video_writer(fake, "y.mp4", 30.0, (64, 48))
    assert fake.tried.count("avc1") == 1 if codec == "mp4v" else 2    # a failed codec is probed once
    with pytest.raises(InputError, match="can be opened"):
        monkeypatch.setattr(render, "_CODEC_OK", {})
        render.video_writer(_FakeCv2(set()), "z.mp4", 30.0, (64, 48))


def test_this_opencv_writes_a_readable_video(tmp_path, monkeypatch):
    """The real codec probe: the writer it picks writes frames that read back."""
    monkeypatch.setattr(render, "_CODEC_OK", {})
    path = str(tmp_path / "probe.mp4")
    writer, codec, note = render.video_writer(cv2, path, 20.0, (64, 48))
    for k in range(8):
        writer.write(np.full((48, 64, 3), 30 * k, np.uint8))
    writer.release()
    assert codec in render.CODECS and bool(note) == (codec not in H264)
    assert len(list(_decoded(path))) == 8


def test_video_writer_takes_one_named_codec(tmp_path, monkeypatch):
    monkeypatch.setattr(render, "_CODEC_OK", {})
    writer, codec, note = render.video_writer(cv2, str(tmp_path / "a.mp4"), 20.0, (64, 48), ("mp4v",))
    writer.release()
    assert codec == "mp4v" and "mp4v" in note
    with pytest.raises(InputError, match="codec"):
        render.video_writer(cv2, str(tmp_path / "b.mp4"), 20.0, (64, 48), ("h265",))


def test_h264_through_imageio_ffmpeg_reads_back_in_opencv(tmp_path, monkeypatch):
    """With imageio-ffmpeg (a dependency) the video is H.264 (browsers play it), and OpenCV, which the
    tracker reads videos with, decodes every frame; an odd size goes to OpenCV's writer instead."""
    pytest.importorskip("imageio_ffmpeg")
    monkeypatch.setattr(render, "_CODEC_OK", {})
    path = str(tmp_path / "h264.mp4")
    writer, codec, note = render.video_writer(cv2, path, 20.0, (64, 48))
    assert codec == "libx264" and note == ""
    for k in range(8):
        writer.write(np.full((48, 64, 3), 30 * k, np.uint8))
    writer.release()
    frames = list(_decoded(path))
    assert len(frames) == 8 and abs(float(frames[5].mean()) - 150.0) < 3.0
    with open(path, "rb") as fh:
        assert b"avc1" in fh.read(4096)          # the sample entry of an H.264 track, moov up front
    _, codec_odd, _ = render.video_writer(cv2, str(tmp_path / "odd.mp4"), 20.0, (65, 48))
    assert codec_odd != "libx264"


def test_side_by_side_puts_the_experiment_on_the_right(tmp_path):
    exp = tmp_path / "exp.mp4"
    wr = cv2.VideoWriter(str(exp), cv2.VideoWriter_fourcc(*"mp4v"), 20.0, (80, 60))
    for _ in range(5):                           # shorter than the simulation: its last frame is held
        wr.write(np.full((60, 80, 3), (0, 200, 0), np.uint8))
    wr.release()
    rm = build(CANTILEVER, ["rod.links=3"])
    traj = simulate(rm, 0.5, sample_rate=20)
    out = tmp_path / "sbs.mp4"
    st = render.render_video(rm, traj, str(out), fps=20, width=160, height=120, experiment_video=str(exp))
    assert st.width == 160 + 160 and st.height == 120
    assert any("last frame is held" in n for n in st.notes)
    cap = cv2.VideoCapture(str(out))
    n = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        right = frame[10:-10, 170:-10].reshape(-1, 3).mean(axis=0)
        assert right[1] > 150 and right[0] < 60 and right[2] < 60
        n += 1
    assert n == st.frames
    with pytest.raises(InputError, match="no such experiment video"):
        render.render_video(rm, traj, str(out), experiment_video=str(tmp_path / "none.mp4"))


def test_trace_registration_recovers_the_bending_plane():
    """A 2-D trace that is the simulated tip in a turned, mirrored and shifted frame maps back onto
    it (the best rigid motion in the tip's plane, mirror allowed)."""
    rng = np.random.default_rng(3)
    t = np.linspace(0, 1, 80)
    plane = np.column_stack([0.03 * np.cos(9 * t) * np.exp(-t), 0.004 * np.sin(18 * t)])
    e1 = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    e2 = np.array([0.0, 0.0, 1.0])
    tip = np.array([0.1, 0.2, 0.3]) + plane[:, :1] * e1 + plane[:, 1:] * e2
    a = 0.7
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    xy = (plane * [1.0, -1.0]) @ R.T + [0.5, -0.2] + rng.normal(0, 1e-12, plane.shape)
    world, err = render.register_trace(t, xy, t, tip)
    assert err < 1e-9 and np.max(np.abs(world - tip)) < 1e-9


@pytest.mark.parametrize("pyopengl, expect", [(None, "egl"), ("osmesa", "osmesa")])
def test_renderer_falls_back_when_mujoco_picked_another_platform(pyopengl, expect):
    """With MUJOCO_GL unset mujoco picks GLFW, which has no display here: make_renderer must hand
    the renderer an EGL context instead, or an OSMesa one when EGL cannot load (PyOpenGL already
    bound to OSMesa), in a fresh interpreter."""
    import ctypes.util

    if expect == "osmesa" and not ctypes.util.find_library("OSMesa"):
        pytest.skip("libOSMesa is not installed")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    if pyopengl:
        env["PYOPENGL_PLATFORM"] = pyopengl
    code = ("import mujoco, numpy as np; from prb_swim.media import render; "
            "m = mujoco.MjModel.from_xml_string(\"<mujoco><worldbody><light pos='0 0 1'/>"
            "<geom size='.1' rgba='1 1 1 1'/></worldbody></mujoco>\"); d = mujoco.MjData(m); mujoco.mj_forward(m, d); "
            "r = render.make_renderer(m, 48, 64); r.update_scene(d); img = r.render(); r.close(); "
            "from mujoco.rendering.classic import gl_context; "
            "print(render.backend(), gl_context.GLContext.__module__, int(img.max() > 50))")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60, cwd=ROOT)
    if expect == "egl" and proc.returncode != 0 and "offscreen rendering unavailable" in proc.stderr:
        pytest.skip("no EGL here")
    assert proc.returncode == 0, proc.stderr[-2000:]
    backend, platform, lit = proc.stdout.split()
    if platform.startswith("mujoco.egl") or platform.startswith("mujoco.osmesa"):
        pytest.skip(f"MUJOCO_GL defaulted to an offscreen platform here ({platform})")
    assert backend == expect and lit == "1"


def test_render_cli_renders_a_spec_and_a_run(tmp_path, capsys):
    out = tmp_path / "c.mp4"
    assert main(["render", CANTILEVER, "--duration", "0.2", "--fps", "20", "--width", "160", "--height", "120",
                 "--markers", "2", "--set", "rod.links=3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert out.exists() and "frames/s" in text and "5 frames 160x120" in text
    # a run, with its tip drawn from a deflection trace in a turned tracker frame
    ov = ["rod.links=3", "simulation.initial_curvature=2.0"]
    rm = build(CANTILEVER, ov)
    traj = simulate(rm, 0.2, sample_rate=50)
    run = tmp_path / "run.csv"
    traj.to_csv(str(run))
    trace = tmp_path / "trace.csv"
    write_trace(str(trace), traj.t, traj.tip_pos[:, [0, 2]] @ np.array([[0.0, -1.0], [1.0, 0.0]]) + [0.3, 0.1])
    out2 = tmp_path / "r.mp4"
    argv = ["render", CANTILEVER, "--run", str(run), "--fps", "50", "--width", "160", "--height", "120",
            "--trace", str(trace), "--out", str(out2)]
    for o in ov:
        argv += ["--set", o]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert out2.exists() and "11 frames" in text and "registered to the simulated tip" in text
    # the old spelling (--run RUN.csv --spec SPEC) still works, with a deprecation line
    out3 = tmp_path / "old.mp4"
    argv = ["render", "--run", str(run), "--spec", CANTILEVER, "--fps", "50", "--width", "64", "--height", "48",
            "--overlays", "none", "--out", str(out3)]
    for o in ov:
        argv += ["--set", o]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert out3.exists() and "11 frames" in captured.out and "--spec is deprecated" in captured.err


@pytest.mark.parametrize("argv, needle", [
    (["--out", "{tmp}/x.avi", CANTILEVER], ".mp4"),
    (["--out", "{tmp}/x.mp4", "{tmp}/missing.toml"], "no such spec"),
    (["--out", "{tmp}/x.mp4"], "SPEC: a model spec"),
    (["--out", "{tmp}/nodir/x.mp4", CANTILEVER], "does not exist"),
    (["--out", "{tmp}/x.mp4", CANTILEVER, "--side-by-side", "{tmp}/nope.mp4"], "no such experiment video"),
    (["--out", "{tmp}/x.mp4", CANTILEVER, "--duration", "0.05", "--camera", "nowhere"], "neither a preset"),
    (["--out", "{tmp}/x.mp4", CANTILEVER, "--fps", "0"], "--fps"),
    (["--out", "{tmp}/x.mp4", CANTILEVER, "--overlays", "time,sparkles"], "sparkles"),
    (["--out", "{tmp}/x.mp4", "--run", "{tmp}/none.csv", CANTILEVER], "no such file"),
    (["--out", "{tmp}/x.mp4", "--run", "{tmp}/none.csv", "--spec", CANTILEVER], "no such file"),
    (["--out", "{tmp}/x.mp4", FLAP, "--spec", CANTILEVER], "two specs"),
])
def test_render_cli_bad_input(tmp_path, capsys, argv, needle):
    """Bad input: exit status 2 and one line naming the option or file, no video written."""
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(["render", *argv, "--set", "rod.links=2", "--width", "64", "--height", "48"]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("error:") == 1, err
    assert not (tmp_path / "x.mp4").exists()


# ------------------------------------------------------------------------------------------------
# the markers of `render --markers` are trackable from every built-in camera
FLAGELLUM = os.path.join(ROOT, "models", "flagellum_smooth_sil_940.toml")
# the strip bends in the horizontal plane along x (seen end-on from the front, where its markers are
# in line); the flagellum hangs along -z from its canister and turns (seen end-on from the top, but
# its pre-curved hook swings the filament out)
# (the strip's 3 links ring at release: its tip jitters by ~15 px from frame to frame at 120 fps, which
# a constant-acceleration prediction once extrapolated out of reach; mp4v as well as H.264)
CAMERA_CASES = ([("strip", cam, None) for cam in render.PRESETS if cam != "front"] + [("strip", "top", "mp4v")]
                + [("flagellum", cam, None) for cam in ("front", "side", "top", "oblique")])


@pytest.mark.parametrize("body,camera,codec", CAMERA_CASES,
                         ids=[f"{b}-{c}" + (f"-{k}" if k else "") for b, c, k in CAMERA_CASES])
def test_render_markers_are_trackable_from_every_camera(tmp_path, body, camera, codec):
    """Two default markers (mid-rod and tip; 240 x 180, 120 fps, 0.15 s): the tracker finds both in
    every frame within 0.6 px RMS (1.2 px at worst) of their projected centres, whatever part of a
    marker the body hides (the strip's edge from the top, the round rod through a sphere)."""
    spec, ov, start = ((STRIP, ["rod.links=3", "simulation.initial_curvature=1"], 0.0) if body == "strip" else
                       (FLAGELLUM, ["rod.segments.1.links=3"], 1.0))
    out = tmp_path / f"{body}_{camera}.mp4"
    st = render.render_spec(spec, str(out), overrides=ov, markers=2, start=start, fps=120, duration=0.15,
                            width=240, height=180, camera=camera, overlays=(), codec=codec)
    res = track.track_video(str(out), markers=2, min_frames=5)
    err = np.linalg.norm(res.px - st.marker_px, axis=-1)
    rms = float(np.sqrt(np.nanmean(err ** 2)))
    print(f"\n{body} {camera} ({st.camera.name}): found {res.found_fraction.tolist()}, rms {rms:.3f} px, "
          f"max {np.nanmax(err):.3f} px")
    assert res.found_fraction.tolist() == [1.0, 1.0]
    assert rms < 0.6 and np.nanmax(err) < 1.2
