"""Rod discretisation: where the joints go, what each joint's springs are, what each link weighs.

The joint rule (README, "Joint rule"): each segment of length L_k is cut into n_k equal elements of
length l_k = L_k / n_k, and one joint sits at the centre of each element. The element's bending
compliance is lumped into that joint, so its stiffness is

    k = 1 / integral_element ds / (E I(s))          (= E I / l for a constant section)

and torsion likewise with G J. Between two joints lies one rigid link; the half-element before the
first joint is a stub fixed to the base (``rod_base``), and the last link ends at the tip. This is the
midpoint (finite-difference) rule: it converges as 1/N^2 in tip deflection and modal frequency, where
the usual "joint at each link start, k = E I / l" converges as 1/N.

``joint_placement = "link_ends"`` (003's chain, Fig. 1): N equal links of length l = L / N with a joint
between each pair of neighbours, N - 1 joints at s = l, 2 l, ..., (N - 1) l; the first link is the stub
rigid with the holder, and each joint lumps the compliance of the rod within l / 2 of it (E I / l for a
constant section; a stiffness override is used as given). The compliance of [0, l/2] is lost, so the
chain is too stiff by O(1/N): a tip-loaded cantilever deflects (1 - 1/N)(1 - 1/(2N)) of Euler-Bernoulli.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from prb_swim.engine.spec import Segment, Spec, distribution_values

_GL = {n: np.polynomial.legendre.leggauss(n) for n in range(1, 9)}


def gauss(a: float, b: float, n: int):
    """Gauss-Legendre nodes and weights on [a, b] (arrays of shape (n,))."""
    x, w = _GL[n]
    return 0.5 * (b - a) * x + 0.5 * (a + b), 0.5 * (b - a) * w


@dataclass(frozen=True)
class Piece:
    """The part of one segment that lies inside one body: arc lengths [a, b] in m."""

    segment: int
    a: float
    b: float


@dataclass
class RodGeometry:
    """Joint positions, spring constants and body extents of a discretised rod.

    Shapes: N joints (= total links). ``s_joint`` (N,) arc length of each joint [m];
    ``body_pieces`` N+1 lists (index 0 = the base stub, i+1 = link i); ``k_bend`` (N, 2) stiffness
    about local y and z [N m/rad]; ``k_twist`` (N,); ``damping`` (N,), ``twist_damping`` (N,)
    [N m s/rad]; ``rest_angle`` (N, 2) [rad] about y and z; ``segment_of_joint`` (N,).
    """

    length: float
    s_joint: np.ndarray
    s_body_start: np.ndarray
    body_pieces: list
    k_bend: np.ndarray
    k_twist: np.ndarray
    damping: np.ndarray
    twist_damping: np.ndarray
    rest_angle: np.ndarray
    segment_of_joint: np.ndarray
    segment_start: np.ndarray


def _segment_fraction(seg_start: float, seg: Segment, s):
    return (np.asarray(s, float) - seg_start) / seg.length


def discretise(spec: Spec) -> RodGeometry:
    """Place joints and compute each joint's springs for ``spec``'s rod (see module docstring)."""
    segs = spec.segments
    starts = np.concatenate([[0.0], np.cumsum([s.length for s in segs])])
    s_joint, seg_of, k_bend, k_twist, damp, tdamp, rest = [], [], [], [], [], [], []
    ends = spec.joint_placement == "link_ends"    # one segment (spec checks), joints at s = l .. (N - 1) l
    for k, seg in enumerate(segs):
        l = seg.length / seg.links
        for j in range(seg.links - 1 if ends else seg.links):
            # the element whose compliance the joint carries: centred on it, one link long
            a, b = (starts[k] + (j + 0.5) * l, starts[k] + (j + 1.5) * l) if ends else \
                (starts[k] + j * l, starts[k] + (j + 1) * l)
            s_joint.append(0.5 * (a + b))
            seg_of.append(k)
            xs, ws = gauss(a, b, 8)
            iy, iz, jt = seg.section.second_moments(_segment_fraction(starts[k], seg, xs))
            e, g = seg.material.youngs_modulus, seg.material.shear_modulus
            k_bend.append((1.0 / np.sum(ws / (e * iy)), 1.0 / np.sum(ws / (e * iz))))
            k_twist.append(1.0 / np.sum(ws / (g * jt)))
            damp.append(seg.joint_damping[j])
            tdamp.append((seg.torsion_damping or seg.joint_damping)[j])
            rest.append((seg.rest_curvature[0] * l, seg.rest_curvature[1] * l))
    s_joint = np.array(s_joint)
    k_bend = np.array(k_bend)
    k_twist = np.array(k_twist)
    seg_of = np.array(seg_of)
    # Overrides replace beam theory joint by joint (both bending directions for spatial rods).
    for k, seg in enumerate(segs):
        idx = np.flatnonzero(seg_of == k)
        override = None
        if seg.stiffness is not None:
            override = np.array(seg.stiffness)
        elif seg.stiffness_distribution is not None:
            dist = seg.stiffness_distribution
            if dist["kind"] == "scale":
                k_bend[idx] *= dist["factor"]
                k_twist[idx] *= dist["factor"]
            else:
                override = distribution_values(dist, s_joint[idx] - starts[k], seg.length)
        if override is not None:
            k_bend[idx, 0] = override
            k_bend[idx, 1] = override
        if seg.torsion_stiffness is not None:
            k_twist[idx] = np.array(seg.torsion_stiffness)

    total = float(starts[-1])
    bounds = np.concatenate([[0.0], s_joint, [total]])
    pieces = []
    for i in range(len(bounds) - 1):
        a, b = bounds[i], bounds[i + 1]
        ps = []
        for k in range(len(segs)):
            lo, hi = max(a, starts[k]), min(b, starts[k + 1])
            if hi - lo > 1e-12 * total:
                ps.append(Piece(k, lo, hi))
        pieces.append(ps)
    return RodGeometry(length=total, s_joint=s_joint, s_body_start=bounds[:-1], body_pieces=pieces,
                       k_bend=k_bend, k_twist=k_twist, damping=np.array(damp, float),
                       twist_damping=np.array(tdamp, float), rest_angle=np.array(rest, float),
                       segment_of_joint=seg_of, segment_start=starts)


@dataclass
class BodyInertia:
    """Mass properties of one rod body in its own frame (x along the rod, origin at its joint).

    ``mass`` [kg], ``com`` (3,) [m], ``inertia`` (3,) principal moments about the com [kg m^2],
    ``volume`` [m^3], ``added_mass`` [kg] (folded into ``mass`` when requested),
    ``structural_mass`` [kg].
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray
    volume: float
    added_mass: float
    structural_mass: float


