"""Merry-go-round runs behind the README's figures (001 Sec. V-A; prb_swim.systems.flagellum.merry_go_round).

    python scripts/merry_go_round_runs.py synthetic [--out models/data/flagellum_mgr_speeds_synthetic.csv]
        The 16 Table IV cases simulated with a KNOWN rig (canister drag coefficient and arm damping
        below, --links filament links), plus seeded Gaussian noise: the speeds file that
        `prb-swim fit speeds --fit rig` must recover the rig from.
    python scripts/merry_go_round_runs.py sensitivity [--workers 1]
        The rig's unknowns that decide the rigid module's sign: the ABS (and a Dragon Skin) speed
        at omega_max against the arm radius R_a and the arm inertia, and both motor directions.

    python scripts/merry_go_round_runs.py candidates [--links 6] [--duration 8] [--workers 2]
        The candidate causes of the Table IV prediction's error, each with its figure stated in
        CANDIDATES: the 16 cases under each against the shipped rig (docs/flagellum.md, "What the
        remaining error is not").

    python scripts/merry_go_round_runs.py towed [--links 6]
        The module's net thrust on the slide (models/flagellum_slide.toml, canister drag off) held
        by a stiff speed servo at 0, 3, 6 and 9 cm/s: how the thrust falls with forward speed.

Run from the repository root (the default spec is models/flagellum_merry_go_round.toml).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from prb_swim.engine import metrics  # noqa: E402
from prb_swim.engine.simulate import simulate  # noqa: E402
from prb_swim.engine.spec import load_spec  # noqa: E402
from prb_swim.systems.flagellum import module as flagellum  # noqa: E402
from prb_swim.systems.flagellum import merry_go_round as mg  # noqa: E402

SYNTHETIC = os.path.join("models", "data", "flagellum_mgr_speeds_synthetic.csv")
TRUTH = {"canister_cd": 2.0, "arm_damping": 0.05}


def synthetic(out: str, links: int, noise: float, seed: int, workers: int, truth=TRUTH) -> mg.SpeedData:
    """Table IV's cases at ``truth``, times (1 + noise N(0, 1)) (seeded); written to ``out``."""
    rig = mg.rig_overrides(truth)
    cases = [dict(material=m, fraction=f, links=links, overrides=tuple(rig)) for m, f, _, _ in flagellum.table_iv()]
    t0 = time.perf_counter()
    res = mg.run_cases(cases, workers)
    rng = np.random.default_rng(seed)
    clean = np.array([r.speed for r in res])
    noisy = clean * (1.0 + noise * rng.standard_normal(len(clean)))
    data = mg.SpeedData(path=out, material=tuple(r.material for r in res), fraction=tuple(r.fraction for r in res),
                        speed=tuple(float(v) for v in noisy))
    header = (f"SYNTHETIC merry-go-round speeds [m/s], not a measurement: {mg.SPEC_PATH} with\n"
              + ", ".join(f"{k} = {v:g}" for k, v in truth.items())
              + f" ({', '.join(rig)}), {links} filament links (ABS {mg.RIGID_LINKS}), Table II C_D and C_L,\n"
              f"then x (1 + {noise:g} N(0, 1)), numpy default_rng({seed}).\n"
              f"Regenerate: python scripts/merry_go_round_runs.py synthetic --links {links} --noise {noise:g} "
              f"--seed {seed}\n"
              f"Fit: prb-swim fit speeds {SYNTHETIC} --fit rig --links {links}\n"
              "  --out fits/flagellum_speeds_synthetic_rig.json")
    mg.write_speeds(out, data, header)
    print(f"wrote {out}: {len(data)} speeds in {time.perf_counter() - t0:.0f} s")
    for r, v in zip(res, noisy):
        print(f"  {r.material:<15} {r.fraction:.2f} clean {r.speed:+.5f} noisy {v:+.5f}"
              + ("" if r.steady else f"  ({r.warning})"))
    return data


