"""Coloured-marker tracking in videos, calibrated to metres: the traces ``prb-swim fit`` reads.

Detection (:func:`detect`): each frame is converted to HSV (OpenCV: H 0-179, S and V 0-255) and
thresholded on the marker colour (a named colour or explicit ranges; red wraps round H = 0). The
mask's connected components are grouped into markers and centred by
:func:`prb_swim.media.blobs.candidates`: fragments of a marker split or partly hidden by the body (a
line across it, a highlight, an occluding edge) are joined, and each marker is placed at its
brightness-weighted sub-pixel centroid when it is seen whole, else at the centre of a circle fitted
robustly to the visible outline. Groups of fewer than ``min_area`` pixels are dropped.

Association (:func:`associate`): the K markers are started in the first frame that shows at least
K candidates (the K largest); afterwards each marker is predicted from its last five known
positions (:func:`predict`: at constant acceleration where the path is smooth, else constant
velocity) and the markers are matched to the candidates by a minimum-total-distance assignment
(Hungarian), refusing matches farther than ``max_jump`` pixels per frame since the marker was last
seen; a marker left without a match is then matched to the blobs left over near where it was last
seen (a prediction thrown off by a jolt). A blob that is also the nearest candidate of a marker left
without a match and predicted inside it (within 1.5 equivalent radii), or much larger than the
marker's unhidden size (``merge_ratio``, default 1.8, times its largest recent area) with another
marker predicted inside it, is two markers seen as one (overlapping in the image) and is given to
neither. A marker without a match is NaN in that frame and is re-associated in the next one.
Identity through an overlap rests on the prediction, so the frame rate must resolve the markers'
relative motion (the flagellum closed loop needs 100 fps at omega_max; at 50 fps two markers
swapped with a constant-velocity prediction).

Order along the body: by distance from a given base point [px] in the first complete frame, or
along the principal axis of that frame's markers, directed from the marker that moves least (a
clamped or hinged base) to the others.

Calibration (:class:`~prb_swim.media.calibration.Calibration`, in :mod:`prb_swim.media.calibration`,
whose names are also importable from here): a scale ``m_per_px``, a planar homography from four or
more points, or a camera matrix from six or more non-coplanar points, for 3-D markers triangulated
from two or more views.

Outputs (:func:`write_deflection_trace`, :func:`write_marker_file`): the deflection trace of
:mod:`prb_swim.fitting.traces` (``t, x, y`` of the tip, i.e. the last marker, plus ``m<i>_x, m<i>_y`` for
every marker when there are several; rows where the tip was missed are left out, and counted in a
comment) or the marker file of :mod:`prb_swim.systems.flagellum.drag_lift` (``t, m1_x, m1_y, m1_z, ...`` in the
calibration's world frame, with its ``# arc_lengths`` line; rows missing any marker are left out;
a marker whose views disagree, reprojecting more than ``max_reprojection`` px from a detection,
counts as missing).
Times are ``frame index / fps + time_offset`` [s].

Losses (:meth:`TrackResult.loss_report`): per marker the share of frames found and the longest run
of frames without it; a marker missing in more than ``WARN_LOSS`` (2 %) of the frames is warned
about with its frames named as ranges, and a trace whose tip is missing in more than
``MAX_TIP_LOSS`` (10 %) of the frames is refused (:func:`check_tip_loss`): frames lost to an
occlusion are not random (they follow the body's phase), so a fit of what is left would be biased.

Bad input raises :class:`~prb_swim.core.errors.InputError` naming the file: missing, not a video or
corrupt, fewer than ``min_frames`` frames, no markers found, fewer markers than asked, a tip missing
in too many frames.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from prb_swim.core.errors import InputError, require_positive
from prb_swim.core.tables import write_table
from prb_swim.media.blobs import candidates
from prb_swim.media.calibration import (Calibration, dlt_calibration, homography_calibration, read_calibration,
                                        scale_calibration, triangulate)
from prb_swim.systems.flagellum.drag_lift import N_DEFAULT_MARKERS, Markers, write_markers

__all__ = ["MIN_FRAMES", "MERGE_RATIO", "MAX_REPROJECTION", "WARN_LOSS", "MAX_TIP_LOSS", "COLORS", "ColorRange", "parse_color", "detect",
           "associate", "predict", "body_order", "frame_ranges", "check_tip_loss", "TrackResult", "open_video", "track_video", "write_deflection_trace",
           "marker_positions_3d", "write_marker_file",
           # re-exported from prb_swim.media.calibration
           "Calibration", "scale_calibration", "homography_calibration", "dlt_calibration", "read_calibration",
           "triangulate"]

MIN_FRAMES = 10
#: a blob this much larger than a marker's recent median area is two markers seen as one
MERGE_RATIO = 1.8
#: the recent detections of a marker its position is predicted from (:func:`predict`)
PREDICTION_POINTS = 5
#: a history the constant-acceleration fit leaves with a larger RMS residual [px] is predicted linearly
SMOOTH_PATH = 0.5
#: detections of a marker whose largest area is its unhidden size (for MERGE_RATIO)
AREA_HISTORY = 25
#: a triangulated marker reprojecting farther than this from a view's detection [px] is rejected
MAX_REPROJECTION = 2.0
#: a marker missing in more than this share of the frames is warned about
WARN_LOSS = 0.02
#: a trace whose tip is missing in more than this share of the frames is refused
MAX_TIP_LOSS = 0.10
#: named colours: hue ranges (OpenCV H, 0-179) and the saturation and value floors
COLORS = {
    "red": ([(0, 10), (170, 179)], 100, 40),
    "orange": ([(10, 22)], 100, 40),
    "yellow": ([(22, 38)], 100, 40),
    "green": ([(38, 85)], 100, 40),
    "cyan": ([(85, 100)], 100, 40),
    "blue": ([(100, 130)], 100, 40),
    "magenta": ([(135, 170)], 100, 40),
}


# ------------------------------------------------------------------------------------------------
# colour
@dataclass
class ColorRange:
    """HSV ranges, OpenCV units: ``hue`` list of (lo, hi) in 0-179 (inclusive), ``sat`` and
    ``val`` (lo, hi) in 0-255."""

    name: str
    hue: list
    sat: tuple = (100, 255)
    val: tuple = (40, 255)

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        import cv2

        out = None
        for lo, hi in self.hue:
            m = cv2.inRange(hsv, (int(lo), int(self.sat[0]), int(self.val[0])),
                            (int(hi), int(self.sat[1]), int(self.val[1])))
            out = m if out is None else cv2.bitwise_or(out, m)
        return out


def parse_color(color) -> ColorRange:
    """A :class:`ColorRange` from a name (``red``, ``orange``, ``yellow``, ``green``, ``cyan``, ``blue``,
    ``magenta``), a string ``"H0-H1,S0-S1,V0-V1"`` (OpenCV units; H0 > H1 wraps through 0), or a
    ColorRange."""
    if isinstance(color, ColorRange):
        return color
    text = str(color).strip().lower()
    if text in COLORS:
        hue, s0, v0 = COLORS[text]
        return ColorRange(name=text, hue=list(hue), sat=(s0, 255), val=(v0, 255))
    parts = [p.strip() for p in text.split(",")]
    try:
        rng = [tuple(int(x) for x in p.split("-")) for p in parts]
        if len(rng) != 3 or any(len(r) != 2 for r in rng):
            raise ValueError
    except ValueError:
        raise InputError(f"--color: {color!r} is neither a colour name ({', '.join(COLORS)}) nor HSV ranges "
                         f"'H0-H1,S0-S1,V0-V1' (OpenCV units: H 0-179, S and V 0-255)") from None
    (h0, h1), (s0, s1), (v0, v1) = rng
    if not (0 <= h0 <= 179 and 0 <= h1 <= 179 and 0 <= s0 <= s1 <= 255 and 0 <= v0 <= v1 <= 255):
        raise InputError(f"--color: {color!r}: H must lie in 0-179, S and V in 0-255, each range low-high")
    hue = [(h0, h1)] if h0 <= h1 else [(h0, 179), (0, h1)]
    return ColorRange(name=text, hue=hue, sat=(s0, s1), val=(v0, v1))


def detect(frame_bgr: np.ndarray, color: ColorRange, *, min_area: int = 4, max_area=None, join=None) -> np.ndarray:
    """Candidate markers in one BGR frame: (M, 3) rows (column, row, area) [px, px, px^2], largest
    first: the colour mask's fragments grouped into markers and centred by
    :func:`prb_swim.media.blobs.candidates` (``join``: the largest gap [px] bridged inside one marker)."""
    import cv2

    hsv = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2HSV)
    return candidates(color.mask(hsv), hsv[:, :, 2], min_area=min_area, max_area=max_area, join=join)


# ------------------------------------------------------------------------------------------------
# association
def associate(detections: list, markers: int, *, max_jump: float,
              merge_ratio: float = MERGE_RATIO) -> tuple[np.ndarray, np.ndarray, int]:
    """Marker tracks from per-frame candidates.

    Args:
        detections: F arrays (M_f, 3) of (column, row, area) (:func:`detect`).
        markers: K, the number of markers to track.
        max_jump: largest distance [px] a marker may move per frame from its prediction.
        merge_ratio: a candidate larger than this times the marker's largest area over its last
            ``AREA_HISTORY`` detections (its unhidden size), with another marker predicted inside it,
            is taken for two markers seen as one (overlapping in the image) and is not assigned; so
            is a candidate that is also the nearest one of a marker left without a match and
            predicted inside it (within 1.5 equivalent radii of its centre). Both
            markers are then missed in that frame rather than misplaced.

    Returns:
        (px (F, K, 2) [px] with NaN where a marker was missed, area (F, K) [px^2], f0 the first frame
        with all K markers). Raises ValueError when no frame has K candidates.
    """
    from scipy.optimize import linear_sum_assignment   # imported when used (heavy)
    F, K = len(detections), int(markers)
    px = np.full((F, K, 2), np.nan)
    area = np.full((F, K), np.nan)
    f0 = next((f for f, d in enumerate(detections) if len(d) >= K), None)
    if f0 is None:
        raise ValueError("no frame with enough markers")
    d0 = detections[f0][:K]
    px[f0] = d0[:, :2]
    area[f0] = d0[:, 2]
    last = [[(f0, d0[k, :2].copy())] for k in range(K)]        # recent (frame, position) per marker
    areas = [[float(d0[k, 2])] for k in range(K)]
    for f in range(f0 + 1, F):
        d = detections[f]
        if len(d) == 0:
            continue
        pred = np.zeros((K, 2))
        gate = np.zeros(K)
        for k in range(K):
            fb = last[k][-1][0]
            pred[k] = predict(last[k], f)
            gate[k] = max_jump * (f - fb)
        cost = np.linalg.norm(pred[:, None, :] - d[None, :, :2], axis=2)
        big = 1e6 + cost.max()
        rows, cols = linear_sum_assignment(np.where(cost <= gate[:, None], cost, big))
        match = {int(k): int(j) for k, j in zip(rows, cols) if cost[k, j] <= gate[k]}
        lost = [k for k in range(K) if k not in match]
        free = [j for j in range(len(d)) if j not in match.values()]
        if lost and free:                  # re-acquire a lost marker near where it was last seen
            held = np.array([last[k][-1][1] for k in lost])
            c2 = np.linalg.norm(held[:, None, :] - d[free][None, :, :2], axis=2)
            g2 = gate[lost][:, None]
            r2, q2 = linear_sum_assignment(np.where(c2 <= g2, c2, 1e6 + c2.max()))
            match.update({lost[a]: free[b] for a, b in zip(r2, q2) if c2[a, b] <= g2[a, 0]})
        # a blob claimed by two markers (the nearest candidate of a marker left without one, which
        # is predicted inside it) is two markers seen as one: neither gets it
        claimed = set()
        for k in range(K):
            if k not in match:
                j = int(np.argmin(cost[k]))
                if cost[k, j] <= min(gate[k], 1.5 * math.sqrt(d[j, 2] / math.pi)):
                    claimed.add(j)
        for k, j in match.items():
            if j in claimed or (d[j, 2] > merge_ratio * max(areas[k]) and _holds_another(d[j], pred, k)):
                continue
            px[f, k] = d[j, :2]
            area[f, k] = d[j, 2]
            last[k] = (last[k] + [(f, d[j, :2].copy())])[-PREDICTION_POINTS:]
            areas[k] = (areas[k] + [float(d[j, 2])])[-AREA_HISTORY:]
    return px, area, f0


def predict(history, frame: int) -> np.ndarray:
    """Where a marker is expected in ``frame`` [px] from its recent ``history`` of (frame, (2,)
    position) pairs, oldest first: held at one point, constant velocity from the last two, and from
    four or more the least-squares quadratic in the frame index (constant acceleration; through a
    long miss, such as two markers seen as one for several frames, a marker that turns meanwhile is
    expected where it went, not where its last velocity pointed) when that quadratic fits the history
    within ``SMOOTH_PATH`` px RMS (else the constant velocity: a vibrating marker's acceleration
    extrapolated would throw its prediction away)."""
    if len(history) == 1:
        return np.asarray(history[0][1], float).copy()
    f = np.array([h[0] for h in history], float)
    p = np.array([h[1] for h in history], float)
    linear = p[-1] + (p[-1] - p[-2]) * (frame - f[-1]) / (f[-1] - f[-2])
    if len(history) < 4:
        return linear
    x = f - f[-1]
    A = np.column_stack([np.ones_like(x), x, 0.5 * x ** 2])
    coef, *_ = np.linalg.lstsq(A, p, rcond=None)
    if np.sqrt(np.mean((A @ coef - p) ** 2)) > SMOOTH_PATH:
        return linear                      # a jittery path (vibration, noise): no acceleration to trust
    dt = frame - f[-1]
    return coef[0] + coef[1] * dt + 0.5 * coef[2] * dt * dt


def _holds_another(blob, pred, k) -> bool:
    """Whether another marker than ``k`` is predicted inside ``blob`` (column, row, area) [px]
    (within 1.5 equivalent radii of its centre): the blob may be two markers seen as one."""
    reach = 1.5 * math.sqrt(blob[2] / math.pi)
    dist = np.linalg.norm(pred - blob[:2], axis=1)
    return bool(np.any(np.delete(dist, k) <= reach))


def body_order(px: np.ndarray, f0: int, base=None) -> np.ndarray:
    """Permutation ordering the K tracks base to tip (module docstring)."""
    K = px.shape[1]
    if K == 1:
        return np.arange(1)
    p0 = px[f0]
    if base is not None:
        return np.argsort(np.linalg.norm(p0 - np.asarray(base, float), axis=1), kind="stable")
    c = p0 - p0.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    s = c @ vt[0]
    motion = np.array([np.nansum(np.nanstd(px[:, k, :], axis=0)) for k in range(K)])
    anchor = int(np.argmin(motion))
    if s[anchor] > np.median(s):
        s = -s
    return np.argsort(s, kind="stable")


# ------------------------------------------------------------------------------------------------
# video
def _runs(flags) -> list:
    """(first, last) index pairs of the runs of True in a boolean sequence."""
    f = np.asarray(flags, bool)
    if not f.any():
        return []
    d = np.diff(np.concatenate([[0], f.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


def frame_ranges(frames, *, limit: int = 12) -> str:
    """Sorted frame indices as compact ranges ("3-7, 12, 40-41"); past ``limit`` ranges, the
    count of the rest ("..., and 9 more ranges")."""
    fr = np.unique(np.asarray(frames, int))
    if fr.size == 0:
        return "none"
    cut = np.flatnonzero(np.diff(fr) != 1) + 1
    parts = [f"{g[0]}" if len(g) == 1 else f"{g[0]}-{g[-1]}" for g in np.split(fr, cut)]
    if len(parts) > limit:
        return ", ".join(parts[:limit]) + f", and {len(parts) - limit} more ranges"
    return ", ".join(parts)


def check_tip_loss(res, *, max_loss: float = MAX_TIP_LOSS) -> None:
    """InputError naming the frames when the tip (the last marker) is missing in more than
    ``max_loss`` (0-1) of the frames of ``res`` (a :class:`TrackResult`)."""
    k = res.n_markers - 1
    loss = 1.0 - float(res.found_fraction[k])
    if loss > max_loss:
        raise InputError(f"{res.path}: the tip (marker {k + 1}) is missing in {loss:.1%} of the "
                         f"{len(res.t)} frames (more than {max_loss:.0%}; --max-tip-loss): frames "
                         f"{res.missing_frames(k)}")


@dataclass
class TrackResult:
    """Tracked markers of one video. F frames, K markers ordered base to tip.

    path; t (F,) [s] frame times (index / fps + time offset); px (F, K, 2) [px] (column, row; pixel
    centres at integers), NaN where missed; area (F, K) [px^2]; fps [Hz]; width, height [px];
    candidates (F,) blobs of the colour per frame; first_frame: the first frame with all markers
    (an index into these arrays); color; notes; frames (F,) the video frame index of each row.
    """

    path: str
    t: np.ndarray
    px: np.ndarray
    area: np.ndarray
    fps: float
    width: int
    height: int
    candidates: np.ndarray
    first_frame: int
    color: str
    notes: list = field(default_factory=list)
    frames: np.ndarray = None

    def __post_init__(self):
        if self.frames is None:
            self.frames = np.arange(len(self.t))

    @property
    def n_markers(self) -> int:
        return self.px.shape[1]

    @property
    def missed(self) -> np.ndarray:
        """(K,) frames in which each marker was not found (from the first complete frame on)."""
        return np.isnan(self.px[self.first_frame:, :, 0]).sum(axis=0)

    @property
    def found_fraction(self) -> np.ndarray:
        """(K,) share of the window's frames in which each marker was found (0-1)."""
        return np.isfinite(self.px[:, :, 0]).mean(axis=0)

    @property
    def longest_gap(self) -> np.ndarray:
        """(K,) the longest run of consecutive frames in which each marker was not found."""
        return np.array([max((b - a + 1 for a, b in _runs(np.isnan(self.px[:, k, 0]))), default=0)
                         for k in range(self.n_markers)], int)

    def missing_frames(self, k: int) -> str:
        """Video frame indices in which marker ``k`` (0 = base) was not found, as ranges ("3-7, 12")."""
        return frame_ranges(self.frames[np.isnan(self.px[:, k, 0])])

    def loss_report(self, *, warn_loss: float = WARN_LOSS) -> tuple[list, list]:
        """(lines, warnings): per marker the share of frames found and the longest gap; a warning for
        each marker missing in more than ``warn_loss`` (0-1) of the frames, naming the frames."""
        lines, warnings = [], []
        F = len(self.t)
        for k, (share, gap) in enumerate(zip(self.found_fraction, self.longest_gap)):
            role = " (tip)" if k == self.n_markers - 1 and self.n_markers > 1 else \
                " (base)" if k == 0 and self.n_markers > 1 else ""
            lines.append(f"marker {k + 1}{role}: found in {int(round(share * F))}/{F} frames ({share:.1%}), "
                         f"longest gap {gap} frame(s)")
            if 1.0 - share > warn_loss:
                warnings.append(f"marker {k + 1}{role} missing in {1 - share:.1%} of the frames (above "
                                f"{warn_loss:.0%}): frames {self.missing_frames(k)}")
        return lines, warnings


