"""Drag and lift coefficients of a flagellum from its deformed shape (001 Sec. IV-B, Tables II-III).

001 identified C_D and C_L of each soft module by trial and error: spin the module with its canister
held (the static test), track six markers drawn on it (two on the hook, four on the filament) over
one motor turn, and change the two coefficients until the simulated deformed shape matches. Here a
bounded least-squares optimiser does the changing (:func:`prb_swim.fitting.fitter.fit`, multistart, with
confidence intervals), and the match is scored the way Table III scores it.

Marker file (CSV)
-----------------
* Read by :func:`prb_swim.core.tables.read_table`. Lines starting with ``#`` are comments. One comment may give the markers' arc lengths s [m]
  along the module, measured from the rod base (the motor end of the hook), base to tip::

      # arc_lengths = 0.025, 0.05, 0.125, 0.2, 0.275, 0.35

  Without it the markers must be six, at the default arc lengths (:func:`default_arc_lengths`):
  the hook's middle and end (L_h / 2, L_h) and the filament's quarter points and tip
  (L_h + L_f x 1/4, 2/4, 3/4, 1); for the 50 mm hook and 300 mm filament of the shipped specs
  exactly the numbers above (m).
* The first other line is the header: ``t`` [s] (time since the motor started), then
  ``m1_x, m1_y, m1_z, ..., mK_z`` [m] (K markers, numbered base to tip; column order free, names
  case-insensitive; other columns are ignored, but a column ``m<i>_<c>`` with c not x/y/z is an
  error). One row per video frame; ``t`` strictly increasing and >= 0. The rows should cover (at
  least) one motor turn in the steady regime (001 took the shapes after five turns; the model's
  shape settles in ~3 turns).
* Positions are in the spec's world frame (the frame ``prb-swim simulate`` reports). For the
  shipped ``models/flagellum_*.toml`` specs: z up, the canister clamped with the module hanging
  along -z from the rod base at (0, 0, -0.035) m (site ``site_base``, the canister's lower face), and, at t = 0, the hook bent
  towards -x. A tracker (DLT) frame must be registered to it: translation and tilt by the user;
  the heading about the module axis (and the motor's angle at t = 0, which is the same thing in
  the steady regime) by the fitted ``azimuth``.
* Anything malformed (missing file, no header, a missing or duplicate column, too few columns or
  rows, a non-number, NaN, t not increasing, an arc length off the module) raises
  :class:`~prb_swim.core.errors.InputError` naming the file, and the column or data row.

Model and residual
------------------
For given (C_D, C_L) the module is simulated in the static test: the spec with
:func:`prb_swim.systems.flagellum.module.module_overrides` (motor at ``fraction`` x 51 r/min in ``direction``;
C_L is given for the positive direction, as in Table II, and its sign follows the direction) and
:func:`prb_swim.systems.flagellum.module.prepare`, from rest at t = 0 until the last marker time. The marker
positions come from the links' poses (:func:`marker_positions`: each link is rigid and straight
along its local x from its joint; the hook's pre-curvature is in the bodies' orientations), are
sampled at >= 100 Hz and interpolated (cubic spline) to the measured times, then turned by the
nuisance angle ``azimuth`` [rad] about the module axis through the rod base (right-handed about
the motor -> tip direction). Once the shape has settled it turns rigidly with the motor (the rig
is axisymmetric: gravity lies along the axis), so the azimuth is exactly an unknown motor angle or
tracker heading, and costs no simulation (simulations are cached by (C_D, C_L)).
Residual: simulated minus measured marker coordinates, all markers, frames and axes.

Parameters: ``cd`` in [0.1, 3], ``cl`` in [-1.5, 0.5] (dimensionless, eq. 23), ``azimuth`` in
[-pi, pi] rad (optional). Starts: 001's rigid values (C_D, C_L) = (1.1, -0.1) (step 1 of its
procedure), Table II's value for the filament material at the nearest tabulated speed (when there
is one), then a Latin hypercube over (cd, cl).

Errors as in Table III: the distance between simulated and measured marker, divided by the
module's length (hook + filament, 0.35 m for the shipped specs), in %: ``mean`` over all markers
and frames, ``tip`` over the frames for the last marker (the tip when it sits at s = L).

Units: SI; C_D and C_L dimensionless.
"""
from __future__ import annotations