def body_inertia(spec: Spec, geo: RodGeometry, body: int, *, fluid_density: float = 0.0,
                 added_mass: bool = False, added_mass_coefficient: float | None = None) -> BodyInertia:
    """Integrate the mass properties of rod body ``body`` (0 = stub, i+1 = link i).

    With ``added_mass`` the body also carries the normal added mass of the fluid: per length
    C_a rho_w pi h^2 with h the half-width presented to the flow (001 eq. 20 for circles, C_a = 0.6
    by default; strip theory C_a = 1 for rectangles). MuJoCo's body mass is a scalar, so the
    translational part is isotropic: the added mass of the bending direction (planar rods) or the
    mean of both normals (spatial rods). The rotational part is exact: the normal added mass times the
    squared distance to the com about the normal axes, and for a strip rho_w pi (w/2)^4 / 8 per length
    about its own axis (001's circles have none).
    """
    x0 = geo.s_body_start[body]
    m = mx = vol = ma = max_ = 0.0
    ixx = 0.0
    iyy_sec = izz_sec = 0.0
    ma_y_terms = []  # (xs, ws, per-length added mass along y) for the rotational added inertia
    ma_z_terms = []
    struct_terms = []
    ixx_added = 0.0
    for p in geo.body_pieces[body]:
        seg = spec.segments[p.segment]
        xs, ws = gauss(p.a, p.b, 8)
        u = _segment_fraction(geo.segment_start[p.segment], seg, xs)
        rho = seg.material.density
        area = seg.section.area(u)
        iy, iz, _ = seg.section.second_moments(u)
        lam = rho * area
        m += np.sum(ws * lam)
        mx += np.sum(ws * lam * (xs - x0))
        vol += np.sum(ws * area)
        ixx += np.sum(ws * rho * (iy + iz))
        iyy_sec += np.sum(ws * rho * iy)
        izz_sec += np.sum(ws * rho * iz)
        struct_terms.append((xs - x0, ws, lam))
        if added_mass and fluid_density > 0:
            hy, hz = seg.section.half_widths(u)
            if seg.section.shape == "circle":
                ca = 0.6 if added_mass_coefficient is None else added_mass_coefficient
                may = maz = ca * fluid_density * math.pi * hy ** 2
            else:
                ca = 1.0 if added_mass_coefficient is None else added_mass_coefficient
                may = ca * fluid_density * math.pi * hy ** 2
                maz = ca * fluid_density * math.pi * hz ** 2
                ixx_added += np.sum(ws * fluid_density * math.pi * np.maximum(hy, hz) ** 4 / 8.0)
            if seg.bending == "spatial":
                iso = 0.5 * (may + maz)
            elif seg.bending_axis == "y":
                iso = maz  # bending about y moves the section along z
            else:
                iso = may
            ma += np.sum(ws * iso)
            max_ += np.sum(ws * iso * (xs - x0))
            ma_y_terms.append((xs - x0, ws, may))
            ma_z_terms.append((xs - x0, ws, maz))
    tip = getattr(spec, "tip", None)
    point_terms = []                          # (x, mass, own inertia) of a tip sphere on the last body
    if tip is not None and body == len(geo.s_joint):
        x_tip = geo.length - x0
        m_add_tip = 0.5 * fluid_density * tip.volume if (added_mass and fluid_density > 0) else 0.0
        own = 0.4 * tip.mass * tip.radius ** 2
        m += tip.mass
        mx += tip.mass * x_tip
        vol += tip.volume
        ixx += own
        ma += m_add_tip
        max_ += m_add_tip * x_tip
        point_terms.append((x_tip, tip.mass + m_add_tip, own))
    total = m + ma
    xc = (mx + max_) / total
    parallel = sum(np.sum(ws * lam * (xs - xc) ** 2) for xs, ws, lam in struct_terms)
    parallel += sum(mp * (xp - xc) ** 2 + own for xp, mp, own in point_terms)
    # Rotation about y moves sections along z (and vice versa).
    added_about_y = sum(np.sum(ws * maz * (xs - xc) ** 2) for xs, ws, maz in ma_z_terms)
    added_about_z = sum(np.sum(ws * may * (xs - xc) ** 2) for xs, ws, may in ma_y_terms)
    inertia = np.array([ixx + ixx_added, iyy_sec + parallel + added_about_y, izz_sec + parallel + added_about_z])
    return BodyInertia(mass=float(total), com=np.array([xc, 0.0, 0.0]), inertia=inertia,
                       volume=float(vol), added_mass=float(ma), structural_mass=float(m))


