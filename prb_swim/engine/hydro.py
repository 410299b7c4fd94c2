"""Hydrodynamic force laws and the passive-force callback that applies them.

Every law is evaluated at *fluid elements*: Gauss points along each link (``quadrature_points`` per
link piece) with the quadrature weight (a length, m) folded into the coefficients, plus one element
at the centre of a rigid head. At an element with velocity ``v`` and angular velocity ``w`` (both in
the link frame, x along the rod) the force and torque on the body are

    f = -|v| D v - C v          t = -|w| Dr w - |v| Dv w - Cr w              (link frame)

- quadratic drag and lift (fluid model "drag"; 001 eqs. 22-23, 000 eq. 5), per unit length:
  ``D = rho [[ct P/4, 0, 0], [0, cd h_z', -cl h], [0, cl h, cd h_y']]`` where the normal entries are
  half the width the section presents to that flow (a circle: its radius R, so ``rho cd R`` is
  ``0.5 rho cd (2R)``), ``P`` is the perimeter (``ct P/4 = 0.5 pi ct R`` for a circle, 000 eq. 5) and
  ``h`` the larger presented half-width (``R`` for a circle). The lift couples the two normals: the y
  row is ``cd v_y - cl v_z``, the z row ``cl v_y + cd v_z`` (001 eq. 23).
- linear viscous drag (fluid model "stokes"), per unit length, ``C = diag(c_t, c_n, c_n)``. Preset
  "rft" (resistive-force theory, slender body of length L and radius a): ``c_n = 4 pi mu / (ln(2L/a) +
  0.5)``, ``c_t = 2 pi mu / (ln(2L/a) - 0.5)``; "custom": the spec's ``cn`` and ``ct_linear``; "sphere"
  (seed 002 eq. 3): each link is a sphere of the local radius, ``6 pi mu R`` per link, isotropic (which,
  for any periodic stroke, gives zero mean thrust: the drag on the whole tail is -C times the velocity of
  its centre of drag, whose mean vanishes); "element" (002's dampers, placed perpendicular to each
  element): ``6 pi mu R`` per element length along the normals only, ``c_t = 0`` (a strip's R is half its
  width).
- a tip sphere (``[tip]``) of radius r: ``6 pi mu r`` and ``8 pi mu r^3`` under "stokes", quadratic
  ``0.5 rho cd pi r^2 |v| v`` under "drag".
- heads: quadratic ``D = 0.5 rho diag(cd_x A_x, cd_y A_y, cd_z A_z)`` on the frontal areas and
  rotational ``0.5 rho cr diag(A_su R^3, A_la R^3, A_la R^3)`` (001 eq. 24, the canister block,
  :func:`canister_block`), as ``Dr`` (scaled by |w|, ``rotational_drag = "angular"``) or as ``Dv``
  (scaled by |v|, ``"linear"``: 001 eq. 22 and the authors' SoRoSim code, ``F = -D |v| eta`` on the
  whole twist); a head's ``shaft`` and ``disk`` (001 Fig. 3c) are further elements at the canister
  face, in the same block form; under "stokes" a sphere of the volume-equivalent radius r:
  ``6 pi mu r`` and ``8 pi mu r^3``.

Added mass and buoyancy are not forces here: they are folded into the inertia and gravity
compensation at build time (see :mod:`prb_swim.engine.build`). The exceptions: the righting couple of
a head whose centre of mass is off its centre of buoyancy, and, with ``added_mass_axial = false``,
the axial added-mass correction (:class:`AxialAddedMass`: MuJoCo's translational mass is a scalar,
so a rod link's folded-in added mass also acts along its axis, where 001 eq. 20 has none; the
correction force ``+m_a (x . a) x`` with the link's previous-step acceleration takes it out there).

The kernel is compiled with numba; :func:`kernel_py` is its pure-Python source and twin, used as
the fallback without numba and as the cross-check (the compiled kernel reproduces it bit for bit).
Both add the generalised force to ``qfrc`` and write the per-body wrench.

Per-step cost: the passive callback's fixed overhead (entering Python, then numba's dispatcher
type-checking and unboxing the kernel's 22 array arguments, ~2 us) exceeded the kernel itself
(~1.5 us for a 20-link chain). The hot path therefore calls :func:`kernel_packed`, which takes a
single int64 array holding the array sizes and the data addresses of the 22 arrays bound for one
``MjData``, rebuilds the arrays in compiled code and calls the same compiled kernel (one argument to
unbox, ~0.45 us). The first call on a newly bound ``MjData`` still goes through the dispatcher; the
packed argument is built on the second. See ``scripts/bench.py``.
"""
from __future__ import annotations

import contextlib
import copy
import math
import operator
from dataclasses import dataclass

import mujoco
import numpy as np

from prb_swim.engine.build import RodModel
from prb_swim.engine.geometry import gauss

try:  # numba is a declared dependency; the NumPy twin keeps the package importable without it.
    import numba
except ImportError:  # pragma: no cover
    numba = None