import math
import os
import re
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from prb_swim.core.errors import InputError, SimulationDiverged, SpecError
from prb_swim.core.tables import read_table, write_table
from prb_swim.engine.build import RodModel, retimed
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import load_spec
from prb_swim.fitting.fitter import FitResult, Parameter, fit
from prb_swim.systems.flagellum import module as fl
from prb_swim.systems.flagellum.module import filament_index

__all__ = ["KIND", "N_DEFAULT_MARKERS", "MIN_ROWS", "CD_BOUNDS", "CL_BOUNDS", "RIGID", "MIN_SAMPLE_RATE",
           "body_of_arc_length", "marker_positions", "trajectory_markers", "rotate_about", "default_arc_lengths",
           "Markers", "read_markers", "write_markers", "ShapeProblem", "parameters", "fit_drag_lift",
           "synthesize"]

KIND = "drag-lift"
N_DEFAULT_MARKERS = 6
MIN_ROWS = 2
CD_BOUNDS = (0.1, 3.0)
CL_BOUNDS = (-1.5, 0.5)
RIGID = (1.1, -0.1)          # 001 Sec. IV-A: the rigid flagellum's coefficients, step 1 of Sec. IV-B
MIN_SAMPLE_RATE = 100.0      # Hz: simulated samples the spline interpolates (error < 1e-7 m at 1 Hz)
_COL = re.compile(r"^m(\d+)_(.*)$")


# --------------------------------------------------------------------------------------------------
# marker kinematics
def _x_axes(quat: np.ndarray) -> np.ndarray:
    """World direction of the local x axis for unit quaternions (..., 4) (w, x, y, z) -> (..., 3)."""
    w, x, y, z = (quat[..., i] for i in range(4))
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=-1)


def body_of_arc_length(geometry, s) -> tuple[np.ndarray, np.ndarray]:
    """(body index (K,), offset along its local x [m] (K,)) of the points at arc lengths ``s`` [m].

    Body 0 (``rod_base``) starts at s = 0, body i + 1 (``link_i``) at its joint s_joint[i]
    (``geometry.s_body_start``); a point on a joint belongs to the link starting there (the two
    coincide). ``geometry`` is a :class:`~prb_swim.engine.geometry.RodGeometry` or a RodModel.
    """
    geo = getattr(geometry, "geometry", geometry)
    s = np.atleast_1d(np.asarray(s, float))
    L = float(geo.length)
    if not np.all(np.isfinite(s)) or np.any(s < 0) or np.any(s > L * (1 + 1e-12)):
        raise ValueError(f"arc lengths must lie in [0, {L:g}] m, got {s.tolist()}")
    start = np.asarray(geo.s_body_start, float)
    b = np.clip(np.searchsorted(start, s, side="right") - 1, 0, len(start) - 1)
    return b, s - start[b]


def marker_positions(geometry, link_pos, link_quat, s) -> np.ndarray:
    """World positions [m] of the rod points at arc lengths ``s`` (K,) [m] from the rod base.

    Args:
        geometry: the rod's :class:`~prb_swim.engine.geometry.RodGeometry` (or its RodModel).
        link_pos: (T, B, 3) or (B, 3) body origins [m] (``Trajectory.link_pos``: the joints).
        link_quat: (T, B, 4) or (B, 4) body orientations (w, x, y, z) (``Trajectory.link_quat``).
        s: (K,) arc lengths in [0, L].

    Returns:
        (T, K, 3) (or (K, 3) for a single pose): origin of the point's body plus its offset along
        the body's local x (the links are rigid and straight; rest curvature is in the poses).
    """
    b, off = body_of_arc_length(geometry, s)
    lp, lq = np.asarray(link_pos, float), np.asarray(link_quat, float)
    single = lp.ndim == 2
    if single:
        lp, lq = lp[None], lq[None]
    out = lp[:, b, :] + _x_axes(lq[:, b, :]) * off[None, :, None]
    return out[0] if single else out


def trajectory_markers(rm, traj, s) -> np.ndarray:
    """(T, K, 3) world positions [m] of the points at arc lengths ``s`` over a Trajectory."""
    return marker_positions(rm.geometry, traj.link_pos, traj.link_quat, s)


