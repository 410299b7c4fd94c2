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

import os

import mujoco
import numpy as np
import pytest

from prb_swim.media import calibration, render, track
from prb_swim.engine.build import build
from prb_swim.engine.simulate import simulate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STRIP = os.path.join(ROOT, "models", "deflection_strip.toml")
FLAGELLUM = os.path.join(ROOT, "models", "flagellum_smooth_sil_940.toml")


def _rms(a, b):
    e = np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)
    return float(np.sqrt(np.nanmean(e ** 2)))


def test_deflection_closed_loop(tmp_path):
    from prb_swim.fitting.deflection import StripModel, fit_deflection
    from prb_swim.fitting.traces import read_trace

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


def _virtual_target():
    """Calibration target: the corners of a 0.3 x 0.3 x 0.45 m box around the module and two inner
    points [m] (world frame of the flagellum specs: the module hangs along -z from z = -0.035)."""
    xs, ys, zs = (-0.15, 0.15), (-0.15, 0.15), (-0.45, 0.0)
    pts = [[x, y, z] for x in xs for y in ys for z in zs] + [[0.0, 0.0, -0.2], [0.05, -0.02, -0.3]]
    return np.array(pts)


@pytest.mark.slow
def test_flagellum_static_closed_loop(tmp_path):
    """~15 s: simulation 1 s, two 117-frame videos, tracking, an 8 s fit."""
    from prb_swim.systems.flagellum import drag_lift as shape_fit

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
    results, cals = [], []
    for view in ("side", "front"):
        video = tmp_path / f"{view}.mp4"
        # mp4v: in the front view markers 5 and 6 overlap for 8 frames; tracked from H.264 (CRF 12) they
        # came out of the overlap swapped (20.9 px RMS on those two), from mp4v not (0.127 px): marker
        # identity through overlaps is fragile, whatever the codec (docs/video.md).
        st = render.render_video(rmk, traj, str(video), fps=fps, width=W, height=H, camera=view, overlays=(),
                                 start=t0, show_body=False, codec="mp4v")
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
    t, pos, rejected = track.marker_positions_3d(results, cals)
    sel = [int(np.argmin(np.abs(traj.t - tk))) for tk in t]
    true = shape_fit.trajectory_markers(rm, traj, prob.arc_lengths)[sel]
    err3 = np.linalg.norm(pos - true, axis=-1)
    assert np.nanmax(err3) < 2e-3 and np.isfinite(pos).all(axis=(1, 2)).sum() > 0.8 * len(t)
    path = tmp_path / "markers.csv"
    track.write_marker_file(str(path), t, pos)
    fit = shape_fit.fit_drag_lift(str(path), FLAGELLUM, fraction=fraction, links=links, starts=1)
    print(f"  3-D rms {1e3 * np.sqrt(np.nanmean(err3 ** 2)):.3g} mm; fit C_D {fit.values['cd']:.4f} (true {cd}), "
          f"C_L {fit.values['cl']:.4f} (true {cl})")
    assert fit.success
    assert abs(fit.values["cd"] - cd) < 0.05 and abs(fit.values["cl"] - cl) < 0.02