@dataclass
class FluidElements:
    """Fluid elements of a model. ne elements; shapes in brackets.

    body (ne,) body ids; pos (ne, 3) element position in the body frame [m];
    quad (ne, 3, 3) quadratic drag matrix [kg/m] (force = -|v| quad @ v [N], v in the body frame);
    lin (ne, 3) linear coefficients [N s/m]; rquad (ne, 6) rotational quadratic: columns 0-2 scaled
    by |w| [N m s^2], columns 3-5 by |v| [N s^2] (torque = -(|w| rquad[:3] + |v| rquad[3:]) * w);
    rlin (ne, 3) rotational linear [N m s]; couple_body (nc,), couple_arm (nc, 3), couple_mass (nc,):
    point loads of weight-like forces ``-couple_mass * gravity`` [kg * m/s^2] applied at
    ``couple_arm``, a point in the body frame [m]. With MuJoCo's gravcomp holding the buoyancy at the
    com, they are pairs (+rho V at the centre of buoyancy, -rho V at the com): the righting couple of
    a head whose com is off its centre of buoyancy. When the kernel takes over gravcomp
    (``elements(rm, take_gravcomp=True)``), they also carry each body's whole compensation.
    """

    body: np.ndarray
    pos: np.ndarray
    quad: np.ndarray
    lin: np.ndarray
    rquad: np.ndarray
    rlin: np.ndarray
    couple_body: np.ndarray
    couple_arm: np.ndarray
    couple_mass: np.ndarray

    @property
    def n(self) -> int:
        return len(self.body)


def _rft(mu: float, length: float, a: float) -> tuple[float, float]:
    """Resistive-force coefficients (c_t, c_n) [N s/m^2] of a slender rod (length L, radius a)."""
    lg = math.log(2.0 * length / a)
    if lg <= 0.5:
        lg = 0.5 + 1e-3  # stubby bodies: RFT is outside its range; keep the coefficients finite
    return 2 * math.pi * mu / (lg - 0.5), 4 * math.pi * mu / (lg + 0.5)


def section_drag_matrix(shape: str, width: float, thickness: float, radius: float, rho: float,
                        cd: float, cl: float, ct: float) -> np.ndarray:
    """Per-unit-length quadratic drag matrix D (3, 3) [kg/m^2] of one section (see module doc)."""
    if shape == "circle":
        hy = hz = h = radius
        half_perimeter = math.pi * radius
    else:
        hy, hz = thickness / 2, width / 2       # presented to flow along y (edge-on) and z (broadside)
        h = max(hy, hz)
        half_perimeter = width + thickness
    return rho * np.array([[0.5 * ct * half_perimeter, 0.0, 0.0],
                           [0.0, cd * hy, -cl * h],
                           [0.0, cl * h, cd * hz]])


def canister_block(rho: float, cd, cr: float, radius: float, length: float, areas=None):
    """The rigid body's drag block of 001 eq. 24 as the authors' code writes it for the canister:
    ``0.5 rho diag(cr A_su R^3, cr A_la R^3, cr A_la R^3, cd_x A_fr, cd_y A_la, cd_z A_la)`` with
    ``A_fr = pi R^2``, ``A_la = 2 R L``, ``A_su = 2 pi R^2 + 2 pi R L`` (a cylinder of radius R and
    length L along x; ``areas`` (A_x, A_y, A_z) [m^2] replaces the translational areas).

    Returns (translational (3,) [kg/m], rotational (3,) [kg m^2]): force = -|v| trans * v; torque
    = -s rot * w with s = |v| (001 eq. 22, ``F = -D |v| eta``) or |w| (see the module doc).
    """
    a_fr, a_la = math.pi * radius ** 2, 2 * radius * length
    a_su = 2 * math.pi * radius ** 2 + 2 * math.pi * radius * length
    ax, ay, az = (a_fr, a_la, a_la) if areas is None else areas
    trans = 0.5 * rho * np.array([cd[0] * ax, cd[1] * ay, cd[2] * az], float)
    rot = 0.5 * rho * cr * np.array([a_su, a_la, a_la]) * radius ** 3
    return trans, rot


def appendage_blocks(rho: float, head) -> list:
    """Drag blocks [(translational (3,), rotational (3,))] of a head's motor shaft and disk (001
    Fig. 3c). The shaft (length L_s, diameter 2 R_s, cd, ct) as the authors' shaft links:
    ``0.5 rho diag(0, 0, 0, ct 2 pi R_s L_s, cd R_s L_s, cd R_s L_s)``; the disk (diameter 2 R_d,
    thickness t, cd) as a short cylinder in :func:`canister_block`'s form with cd on every entry.
    Empty when the head has neither."""
    out = []
    if head.shaft is not None:
        ls, ds, cd, ct = head.shaft
        rs = ds / 2
        out.append((0.5 * rho * np.array([ct * 2 * math.pi * rs * ls, cd * rs * ls, cd * rs * ls]), np.zeros(3)))
    if head.disk is not None:
        dd, t, cd = head.disk
        out.append(canister_block(rho, (cd, cd, cd), cd, dd / 2, t))
    return out


