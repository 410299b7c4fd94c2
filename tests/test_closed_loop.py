"""The closed loop: simulate with known parameters, render a video with coloured markers, track the
video, and fit the tracked trace: the tracker must find the simulated markers (within 1 px RMS of
their projections) and the fitter must give the known parameters back.

1. Deflection test (fast): a 5-link ``models/deflection_strip.toml`` released from 15 mm with known
   k and c, 250 fps, 320 x 240, top view of the bending plane; three red markers on the strip's
   upper edge. Tracked positions are compared with the projected marker centres; the tip is turned
   into metres with the camera's scale in the markers' plane (from the projection) and fitted with
   ``prb_swim.fitting.deflection.fit_deflection``; k and c must come back within the tolerances the
   fitter's own tests state for 1 % noise (k 1 %, c 12.5 %) and inside the fit's 95 % intervals.
2. Flagellum static test (slow): the 2-link Smooth-Sil 940 module at omega_max with known C_D, C_L,
   six markers at the default arc lengths, two views at 100 fps (side and front), each calibrated
   from a virtual 3-D target (its points projected: a DLT camera), tracked, triangulated and fitted
   with ``prb_swim.systems.flagellum.drag_lift.fit_drag_lift``; C_D and C_L must come back within the tolerances of
   ``tests/test_shape_fit.py`` (0.05 and 0.02).
"""
from __future__ import annotations

import contextlib
import io
import os
import re

import mujoco
import numpy as np
import pytest

from prb_swim.cli.main import main
from prb_swim.core.records import load_record
from prb_swim.core.tables import read_table
from prb_swim.engine.build import build
from prb_swim.engine.simulate import simulate
from prb_swim.fitting.deflection import StripModel, fit_deflection
from prb_swim.fitting.traces import read_trace
from prb_swim.media import calibration, render, track
from prb_swim.systems.flagellum import drag_lift as shape_fit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STRIP = os.path.join(ROOT, "models", "deflection_strip.toml")
FLAGELLUM = os.path.join(ROOT, "models", "flagellum_smooth_sil_940.toml")


def _rms(a, b):
    e = np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)
    return float(np.sqrt(np.nanmean(e ** 2)))


def test_deflection_closed_loop(tmp_path):

    k, c, u0 = 0.4, 6.0e-5, 0.015                 # N m/rad, N m s/rad, m (not the spec's values)
    fps, W, H = 250, 320, 240                     # 250 fps: a sample every 160 steps of 2.5e-5 s
    ov = ["rod.links=5", f"rod.stiffness={k}", f"rod.joint_damping={c}"]
    strip = StripModel(STRIP, ov)
    theta0 = strip.initial_angles(k, u0)          # at rest under a tip load: the fitter's initial shape
    rm = build(STRIP, ov)
    traj = simulate(rm, 1.2, sample_rate=fps, initial_joint_angles=theta0)
    width = rm.spec.segments[0].section.width
    rmk = render.add_marker_geoms(rm, [1 / 3, 2 / 3, 1.0], radius=0.003, offset=(0.0, width / 2, 0.0))
    video = tmp_path / "release.mp4"
    stats = render.render_video(rmk, traj, str(video), fps=fps, width=W, height=H, camera="top", overlays=())
    assert stats.frames == len(traj.t)
    np.testing.assert_allclose(stats.times, traj.t, atol=1e-9)       # one frame per sample

    res = track.track_video(str(video), markers=3, color="red")
    assert res.px.shape == (len(traj.t), 3, 2) and not np.isnan(res.px).any()
    # the simulated marker centres, projected independently of the renderer's own record
    m = rmk.model
    d = mujoco.MjData(m)
    mids = render.marker_geom_ids(m)
    true = np.zeros_like(res.px)
    for i, q in enumerate(traj.qpos):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        true[i] = render.project(m, d, stats.camera, d.geom_xpos[mids], W, H)
    rms = _rms(res.px, true)
    assert rms < 1.0, f"tracking rms {rms:.3f} px"
    print(f"\ndeflection closed loop: tracking rms {rms:.3f} px over {res.px.shape[0]} frames x 3 markers "
          f"(max {np.max(np.linalg.norm(res.px - true, axis=-1)):.3f} px), rendered at {stats.render_fps:.0f} fps")

    # metres per pixel in the markers' plane: the camera looks straight down on it
    mujoco.mj_forward(m, d)
    p0 = d.geom_xpos[mids[-1]].copy()
    pix = render.project(m, d, stats.camera, np.array([p0, p0 + [0.01, 0, 0], p0 + [0, 0.01, 0]]), W, H)
    s_x, s_y = 0.01 / np.linalg.norm(pix[1] - pix[0]), 0.01 / np.linalg.norm(pix[2] - pix[0])
    assert s_x == pytest.approx(s_y, rel=1e-9)                       # square pixels, no tilt
    trace_path = tmp_path / "trace.csv"
    rows = track.write_deflection_trace(str(trace_path), res, calibration.scale_calibration(s_x, H))
    assert rows == len(traj.t)
    tr = read_trace(str(trace_path))
    tip_true = traj.tip_pos[:, :2]
    # the tracked tip (on the edge above the tip: the same x, y) against the simulated tip, in metres
    # up to the tracker frame's offset (the top view has world x to the right and y up, as the trace)
    tracked = tr.pos[:, :2]
    off = np.mean(tracked - tip_true, axis=0)
    assert np.sqrt(np.mean(np.sum((tracked - off - tip_true) ** 2, axis=1))) < 1.0 * s_x

    fit = fit_deflection(str(trace_path), STRIP, overrides=ov, starts=2)
    ek, ec = fit.values["stiffness"] / k - 1, fit.values["damping"] / c - 1
    print(f"  fit: k {fit.values['stiffness']:.5g} ({ek:+.3%}), c {fit.values['damping']:.4g} ({ec:+.2%}), "
          f"rmse {fit.rmse * 1e3:.3g} mm")
    assert abs(ek) < 0.01 and abs(ec) < 0.125
    for name, truth in (("stiffness", k), ("damping", c)):
        lo, hi = fit.ci95[name]
        assert lo <= truth <= hi, (name, truth, lo, hi)