def open_video(path: str, fps=None):
    """(cv2.VideoCapture, fps [Hz], width, height) of a readable video; InputError naming the file."""
    import cv2

    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"{path}: no such video file")
    if os.path.isdir(path):
        raise InputError(f"{path}: is a directory, not a video")
    cap = cv2.VideoCapture(path)
    if not cap.isOpened():
        cap.release()
        raise InputError(f"{path}: not a readable video (corrupt or unsupported format)")
    rate = float(fps) if fps is not None else float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    if not (rate > 0 and math.isfinite(rate)):
        cap.release()
        raise InputError(f"{path}: the video does not state its frame rate; give --fps")
    w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
    h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    return cap, rate, w, h


def track_video(path, *, markers: int = 1, color="red", min_area: int = 4, max_area=None, max_jump=None,
                base=None, start: float = 0.0, end=None, fps=None, time_offset: float = 0.0,
                min_frames: int = MIN_FRAMES) -> TrackResult:
    """Track ``markers`` coloured markers through a video (module docstring).

    Args:
        path: the video file.
        markers: K >= 1. color: see :func:`parse_color`. min_area, max_area: blob size limits [px^2].
        max_jump: largest motion per frame [px] from the prediction (default 10 % of the image diagonal).
        base: (column, row) [px] of the body's base, for the order along the body (default: from the motion).
        start, end: video time window [s] (frames with start <= index / fps <= end).
        fps: the video's frame rate [Hz] when the file does not state it (or to override it).
        time_offset: added to the frame times [s] (e.g. the time of the first frame since the motor started).
        min_frames: fewer frames in the window is an error.

    Raises:
        InputError: missing, unreadable or corrupt file, too few frames, no markers, fewer markers than asked.
    """
    if not (isinstance(markers, (int, np.integer)) and markers >= 1):
        raise InputError(f"--markers: must be a whole number >= 1, got {markers}")
    if not (isinstance(min_area, (int, np.integer)) and min_area >= 1):
        raise InputError(f"--min-area: must be a whole number of pixels >= 1, got {min_area}")
    require_positive("max-jump", max_jump)
    require_positive("fps", fps)
    if not (start >= 0 and math.isfinite(start)):
        raise InputError(f"--start: must be >= 0 s, got {start}")
    if end is not None and not end > start:
        raise InputError(f"--end: must be after --start ({start:g} s), got {end}")
    col = parse_color(color)
    path = os.fspath(path)
    import cv2

    cap, rate, w, h = open_video(path, fps)
    stated = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    dets, idx = [], []
    i = -1
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            i += 1
            tf = i / rate
            if tf < start - 1e-9:
                continue
            if end is not None and tf > end + 1e-9:
                break
            if frame is None or frame.ndim != 3:
                raise InputError(f"{path}: frame {i} is not a colour image")
            dets.append(detect(frame, col, min_area=min_area, max_area=max_area))
            idx.append(i)
    finally:
        cap.release()
    if i < 0:
        raise InputError(f"{path}: no frame could be decoded (corrupt or not a video)")
    if len(dets) < min_frames:
        raise InputError(f"{path}: only {len(dets)} frames{' in the time window' if (start or end) else ''} "
                         f"(need at least {min_frames})")
    counts = np.array([len(d) for d in dets])
    if counts.max() == 0:
        raise InputError(f"{path}: no {col.name} markers found in any frame (check --color and --min-area)")
    if counts.max() < markers:
        raise InputError(f"{path}: at most {counts.max()} {col.name} marker(s) in any frame, {markers} asked "
                         f"(markers merged or hidden? check --markers, --min-area)")
    jump = float(max_jump) if max_jump is not None else 0.1 * math.hypot(w, h)
    px, area, f0 = associate(dets, markers, max_jump=jump)
    order = body_order(px, f0, base)
    px, area = px[:, order], area[:, order]
    t = np.array(idx, float) / rate + float(time_offset)
    res = TrackResult(path=path, t=t, px=px, area=area, fps=rate, width=w, height=h, candidates=counts,
                      first_frame=int(f0), color=col.name, frames=np.array(idx, int))
    if end is None and stated > i + 1:
        res.notes.append(f"the file states {stated} frames but only {i + 1} could be decoded (truncated or corrupt?)")
    if f0 > 0:
        res.notes.append(f"the first {f0} frame(s) show fewer than {markers} markers: tracking starts at "
                         f"frame {idx[f0]}")
    extra = int(np.sum(np.maximum(counts[f0:] - markers, 0)))
    if extra:
        res.notes.append(f"{extra} extra {col.name} blob(s) ignored")
    return res