def elements(rm: RodModel, take_gravcomp: bool = False) -> FluidElements:
    """Build the fluid elements of ``rm`` for its spec's fluid model ("drag" or "stokes").

    With ``take_gravcomp`` the elements also carry MuJoCo's gravity compensation of every body (its
    buoyancy and added-mass weight) as point loads at the com, so that a runtime copy of the model
    with ``body_gravcomp = 0`` behaves identically and skips MuJoCo's slower per-body gravcomp
    (see :func:`runtime`).
    """
    spec, geo, m = rm.spec, rm.geometry, rm.model
    fl = spec.fluid
    rho, mu = fl.density, fl.viscosity
    body, pos, quad, lin, rquad, rlin = [], [], [], [], [], []
    nominal = {k: s.length / s.links for k, s in enumerate(spec.segments)}
    for idx, bname in enumerate(rm.body_names):
        bid = rm.body_id(bname)
        x0 = geo.s_body_start[idx]
        for p in geo.body_pieces[idx]:
            seg = spec.segments[p.segment]
            sec = seg.section
            if fl.model == "stokes" and fl.preset == "sphere":
                mid = 0.5 * (p.a + p.b)
                u = (mid - geo.segment_start[p.segment]) / seg.length
                r = float(sec.diameter(u)) / 2 if sec.shape == "circle" else sec.width / 2
                c = 6 * math.pi * mu * r * (p.b - p.a) / nominal[p.segment]
                body.append(bid), pos.append([mid - x0, 0, 0]), quad.append(np.zeros((3, 3)))
                lin.append([c, c, c]), rquad.append(np.zeros(6)), rlin.append(np.zeros(3))
                continue
            xs, ws = gauss(p.a, p.b, fl.quadrature_points)
            for x, w in zip(xs, ws):
                u = (x - geo.segment_start[p.segment]) / seg.length
                r = float(sec.diameter(u)) / 2 if sec.shape == "circle" else 0.0
                body.append(bid)
                pos.append([x - x0, 0.0, 0.0])
                rquad.append(np.zeros(6))
                rlin.append(np.zeros(3))
                if fl.model == "drag":
                    quad.append(w * section_drag_matrix(sec.shape, sec.width, sec.thickness, r, rho,
                                                        fl.cd, fl.cl, fl.ct))
                    lin.append(np.zeros(3))
                else:
                    if fl.preset == "custom":
                        ct_l, cn_l = fl.ct_linear, fl.cn_linear
                    elif fl.preset == "element":
                        # 002's dampers: 6 pi mu R per element, perpendicular to it only
                        rr = r if sec.shape == "circle" else sec.width / 2
                        ct_l, cn_l = 0.0, 6 * math.pi * mu * rr / nominal[p.segment]
                    else:
                        a = r if sec.shape == "circle" else sec.width / 4  # a strip's equivalent radius
                        ct_l, cn_l = _rft(mu, spec.length, a)
                    quad.append(np.zeros((3, 3)))
                    lin.append([w * ct_l, w * cn_l, w * cn_l])
    tip = spec.tip
    if tip is not None and fl.model in ("drag", "stokes"):
        # a sphere at the tip of the last link: Stokes 6 pi mu r v and 8 pi mu r^3 w, or quadratic drag
        # 0.5 rho cd pi r^2 |v| v with the fluid's cd
        last = len(rm.body_names) - 1
        body.append(rm.body_id(rm.body_names[last]))
        pos.append([geo.length - geo.s_body_start[last], 0.0, 0.0])
        r = tip.radius
        if fl.model == "stokes":
            quad.append(np.zeros((3, 3)))
            lin.append([6 * math.pi * mu * r] * 3)
            rquad.append(np.zeros(6))
            rlin.append([8 * math.pi * mu * r ** 3] * 3)
        else:
            quad.append(0.5 * rho * fl.cd * math.pi * r * r * np.eye(3))
            lin.append(np.zeros(3))
            rquad.append(np.zeros(6))
            rlin.append(np.zeros(3))
    head = spec.head
    if head is not None:
        bid = rm.body_id("head")
        a, b, c = head.semi_axes
        body.append(bid)
        pos.append([0.0, 0.0, 0.0])
        if fl.model == "drag":
            linear = head.rotational_drag == "linear"
            q, rq = canister_block(rho, head.cd, head.cr, 0.5 * (b + c), 2 * a, head.frontal_areas)
            quad.append(np.diag(q))
            lin.append(np.zeros(3))
            rquad.append(np.concatenate([np.zeros(3), rq]) if linear else np.concatenate([rq, np.zeros(3)]))
            rlin.append(np.zeros(3))
            for q, rq in appendage_blocks(rho, head):
                # at the canister face (the motor side, +x): shaft and disk spin with the motor about
                # this axis, so their point velocity is the canister's there
                body.append(bid), pos.append([a, 0.0, 0.0]), quad.append(np.diag(q)), lin.append(np.zeros(3))
                rquad.append(np.concatenate([np.zeros(3), rq]) if linear else np.concatenate([rq, np.zeros(3)]))
                rlin.append(np.zeros(3))
        else:
            req = (3 * head.volume / (4 * math.pi)) ** (1 / 3)  # volume-equivalent sphere (any shape)
            quad.append(np.zeros((3, 3)))
            lin.append([6 * math.pi * mu * req] * 3)
            rquad.append(np.zeros(6))
            rlin.append([8 * math.pi * mu * req ** 3] * 3)
    cb, ca, cm = [], [], []
    m = rm.model
    for name, mass, arm in rm.buoyancy:
        if mass > 0 and np.any(arm != 0):
            bid = rm.body_id(name)
            com = np.array(m.body_ipos[bid], float)
            # buoyancy acts at the centre of buoyancy, not at the com where gravcomp puts it
            cb += [bid, bid]
            ca += [com + arm, com]
            cm += [mass, -mass]
    if take_gravcomp:
        for bid in np.flatnonzero(m.body_gravcomp > 0):
            cb.append(int(bid))
            ca.append(np.array(m.body_ipos[bid], float))
            cm.append(float(m.body_gravcomp[bid] * m.body_mass[bid]))
    return FluidElements(body=np.array(body, np.int64), pos=np.array(pos, float).reshape(-1, 3),
                         quad=np.array(quad, float).reshape(-1, 3, 3), lin=np.array(lin, float).reshape(-1, 3),
                         rquad=np.array(rquad, float).reshape(-1, 6), rlin=np.array(rlin, float).reshape(-1, 3),
                         couple_body=np.array(cb, np.int64), couple_arm=np.array(ca, float).reshape(-1, 3),
                         couple_mass=np.array(cm, float))


