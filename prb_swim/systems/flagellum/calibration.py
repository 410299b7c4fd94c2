"""Calibrating the merry-go-round rig on measured speeds through a response surface, and
cross-validating the calibration (001 Table IV).

The rig's unknowns shared by every case are the canister's axial drag coefficient (``head.cd.0``),
the arm's inertia about the stand (``mount.inertia``) and the bearing's dry friction
(``mount.frictionloss``); the filament keeps 001 Table II's C_D and C_L. A direct least-squares fit
simulates every case at every residual evaluation (:func:`prb_swim.systems.flagellum.merry_go_round.fit_speeds`);
this module simulates each case once per point of a small design instead and fits a surrogate:

- at each design inertia ``I_i`` the case runs under resisting arm torques ``tau_j`` (a known load;
  ``arm_speed(arm_torque=...)``), which gives its speed ``g_i(tau)`` (linear through two loads,
  quadratic through three);
- the speed at any inertia interpolates the ``g_i`` quadratically in ln I;
- a canister coefficient C other than the design's C_0 and a bearing friction tau_f act on the arm
  as the extra resisting torque ``tau(u) = tau_f + R_a 0.5 rho (C - C_0) A_fr u^2`` at the speed u,
  so the case's speed solves ``u = g(tau(u))`` (one root: g falls with the load). The equivalence
  is exact under the rig's default canister drag, which acts on the turn-averaged speed
  (:class:`prb_swim.systems.flagellum.merry_go_round.TurnMeanDrag`); under the authors'
  instantaneous form the arm's within-turn swing would change the canister's mean |v| v.

The surrogate's fit (:func:`prb_swim.fitting.fitter.fit`: multistart bounded least squares, intervals
from its Jacobian) is then checked by simulating every case at the optimum: the errors reported as
"verified" come from the full model, not the surrogate. :func:`cross_validate` calibrates on two
materials and predicts the other two, for each of the six splits, from the same design runs.

Units: SI (speeds m/s, torques N m, inertias kg m^2).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from prb_swim.core.errors import InputError, SimulationDiverged
from prb_swim.core.io import atomic_write_text
from prb_swim.fitting.fitter import Parameter
from prb_swim.fitting.fitter import fit as lsq
from prb_swim.systems.flagellum import merry_go_round as mg
from prb_swim.systems.flagellum import module as flagellum

__all__ = ["UNKNOWNS", "DESIGN_INERTIAS", "DESIGN_LOADS", "Design", "run_design", "surrogate_speeds",
           "Calibration", "calibrate", "CrossValidation", "cross_validate", "near_degenerate",
           "as_speeds_fit", "mean_pct", "design_key", "save_design", "load_design", "cached_design"]

#: the rig unknowns: name -> (spec key, unit, lower, upper, log)
UNKNOWNS = {
    "canister_cd": ("head.cd.0", "1", 1.0, 5.0, False),
    "arm_inertia": ("mount.inertia", "kg m^2", 0.1, 0.9, True),
    "arm_friction": ("mount.frictionloss", "N m", 0.0, None, False),
}
#: design inertias [kg m^2] (log-spaced over UNKNOWNS' bounds) and loads (resisting arm torques as
#: fractions of the canister's own drag torque at the measured speed, R_a 0.5 rho C_0 A_fr v^2)
DESIGN_INERTIAS = (0.1, 0.3, 0.9)
DESIGN_LOADS = (0.0, 0.8)
#: |correlation| above which a pair of unknowns is reported as near-degenerate
DEGENERATE = 0.9


def mean_pct(sim, meas) -> float:
    """Mean |sim - meas| / |meas| [%]."""
    sim, meas = np.asarray(sim, float), np.asarray(meas, float)
    return float(np.mean(np.abs(sim - meas) / np.abs(meas)) * 100.0)


@dataclass
class Design:
    """The design runs: ``speeds`` (ncase, ninertia, nload) [m/s] of ``data``'s cases (signed as the
    measurement) at ``inertias`` [kg m^2] under resisting torques ``torques`` (ncase, nload) [N m];
    ``c0``: the spec's canister coefficient; ``radius`` R_a [m]; ``area`` A_fr [m^2]; ``rho``."""

    data: mg.SpeedData
    spec: object
    inertias: tuple
    loads: tuple
    torques: np.ndarray
    speeds: np.ndarray
    c0: float
    radius: float
    area: float
    rho: float
    run: dict
    simulations: int
    wall_time: float