# ------------------------------------------------------------------------------------------------
# outputs
def write_deflection_trace(path: str, res: TrackResult, cal: Calibration, comments=(), *,
                           max_tip_loss: float = MAX_TIP_LOSS) -> int:
    """Write the deflection trace (module docstring) atomically; returns the rows written. A tip
    missing in more than ``max_tip_loss`` (0-1) of the frames is refused (:func:`check_tip_loss`)."""
    check_tip_loss(res, max_loss=max_tip_loss)
    xy = cal.to_plane(res.px)                          # (F, K, 2)
    K = res.n_markers
    keep = np.all(np.isfinite(xy[:, -1, :]), axis=1)
    keep[: res.first_frame] = False
    n = int(keep.sum())
    if n == 0:
        raise InputError(f"{res.path}: the tip marker was never found")
    notes = list(comments)
    notes.append(f"tracked from {res.path}: {len(res.t)} frames at {res.fps:.6g} fps, {K} {res.color} "
                 f"marker(s), tip = marker {K} (the last along the body); {cal.describe()}")
    if n < len(res.t) - res.first_frame:
        notes.append(f"{len(res.t) - res.first_frame - n} frame(s) without the tip left out")
    rows = np.flatnonzero(keep)
    columns = {"t": res.t[rows], "x": xy[rows, -1, 0], "y": xy[rows, -1, 1]}
    if K > 1:
        for i in range(K):
            columns[f"m{i + 1}_x"] = xy[rows, i, 0]
            columns[f"m{i + 1}_y"] = xy[rows, i, 1]
    write_table(os.fspath(path), columns, comments=notes, digits=9)
    return n