# ------------------------------------------------------------------------------------------------
# the closed loop through the CLI, on a strip that is not shipped (issue 15's first acceptance line)
LOOP_K, LOOP_C, LOOP_U0 = 0.031, 3.0e-5, 0.015     # N m/rad, N m s/rad, m: the truth
LOOP_DT, LOOP_FPS = 3.0e-5, 240.0                  # s, Hz: 1/240 s is 138.9 steps (does not divide)
LOOP_SPEC = """# a 120 x 20 x 0.3 mm fiberglass strip of our own (issue 15's closed loop; not a shipped model)
name = "loop_strip"
[rod]
length = 0.12
links = 6
section = {{ shape = "rectangle", width = 0.02, thickness = 0.0003 }}
material = "Fiberglass"
stiffness = {k}                 # N m/rad: the truth the fit must find
joint_damping = {c}             # N m s/rad: the truth the fit must find
[mount]
type = "clamped"
euler_deg = [90.0, 0.0, 0.0]    # width vertical: seen from the top the strip is a line through its markers
[environment]
gravity = [0.0, 0.0, -9.81]
fluid = {{ model = "none" }}
[simulation]
timestep = {dt}                 # s: the frame interval is not a whole number of steps
integrator = "implicitfast"
duration = 1.0
sample_rate = 240.0
"""


