"""The flagellum propeller (000/001): static test, rigs, tables, and their CLI.

The physics claims checked here come out of the simulation, never imposed: the sign of the thrust
(soft modules push, the rigid ABS module pulls: 001 Sec. IV-B/V-A), the vanishing lateral means
over a turn (001 Fig. 9), the mirror symmetry between the two turning directions, and the ordering
of thrust with silicone stiffness. Few links and a few seconds keep them fast.
"""
from __future__ import annotations

import math
import os
import tomllib

import numpy as np
import pytest

from prb_swim.systems.flagellum import module as fl
from prb_swim.engine.build import build
from prb_swim.cli.main import main
from prb_swim.core.errors import InputError
from prb_swim.engine.stability import stable_timestep
from prb_swim.engine import hydro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = os.path.join(ROOT, "models")
DS = os.path.join(MODELS, "flagellum_dragon_skin_30.toml")
FAST = dict(links=6, duration=4.0, settle=1.5)


@pytest.fixture(scope="module")
def static_runs():
    """Static tests at omega_max with Table II coefficients: soft (Dragon Skin 30, Smooth-Sil 940),
    rigid (ABS, 3 links: it barely bends), and Dragon Skin 30 turning the other way."""
    return {
        "ds": fl.static_test(DS, **FAST),
        "ds_rev": fl.static_test(DS, direction=-1, **FAST),
        "ss": fl.static_test(DS, material="Smooth-Sil 940", **FAST),
        "abs": fl.static_test(DS, material="ABS", links=3, duration=3.0, settle=1.0),
    }


def test_lateral_means_vanish_over_whole_turns(static_runs):
    for r in static_runs.values():
        assert r.turns >= 1
        # the lateral force turns with the module (RMS ~0.2-0.7 N); over whole turns its mean is
        # below 1 % of that and far below the axial mean
        assert r.lateral_force < 0.01 * r.lateral_force_rms
        assert r.lateral_force < 0.05 * abs(r.axial_force)
        assert r.lateral_torque < 0.05 * abs(r.axial_torque)
        # the axial torque is the drag's reaction: it opposes the motor's turning direction
        assert np.sign(r.axial_torque) == -r.direction


def test_soft_modules_push_and_the_rigid_module_pulls(static_runs):
    ds, ss, rigid = static_runs["ds"], static_runs["ss"], static_runs["abs"]
    for r in (ds, ss):
        # thrust towards the motor (upwards), opposing the weight: the canister feels less than the
        # module's apparent weight (001 Fig. 9, f_y falls after the transient)
        assert r.thrust > 0.2 * abs(r.weight @ r.axis)
        assert r.axial_force < r.weight @ r.axis
    # the rigid module's thrust adds to its weight (a pulling propeller)
    assert rigid.thrust < -0.2 * abs(rigid.weight @ rigid.axis)
    assert rigid.axial_force > rigid.weight @ rigid.axis
    # the stiffer silicone gives more thrust (001 Fig. 9)
    assert ss.thrust > ds.thrust


def test_stiffer_silicone_more_thrust_at_equal_coefficients():
    """The ordering is the material's doing, not Table II's: with one (C_D, C_L) for all three
    silicones the thrust still rises with Young's modulus."""
    thrust = [fl.static_test(DS, material=m, coefficients_from=(1.1, -0.1), **FAST).thrust
              for m in ("Dragon Skin 30", "Mold Star 30", "Smooth-Sil 940")]
    assert thrust[0] < thrust[1] < thrust[2]


def test_reversed_direction_is_the_mirror_image(static_runs):
    """Turning the other way (with the lift's sign following the rotation) mirrors the run in the
    hook's plane: the same axial force, the opposite axial torque, lateral y components flipped."""
    a, b = static_runs["ds"], static_runs["ds_rev"]
    assert b.cl == pytest.approx(-a.cl)
    scale = np.abs(a.force).max()
    mirror = np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(b.force, a.force * mirror, atol=1e-7 * scale)
    np.testing.assert_allclose(b.torque, -a.torque * mirror, atol=1e-7 * np.abs(a.torque).max())
    assert b.axial_force == pytest.approx(a.axial_force, rel=1e-7)
    assert b.axial_torque == pytest.approx(-a.axial_torque, rel=1e-7)