# --------------------------------------------------------------------------------------------------
# Kernels. Inputs are MjData/MjModel arrays; outputs: qfrc (nv,) is *added to*, wrench (nbody, 6) is
# overwritten with each body's own fluid wrench [torque about the tree's com (world), force (world)].

def _lever_py(xpos, R, c, b, px, py, pz):
    """World vector from the tree's com ``c`` (3,) to the body-frame point (px, py, pz) of body b."""
    return (xpos[b, 0] + R[0] * px + R[1] * py + R[2] * pz - c[0],
            xpos[b, 1] + R[3] * px + R[4] * py + R[5] * pz - c[1],
            xpos[b, 2] + R[6] * px + R[7] * py + R[8] * pz - c[2])


def _point_velocity_py(cvel, b, dx, dy, dz):
    """Body b's angular velocity and the linear velocity of the point at lever (dx, dy, dz) from the
    tree's com, from MuJoCo's com-based ``cvel`` (nbody, 6): (wx, wy, wz, vx, vy, vz)."""
    wx, wy, wz = cvel[b, 0], cvel[b, 1], cvel[b, 2]
    return (wx, wy, wz, cvel[b, 3] + wy * dz - wz * dy, cvel[b, 4] + wz * dx - wx * dz,
            cvel[b, 5] + wx * dy - wy * dx)


def _project_py(wrench, work, qfrc, cdof, parentid, dofadr, dofnum, nb):
    """Add to ``qfrc`` (nv,) the generalised forces of the per-body wrenches ``wrench`` (nbody, 6),
    accumulated from the leaves to the root through ``work`` (nbody, 6), scratch."""
    for b in range(nb):
        for k in range(6):
            work[b, k] = wrench[b, k]
    for b in range(nb - 1, 0, -1):
        for j in range(dofadr[b], dofadr[b] + dofnum[b]):
            s = 0.0
            for k in range(6):
                s += work[b, k] * cdof[j, k]
            qfrc[j] += s
        pb = parentid[b]
        if pb > 0:
            for k in range(6):
                work[pb, k] += work[b, k]


def _add_wrench_py(wrench, b, dx, dy, dz, fx, fy, fz, tx, ty, tz):
    """Add force f at lever d plus couple t to body b's wrench [torque, force]."""
    wrench[b, 0] += dy * fz - dz * fy + tx
    wrench[b, 1] += dz * fx - dx * fz + ty
    wrench[b, 2] += dx * fy - dy * fx + tz
    wrench[b, 3] += fx
    wrench[b, 4] += fy
    wrench[b, 5] += fz


if numba is not None:
    _lever = numba.njit(inline="always", cache=True)(_lever_py)
    _add_wrench = numba.njit(inline="always", cache=True)(_add_wrench_py)
    _project = numba.njit(inline="always", cache=True)(_project_py)
    _point_velocity = numba.njit(inline="always", cache=True)(_point_velocity_py)
else:  # pragma: no cover
    _lever, _add_wrench, _project = _lever_py, _add_wrench_py, _project_py
    _point_velocity = _point_velocity_py


def kernel_py(xpos, xmat, cvel, subtree_com, cdof, rootid, parentid, dofadr, dofnum, gravity,
               e_body, e_pos, e_quad, e_lin, e_rquad, e_rlin, c_body, c_arm, c_mass, qfrc, wrench, work):
    nb = xpos.shape[0]
    for b in range(nb):
        for k in range(6):
            wrench[b, k] = 0.0
    for e in range(e_body.shape[0]):
        b = e_body[e]
        r = rootid[b]
        R = xmat[b]
        dx, dy, dz = _lever(xpos, R, subtree_com[r], b, e_pos[e, 0], e_pos[e, 1], e_pos[e, 2])
        wx, wy, wz, vx, vy, vz = _point_velocity(cvel, b, dx, dy, dz)
        # to the body frame: v_l = R^T v
        lv0 = R[0] * vx + R[3] * vy + R[6] * vz
        lv1 = R[1] * vx + R[4] * vy + R[7] * vz
        lv2 = R[2] * vx + R[5] * vy + R[8] * vz
        lw0 = R[0] * wx + R[3] * wy + R[6] * wz
        lw1 = R[1] * wx + R[4] * wy + R[7] * wz
        lw2 = R[2] * wx + R[5] * wy + R[8] * wz
        sp = math.sqrt(lv0 * lv0 + lv1 * lv1 + lv2 * lv2)
        sw = math.sqrt(lw0 * lw0 + lw1 * lw1 + lw2 * lw2)
        Q = e_quad[e]
        f0 = -sp * (Q[0, 0] * lv0 + Q[0, 1] * lv1 + Q[0, 2] * lv2) - e_lin[e, 0] * lv0
        f1 = -sp * (Q[1, 0] * lv0 + Q[1, 1] * lv1 + Q[1, 2] * lv2) - e_lin[e, 1] * lv1
        f2 = -sp * (Q[2, 0] * lv0 + Q[2, 1] * lv1 + Q[2, 2] * lv2) - e_lin[e, 2] * lv2
        t0 = -(sw * e_rquad[e, 0] + sp * e_rquad[e, 3]) * lw0 - e_rlin[e, 0] * lw0
        t1 = -(sw * e_rquad[e, 1] + sp * e_rquad[e, 4]) * lw1 - e_rlin[e, 1] * lw1
        t2 = -(sw * e_rquad[e, 2] + sp * e_rquad[e, 5]) * lw2 - e_rlin[e, 2] * lw2
        fx = R[0] * f0 + R[1] * f1 + R[2] * f2
        fy = R[3] * f0 + R[4] * f1 + R[5] * f2
        fz = R[6] * f0 + R[7] * f1 + R[8] * f2
        tx = R[0] * t0 + R[1] * t1 + R[2] * t2
        ty = R[3] * t0 + R[4] * t1 + R[5] * t2
        tz = R[6] * t0 + R[7] * t1 + R[8] * t2
        _add_wrench(wrench, b, dx, dy, dz, fx, fy, fz, tx, ty, tz)
    for c in range(c_body.shape[0]):
        b = c_body[c]
        r = rootid[b]
        R = xmat[b]
        dx, dy, dz = _lever(xpos, R, subtree_com[r], b, c_arm[c, 0], c_arm[c, 1], c_arm[c, 2])
        _add_wrench(wrench, b, dx, dy, dz, -c_mass[c] * gravity[0], -c_mass[c] * gravity[1],
                    -c_mass[c] * gravity[2], 0.0, 0.0, 0.0)
    _project(wrench, work, qfrc, cdof, parentid, dofadr, dofnum, nb)


