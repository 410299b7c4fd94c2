"""MuJoCo's native fluid model against our callback, and the callback's installation contract.

What MuJoCo computes (engine_passive.c, mj_inertiaBoxFluidModel / mj_ellipsoidFluidModel, and the
"Fluid forces" chapter of its documentation), for each body (inertia box) or each geom with
``fluidshape="ellipsoid"``, at the body com / geom centre, in its frame:

* inertia box: box sides ``b_i = sqrt(6 (I_j + I_k - I_i) / m)`` from the body's mass and principal
  inertia; quadratic drag ``f_i = -0.5 rho b_j b_k |v_i| v_i`` on each axis, viscous drag
  ``-3 pi mu d v`` with ``d = (b_0 + b_1 + b_2) / 3`` (torque ``-pi d^3 mu w``), quadratic torque
  ``-rho b_i (b_j^4 + b_k^4) |w_i| w_i / 64``.
* ellipsoid (semi-axes a >= b >= c of the geom; a box geom's are its half sizes): drag
  ``-(3 pi mu D + rho |v| (0.5 A_proj + 0.25 (A_max - A_proj))) v`` with ``D = 2/3 (a + b + c)``,
  ``A_max = pi a b`` and ``A_proj`` the area projected along v (default blunt 0.5, slender 0.25
  coefficients), plus Kutta and Magnus lift and the velocity-only added-mass terms (its
  acceleration terms are disabled in the source).

mujoco 4 keeps the native fluid force in ``d.qfrc_fluid`` and adds it into ``qfrc_passive`` with
the springs, dampers and gravity compensation (checked in ``test_native_force_field``); our
callback adds into ``qfrc_passive`` only.

Where the laws coincide (tested below, on a rigid strip translated along a principal axis):

* inertia box vs our "drag" law with cd = 1: our builder gives every body explicit inertias of a
  uniform strip and, on the native path, no added mass, so each body's equivalent box *is* its
  piece of strip (length x width x thickness). Broadside (along z) both give 0.5 rho w L v^2, edge
  on (along y) both 0.5 rho t L v^2.
* ellipsoid vs "drag" with cd = pi/4: broadside, A_proj = A_max = pi (L/2)(w/2) = (pi/4) L w and
  the slender term vanishes. Edge-on the ellipsoid's slender term adds 0.25 rho (A_max - A_proj):
  it matches cd = pi/4 only with the slender coefficient set to 0.
* viscous: both native models give a box body ``pi mu (L_b + w + t)`` per body (box mean size or
  ellipsoid D, they agree for a box geom), isotropic. Our custom "stokes" law is per length, so it
  matches only when every body has the same length: a one-link rod (two bodies of L/2) with
  ``cn = ct_linear = 2 pi mu (L/2 + w + t) / L``.

Where they do not coincide (not tested as agreement): axial motion (native: face drag 0.5 rho w t
v^2 per body, independent of its length; ours: skin friction along the length), oblique motion
(our normal drag is anisotropic, MuJoCo's quadratic drag always points along -v), any rotation
(native lumps each body into one force at its com plus a torque; ours integrates along the link
with Gauss points), and added mass (refused on the native path).
"""
from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
import pytest

from prb_swim.engine import hydro
from prb_swim.engine.build import build
from prb_swim.core.errors import SimulationDiverged, SpecError
from prb_swim.engine.simulate import simulate
from prb_swim.engine.stability import stable_timestep

L, W, T = 0.2, 0.02, 0.001          # strip length, width (local y), thickness (local z) [m]
RHO_S, RHO_W, MU = 1850.0, 1000.0, 0.0009
G = 9.81


# ------------------------------------------------------------------------------------------ helpers
def strip_spec(fluid: dict, *, links: int = 4, mount: dict | None = None, gravity=(0.0, 0.0, 0.0),
               density: float = RHO_S, motor: dict | None = None, timestep: float = 1e-4, **rod) -> dict:
    spec = {"name": "strip",
            "rod": {"length": L, "links": links,
                    "section": {"shape": "rectangle", "width": W, "thickness": T},
                    "material": {"youngs_modulus": 2e10, "density": density}, **rod},
            "mount": mount or {"type": "free"},
            "environment": {"gravity": list(gravity), "fluid": fluid},
            "simulation": {"timestep": timestep, "sample_rate": 1000.0}}
    if motor is not None:
        spec["motor"] = motor
    return spec