def test_apparent_weight_against_the_cone_and_cylinder_volumes():
    rm = build(DS)
    hook, fil = rm.spec.segments
    D, d, L = 0.025, 0.002, 0.30
    v_fil = math.pi * L / 12 * (D * D + D * d + d * d)
    v_hook = math.pi * (0.025 / 2) ** 2 * 0.05
    w = ((fil.material.density - 1000.0) * v_fil + (hook.material.density - 1000.0) * v_hook) * 9.81
    assert fl.apparent_weight(rm) @ np.array([0, 0, -1.0]) == pytest.approx(w, rel=2e-3)


def test_tables_and_coefficients():
    t2 = fl.table_ii()
    assert len(t2) == 16 and t2[("Mold Star 30", 0.85)] == (1.1, -0.5)
    assert len(fl.table_iv()) == 16
    assert fl.coefficients("smooth-sil 940", 0.95) == (1.3, -0.05)
    cd, cl = fl.coefficients("Dragon Skin 30", 0.80)          # halfway between 0.75 and 0.85
    assert cd == pytest.approx(1.0) and cl == pytest.approx(-0.35)
    assert fl.motor_speed(1.0, -1) == pytest.approx(-51 * 2 * math.pi / 60)
    with pytest.raises(InputError, match="material"):
        fl.coefficients("Ecoflex", 1.0)
    with pytest.raises(InputError, match="fraction"):
        fl.coefficients("ABS", 0.5)
    with pytest.raises(InputError, match="direction"):
        fl.motor_speed(1.0, 0)


@pytest.mark.parametrize("material", fl.MATERIALS)
def test_module_specs_match_the_tables(material):
    path = os.path.join(MODELS, f"flagellum_{fl.slug(material)}.toml")
    rm = build(path)
    assert fl.filament_material(rm.spec) == material
    cd, cl = fl.coefficients(material, 1.0)
    assert (rm.spec.fluid.cd, rm.spec.fluid.cl) == (cd, cl)
    assert rm.spec.motor.speed == pytest.approx(fl.OMEGA_MAX, rel=1e-6)
    hook, fil = rm.spec.segments
    assert (hook.length, fil.length) == (0.05, 0.30)
    assert fil.section.diameter(0.0) == pytest.approx(0.025) and fil.section.diameter(1.0) == pytest.approx(0.002)
    # the hook's 45 deg pre-curvature over its 50 mm
    with open(path, "rb") as fh:
        raw = tomllib.load(fh)
    assert raw["rod"]["segments"][0]["rest_curvature"][0] * 0.05 == pytest.approx(math.pi / 4, rel=1e-6)


def test_prepare_picks_a_stable_step_for_a_stiff_filament():
    ov = fl.module_overrides(DS, material="ABS", links=16)
    rm = fl.prepare(DS, ov)

    assert rm.model.opt.timestep <= 0.5 * stable_timestep(rm.model, 1.0) + 1e-15
    assert fl.prepare(DS).model.opt.timestep == 1e-4        # a stable spec is left alone


def test_slide_swims_forward_and_rigid_backward():
    soft = fl.swim(os.path.join(MODELS, "flagellum_slide.toml"), links=4, duration=8.0, settle=4.0)
    rigid = fl.swim(os.path.join(MODELS, "flagellum_slide.toml"), material="ABS", links=3, duration=8.0, settle=4.0)
    assert soft.speed > 0.01 and rigid.speed < -0.005
    assert soft.lateral_speed == pytest.approx(0.0, abs=1e-12)   # a slide allows no other motion
    assert soft.settled < 0.05


def test_cli_static_writes_and_rejects_bad_input(tmp_path, capsys):
    out = tmp_path / "static.csv"
    png = tmp_path / "fig9.png"
    rc = main(["flagellum", "static", DS, "--links", "3", "--duration", "2", "--settle", "0.8",
               "--out", str(out), "--plot", str(png)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "thrust" in text and "Dragon Skin 30" in text
    assert out.read_text().startswith("material,fraction,direction")
    assert png.stat().st_size > 10_000
    assert main(["flagellum", "static", DS, "--material", "Unobtainium"]) == 2
    assert "material" in capsys.readouterr().err
    assert main(["flagellum", "static", DS, "--fraction", "0.5"]) == 2
    assert main(["flagellum", "static", str(tmp_path / "missing.toml")]) == 2
    assert main(["flagellum", "slide", DS]) == 2              # a clamped spec cannot swim
    assert main(["flagellum", "static", DS, "--out", str(tmp_path / "no" / "x.csv")]) == 2
    assert not (tmp_path / "no").exists()


def test_hull_rig_moves_in_the_plane_only():
    """The hull mount frees x, y and heading and holds heave, pitch and roll."""
    r = fl.swim(os.path.join(MODELS, "flagellum_free.toml"), links=3, duration=4.0, settle=2.0)
    tr = r.traj
    rm = build(os.path.join(MODELS, "flagellum_free.toml"))
    assert [rm.model.joint(j).name for j in range(3)] == ["slide_x", "slide_y", "yaw"]
    np.testing.assert_allclose(tr.head_pos[:, 2], tr.head_pos[0, 2], atol=1e-12)
    # the canister's axis stays horizontal (no pitch), whatever its heading
    ax = np.array([_axis(q) for q in tr.head_quat])
    np.testing.assert_allclose(ax[:, 2], 0.0, atol=1e-9)
    assert r.speed > 0.02


def _axis(q):
    import mujoco

    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, float))
    return m.reshape(3, 3)[:, 0]


