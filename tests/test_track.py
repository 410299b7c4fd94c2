"""Marker tracking (prb_swim.media.track) on synthetic videos whose marker centres are known exactly:
discs drawn with exact area coverage (8 x 8 supersampling) on a black background, encoded as mp4v.
Checks: sub-pixel centroids, association through a missed frame and past a close crossing (where
nearest-neighbour alone swaps), merged markers missed rather than misplaced, the order along the
body, calibrations (prb_swim.media.calibration: scale, homography, DLT and triangulation), the output formats the fitters read,
and the bad-input contract."""
from __future__ import annotations

import math
import os

import cv2
import numpy as np
import pytest

from prb_swim.cli.main import main
from prb_swim.core.errors import InputError
from prb_swim.fitting.traces import read_trace
from prb_swim.media import calibration, track
from prb_swim.systems.flagellum.drag_lift import read_markers
from prb_swim.media.blobs import group_fragments

W, H, FPS = 160, 120, 50.0
RED = (0, 0, 255)


def _frame(centres, radius=3.0, bgr=RED):
    """BGR frame with discs of ``radius`` [px] at ``centres`` (column, row; pixel centres at
    integers), intensity = covered fraction of each pixel."""
    ss = 8
    cov = np.zeros((H, W))
    for cx, cy in centres:
        if not np.isfinite(cx):
            continue
        x0, x1 = max(int(math.floor(cx - radius)) - 1, 0), min(int(math.ceil(cx + radius)) + 2, W)
        y0, y1 = max(int(math.floor(cy - radius)) - 1, 0), min(int(math.ceil(cy + radius)) + 2, H)
        xs = x0 - 0.5 + (np.arange((x1 - x0) * ss) + 0.5) / ss
        ys = y0 - 0.5 + (np.arange((y1 - y0) * ss) + 0.5) / ss
        inside = ((xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2) <= radius ** 2
        c = inside.reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
        cov[y0:y1, x0:x1] = np.maximum(cov[y0:y1, x0:x1], c)
    return np.round(cov[..., None] * np.array(bgr, float)).astype(np.uint8)


def _video(path, frames, fps=FPS):
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (W, H))
    assert wr.isOpened()
    for f in frames:
        wr.write(f)
    wr.release()
    return str(path)


def _swing(n=40):
    """Three markers of a swinging 'rod': base fixed-ish at the left, tip moving most. (n, 3, 2)."""
    t = np.arange(n) / FPS
    ang = 0.35 * np.cos(2 * math.pi * 2.0 * t)
    s = np.array([0.15, 0.55, 1.0]) * 100.0
    x = 25.0 + s[None, :] * np.cos(ang)[:, None]
    y = 60.3 + s[None, :] * np.sin(ang)[:, None]
    return np.stack([x, y], axis=-1)


def test_detect_gives_subpixel_centroids():
    rng = np.random.default_rng(0)
    c = np.column_stack([np.linspace(15, 145, 5) + rng.uniform(-0.5, 0.5, 5), rng.uniform(10, 110, 5)])
    d = track.detect(_frame(c, radius=3.3), track.parse_color("red"))
    assert len(d) == 5
    got = d[np.argsort(d[:, 0]), :2]
    assert np.max(np.linalg.norm(got - c, axis=1)) < 0.03     # exact coverage: area centroid


def test_tracks_through_a_missed_frame_in_body_order(tmp_path):
    """The tip is drawn larger (the tracker starts the markers largest first) and the middle marker
    is missing in frame 17: every marker is within 0.25 px, the gap is NaN and the marker is taken up
    again in frame 18; the order is base -> tip (by least motion, or by a base point)."""
    truth = _swing()
    frames = []
    for k, c in enumerate(truth):
        cc = c.copy()
        if k == 17:
            cc[1] = np.nan
        big = _frame([cc[2]], radius=4.0)
        frames.append(np.maximum(_frame(cc[:2], radius=3.0), big))
    path = _video(tmp_path / "swing.mp4", frames)
    res = track.track_video(path, markers=3)
    assert res.px.shape == (40, 3, 2) and res.fps == pytest.approx(FPS)
    assert np.allclose(res.t, np.arange(40) / FPS)
    assert np.isnan(res.px[17, 1]).all() and np.isfinite(res.px[18, 1]).all()
    assert res.missed.tolist() == [0, 1, 0]
    ok = np.isfinite(res.px[..., 0])
    err = np.linalg.norm(res.px - truth, axis=-1)[ok]
    assert np.sqrt(np.mean(err ** 2)) < 0.25 and err.max() < 0.6
    by_base = track.track_video(path, markers=3, base=(0.0, 60.0))
    np.testing.assert_array_equal(np.isnan(by_base.px), np.isnan(res.px))
    np.testing.assert_allclose(by_base.px[ok], res.px[ok])