# The packed argument of kernel_packed (int64): p[0:4] = nbody, nv, elements, couples; p[4:11] = data
# addresses of the per-MjData arguments (xpos, xmat, cvel, subtree_com, cdof, gravity, qfrc); p[11:26]
# = those of the model-constant ones (rootid, parentid, dofadr, dofnum, e_body, e_pos, e_quad, e_lin,
# e_rquad, e_rlin, c_body, c_arm, c_mass, wrench, work). Indices below are positions in kernel_py's
# argument list; every array is C-contiguous with the dtype _PACK_DTYPES gives it.
_PACK_SIZES = 4
_PACK_DYNAMIC = (0, 1, 2, 3, 4, 9, 19)
_PACK_STATIC = (5, 6, 7, 8, 10, 11, 12, 13, 14, 15, 16, 17, 18, 20, 21)
_PACK_DTYPES = (np.float64,) * 5 + (np.int64,) * 4 + (np.float64,) + (np.int64,) + (np.float64,) * 5 + \
    (np.int64,) + (np.float64,) * 5


def _packable(a, dtype, shape) -> bool:
    return isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.c_contiguous and a.shape == shape


if numba is not None:
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    kernel = numba.njit(cache=True, fastmath=False)(kernel_py)

    @intrinsic
    def _address_as_pointer(typingctx, addr):
        """int64 data address -> void* (for numba.carray)."""
        if not isinstance(addr, types.Integer):
            return None

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], cgutils.voidptr_t)

        return types.voidptr(addr), codegen

    address_as_pointer = _address_as_pointer

    @numba.njit(cache=True)
    def _packed_arguments(nb, nv, ne, nc, static_addresses, xpos, xmat, cvel, subtree_com, cdof,
                          gravity, qfrc):
        """The packed argument (layout above) from the per-MjData arrays and the constant addresses
        (compiled: ndarray.ctypes.data costs ~3 us an array in Python)."""
        p = np.empty(_PACK_SIZES + 22, np.int64)
        p[0], p[1], p[2], p[3] = nb, nv, ne, nc
        p[4], p[5], p[6], p[7] = xpos.ctypes.data, xmat.ctypes.data, cvel.ctypes.data, subtree_com.ctypes.data
        p[8], p[9], p[10] = cdof.ctypes.data, gravity.ctypes.data, qfrc.ctypes.data
        p[11:] = static_addresses
        return p

    @numba.njit(cache=True, fastmath=False)
    def kernel_packed(p):
        """Call :func:`kernel` on the arrays described by ``p`` (layout above)."""
        nb, nv, ne, nc = p[0], p[1], p[2], p[3]
        f8, i8 = np.float64, np.int64
        kernel(numba.carray(_address_as_pointer(p[4]), (nb, 3), f8),       # xpos
                numba.carray(_address_as_pointer(p[5]), (nb, 9), f8),       # xmat
                numba.carray(_address_as_pointer(p[6]), (nb, 6), f8),       # cvel
                numba.carray(_address_as_pointer(p[7]), (nb, 3), f8),       # subtree_com
                numba.carray(_address_as_pointer(p[8]), (nv, 6), f8),       # cdof
                numba.carray(_address_as_pointer(p[11]), (nb,), i8),        # rootid
                numba.carray(_address_as_pointer(p[12]), (nb,), i8),        # parentid
                numba.carray(_address_as_pointer(p[13]), (nb,), i8),        # dofadr
                numba.carray(_address_as_pointer(p[14]), (nb,), i8),        # dofnum
                numba.carray(_address_as_pointer(p[9]), (3,), f8),          # gravity
                numba.carray(_address_as_pointer(p[15]), (ne,), i8),        # e_body
                numba.carray(_address_as_pointer(p[16]), (ne, 3), f8),      # e_pos
                numba.carray(_address_as_pointer(p[17]), (ne, 3, 3), f8),   # e_quad
                numba.carray(_address_as_pointer(p[18]), (ne, 3), f8),      # e_lin
                numba.carray(_address_as_pointer(p[19]), (ne, 6), f8),      # e_rquad
                numba.carray(_address_as_pointer(p[20]), (ne, 3), f8),      # e_rlin
                numba.carray(_address_as_pointer(p[21]), (nc,), i8),        # c_body
                numba.carray(_address_as_pointer(p[22]), (nc, 3), f8),      # c_arm
                numba.carray(_address_as_pointer(p[23]), (nc,), f8),        # c_mass
                numba.carray(_address_as_pointer(p[10]), (nv,), f8),        # qfrc
                numba.carray(_address_as_pointer(p[24]), (nb, 6), f8),      # wrench
                numba.carray(_address_as_pointer(p[25]), (nb, 6), f8))      # work