def rotate_about(points: np.ndarray, origin, axis, angle: float) -> np.ndarray:
    """``points`` (..., 3) turned by ``angle`` [rad] about the line through ``origin`` along ``axis``
    (right-handed; Rodrigues)."""
    k = np.asarray(axis, float)
    k = k / np.linalg.norm(k)
    p = np.asarray(points, float) - origin
    c, s_ = math.cos(angle), math.sin(angle)
    kxp = np.cross(k, p)
    kdp = p @ k
    return origin + p * c + kxp * s_ + np.multiply.outer(kdp, k) * (1 - c)


def default_arc_lengths(spec) -> np.ndarray:
    """The default six marker arc lengths [m]: hook middle and end, filament quarter points and tip
    (segment "hook" or the one before the filament; see the module docstring)."""
    kf = filament_index(spec)
    segs = spec.segments
    kh = next((k for k, sg in enumerate(segs) if sg.name == "hook"), kf - 1)
    if kh < 0 or kh == kf:
        raise SpecError("rod.segments", "the default marker arc lengths need a hook segment before the filament")
    start = np.concatenate([[0.0], np.cumsum([sg.length for sg in segs])])
    h0, lh = start[kh], segs[kh].length
    f0, lf = start[kf], segs[kf].length
    return np.array([h0 + lh / 2, h0 + lh, f0 + lf / 4, f0 + lf / 2, f0 + 3 * lf / 4, f0 + lf])


# --------------------------------------------------------------------------------------------------
# marker files
@dataclass
class Markers:
    """Measured markers: ``t`` (T,) [s] since the motor started, ``pos`` (T, K, 3) [m] world frame,
    ``arc_lengths`` (K,) [m] or None (the defaults), ``comments`` (list of str), ``path``."""

    path: str
    t: np.ndarray
    pos: np.ndarray
    arc_lengths: np.ndarray | None = None
    comments: list = field(default_factory=list)

    @property
    def n_markers(self) -> int:
        return self.pos.shape[1]

    def __len__(self) -> int:
        return len(self.t)


def _parse_arc_lengths(path: str, text: str) -> np.ndarray:
    items = [x.strip() for x in text.split(",")]
    try:
        vals = np.array([float(x) for x in items], float)
    except ValueError:
        raise InputError(f"{path}: arc_lengths must be comma-separated numbers [m], "
                         f"got {text.strip()!r}") from None
    if not np.all(np.isfinite(vals)) or np.any(vals < 0):
        raise InputError(f"{path}: arc_lengths must be finite and >= 0 [m]")
    if np.any(np.diff(vals) <= 0):
        raise InputError(f"{path}: arc_lengths must increase (markers numbered base to tip)")
    return vals