def test_constant_velocity_prediction_keeps_identity_past_a_close_crossing(tmp_path):
    """Two markers on lines 5 px apart move 10 px per frame in opposite directions: as they pass,
    each is nearer the other's last position (nearest-neighbour would swap them)."""
    n = 14
    xa = 12.0 + 10.0 * np.arange(n) + 0.3
    xb = 147.0 - 10.0 * np.arange(n)
    truth = np.stack([np.column_stack([xa, np.full(n, 58.0)]), np.column_stack([xb, np.full(n, 63.0)])], axis=1)
    last, now = truth[6], truth[7]                    # the frame where they pass
    assert np.linalg.norm(now[1] - last[0]) < np.linalg.norm(now[0] - last[0])
    path = _video(tmp_path / "cross.mp4", [_frame(c, radius=2.2) for c in truth])
    res = track.track_video(path, markers=2, min_frames=5, base=(0.0, 58.0))
    ok = np.isfinite(res.px[..., 0])
    assert ok.all()
    assert np.max(np.linalg.norm(res.px - truth, axis=-1)) < 0.5


def test_merged_markers_are_missed_not_misplaced(tmp_path):
    """Two markers on one line pass through each other: in the frames where they are one blob both
    are NaN, and after they separate each is found again where it really is."""
    n = 16
    xa = 30.0 + 7.0 * np.arange(n)
    xb = 130.0 - 6.0 * np.arange(n)
    truth = np.stack([np.column_stack([xa, np.full(n, 60.0)]), np.column_stack([xb, np.full(n, 61.0)])], axis=1)
    path = _video(tmp_path / "merge.mp4", [_frame(c, radius=3.0) for c in truth])
    res = track.track_video(path, markers=2, min_frames=5, base=(0.0, 60.0))
    gap = np.abs(xa - xb) < 6.5                       # discs touch or overlap
    assert gap.any()
    assert np.isnan(res.px[gap]).all()
    ok = np.isfinite(res.px[..., 0])
    assert ok[~gap].all()
    assert np.max(np.linalg.norm(res.px - truth, axis=-1)[ok]) < 0.5


# ------------------------------------------------------------------------------------------------
def test_colours():
    red = track.parse_color("red")
    assert len(red.hue) == 2 and red.hue[0][0] == 0 and red.hue[1][1] == 179
    wrap = track.parse_color("170-10,100-255,50-255")
    assert wrap.hue == [(170, 179), (0, 10)] and wrap.sat == (100, 255)
    green = _frame([(50.0, 50.0)], bgr=(0, 255, 0))
    assert len(track.detect(green, track.parse_color("green"))) == 1
    assert len(track.detect(green, red)) == 0
    for bad in ("purple-ish", "0-10,100-255", "0-200,0-255,0-255", "10-0,255-0,0-255"):
        with pytest.raises(InputError, match="--color"):
            track.parse_color(bad)