def native(shape="inertia", density=RHO_W, viscosity=0.0):
    return {"model": "mujoco", "density": density, "viscosity": viscosity, "added_mass": False, "shape": shape}


def drag(cd=1.0, added_mass=False, **kw):
    return {"model": "drag", "density": RHO_W, "cd": cd, "added_mass": added_mass, **kw}


def drop_carriage_mass(rm):
    """Make the free mount's carriage massless in the compiled model.

    The spec's carriage is a point carrier of 1e-6 kg with a 1e-12 kg m^2 inertia; MuJoCo's inertia
    box of that is a 2.4 mm cube whose drag (0.15 % of the strip's broadside drag) and unbuoyed
    weight would pollute an exact comparison. MuJoCo's fluid model skips bodies lighter than
    mjMINVAL, and the free joint's mass matrix is the whole subtree's, so a massless carriage is
    well posed. Applied to both paths so their models stay identical.
    """
    rm.model.body_mass[rm.body_id("carriage")] = 0.0
    return rm


def rotation(seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=4)
    q /= np.linalg.norm(q)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return q, R.reshape(3, 3)


def translated(rm, v_local, seed=None):
    """Forwarded MjData of a free-mounted straight rod translating rigidly at ``v_local`` (rod frame)."""
    m = rm.model
    d = mujoco.MjData(m)
    R = np.eye(3)
    if seed is not None:
        q, R = rotation(seed)
        d.qpos[3:7] = q
    d.qvel[0:3] = R @ np.asarray(v_local, float)   # free joint: world-frame linear velocity
    mujoco.mj_forward(m, d)
    return d


def rel_err(a, b) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.fixture(autouse=True)
def _restore_passive_callback():
    """The passive callback is process-global: put back whatever was installed before each test
    (some tests install a sentinel on purpose; each asserts what simulate() left itself)."""
    before = mujoco.get_mjcb_passive()
    yield
    mujoco.set_mjcb_passive(before)


# ------------------------------------------------------------------ 1. where native and ours coincide
def test_native_force_field():
    """mujoco 4 puts the native fluid force in qfrc_fluid and sums it into qfrc_passive."""
    rm = build(strip_spec(native(viscosity=MU), gravity=(0, 0, -G)))
    d = translated(rm, [0.1, -0.2, 0.3], seed=1)
    assert np.max(np.abs(d.qfrc_fluid)) > 1e-3
    parts = d.qfrc_spring + d.qfrc_damper + d.qfrc_gravcomp + d.qfrc_fluid
    # Same terms summed in another order: rounding only.
    np.testing.assert_allclose(d.qfrc_passive, parts, rtol=0, atol=1e-14)
    # Our callback path leaves MuJoCo's fluid model off.
    rc = build(strip_spec(drag(), gravity=(0, 0, -G)))
    assert rc.model.opt.density == 0 and rc.model.opt.viscosity == 0
    assert not np.any(translated(rc, [0.1, -0.2, 0.3]).qfrc_fluid)


def test_inertia_box_equals_strip_geometry():
    """Explicit uniform-strip inertias without added mass: each body's equivalent box is its piece."""
    rm = build(strip_spec(native()))
    geo = rm.geometry
    ends = np.append(geo.s_body_start[1:], L)
    for k, name in enumerate(rm.body_names):
        b = rm.body_id(name)
        I, m = rm.model.body_inertia[b], rm.model.body_mass[b]
        box = [math.sqrt(6 * (I[(i + 1) % 3] + I[(i + 2) % 3] - I[i]) / m) for i in range(3)]
        # Rounding only, amplified by the cancellation I_x + I_y - I_z ~ m t^2 out of terms ~ m L^2.
        np.testing.assert_allclose(box, [ends[k] - geo.s_body_start[k], W, T], rtol=1e-9)


@pytest.mark.parametrize("seed", [None, 7], ids=["aligned", "rotated"])
@pytest.mark.parametrize("axis,speed,face", [(2, 0.3, W), (2, -1.1, W), (1, 0.7, T), (1, -0.25, T)],
                         ids=["broadside+", "broadside-", "edge+", "edge-"])