def _drag_torque(spec, v: float) -> float:
    """R_a 0.5 rho C_0 A_fr v^2 [N m]: the canister's axial drag torque at speed v."""
    h = spec.head
    return spec.mount.radius * 0.5 * spec.fluid.density * h.cd[0] * h.frontal_areas[0] * v * v


def run_design(data: mg.SpeedData, spec=None, *, pool: mg.CasePool, inertias=DESIGN_INERTIAS,
               loads=DESIGN_LOADS, links=None, rigid_links=mg.RIGID_LINKS, duration=None, settle=None,
               overrides=(), progress=None) -> Design:
    """Simulate every case of ``data`` at every design inertia and load (len(data) x len(inertias)
    x len(loads) runs on ``pool``). The lightest inertia's runs start at the measured speeds, the
    heavier ones at the previous inertia's answers (a heavy arm spins up slowly: the guess keeps
    its transient short)."""
    t0 = time.perf_counter()
    s = mg.load_rig_spec(spec, overrides)
    if len(inertias) != 3 or not 2 <= len(loads) <= 3:
        raise InputError("calibration design: needs three inertias (ln I quadratic) and two or three loads")
    torques = np.array([[f * _drag_torque(s, v) for f in loads] for v in data.speed])
    speeds = np.zeros((len(data), len(inertias), len(loads)))
    guess = np.array([[v] * len(loads) for v in data.speed], float)
    n = 0
    for i, inertia in enumerate(inertias):
        cases = []
        for c, (m, fr, v) in enumerate(zip(data.material, data.fraction, data.speed)):
            for j in range(len(loads)):
                cases.append(dict(spec=s, material=m, fraction=fr, links=links, rigid_links=rigid_links,
                                  duration=duration, settle=settle, initial_speed=float(guess[c, j]),
                                  overrides=(f"mount.inertia={float(inertia)!r}",),
                                  arm_torque=-math.copysign(float(torques[c, j]), v)))
        done = n

        def note(k, total, text, done=done):
            if progress is not None:
                progress(done + k, len(data) * len(inertias) * len(loads), text)

        res = pool.map(cases, note)
        n += len(cases)
        speeds[:, i, :] = np.array([r.speed for r in res]).reshape(len(data), len(loads))
        guess = speeds[:, i, :]
    return Design(data=data, spec=s, inertias=tuple(inertias), loads=tuple(loads), torques=torques,
                  speeds=speeds, c0=float(s.head.cd[0]), radius=float(s.mount.radius),
                  area=float(s.head.frontal_areas[0]), rho=float(s.fluid.density),
                  run=dict(links=links, rigid_links=rigid_links, duration=duration, settle=settle),
                  simulations=n, wall_time=time.perf_counter() - t0)