def test_calibrations_and_triangulation():
    rng = np.random.default_rng(1)
    Htrue = np.array([[1.2e-3, 1e-4, -0.05], [-2e-4, 9e-4, 0.02], [3e-5, -2e-5, 1.0]])
    px = rng.uniform(0, 300, (9, 2))
    hom = np.column_stack([px, np.ones(9)]) @ Htrue.T
    xy = hom[:, :2] / hom[:, 2:]
    four = calibration.homography_calibration(px[:4], xy[:4], "four")
    assert np.max(np.abs(four.to_plane(px) - xy)) < 1e-9
    many = calibration.homography_calibration(px, xy, "nine")
    assert many.rms_px < 1e-6 and np.max(np.abs(many.to_plane(px) - xy)) < 1e-9
    with pytest.raises(InputError, match="collinear"):
        calibration.homography_calibration(np.array([[0, 0], [1, 1], [2, 2], [3, 3.0]]), xy[:4], "line")
    s = calibration.scale_calibration(2e-4, 120)
    assert np.allclose(s.to_plane(np.array([[10.0, 119.0], [10.0, 0.0]])), [[2e-3, 0.0], [2e-3, 119 * 2e-4]])

    def camera(c, look):
        f = look - c
        f /= np.linalg.norm(f)
        r = np.cross(f, [0, 0, 1.0])
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        R = np.array([r, -u, f])                     # x right, y down, z forward
        K = np.array([[400.0, 0, 160], [0, 400.0, 120], [0, 0, 1]])
        return K @ np.column_stack([R, -R @ c])

    P1, P2, P3 = camera(np.array([0.0, -1.0, 0.2]), np.zeros(3)), camera(np.array([1.0, 0.1, 0.3]), np.zeros(3)), \
        camera(np.array([-0.7, 0.7, -0.4]), np.zeros(3))
    X = rng.uniform(-0.2, 0.2, (12, 3))

    def proj(P, X):
        h = np.column_stack([X, np.ones(len(X))]) @ P.T
        return h[:, :2] / h[:, 2:]

    cals = [calibration.dlt_calibration(proj(P, X[:8]), X[:8], f"cam{i}") for i, P in enumerate((P1, P2, P3))]
    assert all(c.rms_px < 1e-6 for c in cals)
    Y = rng.uniform(-0.2, 0.2, (5, 3))
    views = [proj(P, Y) for P in (P1, P2, P3)]
    assert np.max(np.abs(calibration.triangulate(cals[:2], views[:2]) - Y)) < 1e-9
    views[0][2] = np.nan                              # seen by two of three views: still found
    got = calibration.triangulate(cals, views)
    assert np.max(np.abs(got - Y)) < 1e-9
    views[1][2] = np.nan                              # one view left: NaN
    assert np.isnan(calibration.triangulate(cals, views)[2]).all()
    with pytest.raises(InputError, match="coplanar"):
        flat = X[:8].copy()
        flat[:, 2] = 0.0
        calibration.dlt_calibration(proj(P1, flat), flat, "flat")


def test_calibration_files(tmp_path):
    p = tmp_path / "cal.csv"
    p.write_text("# four corners of a sheet\npx_x,px_y,x,y\n0,0,0,0\n100,0,0.1,0\n100,100,0.1,0.1\n0,100,0,0.1\n")
    cal = calibration.read_calibration(str(p))
    assert cal.kind == "homography" and np.allclose(cal.to_plane(np.array([50.0, 50.0])), [0.05, 0.05])
    for text, needle in (("px_x,px_y,x\n1,2,3\n", "missing column"), ("px_x,px_y,x,y\n1,2,3\n", "fields"),
                         ("px_x,px_y,x,y\n1,2,a,4\n", "not a number"), ("", "empty"),
                         ("px_x,px_y,x,y\n0,0,0,0\n1,0,1,0\n", "at least 4"),
                         ("px_x,px_y,x,y,z\n0,0,0,0,0\n1,0,1,0,0\n", "at least 6")):
        p.write_text(text)
        with pytest.raises(InputError, match=needle) as exc:
            calibration.read_calibration(str(p))
        assert str(p) in str(exc.value)
    with pytest.raises(InputError, match="no such calibration file"):
        calibration.read_calibration(str(tmp_path / "none.csv"))


def test_outputs_are_the_formats_the_fitters_read(tmp_path):
    truth = _swing(30)
    frames = [_frame(c) for c in truth]
    frames[0] = _frame(truth[0][:2])                 # the tip is missed in the first frame...
    frames[5] = _frame(truth[5][:2])                 # ...and in frame 5
    path = _video(tmp_path / "v.mp4", frames)
    res = track.track_video(path, markers=3)
    assert res.first_frame == 1
    out = tmp_path / "trace.csv"
    n = track.write_deflection_trace(str(out), res, calibration.scale_calibration(1e-3, H))
    tr = read_trace(str(out))
    assert n == len(tr) == 28
    keep = [i for i in range(30) if i not in (0, 5)]
    np.testing.assert_allclose(tr.t, np.arange(30)[keep] / FPS)
    want = np.column_stack([truth[keep, 2, 0], H - 1 - truth[keep, 2, 1]]) * 1e-3
    assert np.max(np.abs(tr.pos - want)) < 1e-3 * 0.6
    text = out.read_text()
    assert "m1_x,m1_y" in text and "left out" in text
    # markers format: three "views" of a flat scene are not needed here; write K = 3 with arc lengths
    pos = np.random.default_rng(2).normal(size=(4, 3, 3))
    pos[2, 1] = np.nan
    mf = tmp_path / "markers.csv"
    assert track.write_marker_file(str(mf), [0.0, 0.1, 0.2, 0.3], pos, [0.05, 0.1, 0.2]) == 3
    md = read_markers(str(mf))
    assert md.n_markers == 3 and np.allclose(md.arc_lengths, [0.05, 0.1, 0.2])
    assert np.allclose(md.pos, pos[[0, 1, 3]], atol=1e-6)
    with pytest.raises(InputError, match="arc lengths"):
        track.write_marker_file(str(mf), [0.0], pos[:1], None)


