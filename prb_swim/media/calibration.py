"""Pixels to metres for marker tracking: a scale, a planar homography, or a camera matrix (DLT).

A :class:`Calibration` is a scale ``m_per_px`` (x = column s, y = (height - 1 - row) s, a
right-handed frame with y up; :func:`scale_calibration`), a planar homography from four or more
points (CSV ``px_x, px_y, x, y``; normalised DLT, least squares; :func:`homography_calibration`), or
a camera matrix from six or more non-coplanar points (CSV ``px_x, px_y, x, y, z``; normalised DLT;
:func:`dlt_calibration`), for 3-D markers triangulated from two or more views (:func:`triangulate`).
Lenses are taken as ideal (no distortion model). Calibration CSVs are read by
:func:`prb_swim.core.tables.read_table` (:func:`read_calibration`).

Pixel coordinates are (column, row) with pixel centres at integers; world positions in m.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from prb_swim.core.errors import InputError, require_positive
from prb_swim.core.tables import read_table

__all__ = ["Calibration", "scale_calibration", "homography_calibration", "dlt_calibration", "read_calibration",
           "triangulate"]


@dataclass
class Calibration:
    """Pixels to metres. ``kind``: "scale" or "homography" (``matrix`` (3, 3): pixel (column, row, 1)
    -> plane (x, y, 1) [m]), or "dlt" (``matrix`` (3, 4): world (x, y, z, 1) [m] -> pixel, a camera).
    ``rms_px``: reprojection rms of the calibration points [px] (0 for a scale); ``source``."""

    kind: str
    matrix: np.ndarray
    source: str = ""
    rms_px: float = 0.0
    points: int = 0

    def to_plane(self, px: np.ndarray) -> np.ndarray:
        """(..., 2) pixels -> (..., 2) plane coordinates [m] (scale and homography only)."""
        if self.kind == "dlt":
            raise InputError(f"{self.source}: a 3-D (DLT) calibration maps to metres only by triangulating "
                             f"two or more views")
        p = np.asarray(px, float)
        flat = p.reshape(-1, 2)
        hom = np.column_stack([flat, np.ones(len(flat))]) @ self.matrix.T
        with np.errstate(invalid="ignore", divide="ignore"):
            out = hom[:, :2] / hom[:, 2:3]
        return out.reshape(p.shape)

    def project(self, xyz: np.ndarray) -> np.ndarray:
        """(..., 3) world [m] -> (..., 2) pixels (DLT only)."""
        p = np.asarray(xyz, float)
        flat = p.reshape(-1, 3)
        hom = np.column_stack([flat, np.ones(len(flat))]) @ self.matrix.T
        return (hom[:, :2] / hom[:, 2:3]).reshape(p.shape[:-1] + (2,))

    def describe(self) -> str:
        if self.kind == "scale":
            return f"scale {self.matrix[0, 0]:.6g} m/px"
        what = "homography" if self.kind == "homography" else "camera matrix (DLT)"
        return f"{what} from {self.points} points of {self.source} (reprojection rms {self.rms_px:.3g} px)"


def scale_calibration(m_per_px: float, height: int) -> Calibration:
    """x = column m_per_px, y = (height - 1 - row) m_per_px [m] (y up)."""
    require_positive("scale", m_per_px)
    s = float(m_per_px)
    return Calibration(kind="scale", matrix=np.array([[s, 0, 0], [0, -s, (height - 1) * s], [0, 0, 1.0]]),
                       source="--scale")


def _read_points(path: str):
    """(points (N, 4 or 5) [px, px, m, m(, m)], column names) of a calibration CSV."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"{path}: no such calibration file")
    table = read_table(path, min_rows=0, what="calibration file")
    names = {n.lower(): n for n in table.names}
    need = ["px_x", "px_y", "x", "y"]
    missing = [c for c in need if c not in names]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (header px_x, px_y, x, y[, z]; x, y, z in m)")
    cols = need + (["z"] if "z" in names else [])
    if not len(table):
        return np.zeros((0, len(cols))), cols
    return np.column_stack([table[names[c]] for c in cols]), cols


def _normaliser(p: np.ndarray) -> np.ndarray:
    """Hartley's similarity taking points (N, d) to centroid 0 and mean distance sqrt(d)."""
    d = p.shape[1]
    c = p.mean(axis=0)
    s = math.sqrt(d) / max(float(np.mean(np.linalg.norm(p - c, axis=1))), 1e-300)
    T = np.eye(d + 1)
    T[:d, :d] *= s
    T[:d, d] = -s * c
    return T