def read_markers(path) -> Markers:
    """Read and validate a marker CSV (format in the module docstring) with
    :func:`prb_swim.core.tables.read_table`; InputError names the file (and the column or data row)."""
    path = os.fspath(path)
    table = read_table(path, min_rows=MIN_ROWS, what="marker file")
    arc, comments = None, []
    for c in table.comments:
        body = c.lstrip("#").strip()
        m = re.match(r"(?i)^arc[_ ]lengths?\s*[=:]\s*(.*)$", body)
        if m:
            if arc is not None:
                raise InputError(f"{path}: arc_lengths given twice")
            arc = _parse_arc_lengths(path, m.group(1))
        else:
            comments.append(body)
    seen = {}
    for name in table.names:
        low = name.lower()
        if low in seen:
            raise InputError(f"{path}: column {low!r} appears twice in the header")
        seen[low] = name
    if "t" not in seen:
        raise InputError(f"{path}: no 't' column (time since the motor started [s]) in the header")
    markers = {}
    for low in seen:
        m = _COL.match(low)
        if not m:
            continue
        idx, comp = int(m.group(1)), m.group(2)
        if comp not in ("x", "y", "z"):
            raise InputError(f"{path}: column {low!r}: marker columns are m<i>_x, m<i>_y, m<i>_z")
        if idx < 1:
            raise InputError(f"{path}: column {low!r}: markers are numbered from 1")
        markers.setdefault(idx, {})[comp] = low
    if not markers:
        raise InputError(f"{path}: no marker columns (expected m1_x, m1_y, m1_z, ... [m])")
    K = max(markers)
    for i in range(1, K + 1):
        for comp in "xyz":
            if comp not in markers.get(i, {}):
                raise InputError(f"{path}: column 'm{i}_{comp}' is missing ({K} markers, each needs x, y, z)")
    if arc is None and K != N_DEFAULT_MARKERS:
        raise InputError(f"{path}: {K} markers but no '# arc_lengths = ...' line; without one the file needs "
                         f"the {N_DEFAULT_MARKERS} markers at the default arc lengths (columns m1_x ... m6_z)")
    if arc is not None and len(arc) != K:
        raise InputError(f"{path}: arc_lengths lists {len(arc)} values for {K} markers")

    def column(low):
        out = np.empty(len(table))
        for r, f in enumerate(table.text(seen[low])):
            try:
                v = float(f)
            except ValueError:
                v = None
            if v is None or not math.isfinite(v):
                raise InputError(f"{path}: data row {r + 1}, column {low!r}: "
                                 f"{'not a number' if v is None else 'NaN or infinite'} ({f!r})")
            out[r] = v
        return out

    t = column("t")
    if t[0] < 0:
        raise InputError(f"{path}: column 't': times are since the motor started, must be >= 0 (got {t[0]:g})")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise InputError(f"{path}: data row {bad[0] + 2}, column 't': times must increase strictly")
    pos = np.empty((len(table), K, 3))
    for i in range(1, K + 1):
        for c, comp in enumerate("xyz"):
            pos[:, i - 1, c] = column(markers[i][comp])
    return Markers(path=path, t=t, pos=pos, arc_lengths=arc, comments=comments)


def write_markers(path, markers: Markers, comments=()) -> None:
    """Write ``markers`` as a marker CSV (with its ``# arc_lengths`` line; values to 6 decimals [s, m]),
    atomically (:func:`prb_swim.core.tables.write_table`)."""
    comments = list(comments)
    if markers.arc_lengths is not None:
        comments.append("arc_lengths = " + ", ".join(f"{s:.6g}" for s in markers.arc_lengths))
    cols = {"t": [f"{tk:.6f}" for tk in markers.t]}
    for i in range(markers.n_markers):
        for c, comp in enumerate("xyz"):
            cols[f"m{i + 1}_{comp}"] = [f"{v:.6f}" for v in markers.pos[:, i, c]]
    write_table(os.fspath(path), cols, comments=comments)