# --------------------------------------------------------------------------------------------------
# The canister block (the authors' SoRoSim code) against a slow reference

def _free_canister(rot="linear"):
    """The Dragon Skin 30 module spec with the canister free (a free joint) and the motor still."""
    return build(DS, ["mount.type=free", f"head.rotational_drag={rot}", "rod.segments.1.links=2"])


@pytest.mark.parametrize("rot", ["linear", "angular"])
def test_canister_block_matches_a_slow_reference_over_a_velocity_grid(rot):
    import mujoco

    rm = _free_canister(rot)
    m, d = rm.model, mujoco.MjData(rm.model)
    ff = hydro.FluidForces(rm)
    hid = rm.body_id("head")
    head = rm.spec.head
    rho, R, L, C = 1000.0, 0.035, 0.07, 2.5
    # the authors' block written out from DragLiftMatrix.m: 0.5 rho diag(C A_su R^3, C A_la R^3,
    # C A_la R^3, C A_fr, C A_la, C A_la), applied as -D |v| eta (CustomExtForce.m)
    a_fr, a_la, a_su = math.pi * R * R, 2 * R * L, 2 * math.pi * R * R + 2 * math.pi * R * L
    D = 0.5 * rho * np.diag([C * a_su * R ** 3, C * a_la * R ** 3, C * a_la * R ** 3, C * a_fr, C * a_la, C * a_la])
    assert head.cd == (C, C, C) and head.cr == C
    # the head's own element only: the rod, shaft and disk elements switched off
    fe = ff.fe
    keep = np.zeros(fe.n, bool)
    keep[np.flatnonzero((fe.body == hid) & np.all(fe.pos == 0, axis=1))] = True
    assert keep.sum() == 1
    only = hydro.FluidElements(body=fe.body[keep], pos=fe.pos[keep], quad=fe.quad[keep], lin=fe.lin[keep],
                               rquad=fe.rquad[keep], rlin=fe.rlin[keep], couple_body=fe.couple_body[:0],
                               couple_arm=fe.couple_arm[:0], couple_mass=fe.couple_mass[:0])
    ffo = hydro.FluidForces(rm, fe=only)
    ffo.axial = None                            # the axial added-mass correction is tested below
    rng = np.random.default_rng(3)
    grid = [(v, w) for v in (0.0, 0.02, 0.1, 0.4) for w in (0.0, 0.3, 2.0)]
    for vs, ws in grid:
        d.qpos[:] = rm.model.qpos0
        d.qpos[3:7] = rng.normal(size=4) / np.linalg.norm(rng.normal(size=4) + 1e-9)
        d.qpos[3:7] /= np.linalg.norm(d.qpos[3:7])
        d.qvel[:] = 0.0
        v_dir, w_dir = rng.normal(size=3), rng.normal(size=3)
        d.qvel[0:3] = vs * v_dir / np.linalg.norm(v_dir)          # free joint: world linear velocity
        d.qvel[3:6] = ws * w_dir / np.linalg.norm(w_dir)          # body-frame angular velocity
        mujoco.mj_forward(m, d)
        got = ffo.generalized(d)
        # slow reference: the head's twist in its frame by mj_jac, the block, and J^T back
        p = d.xpos[hid]
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jp, jr, p, hid)
        Rm = d.xmat[hid].reshape(3, 3)
        v, w = Rm.T @ (jp @ d.qvel), Rm.T @ (jr @ d.qvel)
        speed = np.linalg.norm(v) if rot == "linear" else None
        eta = np.concatenate([w, v])
        if rot == "linear":
            F = -D @ eta * speed
        else:                                   # ours: |w| on the rotational rows
            F = np.concatenate([-np.linalg.norm(w) * (D[:3, :3] @ w), -np.linalg.norm(v) * (D[3:, 3:] @ v)])
        want = jr.T @ (Rm @ F[:3]) + jp.T @ (Rm @ F[3:])
        assert np.allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max() + 1e-15), (vs, ws)