def test_inertia_box_quadratic_drag_equals_drag_law(axis, speed, face, seed):
    """Inertia-box quadratic drag (viscosity 0) == our drag law at cd = 1, along y and z."""
    nat = drop_carriage_mass(build(strip_spec(native())))
    ours = build(strip_spec(drag(cd=1.0)))
    v = np.zeros(3)
    v[axis] = speed
    dn, dc = translated(nat, v, seed), translated(ours, v, seed)
    q_nat = dn.qfrc_fluid.copy()
    q_ours = hydro.FluidForces(ours).generalized(dc)
    # Same law, same areas, same points of action (a uniform body's centroid): rounding only.
    assert rel_err(q_ours, q_nat) < 1e-9
    # Both against the closed form: the free joint's force is the world resultant.
    R = np.eye(3) if seed is None else rotation(seed)[1]
    f = R @ (-0.5 * RHO_W * face * L * abs(speed) * v)
    np.testing.assert_allclose(q_nat[0:3], f, rtol=0, atol=1e-12 * np.abs(f).max())


def test_inertia_box_axial_is_face_drag():
    """Axial motion: MuJoCo's box drag is 0.5 rho w t v^2 per body, whatever its length (our law is
    skin friction along the length instead: the two do not coincide, so only MuJoCo's closed form is
    checked, confirming our reading of its formula)."""
    nat = drop_carriage_mass(build(strip_spec(native())))
    d = translated(nat, [0.4, 0, 0])
    n_bodies = len(nat.body_names)
    assert d.qfrc_fluid[0] == pytest.approx(-0.5 * RHO_W * W * T * 0.16 * n_bodies, rel=1e-9)


@pytest.mark.parametrize("shape", ["inertia", "ellipsoid"])
@pytest.mark.parametrize("seed", [None, 3])
def test_viscous_drag_equals_custom_stokes(shape, seed):
    """Native viscous drag (density 0) == custom "stokes" with matching per-length coefficients.

    One link: both bodies are L/2 long, so the native per-body coefficient pi mu (L/2 + w + t)
    is one per-length value 2 pi mu (L/2 + w + t) / L. Native viscous drag is isotropic, so any
    translation direction must agree."""
    c = 2 * math.pi * MU * (L / 2 + W + T) / L
    nat = drop_carriage_mass(build(strip_spec(native(shape, density=0.0, viscosity=MU), links=1)))
    ours = build(strip_spec({"model": "stokes", "preset": "custom", "cn": c, "ct_linear": c,
                             "viscosity": MU, "density": 0.0, "added_mass": False}, links=1))
    v = np.array([0.12, -0.31, 0.27])
    dn, dc = translated(nat, v, seed), translated(ours, v, seed)
    q_nat = dn.qfrc_fluid.copy()
    q_ours = hydro.FluidForces(ours).generalized(dc)
    assert rel_err(q_ours, q_nat) < 1e-9
    R = np.eye(3) if seed is None else rotation(seed)[1]
    np.testing.assert_allclose(q_nat[0:3], -2 * math.pi * MU * (L / 2 + W + T) * (R @ v), rtol=1e-9)


@pytest.mark.parametrize("seed", [None, 5])
@pytest.mark.parametrize("speed", [0.3, -0.8])
def test_ellipsoid_broadside_equals_drag_law(speed, seed):
    """Ellipsoid model broadside == our drag law at cd = pi/4 (blunt drag on the ellipse pi a b)."""
    nat = drop_carriage_mass(build(strip_spec(native("ellipsoid"))))
    ours = build(strip_spec(drag(cd=math.pi / 4)))
    dn, dc = translated(nat, [0, 0, speed], seed), translated(ours, [0, 0, speed], seed)
    assert rel_err(hydro.FluidForces(ours).generalized(dc), dn.qfrc_fluid) < 1e-9


def test_ellipsoid_edge_on_needs_zero_slender_drag():
    """Edge-on (along y) the ellipsoid's slender term breaks the match; without it cd = pi/4 holds.

    Checked: MuJoCo's edge-on force is its closed form 0.25 rho pi a (b + c) v^2 per geom (a = the
    body's half length, b = w/2, c = t/2); with the slender coefficient (geom_fluid[2]) zeroed it
    equals our law with cd = pi/4."""
    nat = drop_carriage_mass(build(strip_spec(native("ellipsoid"))))
    ours = build(strip_spec(drag(cd=math.pi / 4)))
    v = [0, 0.6, 0]
    dn = translated(nat, v)
    half = 0.5 * sum(ends - start for start, ends in zip(nat.geometry.s_body_start,
                                                         np.append(nat.geometry.s_body_start[1:], L)))
    expected = -0.25 * RHO_W * math.pi * half * (W / 2 + T / 2) * 0.36
    assert dn.qfrc_fluid[1] == pytest.approx(expected, rel=1e-9)
    q_ours = hydro.FluidForces(ours).generalized(translated(ours, v))
    assert rel_err(q_ours, dn.qfrc_fluid) > 0.5          # default coefficients: no match
    m = nat.model
    rod_geoms = m.geom_fluid[:, 0] > 0
    m.geom_fluid[rod_geoms, 2] = 0.0                        # slender_drag_coef
    assert rel_err(q_ours, translated(nat, v).qfrc_fluid) < 1e-9