def test_bad_videos(tmp_path):
    good = _video(tmp_path / "ok.mp4", [_frame([(40.0, 60.0)]) for _ in range(12)])
    black = _video(tmp_path / "black.mp4", [_frame([]) for _ in range(12)])
    short = _video(tmp_path / "short.mp4", [_frame([(40.0, 60.0)]) for _ in range(4)])
    corrupt = tmp_path / "corrupt.mp4"
    corrupt.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    text = tmp_path / "notes.mp4"
    text.write_text("not a video\n")
    cases = [(str(tmp_path / "missing.mp4"), {}, "no such video"), (str(tmp_path), {}, "directory"),
             (str(corrupt), {}, "not a readable video|no frame could be decoded"),
             (str(text), {}, "not a readable video|no frame could be decoded"),
             (short, {}, "only 4 frames"), (black, {}, "no red markers"),
             (good, {"markers": 2}, "at most 1"), (good, {"color": "blue"}, "no blue markers"),
             (good, {"start": 5.0}, "only 0 frames"), (good, {"markers": 0}, "--markers")]
    for path, kw, needle in cases:
        with pytest.raises(InputError, match=needle) as exc:
            track.track_video(path, **kw)
        if not needle.startswith("--"):
            assert os.fspath(path) in str(exc.value)