@pytest.fixture(scope="module")
def cli_loop(tmp_path_factory):
    """Render, track and fit through the CLI (once for the module's tests): (tracked share of the tip,
    the track command's printout, the fitted k and c records)."""
    tmp_path = tmp_path_factory.mktemp("cli_loop")
    assert abs((1 / LOOP_FPS) / LOOP_DT - round((1 / LOOP_FPS) / LOOP_DT)) > 0.1
    plain = tmp_path / "plain.toml"
    plain.write_text(LOOP_SPEC.format(k=LOOP_K, c=LOOP_C, dt=LOOP_DT))
    # released from rest in the chain's own shape under a tip load (what the fitter assumes)
    theta = StripModel(str(plain)).initial_angles(LOOP_K, LOOP_U0)
    spec = tmp_path / "strip.toml"
    spec.write_text(plain.read_text() + "initial_joint_angles = [" + ", ".join(f"{a:.12g}" for a in theta)
                    + "]   # rad: at rest with the tip 15 mm aside\n")
    video = tmp_path / "release.mp4"
    assert main(["render", str(spec), "--camera", "top", "--markers", "2", "--fps", "240",
                 "--out", str(video), "--quiet"]) == 0
    # calibration as a user would make it: the markers' known spacing (half the strip apart, in
    # the initial shape) over their distance in pixels in the first frame (tracked at 1 px = 1 m)
    px_trace = tmp_path / "px.csv"
    assert main(["track", str(video), "--markers", "2", "--scale", "1", "--out", str(px_trace), "--quiet"]) == 0
    first = read_table(str(px_trace))
    p1 = np.array([first["m1_x"][0], first["m1_y"][0]])
    p2 = np.array([first["m2_x"][0], first["m2_y"][0]])
    rm = render.add_marker_geoms(build(str(spec)), [0.5, 1.0])
    d = mujoco.MjData(rm.model)
    d.qpos[rm.joint_qpos()] = theta
    mujoco.mj_kinematics(rm.model, d)
    world = d.geom_xpos[render.marker_geom_ids(rm.model)]
    scale = float(np.linalg.norm(world[1] - world[0]) / np.linalg.norm(p2 - p1))
    height = 480
    base = p1 - (p2 - p1)                                  # about where the clamp is, (x, y) up
    trace = tmp_path / "trace.csv"
    with contextlib.redirect_stdout(io.StringIO()) as buf:
        assert main(["track", str(video), "--markers", "2", "--scale", f"{scale:.9g}",
                     "--base", f"{base[0]:.1f},{height - 1 - base[1]:.1f}", "--out", str(trace)]) == 0
    printed = buf.getvalue()
    found, frames = (int(v) for v in re.search(r"marker 2 \(tip\): found in (\d+)/(\d+) frames", printed).groups())
    rows = len(read_trace(str(trace)))
    assert rows == found and frames == int(LOOP_FPS * 1.0)
    record = tmp_path / "fit.json"
    assert main(["fit", "deflection", str(spec), str(trace), "--out", str(record), "--quiet"]) == 0
    fit = load_record(str(record))
    k, c = fit.parameters["stiffness"], fit.parameters["damping"]
    print(f"\nCLI closed loop: {printed.strip()}\n  tip found in {rows}/{frames} frames; "
          f"k {k.value:.5g} ({k.value / LOOP_K - 1:+.2%}), 95 % CI {k.ci95}; "
          f"c {c.value:.4g} ({c.value / LOOP_C - 1:+.2%}), 95 % CI {c.ci95}")
    return rows / frames, printed, k, c


@pytest.mark.slow
def test_cli_closed_loop_on_a_strip_of_our_own(cli_loop):
    """Issue 15's loop: ``render --camera top --markers 2 --fps 240``, ``track --scale S --base X,Y``,
    ``fit deflection``; the strip's edge cuts each marker in two from the top. ~80 s on 2 loaded cores."""
    found, printed, k, c = cli_loop
    assert found >= 0.98
    assert "marker 2 (tip): found in" in printed and "warning" not in printed
    assert abs(k.value / LOOP_K - 1) < 0.02 and abs(c.value / LOOP_C - 1) < 0.15


@pytest.mark.slow
def test_cli_closed_loop_intervals_cover_the_truth(cli_loop):
    """The same loop: both truths inside the reported 95 % intervals (the autocorrelation-aware
    intervals of prb_swim.fitting.intervals; the residuals of a tracked video are correlated in time)."""
    _, _, k, c = cli_loop
    assert k.ci95[0] <= LOOP_K <= k.ci95[1]
    assert c.ci95[0] <= LOOP_C <= c.ci95[1]


def _virtual_target():
    """Calibration target: the corners of a 0.3 x 0.3 x 0.45 m box around the module and two inner
    points [m] (world frame of the flagellum specs: the module hangs along -z from z = -0.035)."""
    xs, ys, zs = (-0.15, 0.15), (-0.15, 0.15), (-0.45, 0.0)
    pts = [[x, y, z] for x in xs for y in ys for z in zs] + [[0.0, 0.0, -0.2], [0.05, -0.02, -0.3]]
    return np.array(pts)