def sensitivity(workers: int, links=None) -> None:
    """ABS and Dragon Skin 30 at omega_max against R_a, the arm inertia and the motor direction."""
    grid = []
    for radius in (0.3, 0.5):
        for inertia in (0.015, 0.04, 0.1):
            grid.append((radius, inertia, 1))
    grid += [(0.5, 0.04, -1)]
    cases = []
    for mat in ("ABS", "Dragon Skin 30"):
        for radius, inertia, direction in grid:
            cases.append(dict(material=mat, fraction=1.0, direction=direction, links=links,
                              overrides=(f"mount.radius={radius!r}", f"mount.inertia={inertia!r}")))
    t0 = time.perf_counter()
    res = mg.run_cases(cases, workers)
    print("speed at omega_max [m/s] (+ canister first) against the rig's unknowns")
    print(f"  {'material':<15} {'R_a [m]':>7} {'I_arm':>6} {'dir':>4} {'speed':>8} "
          f"{'swing min..max [m/s]':>22}  steady")
    for c, r in zip(cases, res):
        radius = float(c["overrides"][0].split("=")[1])
        inertia = float(c["overrides"][1].split("=")[1])
        late = r.tangential[r.t >= r.window[0]]
        print(f"  {r.material:<15} {radius:7.2f} {inertia:6.3f} {c['direction']:+4d} {r.speed:+8.4f} "
              f"{late.min():+10.3f}..{late.max():+.3f}  {'yes' if r.steady else 'NO: ' + r.warning}")
    print(f"  {len(cases)} simulations on {workers} workers, {time.perf_counter() - t0:.0f} s")


#: the candidates: name -> (figure and its source, arm_speed keywords or a function of the case)
CANDIDATES = {
    "shipped": ("the rig as shipped", {}),
    "instantaneous canister drag": ("the authors' form: the canister's drag on its instantaneous velocity",
                                    {"canister_drag": "instantaneous"}),
    "motor on its torque-speed line": (
        "kv = T_stall / omega_nl = 2.3 N m / 5.34 rad/s = 0.43 N m s/rad (omega_max = 51 r/min at 11.1 V, "
        "001; the MX-28's stall torque ~2.5 N m at 12 V, ~2.3 at 11.1 V, the maker's figure, not in 001)",
        {"overrides": ("motor.kv=0.43",)}),
    "material damping, loss factor 0.1": (
        "each filament joint damped as c = eta k / omega (hysteretic damping of loss factor eta = 0.1, "
        "the order of platinum silicones' tan delta near 1 Hz), instead of the uniform 0.0005 N m s/rad",
        "damping"),
    "skin friction ct = 0.02": (
        "tangential drag ct = 2 C_f, C_f = 1.328 / sqrt(Re_L) = 0.009 (laminar, Re_L = 0.07 m/s x 0.3 m / "
        "1e-6 m^2/s = 2.1e4); 001 neglects shear", {"overrides": ("environment.fluid.ct=0.02",)}),
    "motor turning the other way": ("direction -1 (001 ran both senses and reports the mean)", {"direction": -1}),
    "R_a 0.75 m": ("the arm 1.5x longer, its mass budget's inertia x 2.25 (0.495 kg m^2)",
                   {"overrides": ("mount.radius=0.75", "mount.inertia=0.495")}),
}
LOSS_FACTOR = 0.1


def _damping_overrides(material, fraction, links) -> tuple:
    """The filament's per-joint damping c_i = LOSS_FACTOR k_i / omega (bending and twist) of a case."""
    s = mg.load_rig_spec(None)
    rm = flagellum.prepare(s, mg.case_overrides(s, material, fraction, 1, links))
    m = rm.model
    k = flagellum.filament_index(rm.spec)
    n = rm.spec.segments[k].links
    omega = abs(rm.spec.motor.speed)
    width = len(str(n))
    bend = [LOSS_FACTOR * m.joint(f"hinge_y_{i:0{width + (width < 2)}d}").stiffness[0] / omega
            for i in range(1, n + 1)]
    twist = [LOSS_FACTOR * m.joint(f"twist_{i:0{width + (width < 2)}d}").stiffness[0] / omega
             for i in range(1, n + 1)]
    fmt = ",".join
    return (f"rod.segments.{k}.joint_damping=[{fmt(f'{c:.6g}' for c in bend)}]",
            f"rod.segments.{k}.torsion_damping=[{fmt(f'{c:.6g}' for c in twist)}]")


def candidates(workers: int, links: int, duration: float) -> None:
    """The 16 Table IV cases under each of CANDIDATES; per-case errors and the mean."""
    paper = flagellum.table_iv()
    t0 = time.perf_counter()
    print(f"Table IV cases, {links} filament links (ABS {mg.RIGID_LINKS}), {duration:g} s, errors vs the experiment [%]")
    for name, (why, kw) in CANDIDATES.items():
        cases = []
        for mat, fr, exp, _ in paper:
            c = dict(material=mat, fraction=fr, links=links, duration=duration, initial_speed=exp)
            if kw == "damping":
                if mat != "ABS":
                    c["overrides"] = _damping_overrides(mat, fr, links)
            else:
                c.update(kw)
            cases.append(c)
        res = mg.run_cases(cases, workers)
        err = [100 * (r.speed - exp) / abs(exp) for r, (_, _, exp, _) in zip(res, paper)]
        print(f"{name}: {why}")
        for j, mat in enumerate(flagellum.MATERIALS):
            print(f"  {mat:<15} " + " ".join(f"{e:+6.1f}" for e in err[4 * j:4 * j + 4])
                  + ("" if all(r.steady for r in res[4 * j:4 * j + 4]) else "  (not all steady)"))
        print(f"  mean |error| {np.mean(np.abs(err)):.1f} %; silicones {np.mean(np.abs(err[:12])):.1f} %, "
              f"ABS {np.mean(np.abs(err[12:])):.1f} %")
    print(f"  {len(CANDIDATES) * len(paper)} simulations on {workers} workers, {time.perf_counter() - t0:.0f} s")