@pytest.mark.parametrize("shape,cd", [("inertia", 1.0), ("ellipsoid", math.pi / 4)])
def test_terminal_velocity_native_equals_callback(shape, cd):
    """A strip falling broadside in water reaches the same terminal speed on both paths.

    No added mass (the native path has none), buoyancy by gravcomp on both. Closed form:
    0.5 rho cd w v^2 = (rho_s - rho_w) t g per area; tau = v_t / g' ~ 0.03 s, so after 0.3 s the
    tanh approach is complete to ~1e-8."""
    spec_n = strip_spec(native(shape), gravity=(0, 0, -G))
    spec_c = strip_spec(drag(cd=cd), gravity=(0, 0, -G))
    v = {}
    for name, spec in (("native", spec_n), ("callback", spec_c)):
        tr = simulate(drop_carriage_mass(build(spec)), 0.3)
        v[name] = tr.qvel[-1, 2]
        # It fell flat: uniform loads keep the rod straight and level (measured ~1e-17 m).
        assert np.ptp(tr.link_pos[-1, :, 2]) < 1e-9
    v_t = math.sqrt(2 * (RHO_S - RHO_W) * T * G / (RHO_W * cd))
    assert v["native"] < 0 and v["callback"] < 0
    assert abs(v["callback"] / v["native"] - 1) < 0.01     # the brief's tolerance (measured ~1e-9)
    assert abs(-v["native"] / v_t - 1) < 1e-3               # closed form; margin for the tanh tail
    assert abs(-v["callback"] / v_t - 1) < 1e-3


# ------------------------------------------------------------------------- 2. native-path buoyancy
@pytest.mark.parametrize("rho_s", [RHO_W, RHO_S])
def test_native_buoyancy_is_gravcomp(rho_s):
    """Native path: buoyancy rho_w V g through gravcomp, so the net gravity load is (1 - rho_w/rho_s)
    of the vacuum one, zero for a rod of the fluid's density."""
    rm = build(strip_spec(native(viscosity=MU), mount={"type": "clamped"}, gravity=(0, 0, -G),
                          density=rho_s))
    m = rm.model
    rod = [rm.body_id(n) for n in rm.body_names]
    np.testing.assert_allclose(m.body_gravcomp[rod], RHO_W / rho_s, rtol=1e-12)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    weight = -d.qfrc_bias                                  # at rest: the generalised weight
    assert np.max(np.abs(weight)) > 1e-4
    np.testing.assert_allclose(d.qfrc_gravcomp, RHO_W / rho_s * (-weight), rtol=1e-12, atol=1e-18)
    # Net load (1 - rho_w / rho_s) of the weight; for the neutral rod that is 0 up to rounding.
    np.testing.assert_allclose(weight + d.qfrc_gravcomp, (1 - RHO_W / rho_s) * weight, rtol=1e-12,
                               atol=1e-14 * np.max(np.abs(weight)))


def test_native_neutral_rod_stays_put():
    """A cantilever of the fluid's density does not sag in native-path water; in vacuum it does
    (static tip deflection q L^4 / 8 EI ~ 1.2 mm, so it swings by that order)."""
    def tip_travel(fluid, mount):
        tr = simulate(strip_spec(fluid, mount=mount, gravity=(0, 0, -G), density=RHO_W), 0.1)
        return np.max(np.abs(tr.tip_pos - tr.tip_pos[0])), tr

    travel, _ = tip_travel(native(viscosity=MU), {"type": "clamped"})
    vacuum, _ = tip_travel({"model": "none"}, {"type": "clamped"})
    assert vacuum > 1e-4
    assert travel < 1e-12                                  # rounding only (forces cancel to ~1e-20 N)
    # Free rod (massless carriage): neutrally buoyant, it neither sinks nor rises.
    rm = drop_carriage_mass(build(strip_spec(native(viscosity=MU), gravity=(0, 0, -G), density=RHO_W)))
    tr = simulate(rm, 0.1)
    assert np.max(np.abs(tr.qvel)) < 1e-12