else:  # pragma: no cover
    kernel = kernel_py
    kernel_packed = None
    address_as_pointer = None

_default_kernel = kernel   # apply()'s ``kernel`` argument shadows the module-level name


# --------------------------------------------------------------------------------------------------
# Axial added-mass correction

def axial_kernel_py(xpos, xmat, cvel, subtree_com, cdof, cdof_dot, qvel, qacc, rootid, parentid, dofadr,
                    dofnum, a_body, a_pos, a_mass, qfrc, acc, wrench, work):
    """Add ``J^T f`` to ``qfrc`` (nv,) for the forces ``f = m_a d/dt[(x . v_p) x] = m_a ((x . a_p +
    xd . v_p) x + (x . v_p) xd)`` [N] at the points ``a_pos`` (na, 3) [m, body frame] of the bodies
    ``a_body`` (na,): the rate of the axial fluid momentum that an isotropic added mass ``m_a``
    wrongly carries, with ``x`` the body's x axis (world), ``xd = w x x`` its rate, ``v_p`` the
    point's velocity and ``a_p`` its acceleration for the joint accelerations ``qacc`` (nv,) [the
    previous step's]. (The bare ``m_a (x . a_p) x`` would not do: on a rigid cone turning steadily,
    x . a_p is a constant centripetal share and its mean along the motor axis a spurious thrust,
    where the exact term is zero since x . v_p = 0.) The spatial body accelerations ``acc``
    (nbody, 6) [com-based, as ``cvel``] come from
    MuJoCo's recursion (``cacc = cacc_parent + cdof qacc + cdof_dot qvel``, gravity left out), then
    at the point ``a_lin + alpha x d + w x v_p`` (mj_objectAcceleration's transport). ``a_mass``
    (na,) [kg] is the added mass to take out along x. ``wrench``/``work`` (nbody, 6) are scratch."""
    nb = xpos.shape[0]
    for k in range(6):
        acc[0, k] = 0.0
    for b in range(1, nb):
        pb = parentid[b]
        for k in range(6):
            acc[b, k] = acc[pb, k]
        for j in range(dofadr[b], dofadr[b] + dofnum[b]):
            for k in range(6):
                acc[b, k] += cdof[j, k] * qacc[j] + cdof_dot[j, k] * qvel[j]
    for b in range(nb):
        for k in range(6):
            wrench[b, k] = 0.0
    for e in range(a_body.shape[0]):
        b = a_body[e]
        R = xmat[b]
        dx, dy, dz = _lever(xpos, R, subtree_com[rootid[b]], b, a_pos[e, 0], a_pos[e, 1], a_pos[e, 2])
        wx, wy, wz, vx, vy, vz = _point_velocity(cvel, b, dx, dy, dz)
        ax_, ay_, az_ = acc[b, 0], acc[b, 1], acc[b, 2]
        px = acc[b, 3] + ay_ * dz - az_ * dy + wy * vz - wz * vy
        py = acc[b, 4] + az_ * dx - ax_ * dz + wz * vx - wx * vz
        pz = acc[b, 5] + ax_ * dy - ay_ * dx + wx * vy - wy * vx
        # x = the body's axis (world), xd = w x x its rate; f = m_a d/dt[(x . v) x]
        x0, x1, x2 = R[0], R[3], R[6]
        xd0, xd1, xd2 = wy * x2 - wz * x1, wz * x0 - wx * x2, wx * x1 - wy * x0
        s1 = a_mass[e] * (x0 * px + x1 * py + x2 * pz + xd0 * vx + xd1 * vy + xd2 * vz)
        s2 = a_mass[e] * (x0 * vx + x1 * vy + x2 * vz)
        _add_wrench(wrench, b, dx, dy, dz, s1 * x0 + s2 * xd0, s1 * x1 + s2 * xd1, s1 * x2 + s2 * xd2,
                    0.0, 0.0, 0.0)
    _project(wrench, work, qfrc, cdof, parentid, dofadr, dofnum, nb)


axial_kernel = numba.njit(cache=True, fastmath=False)(axial_kernel_py) if numba is not None else axial_kernel_py