def test_track_cli(tmp_path, capsys):
    path = _video(tmp_path / "v.mp4", [_frame(c) for c in _swing(30)])
    out = tmp_path / "trace.csv"
    assert main(["track", path, "--markers", "3", "--scale", "0.001", "--out", str(out)]) == 0
    assert len(read_trace(str(out))) == 30
    printed = capsys.readouterr().out
    assert "3 red marker(s)" in printed and "wrote" in printed
    out.unlink()
    assert main(["track", path, "--markers", "3", "--scale", "0.001", "--out", str(out), "--quiet"]) == 0
    assert out.exists() and capsys.readouterr().out == ""
    for argv, needle in (([path, "--out", str(out)], "calibration is needed"),
                         ([path, "--scale", "1e-3", "--calibrate", "c.csv", "--out", str(out)], "not both"),
                         ([path, path, "--scale", "1e-3", "--out", str(out)], "tracks one video"),
                         ([path, "--scale", "1e-3", "--format", "markers", "--markers", "3", "--out", str(out)],
                          "two or more views"),
                         ([path, "--scale", "-1", "--out", str(out)], "--scale"),
                         ([path, "--scale", "1e-3", "--base", "3", "--out", str(out)], "--base"),
                         ([path, "--scale", "1e-3", "--out", str(tmp_path / "no" / "t.csv")], "does not exist")):
        assert main(["track", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and err.count("error:") == 1, err


# ------------------------------------------------------------------------------------------------
# markers split or partly hidden by the body
def _occluded_frame(cx, cy, radius, hidden, occluder_bgr=(200, 200, 120), ss=8):
    """BGR frame (H, W) of a red disc at (cx, cy) [px] on black with the region ``hidden(X, Y)``
    (X, Y sub-pixel sample coordinates) painted over it in ``occluder_bgr``; exact coverage by
    ``ss`` x ``ss`` supersampling."""
    xs = (np.arange(W * ss) + 0.5) / ss - 0.5
    ys = (np.arange(H * ss) + 0.5) / ss - 0.5
    X, Y = np.meshgrid(xs, ys)
    disc = (X - cx) ** 2 + (Y - cy) ** 2 <= radius ** 2
    occ = hidden(X, Y)

    def cover(a):
        return a.reshape(H, ss, W, ss).mean(axis=(1, 3))[..., None]

    img = cover(disc & ~occ) * np.array(RED, float) + cover(occ) * np.array(occluder_bgr, float)
    return np.round(img).astype(np.uint8)


def _band(offset, width):
    """A straight band ``width`` [px] wide at ``offset`` [px] from the disc centre, at angle a."""
    return lambda cx, cy, a: (lambda X, Y: np.abs((X - cx) * math.cos(a) + (Y - cy) * math.sin(a) - offset)
                              <= width / 2)


def _spot(offset, radius):
    """A round highlight of ``radius`` [px] centred ``offset`` [px] from the disc centre."""
    return lambda cx, cy, a: (lambda X, Y: (X - cx - offset * math.cos(a)) ** 2 + (Y - cy - offset * math.sin(a)) ** 2
                              <= radius ** 2)


def _beyond(offset):
    """Everything beyond a straight edge at ``offset`` [px] from the disc centre (a covering body)."""
    return lambda cx, cy, a: (lambda X, Y: (X - cx) * math.cos(a) + (Y - cy) * math.sin(a) >= offset)


# (name, occluder, bgr, rms bound, max bound) [px]; measured on 12 placements (seed 3): line 0.04 /
# 0.06, line near the rim 0.07 / 0.10, highlight 0.03 / 0.05, cut through the middle 0.01 / 0.02,
# 40 % hidden 0.15 / 0.20 (rms / max, radius 6 px)
OCCLUSIONS = [
    ("a line across it, 2 px off centre", _band(2.0, 1.5), (200, 200, 120), 0.08, 0.12),
    ("a wider line near the rim", _band(3.0, 2.5), (120, 120, 120), 0.12, 0.2),
    ("the strip's edge through its centre", _band(0.0, 1.5), (230, 230, 230), 0.05, 0.08),
    ("a specular highlight", _spot(3.0, 1.5), (255, 255, 255), 0.08, 0.12),
    ("a highlight on its rim", _spot(4.8, 2.0), (255, 255, 255), 0.08, 0.12),
    ("hidden beyond 0.4 radii (~30 %)", _beyond(2.4), (60, 60, 60), 0.25, 0.4),
]


@pytest.mark.parametrize("name,hidden,bgr,rms_max,err_max", OCCLUSIONS, ids=[o[0] for o in OCCLUSIONS])
def test_a_marker_split_or_partly_hidden_is_one_marker_at_its_centre(name, hidden, bgr, rms_max, err_max):
    """One candidate, at the disc's true centre to the stated sub-pixel error, for random centres
    and orientations of the occluder."""
    rng = np.random.default_rng(3)
    red = track.parse_color("red")
    errs = []
    for _ in range(12):
        cx, cy, a = 80 + rng.uniform(-0.5, 0.5), 60 + rng.uniform(-0.5, 0.5), rng.uniform(0, math.pi)
        d = track.detect(_occluded_frame(cx, cy, 6.0, hidden(cx, cy, a), bgr), red)
        assert len(d) == 1, (name, d)
        errs.append(math.hypot(d[0, 0] - cx, d[0, 1] - cy))
    rms = math.sqrt(np.mean(np.square(errs)))
    print(f"\n{name}: centroid error rms {rms:.3f} px, max {max(errs):.3f} px")
    assert rms < rms_max and max(errs) < err_max


def test_the_whole_marker_keeps_the_area_centroid_and_close_markers_stay_apart():
    """A whole disc is placed by its area centroid (as before: 0.03 px); two whole discs 2 px apart
    (closer than the gap bridged inside one marker) stay two markers; a disc with the cut pieces of
    another beside it is not joined to them."""
    red = track.parse_color("red")
    c = np.array([[60.3, 60.2], [75.7, 60.6]])        # radius 6.5: a gap of about 2 px
    d = track.detect(_frame(c, radius=6.5), red)
    assert len(d) == 2
    got = d[np.argsort(d[:, 0]), :2]
    assert np.max(np.linalg.norm(got - c, axis=1)) < 0.03
    cut = _occluded_frame(100.2, 40.4, 6.0, _band(0.0, 1.5)(100.2, 40.4, 0.3))
    both = np.maximum(cut, _frame([(86.1, 40.0)], radius=6.0))
    d = track.detect(both, red)
    assert len(d) == 2
    got = d[np.argsort(d[:, 0]), :2]
    assert np.max(np.linalg.norm(got - [[86.1, 40.0], [100.2, 40.4]], axis=1)) < 0.1


def test_fragment_groups():
    """Four quarters of a disc (a cross cut 2 px wide) join; two whole discs touching do not."""

    yy, xx = np.mgrid[0:40, 0:80]
    disc = (xx - 20) ** 2 + (yy - 20) ** 2 <= 81
    pieces = [disc & (xx < 19) & (yy < 19), disc & (xx > 20) & (yy < 19), disc & (xx < 19) & (yy > 20),
              disc & (xx > 20) & (yy > 20), (xx - 60) ** 2 + (yy - 20) ** 2 <= 81]

    def outline(m):
        pad = np.pad(m, 1)
        inner = pad[1:-1, 1:-1] & pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
        return np.column_stack(np.nonzero(m & ~inner)[::-1]).astype(float)

    assert group_fragments([outline(p) for p in pieces], [p.sum() for p in pieces]) == [[0, 1, 2, 3], [4]]
    two = [(xx - 20) ** 2 + (yy - 20) ** 2 <= 81, (xx - 40) ** 2 + (yy - 20) ** 2 <= 81]
    assert group_fragments([outline(p) for p in two], [p.sum() for p in two]) == [[0], [1]]


def test_loss_is_reported_warned_and_refused(tmp_path, capsys):
    """The tip hidden in frames 5-9 and 20 of 40 (15 %): found fraction and longest gap reported, a
    warning naming the frames, and the trace refused (InputError, exit 2) unless --max-tip-loss allows
    it; the ranges are compact."""
    assert track.frame_ranges([3, 4, 5, 7, 9, 10]) == "3-5, 7, 9-10"
    assert track.frame_ranges([]) == "none"
    assert track.frame_ranges(np.arange(0, 60, 2), limit=3) == "0, 2, 4, and 27 more ranges"
    truth = _swing(40)
    frames = [_frame(c if k not in (5, 6, 7, 8, 9, 20) else c[:2]) for k, c in enumerate(truth)]
    path = _video(tmp_path / "lossy.mp4", frames)
    res = track.track_video(path, markers=3)
    np.testing.assert_allclose(res.found_fraction, [1.0, 1.0, 34 / 40])
    assert res.longest_gap.tolist() == [0, 0, 5]
    lines, warnings = res.loss_report()
    assert "found in 34/40 frames (85.0%), longest gap 5" in lines[2]
    assert len(warnings) == 1 and "frames 5-9, 20" in warnings[0]
    with pytest.raises(InputError, match=r"missing in 15.0% .*frames 5-9, 20"):
        track.write_deflection_trace(str(tmp_path / "t.csv"), res, calibration.scale_calibration(1e-3, H))
    out = tmp_path / "trace.csv"
    assert main(["track", path, "--markers", "3", "--scale", "1e-3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "frames 5-9, 20" in err and "--max-tip-loss" in err and not out.exists()
    assert main(["track", path, "--markers", "3", "--scale", "1e-3", "--out", str(out), "--max-tip-loss", "0.2"]) == 0
    printed = capsys.readouterr().out
    assert "warning: marker 3 (tip) missing in 15.0%" in printed and "frames 5-9, 20" in printed
    assert len(read_trace(str(out))) == 34


def test_prediction_holds_extrapolates_velocity_and_acceleration():
    """One point: held; two: constant velocity; three or more: the constant-acceleration path is
    followed exactly, also across a gap (a marker that turns while hidden is expected where it went)."""
    p = np.array([3.0, 4.0])
    np.testing.assert_allclose(track.predict([(5, p)], 9), p)
    np.testing.assert_allclose(track.predict([(5, p), (7, p + [2.0, -1.0])], 10), p + [5.0, -2.5])

    def path(f):                                       # turns back at frame 12
        return np.array([100.0 + 4.0 * f - 0.5 * 0.333 * f * f, 60.0 - 0.1 * f])

    hist = [(f, path(f)) for f in (3, 4, 6, 7, 8)]
    np.testing.assert_allclose(track.predict(hist, 17), path(17), atol=1e-9)
    linear = hist[-1][1] + (hist[-1][1] - hist[-2][1]) * 9
    assert np.linalg.norm(linear - path(17)) > 10.0    # what a constant velocity would have expected
