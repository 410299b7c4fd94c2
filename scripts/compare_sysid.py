"""Compare prb_swim's deflection fit with mujoco.sysid (MuJoCo's own system identification) on the
shipped example trace, whose true joint stiffness and damping are known (it is synthetic):
accuracy, confidence intervals, wall time and simulations used.

Needs the optional extra (not a project dependency):  pip install "mujoco[sysid]==4.0.1"
Run from the repository root:                            python scripts/compare_sysid.py

Both fitters get the same model (models/deflection_strip.toml, 10 links, no fluid), the same
measured samples (the trace truncated where the amplitude is down to 80 %, mapped into the model's
world frame), the same bounds and the same start (k and c from the trace's frequency and decay).
What mujoco.sysid can and cannot express here:
  * it identifies model parameters (joint stiffness and damping, through MjSpec modifiers) by
    rolling the recompiled model out from a *fixed* initial state against measured sensors
    (here the tip_pos framepos sensor) -- that fits this problem;
  * the initial state cannot be a parameter: it is the measured initial deflection (the noisy first
    sample) with the chain's tip-load shape; the release instant between two frames and the rest
    offset cannot be fitted either (prb_swim fits all three, without extra simulations for the
    last two). A custom rollout (CustomRolloutFn) could add them; that is prb_swim's code again;
  * it has no log parameters and no multistart; its residual is normalised per sensor column.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np  # noqa: E402
from prb_swim.fitting.deflection import fit_deflection, synthesize  # noqa: E402
from prb_swim.fitting.traces import deflection_signal, read_trace  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
SPEC = os.path.join(ROOT, "models", "deflection_strip.toml")
TRACE = os.path.join(ROOT, "models", "data", "deflection_trace.csv")
TRUE = {"stiffness": 0.80, "damping": 3.0e-4}           # scripts/make_deflection_trace.py
# sysid divides each sensor column by its norm: a tip z of exactly 0 would be 0/0, so lift the clamp.
OVERRIDES = ["mount.pos=[0.0, 0.0, 0.05]"]


def ours(defl, starts, restricted=False):

    kw = dict(fit_initial_deflection=False, fit_release_time=False, fit_offset=False) if restricted else {}
    t0 = time.perf_counter()
    res = fit_deflection(defl, SPEC, starts=starts, overrides=OVERRIDES, **kw)
    wall = time.perf_counter() - t0
    note = (f"{starts} start(s); " + ("restricted like sysid: u0 = first sample, no t0, no offset" if restricted
                                      else "fits u0, release time t0 and rest offset too"))
    return {"k": res.values["stiffness"], "c": res.values["damping"], "ci_k": res.ci95["stiffness"],
            "ci_c": res.ci95["damping"], "wall": wall, "sims": res.extra["simulations"], "nfev": res.nfev,
            "rmse": res.rmse, "note": note}, res


def sysid_fit(defl, prob, optimizer):
    """mujoco.sysid on ``prob``'s window; ``wall`` counts its own setup (spec copy, compile, initial
    state, time series, residual) and the optimisation, as prb_swim's wall time counts building its
    model (the initial shape comes from prb_swim's chain, as data)."""
    from mujoco import sysid

    t0 = time.perf_counter()
    strip = prob.model
    k0, c0 = prob.estimates()
    params_ours = prob.parameters()
    kb = (params_ours[0].lower, params_ours[0].upper)
    cb = (params_ours[1].lower, params_ours[1].upper)
    c0 = params_ours[1].x0
    spec = strip.rm.mjspec.copy()
    for s in list(spec.sensors):
        if s.name != "tip_pos":
            spec.delete(s)
    dt = strip.timestep(k0)               # stable up to 4 k0 = the upper bound (safety 0.5)
    spec.option.timestep = dt
    names = list(strip.rm.joint_names)

    def set_vec(joint, attr, value):
        cur = np.array(getattr(joint, attr), float)
        if cur.ndim:
            cur[:] = 0.0
            cur[0] = value
            setattr(joint, attr, cur)
        else:
            setattr(joint, attr, float(value))

    def mod_k(s, p):
        for n in names:
            set_vec(s.joint(n), "stiffness", p.value[0])

    def mod_c(s, p):
        for n in names:
            set_vec(s.joint(n), "damping", p.value[0])

    params = sysid.ParameterDict()
    params.add(sysid.Parameter("stiffness", nominal=k0, min_value=kb[0], max_value=kb[1], modifier=mod_k))
    params.add(sysid.Parameter("damping", nominal=c0, min_value=cb[0], max_value=cb[1], modifier=mod_c))

    model = spec.compile()
    # measured tip in the model's world frame
    theta_r, tip_r, e_u, e_w = strip.rest(k0)
    tau = prob.tau
    meas = tip_r[None, :] + np.outer(prob.u, e_u) + np.outer(prob.w, e_w)
    # initial state: the chain's tip-load shape at the measured first-sample deflection, at rest
    theta0 = strip.initial_angles(k0, float(prob.u[0]))
    qpos = model.qpos0.copy()
    qpos[strip.qadr] = theta0
    init = sysid.create_initial_state(model, qpos, np.zeros(model.nv))
    control = sysid.TimeSeries(tau.copy(), np.zeros((len(tau), model.nu)))
    sensors = sysid.TimeSeries.from_names(tau.copy(), meas, model, names=["tip_pos"])
    ms = sysid.ModelSequences("strip", spec, "release", init, control, sensors)

    count = {"builds": 0}

    def build_model(p, s):
        count["builds"] += 1
        return sysid.model_modifier.apply_param_modifiers(p, s)

    residual_fn = sysid.build_residual_fn(models_sequences=[ms], build_model=build_model)
    # sysid.optimize's own `verbose` shadows the backends' `verbose`, which defaults to printing
    # every iteration; silence it here.
    with open(os.devnull, "w") as null, contextlib.redirect_stdout(null):
        opt_params, opt_result = sysid.optimize(initial_params=params, residual_fn=residual_fn,
                                                optimizer=optimizer, verbose=False)
    wall = time.perf_counter() - t0
    x = opt_params.as_vector()
    residuals, _, _ = residual_fn(x, opt_params)
    J = np.asarray(opt_result.jac)
    try:
        _, half = sysid.calculate_intervals(residuals, J)
        ci_k = (x[0] - half[0], x[0] + half[0])
        ci_c = (x[1] - half[1], x[1] + half[1])
    except Exception as exc:  # report, do not hide
        ci_k = ci_c = None
        print(f"  (sysid intervals failed: {exc})")
    # RMSE in metres (sysid's own residual is normalised per column): re-simulate at the optimum
    prob_vals = {"stiffness": x[0], "damping": x[1], "initial_deflection": float(prob.u[0])}
    pred = prob.curve(prob_vals, tau)
    rm = np.concatenate([pred[:, 0] - prob.u, pred[:, 1] - prob.w])
    return {"k": x[0], "c": x[1], "ci_k": ci_k, "ci_c": ci_c, "wall": wall, "sims": count["builds"],
            "nfev": count["builds"], "rmse": float(np.sqrt(np.mean(rm ** 2))),
            "note": f"optimizer={optimizer!r}; u0 = first sample, no t0/offset"}


def compare(defl, quiet=False):
    """Rows (name, result dict) of every fitter on one deflection signal."""
    rows = []
    r4, res = ours(defl, 4)
    rows.append(("prb_swim fit (4 starts)", r4))
    r1, _ = ours(defl, 1)
    rows.append(("prb_swim fit (1 start)", r1))
    rr, _ = ours(defl, 1, restricted=True)
    rows.append(("prb_swim, sysid's limits", rr))
    prob = res.problem
    try:
        import mujoco.sysid as _s
        available = hasattr(_s, "optimize")
    except ImportError:
        available = False
    if not available:
        if not quiet:
            print('mujoco.sysid is not installed: pip install "mujoco[sysid]==4.0.1"')
        return rows
    for opt in ("mujoco", "scipy"):
        try:
            rows.append((f"mujoco.sysid ({opt})", sysid_fit(defl, prob, opt)))
        except Exception as exc:
            print(f"mujoco.sysid ({opt}) failed: {type(exc).__name__}: {exc}")
    return rows


def _inside(ci, true):
    return ci is not None and ci[0] <= true <= ci[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=10,
                    help="also compare over this many fresh synthetic traces like the example (0: skip)")
    args = ap.parse_args(argv)

    import mujoco

    defl = deflection_signal(read_trace(TRACE))
    print(f"trace: models/data/deflection_trace.csv (synthetic; true k = {TRUE['stiffness']} N m/rad, "
          f"c = {TRUE['damping']} N m s/rad)")
    print(f"model: models/deflection_strip.toml, mujoco {mujoco.__version__}; both fitters fit the trace "
          f"until the amplitude is down to 0.8")
    rows = compare(defl)

    def ci_txt(ci, true, scale):
        if ci is None:
            return "n/a".ljust(22)
        inside = "yes" if ci[0] <= true <= ci[1] else "NO"
        return f"[{ci[0] * scale:.4g}, {ci[1] * scale:.4g}] {inside}".ljust(22)

    print()
    hdr = (f"{'method':<26} {'k [N m/rad]':>11} {'k err':>7} {'c [1e-4 N m s/rad]':>18} {'c err':>7} "
           f"{'k 95% CI, truth in':<22} {'c 95% CI [1e-4], truth in':<26} {'RMSE [mm]':>9} {'wall [s]':>8} {'sims':>5}")
    print(hdr)
    print("-" * len(hdr))
    for name, r in rows:
        ek = (r["k"] / TRUE["stiffness"] - 1) * 100
        ec = (r["c"] / TRUE["damping"] - 1) * 100
        print(f"{name:<26} {r['k']:>11.5g} {ek:>+6.2f}% {r['c'] * 1e4:>18.5g} {ec:>+6.2f}% "
              f"{ci_txt(r['ci_k'], TRUE['stiffness'], 1.0)} {ci_txt(r['ci_c'], TRUE['damping'], 1e4):<26} "
              f"{r['rmse'] * 1e3:>9.4g} {r['wall']:>8.2f} {r['sims']:>5d}")
    print()
    for name, r in rows:
        print(f"  {name}: {r['note']}")
    print("  sims = simulations of the strip (prb_swim: cache misses on (k, c, u0); sysid: models built and "
          "rolled out, finite-difference columns included)")

    if args.draws > 0:

        for title, between in (("release uniformly within the first frame (as in a real recording)", True),
                               ("release exactly at the first row (sysid's assumption holds)", False)):
            rng = np.random.default_rng(2026)
            stats = {}
            for i in range(args.draws):
                t_rel = float(rng.uniform(0.0, 1.0 / 360.0)) if between else 0.0
                tr = synthesize(SPEC, TRUE["stiffness"], TRUE["damping"], 0.015, duration=1.5, noise=0.01,
                                seed=100 + i, angle_deg=20.0, offset=(0.3, 0.1), release_time=t_rel)
                for name, r in compare(deflection_signal(tr), quiet=True):
                    st = stats.setdefault(name, {"ek": [], "ec": [], "ik": 0, "ic": 0, "wall": [], "sims": []})
                    st["ek"].append(abs(r["k"] / TRUE["stiffness"] - 1))
                    st["ec"].append(abs(r["c"] / TRUE["damping"] - 1))
                    st["ik"] += _inside(r["ci_k"], TRUE["stiffness"])
                    st["ic"] += _inside(r["ci_c"], TRUE["damping"])
                    st["wall"].append(r["wall"])
                    st["sims"].append(r["sims"])
            n = args.draws
            print()
            print(f"over {n} fresh synthetic traces like the example (1 % noise), {title}:")
            hdr = (f"{'method':<26} {'mean |k err|':>12} {'max |k err|':>11} {'mean |c err|':>12} "
                   f"{'max |c err|':>11} {'k in CI':>8} {'c in CI':>8} {'mean wall [s]':>13} {'mean sims':>9}")
            print(hdr)
            print("-" * len(hdr))
            for name, st in stats.items():
                print(f"{name:<26} {np.mean(st['ek']) * 100:>11.2f}% {np.max(st['ek']) * 100:>10.2f}% "
                      f"{np.mean(st['ec']) * 100:>11.2f}% {np.max(st['ec']) * 100:>10.2f}% "
                      f"{st['ik']:>4d}/{n:<3d} {st['ic']:>4d}/{n:<3d} {np.mean(st['wall']):>13.2f} "
                      f"{np.mean(st['sims']):>9.1f}")


if __name__ == "__main__":
    main()