# ------------------------------------------------------------- 3. callback install / restore contract
def flapping(fluid, links=4, timestep=1e-4):
    return strip_spec(fluid, links=links, mount={"type": "hinge"}, gravity=(0, 0, -G),
                      motor={"control": "position", "kp": 2.0, "kv": 0.01, "amplitude_deg": 20.0,
                             "frequency": 4.0}, timestep=timestep)


def other_model():
    return mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>")


class Sentinel:
    """A previously installed Python passive callback that records which models it saw.

    Models are built *before* it is installed: with any Python passive callback installed, MuJoCo's
    compiler fails ("engine error: Python exception raised", google-deepmind/mujoco#1376, still so
    in 4.0.1) because compiling runs mj_forward on an internal mjData the bindings cannot wrap.
    """

    def __init__(self):
        self.models = []

    def __call__(self, m, d):
        self.models.append(m)


@pytest.mark.parametrize("with_sentinel", [False, True], ids=["none-before", "sentinel-before"])
def test_callback_installed_only_while_simulating(with_sentinel):
    rm = build(flapping(drag(added_mass=True)))
    # simulate() steps a copy with gravcomp moved into the kernel (hydro.runtime)
    ref = hydro.FluidForces(rm, take_gravcomp=True)
    om = other_model()
    od = mujoco.MjData(om)
    seen = []
    prev = Sentinel() if with_sentinel else None
    mujoco.set_mjcb_passive(prev)

    def hook(m, d):
        cb = mujoco.get_mjcb_passive()
        seen.append(cb)
        if len(seen) == 3:
            # The installed callback adds exactly hydro's generalised force to qfrc_passive.
            d2 = copy.copy(d)
            mujoco.mj_forward(m, d2)
            base = d2.qfrc_spring + d2.qfrc_damper + d2.qfrc_gravcomp
            gen = ref.generalized(d2)
            assert np.max(np.abs(gen)) > 0
            np.testing.assert_allclose(d2.qfrc_passive, base + gen, rtol=0,
                                       atol=1e-12 * np.max(np.abs(d2.qfrc_passive)))
            # Another model stepped meanwhile goes to the previous callback.
            mujoco.mj_step(om, od)

    simulate(rm, 0.005, external=hook)
    assert mujoco.get_mjcb_passive() is prev
    assert seen and all(cb is not None and cb is not prev for cb in seen)
    assert all(cb is seen[0] for cb in seen)
    if with_sentinel:
        assert not any(mm is rm.model for mm in prev.models)   # never called for our model
        assert any(mm is om for mm in prev.models)              # chained for the other one


@pytest.mark.parametrize("with_sentinel", [False, True], ids=["none-before", "sentinel-before"])
def test_callback_restored_when_external_raises(with_sentinel):
    rm = build(flapping(drag(added_mass=True)))
    prev = Sentinel() if with_sentinel else None
    mujoco.set_mjcb_passive(prev)
    steps = []

    def hook(m, d):
        steps.append(d.time)
        if len(steps) == 5:
            raise RuntimeError("hook failed")

    with pytest.raises(RuntimeError, match="hook failed"):
        simulate(rm, 0.01, external=hook)
    assert len(steps) == 5
    assert mujoco.get_mjcb_passive() is prev
    if with_sentinel:
        assert prev.models == []


@pytest.mark.parametrize("with_sentinel", [False, True], ids=["none-before", "sentinel-before"])
def test_callback_restored_when_simulation_diverges(with_sentinel):
    spec = strip_spec(drag(added_mass=True), links=10, mount={"type": "clamped"}, timestep=5e-3)
    spec["rod"]["length"] = 0.1
    spec["rod"]["section"]["width"] = 0.01
    spec["simulation"]["initial_joint_angles"] = [0.01] * 10
    rm = build(spec)
    assert stable_timestep(rm.model, 1.0) < 5e-3 / 10       # precondition: far past the stable step
    prev = Sentinel() if with_sentinel else None
    mujoco.set_mjcb_passive(prev)
    with pytest.raises(SimulationDiverged):
        simulate(rm, 0.5)
    assert mujoco.get_mjcb_passive() is prev
    if with_sentinel:
        assert not any(mm is rm.model for mm in prev.models)