def prolate_added_mass(a: float, b: float) -> tuple[float, float, float]:
    """Added-mass coefficients of a prolate spheroid (001 eq. 21, Lamb's k-factors).

    ``a`` semi-axis along the symmetry axis, ``b`` equatorial semi-axis [m]. Returns
    (k_axial, k_lateral, k_rot) such that the added masses are k rho V and the added moment of inertia
    about a lateral axis is k_rot rho V [m^2] (the paper's gamma, which carries units of length^2).
    Oblate or spherical bodies (a <= b) get the sphere's values (0.5, 0.5, 0).
    """
    if a <= b * (1 + 1e-9):
        return 0.5, 0.5, 0.0
    q = (b / a) ** 2                                                 # 1 - e^2, exact for slender bodies
    e = math.sqrt(1.0 - q)
    if e < 0.1:
        # atanh(e) - e by its series avoids the cancellation at small eccentricity.
        tail = sum(e ** (2 * n + 1) / (2 * n + 1) for n in range(1, 12))
    else:
        # atanh(e) = ln((1 + e) / sqrt(1 - e^2)): finite even where e rounds to 1 (a >> b)
        tail = math.log((1.0 + e) * a / b) - e
    lam = 2.0 * q / e ** 3 * tail                                    # alpha_0 (axial)
    beta = 1.0 - q * tail / e ** 3                                   # 1/e^2 - (1-e^2) atanh(e) / e^3
    r2, l2 = b * b, (2 * a) ** 2 / 4.0
    gamma = (lam - beta) / 5.0 * (r2 - l2) ** 2 / (2 * (r2 - l2) + (beta - lam) * (r2 + l2))
    return lam / (2 - lam), beta / (2 - beta), gamma