class AxialAddedMass:
    """The axial added-mass correction of a rod whose added mass is folded into its links' (scalar,
    isotropic) MuJoCo mass: each link gets ``+m_a d/dt[(x . v) x]`` at its com (the isotropic
    added-mass force is ``-m_a a``, exact for isotropic added mass; this takes out its axial part),
    ``m_a`` its folded-in added mass, ``x`` its axis, ``v`` and ``a`` its com's velocity and
    acceleration, the acceleration from the previous step (``qacc_warmstart``, which MuJoCo sets to
    the step's ``qacc``; 0 before the first step). The fluid momentum is then ``m_a`` times the
    lateral velocity only, as in 001 eq. 20 (``diag[0, 0, 0, 0, B_y, B_z]``).

    Why explicit and lagged: MuJoCo's mass cannot be anisotropic. The lag is stable: with C the
    correction's joint-space matrix (C <= the added mass's share of M <= M) the error of the
    acceleration decays by the eigenvalues of M^-1 C, which lie in [0, m_a / (m_s + m_a)] < 1
    (0.36 for silicone, 0.5 for water-dense links), and the step's acceleration changes little
    from one 1e-4 s step to the next. Tested against the same force from the exact acceleration
    (``tests/test_flagellum.py``).
    """

    def __init__(self, model: mujoco.MjModel, body: np.ndarray, pos: np.ndarray, mass: np.ndarray):
        self.model = model
        self.body = np.ascontiguousarray(body, np.int64)
        self.pos = np.ascontiguousarray(pos, float).reshape(-1, 3)
        self.mass = np.ascontiguousarray(mass, float)
        self._rootid = np.ascontiguousarray(model.body_rootid, np.int64)
        self._parentid = np.ascontiguousarray(model.body_parentid, np.int64)
        self._dofadr = np.ascontiguousarray(np.maximum(model.body_dofadr, 0), np.int64)
        self._dofnum = np.ascontiguousarray(model.body_dofnum, np.int64)
        self._acc = np.zeros((model.nbody, 6))
        self._wrench = np.zeros((model.nbody, 6))
        self._work = np.zeros((model.nbody, 6))

    def apply(self, d: mujoco.MjData, qfrc: np.ndarray | None = None, qacc: np.ndarray | None = None,
              kernel=None) -> None:
        """Add the correction to ``qfrc`` (default ``d.qfrc_passive``) for ``qacc`` (default the
        previous step's, ``d.qacc_warmstart``)."""
        (kernel or axial_kernel)(d.xpos, d.xmat, d.cvel, d.subtree_com, d.cdof, d.cdof_dot, d.qvel,
                                 d.qacc_warmstart if qacc is None else qacc, self._rootid, self._parentid,
                                 self._dofadr, self._dofnum, self.body, self.pos, self.mass,
                                 d.qfrc_passive if qfrc is None else qfrc, self._acc, self._wrench, self._work)


def axial_added_mass(rm: RodModel, model: mujoco.MjModel | None = None) -> AxialAddedMass | None:
    """The :class:`AxialAddedMass` correction of ``rm`` (None unless its fluid folds added mass in
    and sets ``added_mass_axial = false``). ``model``: the MjModel stepped (default ``rm.model``)."""
    fl = rm.spec.fluid
    if fl.added_mass_axial or not fl.added_mass or not fl.has_callback:
        return None
    body, pos, mass = [], [], []
    for name, bi in zip(rm.body_names, rm.inertias):
        if bi.added_mass > 0:
            body.append(rm.body_id(name)), pos.append(np.asarray(bi.com, float)), mass.append(bi.added_mass)
    if not body:
        return None
    return AxialAddedMass(rm.model if model is None else model, np.array(body), np.array(pos), np.array(mass))


