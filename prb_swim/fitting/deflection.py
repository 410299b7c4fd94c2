"""The deflection fit (003 Sec. 2.2): joint stiffness and damping of a clamped strip from the tracked
tip of its free vibration after release.

Model. The spec's clamped, planar strip (``models/deflection_strip.toml``: 170 x 40 x 0.254 mm
fiberglass, 10 links, in air without fluid forces, as in 003) with one uniform joint stiffness k
[N m/rad] and damping c [N m s/rad] on every bending joint.

Initial shape. The strip is held by its tip and let go, so it starts at rest in the static shape of
the *chain itself* under a transverse tip load P whose size makes the tip's transverse deflection
equal the fitted initial deflection u0 (Newton on the chain's own equilibrium, MuJoCo's spring and
gravity forces, so geometric nonlinearity and any in-plane gravity are included). An Euler-Bernoulli
shape mapped onto the joints would not be an equilibrium of the chain, and would set its
higher modes ringing at release. For uniform k and no in-plane gravity the shape depends on P/k only,
i.e. on u0 alone.

Fit parameters. ``stiffness`` and ``damping`` (log parameters), and three nuisance parameters
that a real trace needs and that would otherwise bias them: ``initial_deflection`` u0 [m] (the
first sample is noisy, and an amplitude error of 1 % biases a damping fitted over a 20 % decay by
~10 %), ``release_time`` t0 [s] (the release falls between two frames; a third of a frame at 20 Hz
and 360 fps is a 7 deg phase error, which a fit would put into k) and ``rest_offset`` [m] (the
transverse rest position estimated from the trace's end is off by a fraction of the residual
oscillation there, or by creep; 0.14 % of u0 biased k by 0.15 % in a test). t0 and the offset cost
no simulation: the simulated tip is a cubic spline in time, held at its initial value before
release, and the offset is added to it; the simulation cache is keyed on (k, c, u0).

Residual: simulated minus measured tip displacement in the bending plane, both components
(transverse u and axial w, see :mod:`prb_swim.fitting.traces`) at the trace's times, over the truncated
window (``truncate``, default 0.8). MuJoCo steps the chain with dt = safety * 2 / omega_max(k)
(:func:`prb_swim.engine.stability.stable_timestep`, undamped), which scales smoothly as k^-1/2 so the
residual stays smooth in k; rollouts use ``mujoco.rollout`` (C loop) when there is no Python force
callback.

The model's own first mode (:meth:`StripModel.modal`): with K = k I and C = c I the damping is
stiffness-proportional, so mode i has omega_i^2 = k lambda_i and decay rate sigma_i = c lambda_i / 2,
lambda_i the eigenvalues of M^-1 (M the joint-space mass matrix at rest): k sets the frequency,
c the decay. The data-based start uses exactly that.
"""
from __future__ import annotations

import copy
import math
import time

import mujoco
import numpy as np

from prb_swim.core.errors import InputError, SimulationDiverged, SpecError
from prb_swim.engine.batch import DeflectionEvaluator
from prb_swim.engine.build import RodModel, build
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import Spec
from prb_swim.engine.stability import highest_frequency
from prb_swim.fitting.fitter import FitResult, Parameter, fit
from prb_swim.fitting.traces import Deflection, Trace, deflection_signal, read_trace

__all__ = ["StripModel", "DeflectionProblem", "fit_deflection", "synthesize", "spec_values", "SAFETY", "KIND",
           "STIFFNESS_UNIT", "DAMPING_UNIT"]

SAFETY = 0.5          # fraction of the undamped stability limit 2 / omega_max
KIND = "deflection"
STIFFNESS_UNIT = "N m/rad"
DAMPING_UNIT = "N m s/rad"