# --------------------------------------------------------------------------------------------------
# the static-test model and the residual
class ShapeProblem:
    """Simulated against measured markers of a module in the static test (module docstring).

    Args:
        spec: a flagellum module spec (clamped canister, velocity motor); path, dict or Spec.
        markers: :class:`Markers` (arc lengths None: :func:`default_arc_lengths`).
        fraction: motor speed / omega_max (default: the spec's speed). direction: +1 or -1
            (default: the sign of the spec's speed). links: filament links (default: the spec's).
        overrides: extra spec overrides applied after the module's (e.g. a timestep).
        sample_rate: simulated samples per second [Hz] for the time interpolation (default:
            max(100 Hz, 4 x the marker frame rate)).
        timestep_factor: step the simulation at this fraction of the prepared model's timestep
            (1 for fits; the synthesis uses 0.5 so a fit does not share its discretisation).
    """

    def __init__(self, spec, markers: Markers, *, fraction=None, direction=None, links=None, overrides=(),
                 sample_rate=None, timestep_factor: float = 1.0):
        self.base_spec = load_spec(spec)
        sp = self.base_spec
        if sp.mount.type != "clamped":
            raise SpecError("mount.type", "the drag-lift fit simulates the static test: it needs a clamped "
                                          "canister (a models/flagellum_<material>.toml spec)")
        if sp.motor is None or sp.motor.control != "velocity":
            raise SpecError("motor", "the drag-lift fit needs a velocity (wheel-mode) [motor]")
        self.markers = markers
        self.fraction = abs(sp.motor.speed) / fl.OMEGA_MAX if fraction is None else float(fraction)
        self.direction = (1 if sp.motor.speed >= 0 else -1) if direction is None else int(direction)
        self.links = links
        self.overrides = list(overrides)
        # validates fraction/direction/links before anything is built
        ov = fl.module_overrides(sp, fraction=self.fraction, direction=self.direction, links=links,
                                 coefficients_from=RIGID, extra=self.overrides)
        rm = fl.prepare(sp, ov)
        self.spec = rm.spec
        self.geometry = rm.geometry
        self.length = float(rm.geometry.length)
        self.timestep = float(rm.model.opt.timestep) * float(timestep_factor)
        self.timestep_factor = float(timestep_factor)
        arc = markers.arc_lengths if markers.arc_lengths is not None else default_arc_lengths(self.spec)
        arc = np.asarray(arc, float)
        if len(arc) != markers.n_markers:
            raise InputError(f"{markers.path}: {markers.n_markers} markers for {len(arc)} arc lengths")
        if np.any(arc > self.length * (1 + 1e-9)):
            raise InputError(f"{markers.path}: arc_lengths: {arc.max():g} m lies beyond the module's "
                             f"{self.length:g} m (hook + filament)")
        self.arc_lengths = np.minimum(arc, self.length)
        self.axis = fl.module_axis(rm)
        d = mujoco.MjData(rm.model)
        mujoco.mj_kinematics(rm.model, d)
        self.base = d.site_xpos[mujoco.mj_name2id(rm.model, mujoco.mjtObj.mjOBJ_SITE, "site_base")].copy()
        self.omega = fl.motor_speed(self.fraction, self.direction)
        self.period = 2 * math.pi / abs(self.omega)
        t = markers.t
        rate = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else MIN_SAMPLE_RATE
        self.sample_rate = float(sample_rate) if sample_rate else max(MIN_SAMPLE_RATE, 4.0 * rate)
        self.duration = float(t[-1]) + 4.0 / self.sample_rate
        self.material = fl.filament_material(self.spec) if self._has_material() else "?"
        self._cache: dict = {}
        self.simulations = 0
        self.sim_wall = 0.0

    def _has_material(self) -> bool:
        try:
            fl.filament_material(self.spec)
            return True
        except InputError:
            return False

    def model(self, cd: float, cl: float):
        """The prepared RodModel at (cd, cl) (cl for the positive direction), at this problem's step."""
        ov = fl.module_overrides(self.base_spec, fraction=self.fraction, direction=self.direction, links=self.links,
                                 coefficients_from=(cd, cl), extra=self.overrides)
        rm = fl.prepare(self.base_spec, ov)
        if abs(rm.model.opt.timestep - self.timestep) > 1e-15:
            rm = RodModel(**{**rm.__dict__, "model": retimed(rm.model, rm.spec, self.timestep)})
        return rm

    def simulate(self, cd: float, cl: float) -> np.ndarray:
        """(T, K, 3) simulated marker positions [m] at the measured times (before the azimuth); cached."""
        import scipy.interpolate   # imported when used (heavy)
        key = (round(float(cd), 14), round(float(cl), 14))
        if key in self._cache:
            return self._cache[key]
        t0 = time.perf_counter()
        rm = self.model(cd, cl)
        tr = simulate(rm, self.duration, sample_rate=self.sample_rate)
        self.simulations += 1
        self.sim_wall += time.perf_counter() - t0
        t = self.markers.t
        if tr.t[-1] < t[-1] - 1e-12:
            raise SimulationDiverged(float(tr.t[-1]), "the simulation stopped before the last marker time")
        sel = (tr.t >= t[0] - 4.0 / self.sample_rate) & (tr.t <= t[-1] + 4.0 / self.sample_rate)
        pts = trajectory_markers(rm, tr, self.arc_lengths)[sel]
        ts = tr.t[sel]
        if len(ts) >= 4:
            out = scipy.interpolate.CubicSpline(ts, pts, axis=0)(t)
        else:
            out = np.stack([np.stack([np.interp(t, ts, pts[:, k, c]) for c in range(3)], -1)
                            for k in range(pts.shape[1])], 1)
        self._cache[key] = out
        return out

    def predict(self, values: dict) -> np.ndarray:
        """(T, K, 3) simulated markers for {"cd", "cl"[, "azimuth"]}."""
        p = self.simulate(values["cd"], values["cl"])
        a = float(values.get("azimuth", 0.0))
        return rotate_about(p, self.base, self.axis, a) if a else p

    def residual(self, values: dict) -> np.ndarray:
        return (self.predict(values) - self.markers.pos).ravel()

    def errors(self, values: dict) -> dict:
        """Table III-style errors at ``values``: distances divided by the module length, in %."""
        dist = np.linalg.norm(self.predict(values) - self.markers.pos, axis=2)      # (T, K)
        L = self.length
        return {"mean_error_pct": float(100 * dist.mean() / L),
                "tip_error_pct": float(100 * dist[:, -1].mean() / L),
                "max_error_pct": float(100 * dist.max() / L),
                "per_marker_error_pct": (100 * dist.mean(axis=0) / L).tolist(),
                "rms_distance_m": float(np.sqrt(np.mean(dist ** 2))),
                "length_m": L, "last_marker_is_tip": bool(abs(self.arc_lengths[-1] - L) < 1e-9)}