@pytest.mark.slow
def test_flagellum_static_closed_loop(tmp_path):
    """~15 s: simulation 1 s, two 117-frame videos, tracking, an 8 s fit."""

    links, fraction, cd, cl = 2, 1.0, 0.7, -0.3
    fps, W, H = 100, 320, 240
    t0, t1 = 1.2, 2.36
    probe = shape_fit.Markers(path="-", t=np.array([t0, t1]), pos=np.zeros((2, 6, 3)))
    prob = shape_fit.ShapeProblem(FLAGELLUM, probe, fraction=fraction, links=links, timestep_factor=0.5)
    rm = prob.model(cd, cl)                        # the fit's model at half its step
    traj = simulate(rm, t1 + 0.005, sample_rate=fps)
    rmk = render.add_marker_geoms(rm, arc_lengths=prob.arc_lengths, radius=0.006)
    target = _virtual_target()
    m = rmk.model
    d = mujoco.MjData(m)
    site_base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "site_base")
    results, cals, stats = [], [], []
    for view in ("side", "front"):
        video = tmp_path / f"{view}.mp4"
        # H.264 (the default): in the front view markers 5 and 6 overlap for 8 frames, while marker 5
        # turns; predicted at constant velocity they came out of the overlap swapped (11.8 px RMS over
        # all markers), at constant acceleration (track.predict) they do not
        st = render.render_video(rmk, traj, str(video), fps=fps, width=W, height=H, camera=view, overlays=(),
                                 start=t0, show_body=False)
        mujoco.mj_forward(m, d)
        cal = calibration.dlt_calibration(render.project(m, d, st.camera, target, W, H), target, source=view)
        assert cal.rms_px < 1e-6
        base = render.project(m, d, st.camera, d.site_xpos[site_base][None], W, H)[0]
        res = track.track_video(str(video), markers=6, base=base, time_offset=t0)
        rms = _rms(res.px, st.marker_px)
        assert rms < 1.0, (view, rms)
        print(f"\nflagellum {view} view: tracking rms {rms:.3f} px, missed {res.missed.tolist()}")
        results.append(res)
        cals.append(cal)
        stats.append(st)
    t, pos, rejected = track.marker_positions_3d(results, cals)
    sel = [int(np.argmin(np.abs(traj.t - tk))) for tk in t]
    true = shape_fit.trajectory_markers(rm, traj, prob.arc_lengths)[sel]
    err3 = np.linalg.norm(pos - true, axis=-1)
    # Where two markers' images come within 10 px (about a marker's diameter at 320 x 240) in either
    # view their blobs touch or merge, and a centroid is pulled towards the neighbour: the bending
    # hook brings markers 1-2 (and 5-6) that close in ~40 % of the marker images. Elsewhere the 3-D points
    # are within 2 mm (measured 0.84 mm); crowded ones within a marker's size (measured 10.3 mm).
    near = np.full(err3.shape, np.inf)
    for st in stats:
        px = st.marker_px[:len(t)]                 # the videos' frames, as the tracked ones
        gap = np.linalg.norm(px[:, :, None] - px[:, None, :], axis=-1) + np.diag(np.full(px.shape[1], np.inf))
        near = np.minimum(near, gap.min(axis=2))
    clear = near > 10.0
    assert clear.mean() > 0.5
    assert np.nanmax(np.where(clear, err3, np.nan)) < 2e-3
    # A marker missed in a view (merged into a neighbour's blob) is NaN, not a guess: > 80 % of the
    # marker positions are found (measured 83.9 %; 49 % of frames have all six)
    assert np.nanmax(err3) < 0.012 and np.isfinite(pos[..., 0]).mean() > 0.8
    path = tmp_path / "markers.csv"
    track.write_marker_file(str(path), t, pos)
    fit = shape_fit.fit_drag_lift(str(path), FLAGELLUM, fraction=fraction, links=links, starts=1)
    print(f"  3-D rms {1e3 * np.sqrt(np.nanmean(err3 ** 2)):.3g} mm, {np.isfinite(pos[..., 0]).mean():.1%} of the "
          f"markers found, {clear.mean():.1%} clear; fit C_D {fit.values['cd']:.4f} (true {cd}), "
          f"C_L {fit.values['cl']:.4f} (true {cl})")
    assert fit.success
    assert abs(fit.values["cd"] - cd) < 0.05 and abs(fit.values["cl"] - cl) < 0.02