def _check_spec(spec: Spec) -> None:
    if spec.mount.type != "clamped":
        raise SpecError("mount.type", "the deflection fit needs a clamped strip (mount.type = \"clamped\")")
    if spec.motor is not None:
        raise SpecError("motor", "the deflection fit needs a clamped strip without a motor")
    if spec.length_constraint is not None:
        raise SpecError("length_constraint", "the deflection fit needs a free strip (no length constraint)")
    for i, seg in enumerate(spec.segments):
        key = "rod" if len(spec.segments) == 1 else f"rod.segments.{i}"
        if seg.bending != "planar" or seg.torsion:
            raise SpecError(f"{key}.bending", "the deflection fit needs a planar rod without torsion")


class StripModel:
    """A clamped planar strip, ready to be released from a deflection with any uniform (k, c).

    Args:
        spec: a spec (path, dict or :class:`Spec`) of a clamped planar strip.
        overrides: dotted ``KEY=VALUE`` overrides.
        safety: timestep as a fraction of the undamped stability limit.
    """

    def __init__(self, spec, overrides=(), *, safety: float = SAFETY):
        self.rm: RodModel = build(spec, overrides)
        self.spec = self.rm.spec
        _check_spec(self.spec)
        self.safety = float(safety)
        self.callback = self.spec.fluid.has_callback
        if self.callback:
            self.model = copy.deepcopy(self.rm.model)
        else:
            # A lean copy for the C rollout: only the tip sensor (the base wrench sensors cost a
            # post-constraint pass every step), no contact or constraint passes (a clamped strip has
            # neither): 15 % faster, same dynamics.
            ms = self.rm.mjspec.copy()
            for sensor in list(ms.sensors):
                if sensor.name != "tip_pos":
                    ms.delete(sensor)
            self.model = ms.compile()
            self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(
                mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        m = self.model
        self.qadr = np.array([m.joint(n).qposadr[0] for n in self.rm.joint_names], int)
        self.dadr = np.array([m.joint(n).dofadr[0] for n in self.rm.joint_names], int)
        self.jids = np.array([m.joint(n).id for n in self.rm.joint_names])
        self.n = len(self.qadr)
        self.site_tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "site_tip")
        self.site_base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "site_base")
        self.tip_adr = int(m.sensor("tip_pos").adr[0])
        self.data = mujoco.MjData(m)
        #: the MjData the C rollouts (:meth:`release`, :func:`prb_swim.engine.batch.release_many`) run on
        self.roll_data = mujoco.MjData(m)
        # omega_max scales as sqrt(k) for uniform k: measure it once at k = 1.
        self._set(1.0, 0.0)
        self.omega_max_unit = highest_frequency(m)
        self._rest_cache: dict = {}
        self._shape_cache: dict = {}
        self._modal_cache: dict = {}
        self.simulations = 0

    # -- model state -------------------------------------------------------------------------
    def _set(self, k: float, c: float) -> None:
        m = self.model
        for j, dof in zip(self.jids, self.dadr):
            if np.ndim(m.jnt_stiffness[j]):
                m.jnt_stiffness[j][0] = k
            else:
                m.jnt_stiffness[j] = k
            m.dof_damping[dof] = c

    def timestep(self, k: float) -> float:
        """The step used at stiffness ``k``: safety * 2 / omega_max(k) (smooth in k)."""
        return self.safety * 2.0 / (self.omega_max_unit * math.sqrt(k))

    def _forward(self, theta):
        d = self.data
        d.qpos[:] = self.model.qpos0
        d.qpos[self.qadr] = theta
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.model, d)
        return d

    def _tip_jac(self, d):
        jp = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, d, jp, None, self.site_tip)
        return jp[:, self.dadr]

    def _static(self, theta0, load_dir=None, u0=None, tip0=None, scale=1.0):
        """Equilibrium angles under a transverse tip load (None: unloaded) setting tip u to ``u0``."""
        n = self.n

        def F(x):
            th = x[:n]
            d = self._forward(th)
            gen = (d.qfrc_passive - d.qfrc_bias)[self.dadr] / scale
            if load_dir is None:
                return gen
            J = self._tip_jac(d)
            gen = gen + J.T @ (x[n] * load_dir) / scale
            tip = d.site_xpos[self.site_tip]
            return np.concatenate([gen, [(tip - tip0) @ load_dir - u0]])

        import scipy.optimize

        x0 = np.asarray(theta0, float)
        if load_dir is not None:
            x0 = np.concatenate([x0, [0.0]])
        sol = scipy.optimize.root(F, x0, method="hybr", tol=1e-14)
        res = np.max(np.abs(F(sol.x)))
        if not np.isfinite(res) or res > 1e-9:
            raise SimulationDiverged(0.0, "no static equilibrium for the initial deflection",
                                     "the initial deflection may be too large for the chain")
        return sol.x[:n], (sol.x[n] if load_dir is not None else 0.0)

    def rest(self, k: float):
        """(theta_rest, tip_rest (3,), e_u (3,), e_w (3,)) at stiffness k: the unloaded equilibrium and
        the bending-plane frame (e_w along the chord from base to tip, e_u = hinge axis x e_w)."""
        key = round(k, 15)
        if key in self._rest_cache:
            return self._rest_cache[key]
        self._set(k, 0.0)
        d = self._forward(np.zeros(self.n))
        if np.any(np.abs((d.qfrc_passive - d.qfrc_bias)[self.dadr]) > 1e-14 * max(k, 1e-30)):
            theta, _ = self._static(np.zeros(self.n), scale=k)
        else:
            theta = np.zeros(self.n)
        d = self._forward(theta)
        tip = d.site_xpos[self.site_tip].copy()
        base = d.site_xpos[self.site_base].copy()
        axis = d.xaxis[self.jids[0]].copy()
        e_w = tip - base
        e_w /= np.linalg.norm(e_w)
        e_u = np.cross(axis, e_w)
        e_u /= np.linalg.norm(e_u)
        out = (theta, tip, e_u, e_w)
        self._rest_cache[key] = out
        return out

    def initial_angles(self, k: float, u0: float) -> np.ndarray:
        """Joint angles of the chain held at rest with its tip deflected by ``u0`` [m] along e_u."""
        theta_r, tip_r, e_u, _ = self.rest(k)
        d = self._forward(theta_r)
        g = d.qfrc_passive - d.qfrc_bias
        gravity_free = np.all(np.abs(g[self.dadr]) < 1e-12 * max(k, 1e-30))
        key = (round(u0, 15),) if gravity_free else (round(k, 15), round(u0, 15))
        if key in self._shape_cache:
            return self._shape_cache[key]
        self._set(k, 0.0)
        J = self._tip_jac(d)
        a = J.T @ e_u
        guess = theta_r + a * (u0 / float(a @ a))
        theta, _ = self._static(guess, load_dir=e_u, u0=u0, tip0=tip_r, scale=k)
        self._shape_cache[key] = theta
        return theta

    def modal(self, k: float, c: float) -> dict:
        """First bending mode of the chain at rest with uniform (k, c): natural and damped frequency
        [Hz], damping ratio, decay rate sigma [1/s]; ``lambda1`` = omega_1^2 / k [1/(kg m^2)]."""
        import scipy.linalg

        key = (round(k, 15), round(c, 15))
        if key in self._modal_cache:
            return dict(self._modal_cache[key])
        theta_r, *_ = self.rest(k)
        d = self._forward(theta_r)
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, d, M)
        M = M[np.ix_(self.dadr, self.dadr)]
        lam = scipy.linalg.eigh(np.eye(self.n), M, eigvals_only=True)
        lam1 = float(np.min(lam))
        wn = math.sqrt(k * lam1)
        sigma = 0.5 * c * lam1
        wd = math.sqrt(max(wn * wn - sigma * sigma, 0.0))
        out = {"f_natural": wn / (2 * math.pi), "f_damped": wd / (2 * math.pi), "zeta": sigma / wn,
               "decay_rate": sigma, "lambda1": lam1}
        self._modal_cache[key] = dict(out)
        return out

    # -- release -----------------------------------------------------------------------------
    def prepare_release(self, k: float, c: float, u0: float, duration: float):
        """Set the model to (k, c) and its release step; return (theta0 (N,) [rad] the released joint
        angles, nstep, dt [s], tip_r (3,) [m] the rest tip, e_u, e_w (3,) the transverse and axial
        directions). Shared by :meth:`release` and the batched releases of :mod:`prb_swim.engine.batch`."""
        _theta_r, tip_r, e_u, e_w = self.rest(k)
        theta0 = self.initial_angles(k, u0)
        self._set(k, c)
        dt = self.timestep(k)
        self.model.opt.timestep = dt
        nstep = int(math.ceil(duration / dt)) + 2
        return theta0, nstep, dt, tip_r, e_u, e_w

    def release(self, k: float, c: float, u0: float, duration: float):
        """Release the strip from ``u0`` and return (t (S,), u (S,), w (S,)) [s, m] at every step.

        u, w: transverse / axial tip displacement from the rest position at stiffness k.
        """
        theta0, nstep, dt, tip_r, e_u, e_w = self.prepare_release(k, c, u0, duration)
        m = self.model
        self.simulations += 1
        if self.callback:
            rm = RodModel(**{**self.rm.__dict__, "model": m})
            tr = simulate(rm, nstep * dt, sample_rate=1.0 / dt, initial_joint_angles=theta0)
            t, tip = tr.t, tr.tip_pos
        else:
            import mujoco.rollout as rollout

            d = self.roll_data
            mujoco.mj_resetData(m, d)
            d.qpos[self.qadr] = theta0
            state0 = np.zeros(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
            mujoco.mj_getState(m, d, state0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
            state, sens = rollout.rollout(m, d, state0, nstep=nstep)
            state, sens = state[0], sens[0]
            # sensordata[i] is computed at the start of step i, i.e. at t = i dt
            tip = sens[:, self.tip_adr:self.tip_adr + 3]
            t = np.arange(nstep) * dt
            times = state[:, 0]
            if (not np.all(np.isfinite(state)) or not np.all(np.isfinite(tip))
                    or np.any(np.diff(times) <= 0)):
                bad = np.flatnonzero(~np.isfinite(state).all(axis=1) | (np.r_[1.0, np.diff(times)] <= 0))
                t_bad = float(bad[0] * dt) if bad.size else float(nstep * dt)
                raise SimulationDiverged(t_bad, "the released strip blew up",
                                         f"k = {k:g} N m/rad, c = {c:g} N m s/rad, dt = {dt:.3g} s")
        rel = tip - tip_r
        return t, rel @ e_u, rel @ e_w


class _Sim:
    """A simulated release (u, w) over time, interpolated: on the uniform step grid of a rollout by
    a cubic Hermite with central-difference slopes (Catmull-Rom: C1, error ~(omega dt)^3 of the
    amplitude, 1e-7 at the first mode here; built in microseconds, where a global cubic spline cost
    10 % of each simulation), else by a cubic spline."""

    def __init__(self, t, u, w):
        t = np.asarray(t, float)
        self.y = np.column_stack([u, w]).astype(float)
        self.t0, self.t_end = float(t[0]), float(t[-1])
        self.start = self.y[0].copy()
        n = len(t)
        self.dt = (self.t_end - self.t0) / (n - 1) if n > 1 else 1.0
        self.uniform = n >= 4 and bool(np.allclose(np.diff(t), self.dt, rtol=1e-9, atol=0.0))
        if not self.uniform:
            import scipy.interpolate

            self.spline = scipy.interpolate.CubicSpline(t, self.y, axis=0)
        else:
            d = np.empty_like(self.y)           # slopes per step (dy/di)
            d[1:-1] = 0.5 * (self.y[2:] - self.y[:-2])
            d[0] = self.y[1] - self.y[0]
            d[-1] = self.y[-1] - self.y[-2]
            self.d = d

    def __call__(self, s) -> np.ndarray:
        s = np.asarray(s, float)
        if not self.uniform:
            return self.spline(s)
        x = (s - self.t0) / self.dt
        n = len(self.y)
        i = np.clip(np.floor(x).astype(np.int64), 0, n - 2)
        f = (x - i)[:, None]
        p0, p1, d0, d1 = self.y[i], self.y[i + 1], self.d[i], self.d[i + 1]
        f2, f3 = f * f, f * f * f
        return ((2 * f3 - 3 * f2 + 1) * p0 + (f3 - 2 * f2 + f) * d0 + (-2 * f3 + 3 * f2) * p1
                + (f3 - f2) * d1)


def _spline(t, u, w) -> _Sim:
    return _Sim(t, u, w)


class DeflectionProblem:
    """Residual of a measured deflection against the released strip (module docstring)."""

    def __init__(self, model: StripModel, defl: Deflection, *, truncate: float = 0.8,
                 components: str = "plane", fit_release_time: bool = True, fit_offset: bool = True,
                 fit_initial_deflection: bool = True):
        if components not in ("plane", "transverse"):
            raise ValueError("components must be 'plane' or 'transverse'")
        self.model, self.defl = model, defl
        self.truncate = truncate
        self.t_cut = defl.truncation_time(truncate)
        mask = defl.window(truncate)
        self.mask = mask
        self.tau = defl.t[mask] - defl.t[0]
        self.u = defl.u[mask]
        self.w = defl.w[mask]
        # the frame of each sample (dropped frames leave gaps): the residuals' time series for the
        # intervals (fitting.intervals); the frame interval is the trace's median sample spacing
        step = float(np.median(np.diff(defl.t))) if len(defl.t) > 1 else 1.0
        self.frames = np.round(self.tau / step).astype(np.int64)
        # the release falls anywhere in the first frame interval (or just before the first frame): at
        # 240 fps a frame is 4 ms, more than a tenth of this strip's period, and a bound inside the
        # truth made the fit put the missing release time into k (3 % low)
        self.t0_bound = max(0.1 * defl.period, 1.5 * step)
        n = int(mask.sum())
        if n < 8 or self.tau[-1] < 0.5 * defl.period:
            raise InputError(f"{defl.trace.path}: the amplitude falls to {truncate:g} of the initial deflection "
                             f"after only {n} samples ({self.tau[-1] * 1e3:.3g} ms, less than half a period); "
                             f"use a smaller --truncate fraction or a faster tracker")
        self.components = components
        self.fit_release_time = fit_release_time
        self.fit_offset = fit_offset
        self.fit_initial_deflection = fit_initial_deflection
        # parameters held fixed (not fitted): the first sample's deflection when u0 is not fitted
        self.fixed = {} if fit_initial_deflection else {"initial_deflection": float(defl.amplitude0)}
        self._cache: dict = {}

    @property
    def release_duration(self) -> float:
        """[s] how long each release is simulated: the fitted window plus the release-time bound."""
        return self.tau[-1] + self.t0_bound + 1e-3 * self.defl.period

    def missing(self, keys) -> list:
        """The (k, c, u0) of ``keys`` not simulated yet (first occurrence order, no repeats). If the
        cache could not also hold them, it starts afresh, so a batch stored next is kept whole."""
        keys = list(dict.fromkeys(keys))
        todo = [key for key in keys if key not in self._cache]
        if len(self._cache) + len(todo) > 256:
            self._cache.clear()
            todo = keys
        return todo

    def store(self, key, t, u, w) -> _Sim:
        """Keep release ``key`` = (k, c, u0) with its (t, u, w) series (the cache holds at most 257)."""
        sim = _spline(t, u, w)
        if len(self._cache) > 256:
            self._cache.clear()
        self._cache[key] = sim
        return sim

    def _sim(self, k, c, u0) -> _Sim:
        key = (k, c, u0)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        return self.store(key, *self.model.release(k, c, u0, self.release_duration))

    @staticmethod
    def _eval(sim: _Sim, tau, t0) -> np.ndarray:
        s = np.asarray(tau, float) - t0
        out = sim(np.clip(s, 0.0, sim.t_end))
        out[s <= 0.0] = sim.start          # held at the initial deflection before release
        return out

    def predict(self, values: dict) -> np.ndarray:
        """Modelled (u, w) (n, 2) [m] at the window's times (cached simulation), rest offset included."""
        values = {**self.fixed, **values}
        sim = self._sim(values["stiffness"], values["damping"], values["initial_deflection"])
        out = self._eval(sim, self.tau, values.get("release_time", 0.0))
        out[:, 0] += values.get("rest_offset", 0.0)
        return out

    def curve(self, values: dict, tau) -> np.ndarray:
        """Simulated (u, w) (n, 2) [m] at any times ``tau`` after the first sample (new simulation)."""
        tau = np.asarray(tau, float)
        values = {**self.fixed, **values}
        t0 = values.get("release_time", 0.0)
        t, u, w = self.model.release(values["stiffness"], values["damping"], values["initial_deflection"],
                                     max(float(tau[-1]) - t0, 0.0) + 1e-3 * self.defl.period)
        sim = _spline(t, u, w)
        out = self._eval(sim, tau, t0)
        out[:, 0] += values.get("rest_offset", 0.0)
        return out

    @property
    def time_index(self) -> np.ndarray:
        """(m,) the frame of each residual element (u then w of each sample share it)."""
        return self.frames if self.components == "transverse" else np.concatenate([self.frames, self.frames])

    def residual(self, values: dict) -> np.ndarray:
        pr = self.predict(values)
        ru = pr[:, 0] - self.u
        if self.components == "transverse":
            return ru
        return np.concatenate([ru, pr[:, 1] - self.w])

    def estimates(self) -> tuple[float, float]:
        """(k, c) from the measured damped frequency and decay rate and the model's modal lambda_1."""
        lam1 = self.model.modal(1.0, 0.0)["lambda1"]
        wd = 2 * math.pi / self.defl.period
        sig = self.defl.decay_rate
        k = (wd * wd + sig * sig) / lam1
        c = 2.0 * sig / lam1
        return k, c

    def parameters(self, x0=None, bounds=None) -> list:
        x0, bounds = dict(x0 or {}), dict(bounds or {})
        k_est, c_est = self.estimates()
        lam1 = self.model.modal(1.0, 0.0)["lambda1"]
        c_crit = 2.0 * math.sqrt(k_est * lam1) / lam1        # sigma_1 = omega_1: critical damping
        c_est = min(max(c_est, 1e-4 * c_crit), 0.5 * c_crit)
        kb = bounds.get("stiffness", (k_est / 4.0, k_est * 4.0))
        cb = bounds.get("damping", (c_est / 30.0, c_est * 30.0))
        a0 = self.defl.amplitude0
        ub = bounds.get("initial_deflection", (0.8 * a0, 1.2 * a0))
        tb = bounds.get("release_time", (-self.t0_bound, self.t0_bound))

        def widen(b, v, log):
            lo, hi = b
            if v < lo:
                lo = v / 2 if log else v - 0.5 * (hi - lo)
            if v > hi:
                hi = v * 2 if log else v + 0.5 * (hi - lo)
            return lo, hi

        k0 = x0.get("stiffness", k_est)
        c0 = x0.get("damping", c_est)
        u00 = x0.get("initial_deflection", a0)
        t00 = x0.get("release_time", 0.0)
        kb, cb = widen(kb, k0, True), widen(cb, c0, True)
        ub, tb = widen(ub, u00, False), widen(tb, t00, False)
        ps = [Parameter("stiffness", STIFFNESS_UNIT, kb[0], kb[1], k0, log=True),
              Parameter("damping", DAMPING_UNIT, cb[0], cb[1], c0, log=True)]
        if self.fit_initial_deflection:
            ps.append(Parameter("initial_deflection", "m", ub[0], ub[1], u00, scatter=False))
        if self.fit_release_time:
            ps.append(Parameter("release_time", "s", tb[0], tb[1], t00, scatter=False))
        if self.fit_offset:
            ob = bounds.get("rest_offset", (-0.1 * a0, 0.1 * a0))
            o0 = x0.get("rest_offset", 0.0)
            ps.append(Parameter("rest_offset", "m", *widen(ob, o0, False), o0, scatter=False))
        return ps


def spec_values(model: StripModel) -> tuple[float, float]:
    """The spec's own (mean) joint stiffness [N m/rad] and damping [N m s/rad] of ``model``."""
    g = model.rm.geometry
    return float(np.mean(g.k_bend[:, 0])), float(np.mean(g.damping))


def fit_deflection(trace, spec, *, truncate: float = 0.8, starts: int = 4, seed: int = 0, overrides=(),
                   x0: dict | None = None, bounds: dict | None = None, components: str = "plane",
                   fit_release_time: bool = True, fit_offset: bool = True, fit_initial_deflection: bool = True,
                   refine: int | None = 2, safety: float = SAFETY, threads: int | None = None,
                   correlated: bool = True, intervals: str = "auto") -> FitResult:
    """Fit uniform joint stiffness and damping of a clamped strip to a released-tip trace.

    Args:
        trace: a trace CSV path, a :class:`~prb_swim.fitting.traces.Trace` or a
            :class:`~prb_swim.fitting.traces.Deflection`.
        spec: the strip's spec (path, dict or :class:`Spec`); ``overrides`` are applied to it.
        truncate: fit until the amplitude envelope falls to this fraction of the initial deflection.
        starts, seed: multistart count and Latin-hypercube seed. The first start is ``x0`` (default:
            k and c from the trace's frequency and decay via the model's first mode), the second the
            spec's own joint stiffness and damping (when inside the bounds), the rest a Latin
            hypercube over (ln k, ln c).
        refine: the local solver runs from x0 and the ``refine - 1`` other starts with the lowest
            initial cost (one simulation each to screen them); None runs it from every start.
        bounds: {name: (lo, hi)} (default k_est/4..4 k_est, c_est/30..30 c_est, u0 +-20 %, t0 +- max(0.1 period, 1.5 frames),
            rest offset +-10 % of u0).
        components: "plane" (u and w) or "transverse" (u only).
        fit_release_time: fit the release instant t0 (else t0 = 0: the first row is the release).
        fit_offset: fit the transverse rest offset (else the rest is the trace's own estimate).
        fit_initial_deflection: fit u0 (else u0 is the first sample's deflection).
        threads: None (default) evaluates one simulation at a time; N >= 1 evaluates each
            finite-difference Jacobian's simulations in one batched ``mujoco.rollout`` call on N
            threads (:class:`prb_swim.engine.batch.DeflectionEvaluator`): the same fit and the same
            simulations (18 on the shipped trace); on the loaded 2-core VM no faster than serial
            (``python scripts/bench_fit.py``). Speculative evaluation (each trial with its Jacobian's
            points) paid when a fit took 39 simulations; with the statistical stop it wastes 12.
        correlated: the residuals are a time series (the tracker's error and any model error are
            correlated from frame to frame): intervals from the sandwich covariance with their
            autocorrelation (:mod:`prb_swim.fitting.intervals`); False: independent residuals.
        intervals: the fitter's ``intervals`` ("auto", "profile", "wald").

    Returns:
        :class:`~prb_swim.fitting.fitter.FitResult`; ``extra`` holds the simulations used, the window, the
        measured and fitted first-mode figures, and the frame; ``problem`` is attached as an attribute.
    """
    t_wall = time.perf_counter()
    if isinstance(trace, Deflection):
        defl = trace
    else:
        tr = trace if isinstance(trace, Trace) else read_trace(trace)
        defl = deflection_signal(tr)
    model = StripModel(spec, overrides, safety=safety)
    prob = DeflectionProblem(model, defl, truncate=truncate, components=components,
                             fit_release_time=fit_release_time, fit_offset=fit_offset,
                             fit_initial_deflection=fit_initial_deflection)
    params = prob.parameters(x0, bounds)
    k_spec, c_spec = spec_values(model)
    extra_starts = []
    pk, pc = params[0], params[1]
    if pk.lower <= k_spec <= pk.upper and pc.lower <= c_spec <= pc.upper and c_spec > 0:
        extra_starts.append({"stiffness": k_spec, "damping": c_spec})
    batched = {}
    if threads is not None:
        batched = dict(evaluate_many=DeflectionEvaluator(prob, threads=threads), speculative=False)
    res = fit(prob.residual, params, starts=max(1, starts), seed=seed,
              start_points=extra_starts[: max(0, starts - 1)], skip_errors=(SimulationDiverged,),
              diff_step=1e-7, ftol=1e-9, xtol=1e-9, gtol=1e-10, refine=refine, intervals=intervals,
              time_index=prob.time_index if correlated else None, **batched)
    v = res.values
    mode = model.modal(v["stiffness"], v["damping"])
    k_est, c_est = prob.estimates()
    res.extra.update({
        "simulations": model.simulations,
        "timestep_s": model.timestep(v["stiffness"]),
        "truncate_fraction": truncate,
        "truncation_time_s": float(prob.t_cut - defl.t[0]),
        "window_samples": int(prob.mask.sum()),
        "components": components,
        "trace_rows": int(len(defl.t)),
        "trace_sample_rate_hz": defl.trace.sample_rate,
        "measured": {"initial_deflection_m": defl.amplitude0, "f_damped_hz": defl.frequency,
                     "decay_rate_per_s": defl.decay_rate, "periods": defl.n_periods,
                     "settled": defl.settled},
        "model_first_mode": mode,
        "start_estimate": {"stiffness": k_est, "damping": c_est},
        "spec_values": {"stiffness": k_spec, "damping": c_spec},
        "links": model.spec.n_links,
        "link_length_m": model.spec.length / model.spec.n_links,
        "frame": {"rest": defl.rest.tolist(), "e_u": defl.e_u.tolist(), "e_w": defl.e_w.tolist()},
        "notes": list(defl.notes),
    })
    res.wall_time = time.perf_counter() - t_wall
    res.problem = prob  # for plots and checks (not stored in records)
    return res


# --------------------------------------------------------------------------------------------------
def synthesize(spec, k: float, c: float, u0: float, *, duration: float = 1.0, rate: float = 360.0,
               noise: float = 0.0, seed: int = 0, safety: float = 0.25, overrides=(), angle_deg: float = 0.0,
               offset=(0.0, 0.0), release_time: float = 0.0, path: str = "<synthetic>") -> Trace:
    """A tracked-tip trace made by the model: the strip released from ``u0`` [m] with uniform (k, c),
    sampled at ``rate`` [Hz] from the release (``release_time`` > 0 moves the release after the
    first sample), Gaussian noise of ``noise`` * u0 [m] on each coordinate (seeded), in a 2-D tracker
    frame turned by ``angle_deg`` and shifted by ``offset`` [m] (x along the strip when 0).

    The default ``safety`` (0.25, half the fit's step) keeps the synthesis from sharing the fit's
    time discretisation.
    """
    model = StripModel(spec, overrides, safety=safety)
    t_meas = np.arange(int(round(duration * rate)) + 1) / rate
    t, u, w = model.release(k, c, u0, duration + 2.0 / rate)
    uw = DeflectionProblem._eval(_spline(t, u, w), t_meas, release_time)
    L = model.spec.length
    phi = math.radians(angle_deg)
    along, across = L + uw[:, 1], uw[:, 0]
    x = offset[0] + along * math.cos(phi) - across * math.sin(phi)
    y = offset[1] + along * math.sin(phi) + across * math.cos(phi)
    pos = np.column_stack([x, y])
    if noise > 0:
        pos = pos + np.random.default_rng(seed).normal(0.0, noise * u0, pos.shape)
    return Trace(path=path, t=t_meas, pos=pos, columns=["t", "x", "y"])