def parameters(fit_azimuth: bool = True, x0=None, bounds=None) -> list:
    """The fit's parameters (cd, cl[, azimuth]) with the default bounds and 001's rigid start."""
    x0, bounds = dict(x0 or {}), dict(bounds or {})
    cdb = bounds.get("cd", CD_BOUNDS)
    clb = bounds.get("cl", CL_BOUNDS)
    ps = [Parameter("cd", "1", cdb[0], cdb[1], float(np.clip(x0.get("cd", RIGID[0]), *cdb))),
          Parameter("cl", "1", clb[0], clb[1], float(np.clip(x0.get("cl", RIGID[1]), *clb)))]
    if fit_azimuth:
        ab = bounds.get("azimuth", (-math.pi, math.pi))
        ps.append(Parameter("azimuth", "rad", ab[0], ab[1], float(x0.get("azimuth", 0.0)), scatter=False))
    return ps


def _table_ii_start(prob: ShapeProblem):
    """Table II's (cd, cl) for the filament material at the nearest tabulated speed (or None)."""
    if prob.material == "?":
        return None, None
    f = min(fl.FRACTIONS, key=lambda x: abs(x - prob.fraction))
    try:
        return fl.table_ii()[(prob.material, f)], f
    except KeyError:
        return None, None


def fit_drag_lift(markers, spec, *, fraction=None, direction=None, links=None, overrides=(), starts: int = 3,
                  seed: int = 0, fit_azimuth: bool = True, x0=None, bounds=None, refine: int | None = 2,
                  sample_rate=None) -> FitResult:
    """Fit (C_D, C_L) of a module's filament to measured marker positions in the static test.

    Args:
        markers: a marker CSV path or :class:`Markers`.
        spec: the module spec; ``fraction``, ``direction``, ``links``, ``overrides`` as
            :class:`ShapeProblem`.
        starts, seed: multistart count and Latin-hypercube seed. Start 0 is ``x0`` (default 001's
            rigid (1.1, -0.1)), start 1 Table II's value for the material (nearest tabulated
            speed), the rest a Latin hypercube over (cd, cl).
        fit_azimuth: also fit the heading ``azimuth`` [rad] about the module axis (else 0).
        refine: run the local solver from x0 and the ``refine - 1`` best other starts (each screened
            by one simulation); None: from all.

    Returns:
        :class:`~prb_swim.fitting.fitter.FitResult` with ``extra`` (Table III-style errors at the fit and
        at Table II, simulations, timings, the setting) and the ``problem`` attribute.
    """
    t_wall = time.perf_counter()
    md = markers if isinstance(markers, Markers) else read_markers(markers)
    prob = ShapeProblem(spec, md, fraction=fraction, direction=direction, links=links, overrides=overrides,
                        sample_rate=sample_rate)
    params = parameters(fit_azimuth, x0, bounds)
    tab, tab_fraction = _table_ii_start(prob)
    extra_starts = []
    if tab is not None and starts > 1:
        cdb, clb = (params[0].lower, params[0].upper), (params[1].lower, params[1].upper)
        if cdb[0] <= tab[0] <= cdb[1] and clb[0] <= tab[1] <= clb[1] and \
                (tab[0], tab[1]) != (params[0].x0, params[1].x0):
            extra_starts.append({"cd": tab[0], "cl": tab[1]})
    res = fit(prob.residual, params, starts=max(1, starts), seed=seed, start_points=extra_starts,
              skip_errors=(SimulationDiverged,), diff_step=1e-5, ftol=1e-8, xtol=1e-8, gtol=1e-10,
              refine=refine)
    v = dict(res.values)
    at_fit = prob.errors(v)
    az = v.get("azimuth", 0.0)
    at_rigid = prob.errors({"cd": RIGID[0], "cl": RIGID[1], "azimuth": az})
    extra = {
        "material": prob.material, "fraction": prob.fraction, "direction": prob.direction,
        "motor_speed_rad_s": prob.omega, "motor_period_s": prob.period,
        "links": prob.spec.segments[filament_index(prob.spec)].links, "timestep_s": prob.timestep,
        "simulated_duration_s": prob.duration, "sample_rate_hz": prob.sample_rate,
        "markers": md.n_markers, "frames": len(md), "arc_lengths_m": prob.arc_lengths.tolist(),
        "window_s": [float(md.t[0]), float(md.t[-1])],
        "window_turns": [float(md.t[0] / prob.period), float(md.t[-1] / prob.period)],
        "module_length_m": prob.length,
        "errors_at_fit": at_fit,
        "errors_at_rigid_start": {**at_rigid, "cd": RIGID[0], "cl": RIGID[1]},
        "simulations": prob.simulations, "simulation_wall_s": prob.sim_wall,
        "fit_azimuth": bool(fit_azimuth),
    }
    if tab is not None:
        extra["table_ii"] = {"fraction": tab_fraction, "cd": tab[0], "cl": tab[1],
                             "errors": prob.errors({"cd": tab[0], "cl": tab[1], "azimuth": az})}
        extra["simulations"] = prob.simulations
        extra["simulation_wall_s"] = prob.sim_wall
    notes = []
    if md.t[-1] - md.t[0] < 0.95 * prob.period:
        notes.append(f"the markers span {(md.t[-1] - md.t[0]) / prob.period:.2f} motor turns (001 used one whole turn)")
    if md.t[0] < 2.5 * prob.period:
        notes.append(f"the markers start after {md.t[0] / prob.period:.2f} turns: the simulated shape settles in "
                     f"~3 turns, so the fit also matches the start-up transient")
    extra["notes"] = notes
    res.extra.update(extra)
    res.wall_time = time.perf_counter() - t_wall
    res.problem = prob
    return res


