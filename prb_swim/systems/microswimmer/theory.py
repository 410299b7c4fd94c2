"""Linear theory of the angle-driven elastic tail, and the sperm numbers of the study's tails.

The tail of 002 is driven by its base angle (the motor hinge tracks ``theta_0 sin(omega t)`` while the
head is held): in linear resistive-force theory (Wiggins & Goldstein 1998; Lauga 2007) a filament of
length L, bending stiffness B and normal / tangential drag coefficients xi_n, xi_t [N s/m^2] obeys
``B y'''' = -xi_n y_t``. With ``y = Re(L theta_0 eta(s/L) e^(i omega t))``:

    eta'''' = -i Sp^4 eta,   Sp = L (xi_n omega / B)^(1/4)         (the sperm number)
    eta(0) = 0, eta'(0) = 1 (clamped angle); eta''(1) = eta'''(1) = 0 (free end)

and the cycle-mean propulsive force (head first) is ``T = xi_n omega L^2 theta_0^2 t(Sp)`` with

    t(Sp) = -(1 - xi_t / xi_n) / 2  integral_0^1 Re(i eta conj(eta')) ds.

:func:`linear_thrust` solves this exactly (the four exponentials, the growing ones scaled at the free
end), :func:`optimum_sperm` finds the Sp of the largest thrust (about 1.9 for xi_t / xi_n = 1/2). A
tail far above that Sp is too soft (or too long) for its drive: its wave dies within ``L / Sp`` of
the base.

:func:`sperm_numbers` gives each geometry's Sp at each frequency for a swimmer spec, with the normal
drag as the engine applies it (the mean over the tail of its fluid elements' normal coefficient, so
002's per-element law shows its growth with the joint count) and B = ``k_ref x`` the joint spacing
(the base segment's stiffness; for the cones the mean section's).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from prb_swim.engine.build import build
from prb_swim.engine.hydro import elements
from prb_swim.systems.microswimmer import swimmer as sw_mod

__all__ = ["XI_RATIO", "modes", "linear_thrust", "profile_thrust", "distribution_thrust", "optimum_sperm", "tail_sperm", "sperm_numbers"]

#: xi_t / xi_n of a slender filament in resistive-force theory (the usual 1/2)
XI_RATIO = 0.5


def modes(sp: float, points: int = 2001) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, eta, eta') on ``points`` equally spaced s in [0, 1]: the complex amplitude of the
    clamped-angle filament at sperm number ``sp`` (module doc), exact up to rounding."""
    if not (math.isfinite(sp) and sp > 0):
        raise ValueError(f"sperm number must be positive, got {sp!r}")
    lam = sp * np.exp(-1j * math.pi / 8) * 1j ** np.arange(4)       # lambda^4 = -i Sp^4
    grow = lam.real > 0
    # basis phi_k(s) = exp(lam_k (s - s_k)), s_k = 1 for the growing roots: every entry stays <= 1
    shift = np.where(grow, 1.0, 0.0)
    at0 = np.exp(-lam * shift)
    at1 = np.exp(lam * (1.0 - shift))
    a = np.array([at0, lam * at0, lam ** 2 * at1, lam ** 3 * at1])
    c = np.linalg.solve(a, np.array([0, 1, 0, 0], complex))
    s = np.linspace(0.0, 1.0, points)
    e = np.exp(np.outer(s, lam) - lam * shift)
    return s, e @ c, e @ (lam * c)


def linear_thrust(sp: float, xi_ratio: float = XI_RATIO, points: int = 2001) -> float:
    """t(Sp) [-]: the cycle-mean propulsive force over xi_n omega L^2 theta_0^2 (module doc)."""
    s, eta, deta = modes(sp, points)
    f = np.real(1j * eta * np.conj(deta))
    h = s[1] - s[0]
    integral = h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())   # Simpson (odd points)
    return float(-(1.0 - xi_ratio) / 2 * integral)