class FluidForces:
    """The compiled force path for one model: call :meth:`apply` with an ``MjData``.

    ``apply(d, qfrc)`` adds the fluid generalised force to ``qfrc`` (default ``d.qfrc_passive``) and
    keeps each body's own fluid wrench in :attr:`wrench` (nbody, 6): torque about its tree's centre
    of mass, then force, both world frame [N m, N].
    """

    def __init__(self, rm: RodModel, fe: FluidElements | None = None, take_gravcomp: bool = False):
        self.rm = rm
        m = rm.model
        self.model = m
        self.take_gravcomp = take_gravcomp
        self.fe = fe if fe is not None else elements(rm, take_gravcomp)
        self.wrench = np.zeros((m.nbody, 6))
        self._work = np.zeros((m.nbody, 6))
        self._rootid = np.ascontiguousarray(m.body_rootid, np.int64)
        self._parentid = np.ascontiguousarray(m.body_parentid, np.int64)
        self._dofadr = np.ascontiguousarray(np.maximum(m.body_dofadr, 0), np.int64)
        self._dofnum = np.ascontiguousarray(m.body_dofnum, np.int64)
        self._gravity = np.array(m.opt.gravity, float)
        self._bound_data = None
        self._bound_args = None
        self._packed = None
        self._pack_tried = False
        self._static = None
        self.axial = axial_added_mass(rm, m) if hasattr(rm, "spec") else None

    def _bind(self, d: mujoco.MjData, qfrc):
        """Kernel arguments for ``d``. MjData arrays are fixed buffers, so the views are cached per
        MjData (binding them costs more than the kernel itself)."""
        fe = self.fe
        return (d.xpos, d.xmat, d.cvel, d.subtree_com, d.cdof, self._rootid, self._parentid,
                self._dofadr, self._dofnum, self._gravity, fe.body, fe.pos, fe.quad, fe.lin,
                fe.rquad, fe.rlin, fe.couple_body, fe.couple_arm, fe.couple_mass,
                d.qfrc_passive if qfrc is None else qfrc, self.wrench, self._work)

    def _pack(self, d, args) -> np.ndarray | None:
        """The packed argument of :func:`kernel_packed` for ``args`` bound to ``d`` (or None).

        It holds raw data addresses, valid while the arrays are alive: the ``MjData`` is kept in
        ``_bound_data``, the other arrays in ``_bound_args`` and ``_static``. The MjData arrays
        are C-contiguous float64 by construction (only their model's sizes are checked); the
        model-constant arrays are checked (dtype, contiguity, shape) and addressed once, and again
        only if one of them is replaced. Anything unusual, or a missing numba, returns None and
        the caller uses the dispatcher path.
        """
        if kernel_packed is None or not isinstance(d, mujoco.MjData):
            return None
        nb, nv = self.model.nbody, self.model.nv
        if args[0].shape[0] != nb or args[4].shape[0] != nv or args[19].shape[0] != nv:
            return None
        ne, nc = len(args[10]), len(args[16])
        static = tuple(args[i] for i in _PACK_STATIC)
        cached = self._static
        if cached is None or not all(map(operator.is_, static, cached[0])):
            shapes = ((nb,), (nb,), (nb,), (nb,), (ne,), (ne, 3), (ne, 3, 3), (ne, 3), (ne, 6), (ne, 3),
                      (nc,), (nc, 3), (nc,), (nb, 6), (nb, 6))
            addr = None
            if all(_packable(a, _PACK_DTYPES[i], sh) for a, i, sh in zip(static, _PACK_STATIC, shapes)):
                addr = np.array([a.ctypes.data for a in static], np.int64)
            self._static = cached = (static, addr)
        if cached[1] is None or not _packable(args[9], np.float64, (3,)):
            return None
        return _packed_arguments(nb, nv, ne, nc, cached[1], args[0], args[1], args[2], args[3], args[4],
                                 args[9], args[19])

    def packed_for(self, d: mujoco.MjData) -> np.ndarray | None:
        """The packed argument of :func:`kernel_packed` for ``d`` (int64 addresses, valid while this
        object and ``d`` live; ``d`` becomes the bound MjData of the hot path), or None when the
        path cannot be packed: no numba, the axial added-mass correction on (it runs in Python), or
        arrays of unusual layout. :mod:`prb_swim.engine.native` runs the kernel from it natively."""
        if kernel_packed is None or self.axial is not None or not isinstance(d, mujoco.MjData):
            return None
        if d is not self._bound_data:
            self._rebind(d)
        if self._packed is None and not self._pack_tried:
            self._pack_tried = True
            self._packed = self._pack(d, self._bound_args)
        return self._packed

    def _rebind(self, d: mujoco.MjData) -> None:
        """Make ``d`` the bound MjData of the hot path (its packed argument is made on demand)."""
        self._gravity = np.array(self.model.opt.gravity, float)
        self._bound_args = self._bind(d, None)
        self._bound_data = d
        self._packed = None
        self._pack_tried = False

    def apply(self, d: mujoco.MjData, qfrc: np.ndarray | None = None, kernel=None) -> None:
        self._apply(d, qfrc, kernel)
        if self.axial is not None:
            self.axial.apply(d, qfrc)

    def _apply(self, d: mujoco.MjData, qfrc: np.ndarray | None = None, kernel=None) -> None:
        if qfrc is None and kernel is None:
            if d is not self._bound_data:
                self._rebind(d)
                # First call on this MjData: the dispatcher. Packing (~10 us) pays off only when the
                # same MjData comes back, so code alternating between MjData never pays for it.
                _default_kernel(*self._bound_args)
                return
            if self._packed is None and not self._pack_tried:
                self._pack_tried = True
                self._packed = self._pack(d, self._bound_args)
            if self._packed is not None:
                kernel_packed(self._packed)
            else:
                _default_kernel(*self._bound_args)
            return
        self._gravity = np.array(self.model.opt.gravity, float)
        (kernel or _default_kernel)(*self._bind(d, qfrc))

    def generalized(self, d: mujoco.MjData, kernel=None) -> np.ndarray:
        """The fluid generalised force (nv,) at ``d``'s current state (``d`` must be forwarded)."""
        q = np.zeros(self.model.nv)
        self.apply(d, q, kernel)
        return q

    def callback(self, previous=None):
        """An ``mjcb_passive`` function for this model (MuJoCo passes the very MjModel object that
        is stepped); other models are passed on to ``previous``."""
        model = self.model
        packed_kernel = kernel_packed
        axial = self.axial

        def cb(m, d):
            if m is model:
                # Hot path (the MjData bound last time): skip the method call; same as apply(d).
                if d is self._bound_data and self._packed is not None:
                    packed_kernel(self._packed)
                    if axial is not None:
                        axial.apply(d)
                else:
                    self.apply(d)
            elif previous is not None:
                previous(m, d)

        return cb


@contextlib.contextmanager
def installed(forces: FluidForces | None):
    """Install ``forces``' passive callback for the duration of a ``with`` block, then restore.

    The previous callback is restored even when the block raises. ``None`` installs nothing.
    """
    if forces is None:
        yield
        return
    previous = mujoco.get_mjcb_passive()
    mujoco.set_mjcb_passive(forces.callback(previous))
    try:
        yield
    finally:
        mujoco.set_mjcb_passive(previous)


def forces_for(rm: RodModel) -> FluidForces | None:
    """The callback force path of ``rm`` (None when its fluid model needs no callback)."""
    if not rm.spec.fluid.has_callback:
        return None
    return FluidForces(rm)


def runtime(rm: RodModel, *, own: bool = False) -> tuple[RodModel, FluidForces | None]:
    """The model to step and its force path, with gravity compensation moved into the kernel.

    MuJoCo's gravcomp (buoyancy and the weight of folded-in added mass) costs ~3.5 us a step at 20
    links; the kernel adds the same loads for ~0.1 us. So callback runs step a copy of the model with
    ``body_gravcomp = 0`` and a :class:`FluidForces` that carries the compensation (the built model,
    and its MJCF, keep gravcomp, so they stay right on their own). Models without a callback are
    returned unchanged. ``own``: ``rm.model`` is the caller's private copy (e.g. a retimed one), so its
    gravcomp is zeroed in place instead of on another copy.
    """
    if not rm.spec.fluid.has_callback:
        return rm, None
    if not np.any(rm.model.body_gravcomp > 0):
        return rm, FluidForces(rm)
    m = rm.model if own else copy.deepcopy(rm.model)
    ff = FluidForces(rm, take_gravcomp=True)   # reads the loads from the original's gravcomp
    m.body_gravcomp[:] = 0.0
    rt = rm if own else RodModel(**{**rm.__dict__, "model": m})
    ff.rm, ff.model = rt, m
    if ff.axial is not None:
        ff.axial.model = m
    return rt, ff