# --------------------------------------------------------------------------------------------------
# synthetic markers (tests, scripts/make_flagellum_markers.py)
def synthesize(spec, cd: float, cl: float, t, *, fraction=None, direction=None, links=None, overrides=(),
               arc_lengths=None, azimuth: float = 0.0, noise: float = 0.0, seed: int = 0,
               timestep_factor: float = 0.5, path: str = "<synthetic>") -> Markers:
    """Markers made by the model: the static test at (cd, cl) (cl for the positive direction),
    sampled at times ``t`` (T,) [s], turned by ``azimuth`` [rad] about the module axis, with seeded
    Gaussian noise of ``noise`` [m] on every coordinate. The step is ``timestep_factor`` (default
    half) of the fit's, so a fit does not share the synthesis' time discretisation."""
    t = np.asarray(t, float)
    arc = None if arc_lengths is None else np.asarray(arc_lengths, float)
    md = Markers(path=path, t=t, pos=np.zeros((len(t), N_DEFAULT_MARKERS if arc is None else len(arc), 3)),
                 arc_lengths=arc)
    prob = ShapeProblem(spec, md, fraction=fraction, direction=direction, links=links, overrides=overrides,
                        timestep_factor=timestep_factor)
    pos = prob.predict({"cd": cd, "cl": cl, "azimuth": azimuth})
    if noise > 0:
        pos = pos + np.random.default_rng(seed).normal(0.0, noise, pos.shape)
    return Markers(path=path, t=t, pos=pos, arc_lengths=prob.arc_lengths.copy())