def profile_thrust(sp: float, factors, breaks=sw_mod.SEGMENT_BREAKS, xi_ratio: float = XI_RATIO,
                   intervals: int = 4000) -> float:
    """t(Sp) [-] of a tail whose bending stiffness is piecewise constant: ``factors`` (len(breaks) + 1,)
    times the base segment's B (the sperm number ``sp`` is the base segment's), segments split at
    ``breaks`` (fractions of L). The first-order system (eta, eta', M = b eta'', M') is solved by the
    midpoint box scheme (second order; every break is a node, so the jumps in b are exact) as one
    sparse linear system with the four end conditions."""
    from scipy import sparse                      # imported when used (heavy)
    from scipy.sparse import linalg as splinalg

    f = np.asarray(factors, float)
    edges = np.concatenate([[0.0], np.asarray(breaks, float), [1.0]])
    if f.shape != (len(edges) - 1,) or np.any(f <= 0):
        raise ValueError("factors: one positive value per segment")
    per = np.maximum(2, np.round(np.diff(edges) * intervals).astype(int))
    s = np.concatenate([np.linspace(a, b, n, endpoint=False) for a, b, n in zip(edges[:-1], edges[1:], per)] + [[1.0]])
    h = np.diff(s)
    b = np.repeat(f, per)                                 # b on every interval
    n, m = len(s), len(s) - 1
    iv = np.arange(m)
    rows, cols, vals = [], [], []

    def put(r, c, v):
        rows.append(r), cols.append(c), vals.append(np.broadcast_to(np.asarray(v, complex), r.shape))

    for sign, off in ((-1.0, 0), (1.0, 4)):      # y_i block (-I - h A / 2), y_(i+1) block (I - h A / 2)
        for k in range(4):
            put(4 * iv + k, 4 * iv + off + k, sign)
        put(4 * iv + 0, 4 * iv + off + 1, -0.5 * h)
        put(4 * iv + 1, 4 * iv + off + 2, -0.5 * h / b)
        put(4 * iv + 2, 4 * iv + off + 3, -0.5 * h)
        put(4 * iv + 3, 4 * iv + off + 0, 0.5j * h * sp ** 4)
    base = 4 * m                                  # eta(0) = 0, eta'(0) = 1, M(1) = M'(1) = 0
    put(base + np.arange(4), np.array([0, 1, 4 * m + 2, 4 * m + 3]), 1.0)
    rhs = np.zeros(4 * n, complex)
    rhs[base + 1] = 1.0
    a = sparse.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(4 * n, 4 * n))
    y = splinalg.spsolve(a, rhs).reshape(n, 4)
    g = np.real(1j * y[:, 0] * np.conj(y[:, 1]))
    return float(-(1.0 - xi_ratio) / 2 * np.sum(0.5 * h * (g[1:] + g[:-1])))


def optimum_sperm(xi_ratio: float = XI_RATIO) -> tuple[float, float]:
    """(Sp*, t(Sp*)): the sperm number of the largest linear-theory thrust and that thrust."""
    from scipy import optimize                    # imported when used (heavy)

    r = optimize.minimize_scalar(lambda x: -linear_thrust(x, xi_ratio), bounds=(0.5, 6.0), method="bounded",
                                 options={"xatol": 1e-6})
    return float(r.x), float(-r.fun)


def tail_sperm(sw) -> dict:
    """The sperm number of swimmer spec ``sw`` (its geometry, drag law, frequency and joint count):
    {"sp", "xi_n" [N s/m^2] (the mean normal coefficient per unit length the engine applies),
    "xi_t" [N s/m^2] (same, tangential), "bending" [N m^2] (B of the base segment)}."""
    rm = build(sw_mod.rod_spec(sw, "clamped"))
    fe = elements(rm)
    n_links = fe.n - (rm.spec.tip is not None) - (rm.spec.head is not None)
    tg = sw_mod.tail_geometry(sw)
    # lin [model force / velocity] summed over the tail's elements, per unit length, to SI (N s/m^2)
    per_length = sw_mod.UF / sw_mod.UL / tg.length
    xi_n = float(fe.lin[:n_links, 2].sum()) * per_length
    xi_t = float(fe.lin[:n_links, 0].sum()) * per_length
    b = sw_mod.bending_stiffness(sw, tg)
    sp = tg.length * (xi_n * 2 * math.pi * sw.frequency / b) ** 0.25
    return {"sp": float(sp), "xi_n": xi_n, "xi_t": xi_t, "bending": float(b)}


def distribution_thrust(sp: float, distributions, contrast: float = 10.0, intervals: int = 500) -> dict:
    """{distribution: t} [-]: the linear-theory thrust (:func:`profile_thrust`) of each stiffness
    distribution of 002 (:func:`prb_swim.systems.microswimmer.swimmer.segment_factors`; all start from
    the same base stiffness, whose sperm number is ``sp``). ``beam`` is left out (no segment law)."""
    out = {}
    for d in distributions:
        f = sw_mod.segment_factors(d, contrast)
        if f is not None:
            out[d] = _cached_profile_thrust(float(sp), tuple(float(x) for x in f), int(intervals))
    return out


@functools.lru_cache(maxsize=512)
def _cached_profile_thrust(sp: float, factors: tuple, intervals: int) -> float:
    return profile_thrust(sp, np.array(factors), intervals=intervals)


def sperm_numbers(base=None, drags=("rft",), geometries=sw_mod.GEOMETRIES,
                  frequencies=(30.0, 50.0, 70.0, 90.0), distributions=()) -> list[dict]:
    """Each tail's sperm number under each drag law and frequency [Hz], for the swimmer spec ``base``
    (a TOML path, a dict or None: the defaults; its distribution is replaced by the uniform one).
    Returns dicts: geometry, drag, frequency, sp, xi_n, xi_t, bending (:func:`tail_sperm`), and
    with ``distributions`` "thrust": their linear-theory thrust at that Sp (:func:`distribution_thrust`)."""
    out = []
    for drag in drags:
        for g in geometries:
            for f in frequencies:
                sw = sw_mod.load_swimmer(base, {"swimmer.geometry": g, "swimmer.drag": drag,
                                                "swimmer.frequency": float(f), "swimmer.distribution": "uniform"})
                row = {"geometry": g, "drag": drag, "frequency": float(f), **tail_sperm(sw)}
                if distributions:
                    row["thrust"] = distribution_thrust(row["sp"], distributions, sw.contrast)
                out.append(row)
    return out
