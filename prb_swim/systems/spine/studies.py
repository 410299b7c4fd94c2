"""Studies of the spine: the speed-optimal design, the trend of speed with constraint length, and the
paper setting against the complete one.

* :func:`optimize`: maximise the mean speed over (constraint length, servo amplitude).
* :func:`check_lengths`, :func:`length_trend`: the constraint lengths of a length sweep, and what
  003 reads from it (shorter constraints swim faster). The sweep itself is
  ``prb_swim.sweep(spec, {"length_constraint.length": [...]}, system="spine")`` (or
  ``prb-swim spine sweep``), whose evaluator is :func:`~.dynamics.evaluate_point`.
* :func:`compare_settings`, :func:`format_comparison`: threshold, speeds and the fitted gantry
  friction under each setting of :data:`~.statics.SETTINGS`.
* :func:`compare_placements`, :func:`format_placements`: the quasi-static fold and the snap threshold
  of 003's equal-links chain (``rod.joint_placement = "link_ends"``) beside ours, over link counts.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from prb_swim.core.errors import InputError, SpecError
from prb_swim.core.io import REPO_DIR
from prb_swim.engine.build import build
from prb_swim.engine.spec import JOINT_PLACEMENTS
from prb_swim.engine.stability import stable_timestep
from prb_swim.systems.spine.dynamics import BudgetSpent, Counter, speed, states, threshold
from prb_swim.systems.spine.gantry import fit_gantry, read_speeds
from prb_swim.systems.spine.statics import SETTINGS, SPEC_PATH, gait_side, load, static_fold, with_values

__all__ = ["OptimizeResult", "optimize", "LengthTrend", "check_lengths", "length_trend", "compare_settings",
           "format_comparison", "DEFAULT_LENGTHS", "placement_overrides", "compare_placements", "format_placements"]

#: The constraint lengths [m] of 003's length study.
DEFAULT_LENGTHS = (0.18, 0.20, 0.22, 0.24, 0.26)


# ------------------------------------------------------------------------------------- optimize
@dataclass
class OptimizeResult:
    length: float
    amplitude_deg: float
    speed: float
    simulations: int
    budget: int
    method: str
    history: list            # (length, amplitude_deg, speed) per simulation, in order
    bounds: dict = field(default_factory=dict)
    message: str = ""


def optimize(spec=None, overrides=(), length_bounds=(0.18, 0.26), amplitude_bounds_deg=(80.0, 130.0),
             max_simulations: int = 40, grid: int | None = None, snap_aware: bool = True,
             progress=None) -> OptimizeResult:
    """Maximise the mean forward speed over (constraint length [m], servo amplitude [deg]) within bounds.

    The speed has a cliff: below the snap-through threshold, which falls as the constraint
    lengthens (97 deg at 180 mm, 74 deg at 260 mm, quasi-statically), the spine does not snap and
    hardly moves, and the fastest gaits lie just above it. With ``snap_aware`` (default) the
    amplitude is therefore searched as a fraction u of [max(lo, fold(L)), hi], where fold(L) is the
    quasi-static snap angle of that length (:func:`~.statics.static_fold`, statics only, no
    simulation), so the cliff lies along an edge of the search box instead of across it.

    A coarse grid (``grid`` x ``grid``; default 3 x 3 when the budget allows, 2 x 2 below 15
    simulations) on scaled coordinates locates the basin; SciPy's bounded Nelder-Mead (derivative-
    free, tolerant of the non-smooth objective) refines from the best point, restarted with a halved
    simplex while it improves and budget remains (tolerances: 0.5 % of each range, 0.1 mm/s).
    Every simulation counts against ``max_simulations``; repeated points are not re-simulated.
    ``progress(done, budget, note)`` is called after each evaluated design."""
    import scipy.optimize   # imported when used (heavy)
    lb = tuple(float(x) for x in length_bounds)
    ab = tuple(float(x) for x in amplitude_bounds_deg)
    base = load(spec, overrides)
    if isinstance(max_simulations, bool) or not (isinstance(max_simulations, int) and max_simulations >= 1):
        raise InputError(f"--max-simulations: must be a positive integer, got {max_simulations}")
    if not (all(math.isfinite(x) for x in lb + ab) and 0 < lb[0] < lb[1] < base.length):
        raise InputError(f"--length-bounds: need 0 < LO < HI < {base.length:g} m, got {lb[0]:g} {lb[1]:g}")
    if not 0 < ab[0] < ab[1] <= 180:
        raise InputError(f"--amplitude-bounds-deg: need 0 < LO < HI <= 180, got {ab[0]:g} {ab[1]:g}")
    counter = Counter(max_simulations)
    history = []
    cache = {}
    folds = {}

    def fold(L):
        key = round(L, 6)
        if key not in folds:
            try:
                folds[key] = static_fold(build(with_values(base, length=L)), gait_side(base), step_deg=5.0,
                                         tol_deg=0.25)
            except SpecError:
                folds[key] = ab[0]
        return folds[key]

    def to_phys(z):
        z = np.clip(np.asarray(z, float), 0.0, 1.0)
        L = lb[0] + z[0] * (lb[1] - lb[0])
        a0 = min(max(ab[0], fold(L)), ab[1]) if snap_aware else ab[0]
        return L, a0 + z[1] * (ab[1] - a0)

    def objective(z):
        L, A = to_phys(z)
        key = (round(L, 9), round(A, 7))
        if key not in cache:
            try:
                r = speed(base, length=L, amplitude_deg=A, counter=counter)
                v = r.speed
            except SpecError:            # no rest shape the servo can hold: not a design
                counter.tick()
                v = -1.0
            cache[key] = v
            history.append((L, A, v))
            if progress is not None:
                progress(counter.n, max_simulations, f"{L * 1e3:.1f} mm, {A:.1f} deg: {v * 1e3:.2f} mm/s")
        return -cache[key]

    if grid is None:
        grid = 3 if max_simulations >= 15 else (2 if max_simulations >= 6 else 1)
    ticks = [0.5] if grid == 1 else list(np.linspace(0.0, 1.0, grid))
    uticks = [0.5] if grid == 1 else list(np.linspace(1.0 / (2 * grid), 1.0 - 1.0 / (2 * grid), grid))
    pts = [np.array([a, b]) for a in ticks for b in uticks]
    message = ""
    restarts = 0
    try:
        for z in pts:
            objective(z)
        zb = min(pts, key=lambda z: objective(z))
        step = 0.5 / max(grid - 1, 1)
        best = objective(zb)
        while True:
            simplex = np.array([zb, zb + [step if zb[0] < 0.5 else -step, 0.0],
                                zb + [0.0, step if zb[1] < 0.5 else -step]])
            r = scipy.optimize.minimize(objective, zb, method="Nelder-Mead", bounds=[(0, 1), (0, 1)],
                                        options={"initial_simplex": simplex, "xatol": 5e-3, "fatol": 1e-4,
                                                 "maxfev": 10 * max_simulations})
            message = f"Nelder-Mead: {r.message}"
            if r.fun >= best - 1e-4 or restarts >= 3:
                break
            best, zb, step = r.fun, np.clip(r.x, 0, 1), step / 2
            restarts += 1
    except BudgetSpent:
        message = f"stopped at the budget of {max_simulations} simulations"
    L, A, v = max(history, key=lambda h: h[2])
    how = "amplitude above the quasi-static snap angle, " if snap_aware else ""
    return OptimizeResult(length=L, amplitude_deg=A, speed=v, simulations=counter.n, budget=max_simulations,
                          method=f"{how}{grid}x{grid} grid + bounded Nelder-Mead (scipy), {restarts} restarts",
                          history=history, bounds={"length": lb, "amplitude_deg": ab}, message=message)


# ------------------------------------------------------------------------- speed against length
@dataclass
class LengthTrend:
    slope: float             # d(speed)/d(length) by least squares [m/s per m]
    shorter_is_faster: bool  # the least-squares slope is negative (003's trend)
    monotone: bool           # every shorter length is faster than every longer one
    ratio: float             # speed at the shortest / at the longest length


def check_lengths(spec, lengths) -> list:
    """``lengths`` as floats [m]: at least two, each a constraint length in (0, rod length) of ``spec``
    (:class:`InputError` naming ``--lengths`` otherwise)."""
    try:
        lengths = [float(x) for x in lengths]
    except (TypeError, ValueError):
        raise InputError(f"--lengths: not a list of numbers: {lengths!r}") from None
    if len(lengths) < 2:
        raise InputError("--lengths: give at least two constraint lengths")
    rod = load(spec).length
    for x in lengths:
        if not (x > 0 and math.isfinite(x) and x < rod):
            raise InputError(f"--lengths: {x!r} is not a constraint length in (0, {rod:g}) m")
    return lengths


def length_trend(lengths, speeds) -> LengthTrend:
    """What a length sweep shows: the least-squares slope of speed [m/s] against constraint length
    [m], whether shorter is faster (negative slope), monotonically, and the speed ratio
    shortest / longest. ``lengths``, ``speeds``: (n,), n >= 2."""
    L = np.asarray(lengths, float)
    v = np.asarray(speeds, float)
    slope = float(np.polyfit(L, v, 1)[0])
    i_short, i_long = int(np.argmin(L)), int(np.argmax(L))
    ratio = float(v[i_short] / v[i_long]) if v[i_long] != 0 else float("inf")
    order = np.argsort(L)
    monotone = bool(np.all(np.diff(v[order]) < 0))
    return LengthTrend(slope=slope, shorter_is_faster=bool(slope < 0), monotone=monotone, ratio=ratio)


# ------------------------------------------------------------------------ paper vs complete setting
def compare_settings(spec=None, data_path=None, lengths=DEFAULT_LENGTHS, settings=None,
                     tolerance_deg: float = 0.25, friction_bounds=(0.0, 10.0), frequencies=(0.5, 1.0, 2.0),
                     progress=None) -> dict:
    """Threshold, speeds (default design and one per constraint length) and the fitted gantry friction
    (on ``data_path``, default ``models/data/spine_speeds.csv`` next to the shipped spec) under each
    setting of :data:`~.statics.SETTINGS` (or ``settings``: name -> overrides). Returns name -> dict.
    ``progress(done, total, note)`` is called after each setting."""
    settings = SETTINGS if settings is None else settings
    if data_path is None:
        data_path = os.path.join(os.path.dirname(os.path.abspath(SPEC_PATH if spec is None else spec)),
                                 "data", "spine_speeds.csv")
        if not os.path.exists(data_path):
            data_path = os.path.join(REPO_DIR, "models", "data", "spine_speeds.csv")
    meas = read_speeds(data_path)
    out = {}
    for k, (name, ov) in enumerate(settings.items()):
        t0 = time.time()
        s = load(spec, ov)
        rm = build(s)
        row = {"overrides": list(ov), "timestep": rm.model.opt.timestep,
               "stable_timestep": stable_timestep(rm.model, 1.0),
               "strip_mass": float(sum(b.structural_mass for b in rm.inertias)),
               "strip_added_mass": float(sum(b.added_mass for b in rm.inertias))}
        st = states(s)
        row["mirror_error"] = st.shape_mirror_error
        row["state_mid"] = st.plus.mid
        row["thresholds"] = {}
        for fq in frequencies:
            try:
                th = threshold(s, frequency=fq, tolerance_deg=tolerance_deg)
                row["thresholds"][fq] = (th.amplitude_deg, th.bracket_deg, th.simulations)
                row["static_fold_deg"] = th.static_fold_deg
            except InputError:             # e.g. the servo is too slow to reach the fold at all
                row["thresholds"][fq] = None
        sp = speed(s)
        row.update(speed=sp.speed, lateral=sp.lateral)
        ls = [float(x) for x in lengths]
        vs = [speed(s, length=x).speed for x in ls]
        tr = length_trend(ls, vs)
        row.update(sweep=dict(zip(ls, vs)), sweep_slope=tr.slope, sweep_ratio=tr.ratio,
                   shorter_is_faster=tr.shorter_is_faster)
        try:
            fit = fit_gantry(meas, s, bounds=friction_bounds)
            row.update(friction=fit.value, friction_spread=fit.spread, friction_ci95=fit.ci95,
                       friction_per_length={x.constraint_length: x.value for x in fit.per_length},
                       friction_rmse=fit.rmse, fit_simulations=fit.simulations, fit_error=None)
        except InputError as exc:
            row.update(friction=None, fit_error=str(exc))
        row["wall_time"] = time.time() - t0
        out[name] = row
        if progress is not None:
            progress(k + 1, len(settings), f"{name}: done in {row['wall_time']:.0f} s")
    return out


def format_comparison(res: dict) -> str:
    """The result of :func:`compare_settings` as a Markdown table (one column per setting)."""
    names = list(res)
    rows = []

    def line(label, fn):
        vals = []
        for n in names:
            try:
                vals.append(fn(res[n]))
            except Exception:  # a missing entry (e.g. a failed fit) prints as a dash
                vals.append("-")
        rows.append(f"| {label} | " + " | ".join(vals) + " |")

    rows.append("| quantity | " + " | ".join(names) + " |")
    rows.append("|---|" + "---|" * len(names))
    line("fluid path / added mass", lambda r: " ".join(r["overrides"]) or "native (spec as shipped)")
    line("timestep used / stable limit [s]", lambda r: f"{r['timestep']:.3g} / {r['stable_timestep']:.3g}")
    line("strip mass / added mass [g]", lambda r: f"{r['strip_mass'] * 1e3:.2f} / {r['strip_added_mass'] * 1e3:.1f}")
    line("mirror error of the two states [m]", lambda r: f"{r['mirror_error']:.2g}")
    for fq in next(iter(res.values()))["thresholds"]:
        line(f"snap threshold at {fq:g} Hz [deg] (bracket, sims)",
             lambda r, fq=fq: "no snap up to 180 deg" if r["thresholds"][fq] is None else
             f"{r['thresholds'][fq][0]:.2f} ({r['thresholds'][fq][1][0]:.2f}..{r['thresholds'][fq][1][1]:.2f}, "
             f"{r['thresholds'][fq][2]})")
    line("quasi-static fold [deg]", lambda r: f"{r['static_fold_deg']:.2f}")
    line("speed, 200 mm, 115 deg, 0.0907 N [mm/s]", lambda r: f"{r['speed'] * 1e3:.2f}")
    for L in next(iter(res.values()))["sweep"]:
        line(f"speed at {L * 1e3:.0f} mm [mm/s]", lambda r, L=L: f"{r['sweep'][L] * 1e3:.2f}")
    line("sweep slope [mm/s per m]; v(short)/v(long)",
         lambda r: f"{r['sweep_slope'] * 1e3:.1f}; {r['sweep_ratio']:.3f}")
    line("shorter swims faster (003)?", lambda r: "yes" if r["shorter_is_faster"] else "no")
    line("fitted gantry frictionloss [N] (mean, s.d.)",
         lambda r: f"{r['friction']:.4f} +- {r['friction_spread']:.4f}" if r["friction"] is not None
         else f"no fit: {r['fit_error']}")
    line("per-length friction [N]", lambda r: ", ".join(f"{v:.4f}" for v in r["friction_per_length"].values()))
    line("fit rmse [mm/s] / simulations", lambda r: f"{r['friction_rmse'] * 1e3:.2f} / {r['fit_simulations']}")
    line("wall time [s]", lambda r: f"{r['wall_time']:.0f}")
    return "\n".join(rows)


# ---------------------------------------------------------------------- joint placement and link count
def placement_overrides(spec, placement: str, links: int) -> list:
    """Overrides [str] for ``links`` links under ``placement`` with the same continuum as ``spec``:
    joint stiffness and damping scaled by links / (the spec's links) (each joint carries one link
    length of compliance under either placement), and the timestep lowered, when needed, to half
    the new chain's stable step (the stiffest mode's step shrinks as 1/N^2)."""
    if placement not in JOINT_PLACEMENTS:
        raise InputError(f"joint placement {placement!r}: must be one of {', '.join(JOINT_PLACEMENTS)}")
    base = load(spec)
    seg = base.segments[0]
    if len(base.segments) != 1 or seg.stiffness is None or len(set(seg.stiffness)) != 1:
        raise InputError("the placement study needs a one-segment rod with one stiffness value for every joint")
    f = links / seg.links
    ov = [f'rod.joint_placement="{placement}"', f"rod.links={int(links)}", f"rod.stiffness={seg.stiffness[0] * f!r}",
          f"rod.joint_damping={seg.joint_damping[0] * f!r}"]
    limit = stable_timestep(build(load(spec, ov)).model, 0.5)
    if base.simulation.timestep > limit:
        unit = 10.0 ** (math.floor(math.log10(limit)) - 1)
        ov.append(f"simulation.timestep={math.floor(limit / unit) * unit:.2g}")   # two digits, rounded down
    return ov


def compare_placements(spec=None, links=(10, 20, 40), dynamic_links=(10,), frequency: float | None = None,
                       tolerance_deg: float = 0.5, overrides=(), progress=None) -> list:
    """The quasi-static fold [deg] (:func:`~.statics.static_fold`) of each placement at each link count
    in ``links`` and, for those in ``dynamic_links``, the snap threshold [deg] at ``frequency`` [Hz]
    (default the spec's) by :func:`~.dynamics.threshold` to ``tolerance_deg``. Each chain keeps the
    spec's continuum (:func:`placement_overrides`); ``overrides`` apply on top (e.g. the complete
    setting). Returns one dict per (placement, links): placement, links, timestep [s], fold_deg,
    threshold_deg (None if not run), bracket_deg, simulations, wall_time [s]."""
    base = load(spec, overrides)
    rows = []
    jobs = [(p, n) for p in JOINT_PLACEMENTS for n in links]
    for i, (p, n) in enumerate(jobs):
        t0 = time.time()
        ov = list(overrides) + placement_overrides(base, p, n)
        s = load(spec, ov)
        row = {"placement": p, "links": int(n), "timestep": s.simulation.timestep,
               "fold_deg": static_fold(build(s), 1), "threshold_deg": None, "bracket_deg": None, "simulations": 0}
        if n in dynamic_links:
            th = threshold(s, frequency=frequency, tolerance_deg=tolerance_deg,
                           lo_deg=max(0.0, row["fold_deg"] - 5.0), hi_deg=row["fold_deg"] + 10.0)
            row.update(threshold_deg=th.amplitude_deg, bracket_deg=th.bracket_deg, simulations=th.simulations,
                       frequency=th.frequency)
        row["wall_time"] = time.time() - t0
        rows.append(row)
        if progress is not None:
            progress(i + 1, len(jobs), f"{p}, {n} links: fold {row['fold_deg']:.2f} deg")
    return rows


def format_placements(rows) -> str:
    """The rows of :func:`compare_placements` as a Markdown table."""
    out = ["| joints | links | timestep [s] | quasi-static fold [deg] | threshold [deg] (bracket, sims) |",
           "|---|---|---|---|---|"]
    names = {"element_centres": "element centres (ours)", "link_ends": "link ends (003's chain)"}
    for r in rows:
        th = "-" if r["threshold_deg"] is None else (
            f"{r['threshold_deg']:.2f} ({r['bracket_deg'][0]:.2f}..{r['bracket_deg'][1]:.2f}, {r['simulations']})")
        out.append(f"| {names.get(r['placement'], r['placement'])} | {r['links']} | {r['timestep']:.3g} | "
                   f"{r['fold_deg']:.2f} | {th} |")
    return "\n".join(out)