def marker_positions_3d(results, calibrations, *, max_reprojection: float = MAX_REPROJECTION):
    """(t (F,), pos (F, K, 3) [m], rejected) triangulated from synchronised views (the shortest
    video's frames).

    A marker whose triangulated point reprojects farther than ``max_reprojection`` [px] from where a
    view saw it (two markers swapped or merged in one view) is retried without its worst view while
    two views remain, else left NaN; ``rejected`` counts those left NaN.
    """
    if len(results) != len(calibrations):
        raise InputError("give one --calibrate file per video")
    if len(results) < 2:
        raise InputError("3-D markers need two or more views, each with a 3-D (px_x, px_y, x, y, z) calibration")
    for r, c in zip(results, calibrations):
        if c.kind != "dlt":
            raise InputError(f"{c.source or '--scale'}: 3-D markers need a calibration with x, y, z "
                             f"(at least 6 points) for {r.path}")
    K = {r.n_markers for r in results}
    if len(K) != 1:
        raise InputError("every view must track the same number of markers")
    F = min(len(r.t) for r in results)
    views = [r.px[:F].copy() for r in results]
    rejected = 0
    while True:
        pos = triangulate(calibrations, views)
        err = np.stack([np.linalg.norm(c.project(pos) - v, axis=-1) for c, v in zip(calibrations, views)])
        bad = np.nan_to_num(err, nan=-1.0) > max_reprojection              # (V, F, K)
        worst = np.argmax(np.nan_to_num(err, nan=-1.0), axis=0)             # (F, K)
        seen = np.sum(np.isfinite(np.stack([v[..., 0] for v in views])), axis=0)
        fix = bad.any(axis=0)
        if not fix.any():
            break
        for f, k in zip(*np.nonzero(fix)):
            if seen[f, k] > 2:
                views[worst[f, k]][f, k] = np.nan
            else:
                for v in views:
                    v[f, k] = np.nan
                rejected += 1
    return results[0].t[:F], pos, rejected


def write_marker_file(path: str, t, pos, arc_lengths=None, comments=()) -> int:
    """Write the marker CSV of :mod:`prb_swim.systems.flagellum.drag_lift` (rows with a missed marker left out);
    returns the rows written."""
    pos = np.asarray(pos, float)
    K = pos.shape[1]
    if arc_lengths is None and K != N_DEFAULT_MARKERS:
        raise InputError(f"--arc-lengths: {K} markers need their arc lengths (without them the marker file "
                         f"must hold the {N_DEFAULT_MARKERS} default markers)")
    if arc_lengths is not None and len(arc_lengths) != K:
        raise InputError(f"--arc-lengths: {len(arc_lengths)} values for {K} markers")
    keep = np.all(np.isfinite(pos), axis=(1, 2))
    if not keep.any():
        raise InputError("no frame has every marker in every view")
    md = Markers(path=os.fspath(path), t=np.asarray(t, float)[keep], pos=pos[keep],
                 arc_lengths=None if arc_lengths is None else np.asarray(arc_lengths, float))
    extra = list(comments)
    if (~keep).any():
        extra.append(f"{int((~keep).sum())} frame(s) with a missed marker left out")
    write_markers(path, md, comments=extra)
    return int(keep.sum())