def design_key(data: mg.SpeedData, spec, inertias, loads, run: dict) -> str:
    """A hash of everything a design's runs depend on (the spec as validated, the cases, the design
    and the run settings)."""
    blob = json.dumps({"spec": repr(spec), "cases": [list(data.material), list(data.fraction), list(data.speed)],
                       "inertias": list(inertias), "loads": list(loads), "run": run,
                       "canister_drag": mg.CANISTER_DRAG}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def save_design(path, design: Design) -> None:
    """Write the design's runs (JSON, atomically) for :func:`load_design`."""
    atomic_write_text(os.fspath(path), json.dumps({
        "key": design_key(design.data, design.spec, design.inertias, design.loads, design.run),
        "speeds": design.speeds.tolist(), "simulations": design.simulations, "wall_time_s": design.wall_time},
        indent=1))


def load_design(path, data: mg.SpeedData, spec, *, inertias=DESIGN_INERTIAS, loads=DESIGN_LOADS, links=None,
                rigid_links=mg.RIGID_LINKS, duration=None, settle=None, overrides=()) -> Design | None:
    """The design saved at ``path`` if it was run for exactly these cases, spec and settings, else None."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        return None
    s = mg.load_rig_spec(spec, overrides)
    run = dict(links=links, rigid_links=rigid_links, duration=duration, settle=settle)
    try:
        with open(path) as f:
            saved = json.load(f)
    except (OSError, ValueError):
        return None
    if saved.get("key") != design_key(data, s, inertias, loads, run):
        return None
    torques = np.array([[fr * _drag_torque(s, v) for fr in loads] for v in data.speed])
    return Design(data=data, spec=s, inertias=tuple(inertias), loads=tuple(loads), torques=torques,
                  speeds=np.array(saved["speeds"], float), c0=float(s.head.cd[0]), radius=float(s.mount.radius),
                  area=float(s.head.frontal_areas[0]), rho=float(s.fluid.density), run=run,
                  simulations=0, wall_time=0.0)


def cached_design(cache, data: mg.SpeedData, spec=None, *, pool: mg.CasePool, progress=None, **kw) -> Design:
    """:func:`load_design` from ``cache`` (a path or None) if it matches, else :func:`run_design`
    (saved to ``cache`` when given)."""
    if cache:
        d = load_design(cache, data, spec, **kw)
        if d is not None:
            return d
    d = run_design(data, spec, pool=pool, progress=progress, **kw)
    if cache:
        save_design(cache, d)
    return d


def _lagrange(x, nodes) -> np.ndarray:
    """Lagrange weights (n,) at x for n nodes (linear for two, quadratic for three)."""
    nodes = list(nodes)
    w = np.ones(len(nodes))
    for i, a in enumerate(nodes):
        for j, b in enumerate(nodes):
            if i != j:
                w[i] *= (x - b) / (a - b)
    return w


def surrogate_speeds(design: Design, values: dict, rows=None) -> np.ndarray:
    """The surrogate's speeds [m/s] (signed as the measurements) of ``design``'s cases ``rows``
    (default all) at the rig ``values`` ({canister_cd, arm_inertia, arm_friction}; missing ones
    take the design's C_0, the spec's inertia, zero friction). Vectorised over the cases."""
    rows = np.arange(len(design.data)) if rows is None else np.asarray(list(rows), int)
    c = float(values.get("canister_cd", design.c0))
    inertia = float(values.get("arm_inertia", design.spec.mount.inertia))
    tau_f = float(values.get("arm_friction", 0.0))
    wi = _lagrange(math.log(inertia), [math.log(x) for x in design.inertias])
    k = design.radius * 0.5 * design.rho * (c - design.c0) * design.area
    sign = np.sign(np.array(design.data.speed, float)[rows])
    g = sign[:, None] * np.einsum("i,rij->rj", wi, design.speeds[rows])     # magnitudes at the loads
    tau = design.torques[rows]
    nl = tau.shape[1]

    def G(t):                                   # Lagrange in the load, per case
        out = np.zeros_like(t)
        for a in range(nl):
            w = np.ones_like(t)
            for b in range(nl):
                if a != b:
                    w *= (t - tau[:, b]) / (tau[:, a] - tau[:, b])
            out += w * g[:, a]
        return out

    def F(u):
        return u - G(tau_f + k * u * u)

    lo = np.zeros(len(rows))
    hi = np.maximum(2.0 * np.abs(g).max(axis=1), 1e-4)
    stuck = F(lo) >= 0.0                        # the load holds the arm still
    for _ in range(8):
        grow = F(hi) < 0.0
        if not grow.any():
            break
        hi = np.where(grow, 2.0 * hi, hi)
    for _ in range(48):                         # bisection: F rises through its one root
        mid = 0.5 * (lo + hi)
        below = F(mid) < 0.0
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return np.where(stuck, 0.0, sign * 0.5 * (lo + hi))


def near_degenerate(fit_result, threshold: float = DEGENERATE) -> list:
    """[(name_a, name_b, correlation)] of the fitted unknowns whose |correlation| exceeds ``threshold``."""
    names = [p.name for p in fit_result.params]
    corr = np.asarray(fit_result.corr, float)
    return [(names[i], names[j], float(corr[i, j])) for i, j in itertools.combinations(range(len(names)), 2)
            if np.isfinite(corr[i, j]) and abs(corr[i, j]) > threshold]


def _params(design: Design, names) -> list:
    tmax = 0.5 * float(design.torques[:, -1].min())     # friction within the design's smallest load
    out = []
    for nm in names:
        if nm not in UNKNOWNS:
            raise InputError(f"--parameters: unknown rig unknown {nm!r} (one of {', '.join(UNKNOWNS)})")
        _, unit, lo, hi, is_log = UNKNOWNS[nm]
        hi = tmax if hi is None else hi
        x0 = {"canister_cd": design.c0, "arm_inertia": design.spec.mount.inertia, "arm_friction": 0.0}[nm]
        out.append(Parameter(nm, unit, lo, hi, x0=min(max(x0, lo), hi), log=is_log))
    return out


@dataclass
class Calibration:
    """A surrogate calibration: ``fit`` (:class:`prb_swim.fitting.fitter.FitResult`), the rows it
    used, the surrogate's speeds there, ``verified`` (ArmResults of the full model at the optimum,
    or None), ``degenerate`` pairs (:func:`near_degenerate`)."""

    fit: object
    rows: list
    surrogate: np.ndarray
    verified: list | None
    degenerate: list
    design: Design = field(repr=False, default=None)

    @property
    def values(self) -> dict:
        return dict(self.fit.values)

    def verified_pct(self) -> float:
        meas = [self.design.data.speed[i] for i in self.rows]
        return mean_pct([r.speed for r in self.verified], meas)

    def surrogate_pct(self) -> float:
        return mean_pct(self.surrogate, [self.design.data.speed[i] for i in self.rows])


def overrides_of(values: dict) -> list:
    """Spec overrides setting the rig unknowns ``values``."""
    return [f"{UNKNOWNS[k][0]}={float(v)!r}" for k, v in values.items()]


def _simulate(design: Design, values: dict, rows, pool: mg.CasePool) -> list:
    d = design.data
    s = mg.load_rig_spec(design.spec, overrides_of(values))
    cases = [dict(spec=s, material=d.material[i], fraction=d.fraction[i], initial_speed=float(d.speed[i]),
                  **design.run) for i in rows]
    return pool.map(cases)


#: cross-validation's prior on the arm's inertia, log-normal about the prediction's figure (the
#: spec's mass budget, 0.22 kg m^2): its 1-sigma factor PRIOR_FACTOR from the budget's items (bars
#: 0.042 +-50 %, clamp and holder 0.10 within 0.05-0.20, board and battery 0.075 from mid-arm to the
#: end, 0.019-0.075: together 0.09-0.34 kg m^2, a factor ~1.9 either way taken as 2 sigma); a speed
#: residual counts against it with the model's residual scale PRIOR_SPEED [m/s] (the calibrated
#: rmse: 3.2 mm/s under the instantaneous canister drag, 3.9 under the turn-mean one; the model's own
#: error, not Table IV's 1 mm/s rounding), so the MAP residual is
#: PRIOR_SPEED ln(I / I_spec) / ln(PRIOR_FACTOR). (Was 2.0 and 0.002, weighted as one 2 mm/s residual;
#: changed after the cross-validation had shown splits without the rigid module running to the
#: lightest arm: their silicones' weak trend is the model's error, which that weak a prior let stand
#: in for information about the arm. docs/flagellum.md says so.)
PRIOR_FACTOR = 1.4
PRIOR_SPEED = 0.003


def calibrate(design: Design, names=tuple(UNKNOWNS), rows=None, *, pool: mg.CasePool | None = None,
              starts: int = 4, seed: int = 0, prior: bool = False) -> Calibration:
    """Fit the rig unknowns ``names`` to ``design``'s measured speeds ``rows`` (default all) on the
    surrogate; with ``pool``, simulate the cases at the optimum to verify. ``prior``: add the
    prior on the arm's inertia (``PRIOR_SPEED * ln(I / I_spec) / ln(PRIOR_FACTOR)`` as one more
    residual), which decides it only where the speeds do not (cases without the rigid module)."""
    rows = list(range(len(design.data))) if rows is None else list(rows)
    params = _params(design, names)
    meas = np.array([design.data.speed[i] for i in rows])
    if len(rows) <= len(params):
        raise InputError(f"{len(rows)} speeds cannot determine {len(params)} rig unknowns")
    i0 = float(design.spec.mount.inertia)

    def residual(v):
        r = surrogate_speeds(design, v, rows) - meas
        if prior and "arm_inertia" in v:
            r = np.append(r, PRIOR_SPEED * math.log(v["arm_inertia"] / i0) / math.log(PRIOR_FACTOR))
        return r

    res = lsq(residual, params, starts=starts, seed=seed, skip_errors=(SimulationDiverged,))
    sur = surrogate_speeds(design, res.values, rows)
    ver = _simulate(design, res.values, rows, pool) if pool is not None else None
    return Calibration(fit=res, rows=rows, surrogate=sur, verified=ver, degenerate=near_degenerate(res),
                       design=design)


@dataclass
class CrossValidation:
    """:func:`cross_validate`'s output: one dict per split (train, test materials, the fitted
    values, the held-out surrogate and verified speeds and their mean errors [%])."""

    splits: list
    design: Design = field(repr=False, default=None)

    @property
    def worst_pct(self) -> float:
        return max(s["verified_pct"] if s["verified_pct"] is not None else s["surrogate_pct"] for s in self.splits)


def cross_validate(design: Design, names=tuple(UNKNOWNS), *, pool: mg.CasePool | None = None,
                   starts: int = 4, seed: int = 0, prior: bool = True) -> CrossValidation:
    """For each pair of materials: calibrate on its cases, predict the other two materials' cases
    (surrogate, and with ``pool`` the full model at the calibrated values). ``prior``: the prior
    on the arm's inertia (:func:`calibrate`): the soft modules barely feel the inertia, so a split
    trained on two silicones cannot determine it and keeps the prediction's figure."""
    d = design.data
    mats = d.materials()
    splits = []
    for train in itertools.combinations(mats, 2):
        tr = [i for i, m in enumerate(d.material) if m in train]
        te = [i for i, m in enumerate(d.material) if m not in train]
        cal = calibrate(design, names, tr, starts=starts, seed=seed, prior=prior)
        meas = [d.speed[i] for i in te]
        sur = surrogate_speeds(design, cal.values, te)
        ver = _simulate(design, cal.values, te, pool) if pool is not None else None
        splits.append({"train": list(train), "test": [m for m in mats if m not in train],
                       "values": cal.values, "train_surrogate_pct": cal.surrogate_pct(),
                       "rows": te, "measured": meas, "surrogate": [float(x) for x in sur],
                       "verified": None if ver is None else [r.speed for r in ver],
                       "surrogate_pct": mean_pct(sur, meas),
                       "verified_pct": None if ver is None else mean_pct([r.speed for r in ver], meas),
                       "degenerate": cal.degenerate})
    return CrossValidation(splits=splits, design=design)


