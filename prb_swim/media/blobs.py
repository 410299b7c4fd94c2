"""Marker candidates from a colour mask: fragments grouped into markers, and sub-pixel centres that
survive a marker split or partly hidden by the body.

A marker seen through a real scene is rarely one clean blob: seen from above, a strip standing on
its edge draws a line through a centred marker sphere and cuts its blob in two; a specular highlight
leaves a hole or a notch of unsaturated pixels; the body hides part of it. :func:`candidates` turns
the connected components (8-connected) of a thresholded mask into marker candidates in two steps.

Grouping (agglomerative: the nearest two groups that may join are joined, until none may). Two
groups of fragments belong to one marker when the gap between their pixels is at most ``join``
[px] (default: the larger of 1.5 px and half the equivalent radius sqrt(A / pi) of the two
together) and their union could be one marker: its largest extent at most 2.6 equivalent radii
(two halves of a disc cut by a line have about 2.2; two neighbouring discs at least 2.8), or at
most 1.8 times the larger piece's extent (a quarter and a half of a disc: 1, two quarters across a
cut: 1.4; two whole discs side by side: 2 or more) when neither is a whole marker (a fragment whose
outline is a circle, see below: a whole marker has no missing piece to be joined to).

Centre. A group that is one fragment without holes and whose outline is a circle (see below) is
placed at its centroid weighted by brightness V (an anti-aliased edge pixel is dimmer in proportion
to how much of it the marker covers, so this is the centroid of the covered area, exact for a whole
marker). Any other group (several fragments, holes, or an outline with a straight or notched part)
is placed at the centre of a circle fitted to its outline: the boundary pixels (mask pixels with a
4-neighbour outside the mask), each moved along the radius by (coverage - 0.5) px to the sub-pixel
edge (coverage = V / the group's 90th-percentile V), fitted by geometric least squares with a Cauchy
loss (scale 0.3 px) from an algebraic (Kasa) start; the outline pieces that border the occluder
(a cut, a highlight, the covering body) lie inside the circle and are down-weighted as outliers.
The outline is "a circle" when no more than 5 % of its points lie farther than
``max(0.75, 0.1 r)`` px from the fitted circle.

Returned areas [px^2] are the group's pixel counts (the visible marker), so a marker seen partly is
smaller than its history and two markers seen as one are larger (see :func:`prb_swim.media.track.associate`).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["ROUNDNESS", "PIECE_GROWTH", "candidates", "fit_circle", "group_fragments"]

#: the largest extent of a group over its equivalent radius sqrt(A / pi) (a whole disc: 2)
ROUNDNESS = 2.6
#: pieces of one marker: joining them grows the larger piece's extent at most this much (two
#: quarters of a disc across a cut: sqrt(2); two whole discs side by side: 2)
PIECE_GROWTH = 1.8
_OUTLIER_SHARE = 0.05
_RIDGE = 1e-9 * np.eye(3)
SUBPIXEL_PASSES = 2


def _equivalent_radius(area: float) -> float:
    return math.sqrt(max(area, 0.0) / math.pi)


def _extent(pts: np.ndarray) -> float:
    """Largest distance across a pixel set [px] (between pixel centres, plus one pixel)."""
    import cv2

    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    d = np.sqrt(((hull[:, None, :] - hull[None, :, :]) ** 2).sum(-1))
    return float(d.max()) + 1.0


def group_fragments(points: list, areas, *, join=None) -> list:
    """Group fragments into markers (module docstring).

    Args:
        points: F arrays (P_i, 2) of each fragment's outline pixels (column, row) [px]: its pixels
            with a 4-neighbour outside it.
        areas: (F,) pixel counts.
        join: largest gap [px] between two fragments of one marker (default: module docstring).

    Returns:
        a list of groups, each a sorted list of fragment indices.
    """
    n = len(points)
    areas = [float(a) for a in areas]
    lo = [p.min(axis=0) for p in points]
    hi = [p.max(axis=0) for p in points]
    far = (join if join is not None else max(1.5, 0.5 * _equivalent_radius(sum(areas)))) + 1.0
    gap = np.full((n, n), np.inf)           # gap between the fragments' pixels [px]
    for i in range(n):
        for j in range(i + 1, n):
            box_gap = np.maximum(0.0, np.maximum(lo[i] - hi[j], lo[j] - hi[i]))
            if np.hypot(*box_gap) <= far:
                d = np.sqrt(((points[i][:, None, :] - points[j][None, :, :]) ** 2).sum(-1)).min() - 1.0
                gap[i, j] = gap[j, i] = d
    groups = [[i] for i in range(n)]
    extents = [_extent(points[i]) for i in range(n)]
    whole = [None] * n                     # whether each group is a whole marker (computed when needed)

    def is_whole(g):
        if whole[g] is None:
            whole[g] = len(groups[g]) == 1 and _whole_disc(points[groups[g][0]])
        return whole[g]

    area = list(areas)
    while True:                            # agglomerate: the nearest two groups that may join
        best = None
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                d = float(gap[np.ix_(groups[a], groups[b])].min())
                reach = join if join is not None else max(1.5, 0.5 * _equivalent_radius(area[a] + area[b]))
                if d > reach or (best is not None and d >= best[0]):
                    continue
                pts = np.concatenate([points[k] for k in groups[a] + groups[b]])
                ext = _extent(pts)
                if ext <= ROUNDNESS * _equivalent_radius(area[a] + area[b]) or \
                        (ext <= PIECE_GROWTH * max(extents[a], extents[b]) and not is_whole(a) and not is_whole(b)):
                    best = (d, a, b, ext)
        if best is None:
            break
        _, a, b, ext = best
        groups[a] = sorted(groups[a] + groups[b])
        extents[a], area[a], whole[a] = ext, area[a] + area[b], False
        del groups[b], extents[b], area[b], whole[b]
    return sorted(groups)


def _round_outline(resid: np.ndarray, r: float) -> bool:
    """At most 5 % of an outline's residuals from its fitted circle beyond max(0.75, 0.1 r) px."""
    return bool(np.mean(np.abs(resid) > max(0.75, 0.1 * r)) <= _OUTLIER_SHARE)