SLIDE = os.path.join("models", "flagellum_slide.toml")
TOW_SPEEDS = (0.0, 0.03, 0.06, 0.09)
TOW_CASES = (("Dragon Skin 30", 0.75), ("Dragon Skin 30", 0.85), ("Dragon Skin 30", 1.0), ("Mold Star 30", 0.75),
             ("Mold Star 30", 1.0), ("Smooth-Sil 940", 0.75), ("Smooth-Sil 940", 0.85))


def towed_thrust(material, fraction, speed, links, duration=8.0, settle=3.0, gain=200.0) -> float:
    """The module's mean net force forward [N] with its canister held at ``speed`` [m/s] along the
    slide by a servo (force -gain (v - speed) on the slide, N s/m; 1/e in ~3 ms): the thrust left
    at that speed, the canister's own drag (and the shaft's, the disk's) switched off."""
    s = load_spec(SLIDE)
    ov = flagellum.module_overrides(s, material=material, fraction=fraction, links=links,
                                    extra=["head.cd.0=0.0", "head.disk.cd=0.0", "head.shaft.cd=0.0", "head.cr=0.0"])
    rm = flagellum.prepare(s, ov)
    dof = int(rm.model.joint("slide").dofadr[0])
    sign = 1.0 if -flagellum.module_axis(rm) @ np.asarray(rm.spec.mount.axis, float) > 0 else -1.0
    samples = []

    def servo(m, d):
        f = -gain * (d.qvel[dof] - sign * speed)
        d.qfrc_applied[dof] = f
        samples.append((d.time, f))

    simulate(rm, duration, external=servo)
    t, f = np.array(samples).T
    t0, t1, _ = metrics.cycle_window(t, abs(rm.spec.motor.speed) / (2 * np.pi), settle)
    return float(-sign * f[(t >= t0) & (t < t1)].mean())


def towed(links: int) -> None:
    t0 = time.perf_counter()
    print(f"net thrust [N] on the slide held at {', '.join(f'{v * 100:g}' for v in TOW_SPEEDS)} cm/s "
          f"({links} links, 8 s; canister drag off), its share of the static thrust, and the slope")
    for mat, fr in TOW_CASES:
        th = np.array([towed_thrust(mat, fr, v, links) for v in TOW_SPEEDS])
        slope = np.polyfit(TOW_SPEEDS, th, 1)[0]
        print(f"  {mat:<15} {fr:.2f}  " + " ".join(f"{x:+.4f}" for x in th) + "   share "
              + " ".join(f"{x / th[0]:+.2f}" for x in th[1:]) + f"   dT/dv {slope:+.3f} N s/m")
    print(f"  {len(TOW_CASES) * len(TOW_SPEEDS)} simulations, {time.perf_counter() - t0:.0f} s")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("synthetic")
    s.add_argument("--out", default=SYNTHETIC)
    s.add_argument("--links", type=int, default=6)
    s.add_argument("--noise", type=float, default=0.02)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--workers", type=int, default=1)
    v = sub.add_parser("sensitivity")
    v.add_argument("--workers", type=int, default=1)
    v.add_argument("--links", type=int, default=None)
    c = sub.add_parser("candidates")
    c.add_argument("--workers", type=int, default=2)
    c.add_argument("--links", type=int, default=6)
    c.add_argument("--duration", type=float, default=8.0)
    w = sub.add_parser("towed")
    w.add_argument("--links", type=int, default=6)
    a = p.parse_args(argv)
    if a.cmd == "towed":
        towed(a.links)
    elif a.cmd == "synthetic":
        synthetic(a.out, a.links, a.noise, a.seed, a.workers)
    elif a.cmd == "candidates":
        candidates(a.workers, a.links, a.duration)
    else:
        sensitivity(a.workers, a.links)
    return 0


if __name__ == "__main__":
    sys.exit(main())