def test_shaft_and_disk_blocks_at_the_canister_face():

    rm = build(DS)
    head = rm.spec.head
    blocks = hydro.appendage_blocks(1000.0, head)
    assert len(blocks) == 2
    (st, sr), (dt, dr) = blocks
    ls, ds_, cd, ct = head.shaft
    assert np.allclose(st, 0.5 * 1000 * np.array([ct * 2 * math.pi * ds_ / 2 * ls, cd * ds_ / 2 * ls, cd * ds_ / 2 * ls]))
    assert np.all(sr == 0)
    dd, t, cdd = head.disk
    assert math.isclose(dt[0], 0.5 * 1000 * cdd * math.pi * (dd / 2) ** 2)       # the disk faces the axial flow
    assert math.isclose(dt[1], 0.5 * 1000 * cdd * dd * t)
    fe = hydro.elements(rm)
    hid = rm.body_id("head")
    face = np.flatnonzero((fe.body == hid) & (fe.pos[:, 0] > 0))
    assert len(face) == 2 and np.allclose(fe.pos[face, 0], head.length / 2)
    # rotational rows on the |v| columns (the authors' form)
    assert np.all(fe.rquad[face, :3] == 0)


# --------------------------------------------------------------------------------------------------
# Axial added mass

def test_axial_added_mass_correction_is_the_rate_of_the_axial_fluid_momentum():
    """The kernel's force m_a d/dt[(x . v) x] at each link com against a finite difference of that
    momentum along a short free run (the exact accelerations, from mj_forward)."""
    import mujoco

    rm = build(DS, ["mount.type=free", "rod.segments.1.links=3"])
    ax = hydro.axial_added_mass(rm)
    assert ax is not None and len(ax.body) == sum(bi.added_mass > 0 for bi in rm.inertias)
    m, d = rm.model, mujoco.MjData(rm.model)
    rng = np.random.default_rng(0)
    d.qvel[:] = rng.normal(size=m.nv) * 0.5
    d.qpos[7:] = rng.normal(size=m.nq - 7) * 0.2
    mujoco.mj_forward(m, d)
    qacc = d.qacc.copy()
    got = np.zeros(m.nv)
    ax.apply(d, got, qacc=qacc)

    def axial_momentum(q, qv):
        dd = mujoco.MjData(m)
        dd.qpos[:], dd.qvel[:] = q, qv
        mujoco.mj_forward(m, dd)
        out = []
        for b, p, ma in zip(ax.body, ax.pos, ax.mass):
            R = dd.xmat[b].reshape(3, 3)
            pt = dd.xpos[b] + R @ p
            jp = np.zeros((3, m.nv))
            mujoco.mj_jac(m, dd, jp, None, pt, b)
            x = R[:, 0]
            out.append((ma * (x @ (jp @ qv)) * x, jp))
        return out

    h = 1e-6
    qp, qm = np.zeros(m.nq), np.zeros(m.nq)
    mujoco.mj_integratePos(m, qp := d.qpos.copy(), d.qvel, h)
    mujoco.mj_integratePos(m, qm := d.qpos.copy(), d.qvel, -h)
    plus = axial_momentum(qp, d.qvel + h * qacc)
    minus = axial_momentum(qm, d.qvel - h * qacc)
    now = axial_momentum(d.qpos.copy(), d.qvel.copy())
    want = np.zeros(m.nv)
    for (pp, _), (mm, _), (_, jp) in zip(plus, minus, now):
        want += jp.T @ ((pp - mm) / (2 * h))
    assert np.allclose(got, want, rtol=1e-5, atol=1e-7 * np.abs(want).max())


def test_rigid_cone_turning_steadily_gets_no_axial_correction():
    """x . v = 0 on a rigid cone spinning about its motor axis: the exact correction vanishes (the
    bare m_a (x . a) x would push along the axis)."""
    import mujoco

    rm = build(os.path.join(MODELS, "flagellum_abs.toml"), ["rod.segments.1.links=3"])
    ax = hydro.axial_added_mass(rm)
    m, d = rm.model, mujoco.MjData(rm.model)
    d.qvel[int(m.joint("motor").dofadr[0])] = 5.34
    mujoco.mj_forward(m, d)
    q = np.zeros(m.nv)
    ax.apply(d, q, qacc=np.zeros(m.nv))        # steady: no joint acceleration
    assert np.abs(q).max() < 1e-12