def homography_calibration(px, xy, source: str = "") -> Calibration:
    """Planar homography px (N, 2) [px] -> xy (N, 2) [m] from N >= 4 points: the normalised DLT
    (exact for four points, linear least squares for more), in double precision: it reproduces a
    known homography to ~1e-16, where ``cv2.findHomography`` gave ~1e-8 relative errors."""
    px, xy = np.asarray(px, float), np.asarray(xy, float)
    n = len(px)
    if n < 4:
        raise InputError(f"{source}: a homography needs at least 4 points, got {n}")
    Tp, Tw = _normaliser(px), _normaliser(xy)
    a = np.column_stack([px, np.ones(n)]) @ Tp.T
    b = np.column_stack([xy, np.ones(n)]) @ Tw.T
    A = np.zeros((2 * n, 9))
    A[0::2, 0:3] = a
    A[0::2, 6:9] = -b[:, :1] * a
    A[1::2, 3:6] = a
    A[1::2, 6:9] = -b[:, 1:2] * a
    _, sv, vt = np.linalg.svd(A)
    Hn = vt[-1].reshape(3, 3)
    if sv[-2] < 1e-9 * sv[0] or abs(np.linalg.det(Hn)) < 1e-12:
        raise InputError(f"{source}: the points do not define a homography (three or more collinear?)")
    Hm = np.linalg.inv(Tw) @ Hn @ Tp
    Hm /= Hm[2, 2] if abs(Hm[2, 2]) > 1e-300 else np.linalg.norm(Hm)
    Hi = np.linalg.inv(Hm)
    back = np.column_stack([xy, np.ones(n)]) @ Hi.T
    rms = float(np.sqrt(np.mean(np.sum((back[:, :2] / back[:, 2:3] - px) ** 2, axis=1))))
    return Calibration(kind="homography", matrix=Hm, source=source, rms_px=rms, points=n)


def dlt_calibration(px, xyz, source: str = "") -> Calibration:
    """Camera matrix P (3, 4) from >= 6 non-coplanar points (normalised DLT): xyz (N, 3) [m] -> px (N, 2)."""
    px, xyz = np.asarray(px, float), np.asarray(xyz, float)
    n = len(px)
    if n < 6:
        raise InputError(f"{source}: a 3-D camera calibration needs at least 6 points, got {n}")
    T2, T3 = _normaliser(px), _normaliser(xyz)
    u = (np.column_stack([px, np.ones(n)]) @ T2.T)[:, :2]
    X = np.column_stack([xyz, np.ones(n)]) @ T3.T
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = X
    A[0::2, 8:12] = -u[:, :1] * X
    A[1::2, 4:8] = X
    A[1::2, 8:12] = -u[:, 1:2] * X
    _, sv, vt = np.linalg.svd(A)
    if sv[-2] < 1e-9 * sv[0]:
        raise InputError(f"{source}: the points do not determine a camera (coplanar or degenerate?)")
    P = np.linalg.inv(T2) @ vt[-1].reshape(3, 4) @ T3
    P /= np.linalg.norm(P[2, :3])
    cal = Calibration(kind="dlt", matrix=P, source=source, points=n)
    cal.rms_px = float(np.sqrt(np.mean(np.sum((cal.project(xyz) - px) ** 2, axis=1))))
    return cal


def read_calibration(path: str) -> Calibration:
    """A calibration CSV (``#`` comments; header ``px_x, px_y, x, y`` for a planar homography, plus
    ``z`` for a 3-D camera; one row per calibration point, positions in m)."""
    path = os.fspath(path)
    data, cols = _read_points(path)
    if "z" in cols:
        return dlt_calibration(data[:, :2], data[:, 2:5], source=path)
    return homography_calibration(data[:, :2], data[:, 2:4], source=path)


def triangulate(calibrations, px_views) -> np.ndarray:
    """World points (..., 3) [m] from V >= 2 DLT views: ``px_views`` V arrays (..., 2) [px] of the same
    points (linear least squares over the views that saw the point; NaN where fewer than two did)."""
    Ps = [c.matrix for c in calibrations]
    views = [np.asarray(p, float) for p in px_views]
    shape = views[0].shape[:-1]
    flat = [v.reshape(-1, 2) for v in views]
    N = len(flat[0])
    out = np.full((N, 3), np.nan)
    for i in range(N):
        rows = []
        for P, v in zip(Ps, flat):
            if np.all(np.isfinite(v[i])):
                rows.append(v[i, 0] * P[2] - P[0])
                rows.append(v[i, 1] * P[2] - P[1])
        if len(rows) < 4:
            continue
        A = np.array(rows)
        _, _, vt = np.linalg.svd(A)
        X = vt[-1]
        out[i] = X[:3] / X[3]
    return out.reshape(shape + (3,))