def as_speeds_fit(cal: Calibration, wall_time: float) -> mg.SpeedsFit:
    """The calibration as a :class:`~prb_swim.systems.flagellum.merry_go_round.SpeedsFit` (mode "rig",
    the verified runs as its simulated cases) for :func:`~prb_swim.systems.flagellum.merry_go_round.fit_record`."""
    d = cal.design.data
    tab = {}
    for mat in d.materials():
        frs = sorted({f for m, f in zip(d.material, d.fraction) if m == mat})
        cc = [flagellum.coefficients(mat, f) for f in frs]
        tab[mat] = (float(np.mean([c[0] for c in cc])), float(np.mean([c[1] for c in cc])))
    setting = mg.rig_setting(mg.load_rig_spec(cal.design.spec, overrides_of(cal.values)))
    setting.update({"links_override": cal.design.run["links"], "rigid_links": cal.design.run["rigid_links"],
                    "method": "response surface (prb_swim.systems.flagellum.calibration), verified by simulation",
                    "design_inertias": list(cal.design.inertias), "design_loads": list(cal.design.loads),
                    "surrogate_mean_error_pct": cal.surrogate_pct(),
                    "near_degenerate": [list(x) for x in cal.degenerate]})
    return mg.SpeedsFit(mode="rig", data=d, fits={"rig": cal.fit}, simulated=cal.verified, table_ii=tab,
                        setting=setting, simulations=cal.design.simulations + len(cal.verified),
                        wall_time=wall_time)