def test_fluid_then_vacuum_equals_fresh_vacuum():
    """A fluid run leaves nothing behind: the vacuum run after it is bitwise a fresh one."""
    vac = flapping({"model": "none"})
    fresh = simulate(vac, 0.05)
    wet = simulate(flapping(drag(added_mass=True)), 0.05)
    after = simulate(vac, 0.05)
    for name in ("qpos", "qvel", "base_force", "base_torque", "motor_torque", "tip_pos"):
        assert np.array_equal(getattr(after, name), getattr(fresh, name)), name
    # ... and the fluid run did feel the fluid (the callback was active).
    assert np.max(np.abs(wet.tip_pos - fresh.tip_pos)) > 1e-4


# ------------------------------------------------------------------------------- 4. spec refusal
def test_native_fluid_with_added_mass_is_refused():
    spec = strip_spec({"model": "mujoco", "density": RHO_W, "added_mass": True})
    with pytest.raises(SpecError) as info:
        build(spec)
    assert info.value.key == "environment.fluid.added_mass"
    assert "environment.fluid.added_mass" in str(info.value)
    with pytest.raises(SpecError, match="environment.fluid.added_mass"):
        simulate(spec, 0.01)
    # The native default (no added mass) builds.
    assert build(strip_spec({"model": "mujoco", "density": RHO_W})).model.opt.density == RHO_W


# ------------------------------------------------------------------------------- 5. determinism
@pytest.mark.parametrize("fluid", [drag(added_mass=True, cl=0.3), native("ellipsoid", viscosity=MU)],
                         ids=["callback", "native-ellipsoid"])
