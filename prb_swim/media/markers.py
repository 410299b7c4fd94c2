"""Markers in videos: coloured marker spheres on a model's rod, and measured markers to draw over it.

Coloured markers (:func:`add_marker_geoms`): spheres named ``marker_01 ...`` on the link bodies at
given arc lengths, with an emissive material (flat colour, no shading, so a thresholded blob is the
sphere's silhouette), ``contype = conaffinity = 0`` and no mass (the model's inertias are explicit),
so the physics is unchanged; the model is recompiled with the same ``nq``, and a trajectory of the
original model replays on it.

Measured markers (:func:`measured_markers`): a marker CSV (world frame,
:func:`prb_swim.systems.flagellum.drag_lift.read_markers`) or a deflection trace
(:func:`prb_swim.fitting.traces.read_trace`, registered to the simulated tip by the best rigid motion
in the bending plane, see :func:`register_trace`).

Units: SI (times in s, positions and radii in m).
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.core.tables import read_table
from prb_swim.fitting.traces import read_trace
from prb_swim.systems.flagellum.drag_lift import body_of_arc_length, read_markers
from prb_swim.engine.build import compile_spec

__all__ = ["MARKER_RGBA", "ROD_MARKER_RATIO", "marker_geom_ids", "add_marker_geoms", "MeasuredMarkers", "register_trace",
           "measured_markers"]

MARKER_RGBA = (1.0, 0.0, 0.0, 1.0)          # pure red: hue 0, full saturation
#: a marker sphere on a round rod is this many times the rod's radius (add_marker_geoms)
ROD_MARKER_RATIO = 2.0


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
        radius: sphere radius [m] (default: the larger of 2 % of the rod length and, on a round rod,
            ``ROD_MARKER_RATIO`` (2) x the rod's radius there, as drawn (the link geoms') or as
            specified, whichever is larger: seen from any side the rod, which runs through the
            sphere's centre, hides a band of the marker as wide as the rod, and leaves caps as tall as
            the rod's radius on both sides for the tracker to fit the marker's outline to).
        rgba: colour (default pure red). offset: (3,) [m] added in the link's frame (x along the rod;
            e.g. ``(0, width / 2, 0)`` puts a marker on a strip's edge).

    Returns:
        a RodModel whose ``model``/``mjspec`` carry geoms ``marker_01 ...`` (base to tip), with the same
        ``nq`` and dynamics (no contacts, no mass: inertias are explicit).
    """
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
        elif _circle_at(rm, si):
            r = max(0.02 * L, ROD_MARKER_RATIO * max(_local_radius(rm, si), _drawn_radius(rm, int(b))))
        else:
            r = 0.02 * L
        body = ms.body(rm.body_names[int(b)])
        body.add_geom(name=f"marker_{i:02d}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0.0, 0.0],
                      pos=[float(x) + off[0], off[1], off[2]], material=mat, contype=0, conaffinity=0,
                      density=0.0, group=2)
    model = compile_spec(ms)
    if model.nq != rm.model.nq:  # pragma: no cover - geoms cannot add joints
        raise RuntimeError("adding marker geoms changed nq")
    _copy_runtime_fields(rm.model, model)
    return dataclasses.replace(rm, model=model, mjspec=ms)


def _drawn_radius(rm, b: int) -> float:
    """The largest radius [m] of the round geoms drawn on link body ``b`` and on the body before it
    (a marker sphere reaches into the neighbouring link): a tapered rod's links are drawn with
    one diameter each, thicker than the section at most of their arc lengths."""
    m = rm.model
    ids = {m.body(rm.body_names[b]).id}
    if b > 0:
        ids.add(m.body(rm.body_names[b - 1]).id)
    round_types = (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_SPHERE)
    sizes = [float(m.geom_size[g, 0]) for g in range(m.ngeom)
             if m.geom_bodyid[g] in ids and m.geom_type[g] in round_types]
    return max(sizes, default=0.0)


def _circle_at(rm, s: float) -> bool:
    geo = rm.geometry
    k = int(np.clip(np.searchsorted(geo.segment_start, s, side="right") - 1, 0, len(rm.spec.segments) - 1))
    return rm.spec.segments[k].section.shape == "circle"


def _copy_runtime_fields(src: mujoco.MjModel, dst: mujoco.MjModel) -> None:
    """Fields build.py sets on the compiled model after compiling (length-constraint data)."""
    if src.neq == dst.neq:
        dst.eq_data[:] = src.eq_data
    if src.ntendon == dst.ntendon:
        dst.tendon_invweight0[:] = src.tendon_invweight0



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
    deflection trace (registered to the simulated tip, :func:`register_trace`; needs ``sim_t`` (S,) [s],
    ``sim_tip`` (S, 3) [m]). The kind is told by the header: ``m1_x`` and ``m1_z`` make a marker file."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"{path}: no such trace or marker file")
    names = {n.lower() for n in read_table(path, min_rows=0, what="trace or marker file").names}
    if "m1_x" in names and "m1_z" in names:
        md = read_markers(path)
        return MeasuredMarkers(t=md.t, pos=md.pos, source=path)
    tr = read_trace(path, min_rows=3)
    if sim_t is None or sim_tip is None:
        raise InputError(f"{path}: a deflection trace is drawn registered to the simulated tip; no simulated tip given")
    world, err = register_trace(tr.t, tr.pos[:, :2], sim_t, sim_tip)
    return MeasuredMarkers(t=tr.t, pos=world[:, None, :], source=path,
                           notes=[f"trace registered to the simulated tip in the bending plane: "
                                  f"rms {err * 1e3:.3g} mm"])