def _whole_disc(outline: np.ndarray) -> bool:
    """Whether one fragment's outline (P, 2) [px] is a whole circle (nothing cut off it)."""
    if len(outline) < 8:
        return False
    _, r, res = fit_circle(outline)
    return _round_outline(res, r)


def fit_circle(points, *, start=None, scale: float = 0.3, iterations: int = 20):
    """Circle through 2-D ``points`` (P, 2) [px]: (centre (2,), radius, residuals (P,)), by geometric
    least squares with a Cauchy loss of ``scale`` [px] (iteratively reweighted Gauss-Newton) from an
    algebraic (Kasa) start or ``start`` ((cx, cy, r))."""
    p = np.asarray(points, float)
    if start is None:
        A = np.column_stack([2.0 * p, np.ones(len(p))])
        b = (p ** 2).sum(axis=1)
        sol, *_ = np.linalg.lstsq(A, b, rcond=None)
        start = (sol[0], sol[1], math.sqrt(max(sol[2] + sol[0] ** 2 + sol[1] ** 2, 1e-12)))
    q = np.asarray(start, float).copy()
    for _ in range(iterations):
        d = p - q[:2]
        rho = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        res = rho - q[2]
        w = 1.0 / (1.0 + (res / scale) ** 2)
        J = np.column_stack([-d / rho[:, None], -np.ones(len(p))])
        JW = J * w[:, None]
        try:
            step = np.linalg.solve(JW.T @ J + _RIDGE, -JW.T @ res)
        except np.linalg.LinAlgError:
            break
        q += step
        if np.max(np.abs(step)) < 1e-3:      # px: far below the edge noise
            break
    d = p - q[:2]
    return q[:2].copy(), float(abs(q[2])), np.hypot(d[:, 0], d[:, 1]) - abs(q[2])