def test_same_spec_twice_is_bitwise_identical(fluid):
    spec = flapping(fluid)
    a, b = simulate(spec, 0.05), simulate(spec, 0.05)
    for name in ("t", "qpos", "qvel", "base_force", "base_torque", "motor_torque", "link_quat"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


# -------------------------------------------------- the compiled paths reproduce the Python twin
KERNEL_CASES = {
    "drag-lift-free": strip_spec(drag(added_mass=True, cl=0.4, ct=0.02), links=5, gravity=(0, 0, -G)),
    "stokes-rft-spatial-torsion": {
        "rod": {"length": 0.1, "links": 4, "section": {"shape": "circle", "base_diameter": 0.004,
                                                       "tip_diameter": 0.002},
                "material": {"youngs_modulus": 1e6, "density": 1100.0}, "bending": "spatial",
                "torsion": True},
        "mount": {"type": "gantry"},
        "environment": {"gravity": [0, 0, -G], "fluid": {"model": "stokes", "viscosity": 1.0}}},
    "drag-head-offset-com": {
        "rod": {"length": 0.1, "links": 3, "section": {"shape": "circle", "diameter": 0.003},
                "material": {"youngs_modulus": 1e6, "density": 1100.0}},
        "head": {"shape": "ellipsoid", "length": 0.04, "diameter": 0.02, "mass": 0.012,
                 "com": [0.002, 0.0, -0.003], "cr": 1.0},
        "mount": {"type": "free"},
        "environment": {"gravity": [0, 0, -G], "fluid": {"model": "drag", "cd": 1.1, "cl": 0.2}}},
}


@pytest.mark.parametrize("case", list(KERNEL_CASES))
def test_compiled_kernel_paths_equal_python_twin(case):
    """The dispatcher kernel, the packed hot path (apply / callback) and hydro.kernel_py agree
    bit for bit on random states (same operations in the same order, no fast-math)."""
    rm = build(KERNEL_CASES[case])
    m = rm.model
    ff = hydro.FluidForces(rm)
    if case == "drag-head-offset-com":
        assert ff.fe.couple_body.size > 0
    rng = np.random.default_rng(42)
    d = mujoco.MjData(m)
    cb = ff.callback(None)
    for trial in range(5):
        d.qpos[:] = m.qpos0 + 0.3 * rng.normal(size=m.nq)
        mujoco.mj_normalizeQuat(m, d.qpos)
        d.qvel[:] = rng.normal(size=m.nv)
        mujoco.mj_forward(m, d)
        q_py = np.zeros(m.nv)
        ff.apply(d, q_py, kernel=hydro.kernel_py)
        w_py = ff.wrench.copy()
        q_jit = ff.generalized(d)
        assert np.array_equal(q_jit, q_py) and np.array_equal(ff.wrench, w_py)
        d.qfrc_passive[:] = 0.0
        ff.apply(d)                                        # hot path (packed when numba is present)
        assert np.array_equal(d.qfrc_passive, q_py) and np.array_equal(ff.wrench, w_py)
        d.qfrc_passive[:] = 0.0
        cb(m, d)
        assert np.array_equal(d.qfrc_passive, q_py)
        assert np.max(np.abs(q_py)) > 0
    if hydro.numba is not None:
        assert ff._packed is not None                      # the hot path really was the packed one


def test_hot_path_follows_the_bound_mjdata():
    """Rebinding between MjData (and replacing the fluid elements) never uses stale addresses:
    every call equals the Python twin on that call's own MjData."""
    rm = build(KERNEL_CASES["drag-lift-free"])
    m = rm.model
    ff = hydro.FluidForces(rm)
    cb = ff.callback(None)
    rng = np.random.default_rng(1)
    datas = []
    for _ in range(2):
        d = mujoco.MjData(m)
        d.qpos[:] = m.qpos0 + 0.2 * rng.normal(size=m.nq)
        mujoco.mj_normalizeQuat(m, d.qpos)
        d.qvel[:] = rng.normal(size=m.nv)
        mujoco.mj_forward(m, d)
        datas.append(d)
    expected = []
    for d in datas:
        q = np.zeros(m.nv)
        ff.apply(d, q, kernel=hydro.kernel_py)
        expected.append(q)
    for order in ([0, 0, 0, 1, 1, 1, 0, 1, 0, 0], [1, 0, 1, 0]):
        for k in order:
            datas[k].qfrc_passive[:] = 0.0
            cb(m, datas[k])
            assert np.array_equal(datas[k].qfrc_passive, expected[k])
    # Replacing an element array (a new buffer, the old one freed) is picked up at the next binding,
    # by the dispatcher call and by the packed path after it.
    ff.fe.quad = 2.0 * ff.fe.quad
    for k in (1, 1, 1, 0, 0):
        q = np.zeros(m.nv)
        ff.apply(datas[k], q, kernel=hydro.kernel_py)
        datas[k].qfrc_passive[:] = 0.0
        cb(m, datas[k])
        assert np.array_equal(datas[k].qfrc_passive, q)
        assert np.array_equal(q, 2.0 * expected[k])       # drag only: doubling D doubles the force


@pytest.mark.parametrize("case", list(KERNEL_CASES))
def test_kernel_gravcomp_takeover_equals_mujoco_gravcomp(case):
    """hydro.runtime moves buoyancy and added-mass weight from MuJoCo's gravcomp into the kernel:
    at any state, runtime fluid force == MuJoCo gravcomp + fluid force on the built model."""
    rm = build(KERNEL_CASES[case])
    rt, ff_rt = hydro.runtime(rm)
    assert ff_rt is not None
    assert not np.any(rt.model.body_gravcomp)
    if np.any(rm.model.body_gravcomp):
        assert rt.model is not rm.model and np.any(rm.model.body_gravcomp)   # the built model is untouched
    ff = hydro.FluidForces(rm)
    rng = np.random.default_rng(7)
    d0, d1 = mujoco.MjData(rm.model), mujoco.MjData(rt.model)
    for _ in range(4):
        q = rm.model.qpos0 + 0.3 * rng.normal(size=rm.model.nq)
        v = rng.normal(size=rm.model.nv)
        for d in (d0, d1):
            d.qpos[:] = q
            mujoco.mj_normalizeQuat(rm.model, d.qpos)
            d.qvel[:] = v
        mujoco.mj_forward(rm.model, d0)
        mujoco.mj_forward(rt.model, d1)
        want = d0.qfrc_gravcomp + ff.generalized(d0)
        got = d1.qfrc_gravcomp + ff_rt.generalized(d1)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(np.max(np.abs(want)), 1e-30))


def test_build_and_simulate_inside_another_simulation():
    """A model built (and run) from inside another run's hook: the compiler must not see the outer
    callback, and the outer callback must be back in place afterwards."""
    inner = []

    def hook(m, d):
        if not inner:
            outer_cb = mujoco.get_mjcb_passive()
            inner.append(simulate(strip_spec(drag(added_mass=True), links=3), 0.002))
            assert mujoco.get_mjcb_passive() is outer_cb

    simulate(flapping(drag(added_mass=True)), 0.002, external=hook)
    assert inner and len(inner[0].t) > 1
    assert mujoco.get_mjcb_passive() is None