def _boundary(mask: np.ndarray) -> np.ndarray:
    """Boolean image of the mask pixels with a 4-neighbour outside the mask (image edge = outside)."""
    pad = np.pad(mask, 1, constant_values=False)
    inner = pad[1:-1, 1:-1] & pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    return mask & ~inner


def _has_holes(mask: np.ndarray) -> bool:
    """Whether background pixels are enclosed by the mask (not 4-connected to the ROI's border)."""
    import cv2

    bg = (~mask).astype(np.uint8)
    pad = np.pad(bg, 1, constant_values=1)
    n, lab = cv2.connectedComponents(pad, connectivity=4)
    return n > 2


def group_centre(mask: np.ndarray, val: np.ndarray, x0: int, y0: int, fragments: int):
    """((column, row) [px], kind) of one marker group: ``mask`` (h, w) bool and ``val`` (h, w) V of
    its bounding box at image offset (x0, y0); ``fragments`` in the group. ``kind`` is "centroid" or
    "circle" (module docstring)."""
    rows, cols = np.nonzero(mask)
    w = val[rows, cols].astype(np.float64)
    tot = w.sum()
    centroid = np.array([(w * cols).sum() / tot, (w * rows).sum() / tot]) if tot > 0 else \
        np.array([cols.mean(), rows.mean()])
    if mask.sum() < 12:                    # too few outline points for a circle
        return centroid + (x0, y0), "centroid"
    br, bc = np.nonzero(_boundary(mask))
    ref = float(np.percentile(w, 90)) or 1.0
    cover = np.clip(val[br, bc] / ref, 0.0, 1.0)
    pts = np.column_stack([bc, br]).astype(np.float64)
    centre, r, resid = fit_circle(pts)
    for _ in range(SUBPIXEL_PASSES):       # move each outline pixel to the sub-pixel edge along the radius
        u = pts - centre
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
        edge = pts + (cover - 0.5)[:, None] * u
        centre, r, resid = fit_circle(edge, start=(centre[0], centre[1], r))
    if fragments == 1 and _round_outline(resid, r) and not _has_holes(mask):
        return centroid + (x0, y0), "centroid"
    return centre + (x0, y0), "circle"


def candidates(mask: np.ndarray, val: np.ndarray, *, min_area: int = 4, max_area=None, join=None) -> np.ndarray:
    """Marker candidates in one frame: (M, 3) rows (column, row, area) [px, px, px^2], largest first.

    Args:
        mask: (H, W) uint8 or bool colour mask (non-zero = marker colour).
        val: (H, W) brightness V (0-255) of the frame.
        min_area, max_area: limits on a group's pixel count [px^2].
        join: largest gap [px] bridged between fragments of one marker (default: module docstring).
    """
    import cv2

    m8 = (np.asarray(mask) > 0).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m8, connectivity=8)
    if n <= 1:
        return np.zeros((0, 3))
    pts, edges, areas = [], [], []
    for i in range(1, n):
        x, y, w, h, a = stats[i]
        sub = labels[y:y + h, x:x + w] == i
        r, c = np.nonzero(sub)
        pts.append(np.column_stack([c + x, r + y]).astype(np.float64))
        r, c = np.nonzero(_boundary(sub))
        edges.append(np.column_stack([c + x, r + y]).astype(np.float64))
        areas.append(float(a))
    out = []
    for g in group_fragments(edges, areas, join=join):
        area = float(sum(areas[i] for i in g))
        if area < min_area or (max_area is not None and area > max_area):
            continue
        allp = np.concatenate([pts[i] for i in g]).astype(int)
        x0, y0 = allp.min(axis=0)
        x1, y1 = allp.max(axis=0)
        sub = np.zeros((y1 - y0 + 1, x1 - x0 + 1), bool)
        sub[allp[:, 1] - y0, allp[:, 0] - x0] = True
        (cx, cy), _ = group_centre(sub, val[y0:y1 + 1, x0:x1 + 1], int(x0), int(y0), len(g))
        out.append((cx, cy, area))
    out.sort(key=lambda row: -row[2])
    return np.array(out, float).reshape(-1, 3)
