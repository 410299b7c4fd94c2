"""A fuzz test of the CLI's input handling (issue 17): spec values and ``--set`` strings through
``prb_swim.cli.main.main([...])``.

For every generated case the contract of the README holds: the exit status is 0, 2 (bad input) or 3
(a diverged run); nothing escapes as an exception (which the console script would print as a
traceback) and stderr holds no traceback; a failed command leaves no file behind (no output, no
temporary file) and a successful one its output. Deterministic: hypothesis with ``derandomize=True``
and no example database, so CI runs the same cases every time. Models are tiny (a 2-link rod;
``simulate`` runs at most a few steps) so a few thousand cases take well under a minute.
"""
from __future__ import annotations

import contextlib
import io
import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from prb_swim.cli.main import main

SPEC = """\
name = "fuzz"
[rod]
length = {length}
links = {links}
section = {{ shape = "rectangle", width = {width}, thickness = {thickness} }}
material = {material}
joint_damping = {damping}
[mount]
type = "hinge"
[motor]
kp = {kp}
amplitude_deg = {amplitude}
frequency = {frequency}
[head]
shape = "ellipsoid"
length = {head_length}
diameter = {head_diameter}
mass = {head_mass}
[environment]
fluid = {{ model = "drag", density = {density} }}
[simulation]
timestep = {timestep}
duration = {duration}
sample_rate = {sample_rate}
"""
GOOD = dict(length="0.1", links="2", width="0.02", thickness="0.0005", material='"Fiberglass"', damping="1e-4",
            kp="2.0", amplitude="10.0", frequency="2.0", head_length="0.02", head_diameter="0.01",
            head_mass="0.01", density="1000.0", timestep="1e-3", duration="0.004", sample_rate="500.0")

#: dotted keys of the spec (and a few of other tables) the --set strings aim at
KEYS = ["rod.length", "rod.links", "rod.section.width", "rod.section.thickness", "rod.section.shape",
        "rod.section.diameter", "rod.material", "rod.material.youngs_modulus", "rod.joint_damping",
        "rod.stiffness", "rod.rest_curvature", "rod.bending", "rod.torsion", "rod.segments.0.links",
        "motor.kp", "motor.kv", "motor.axis", "motor.amplitude_deg", "motor.frequency", "motor.control",
        "head.length", "head.diameter", "head.mass", "head.shape", "head.com", "head.inertia", "head.cd",
        "mount.type", "mount.pos", "mount.axis", "mount.euler_deg", "environment.gravity",
        "environment.fluid.model", "environment.fluid.density", "environment.fluid.viscosity",
        "simulation.timestep", "simulation.duration", "simulation.sample_rate", "simulation.integrator",
        "simulation.initial_joint_angles", "tip.diameter", "tip.mass", "length_constraint.length", "name"]

NUMBERS = st.one_of(
    st.sampled_from(["0", "-0.0", "1", "-1", "2", "3", "1e-300", "1e300", "-1e300", "1e12", "1e-12", "1e24",
                     "1e25", "nan", "inf", "-inf", "+inf", "99999999999999999999", "5000", "2001", "0x10",
                     "1_000", "true", "false", "\"\"", "\"x\"", "[]", "[1, 2, 3]", "[1e300, 0, 0]", "[0, 0, 0]",
                     "{}", "{ a = 1 }", "[[[[[[1]]]]]]", "1e", "--", "'", "\"unterminated", "[1,", "\u00b2",
                     "\u0661", "1" * 400]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-10 ** 25, max_value=10 ** 25).map(str),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12),
)
KEY_TEXT = st.one_of(
    st.sampled_from(KEYS),
    st.sampled_from(KEYS).map(lambda k: k + ".x"),
    st.sampled_from(["rod.segments.\u00b2.links", "rod..links", ".rod", "rod.", "", "=", "rod.links.0",
                     "rod.segments.99.links", "motor.axis.5", "rod.section.width.deep", "\u0661", "rod. links"]),
    st.text(alphabet="abcdefghijklmnopqrstuvwxyz._0123456789\u00b2\u00e9 ", max_size=20),
)
SET = st.one_of(st.builds(lambda k, v: f"{k}={v}", KEY_TEXT, NUMBERS),
                st.text(max_size=20))                                   # no '=' at all, or anything


def _no_stray_files(d, allowed: set) -> list:
    return sorted(f for f in os.listdir(d) if f not in allowed)


def _run(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, err.getvalue()


def _check(d, argv, out_name: str, inputs: set) -> None:
    out = os.path.join(d, out_name)
    rc, err = _run(argv)
    assert rc in (0, 2, 3), (argv, rc, err)
    assert "Traceback" not in err, (argv, err)
    if rc == 0:
        assert os.path.isfile(out), argv
        os.remove(out)
    else:
        lines = [ln for ln in err.splitlines() if ln.startswith("prb-swim: error: ")]
        assert len(lines) == 1, (argv, err)
    assert _no_stray_files(d, inputs) == [], (argv, rc, err)


def fuzz(n: int) -> settings:
    """The fuzz settings with ``n`` examples."""
    return settings(max_examples=n, derandomize=True, database=None, deadline=None, print_blob=False,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                           HealthCheck.data_too_large])
#: cases per test (the closing note of issue 17 quotes their sum)
N_SET, N_SPEC, N_SIMULATE = 1200, 700, 100





@fuzz(N_SET)
@given(sets=st.lists(SET, min_size=1, max_size=3))
def test_fuzz_set_strings_on_build(tmp_path_factory, sets):
    d = _dir(tmp_path_factory)
    argv = ["build", os.path.join(d, "S.toml"), "--out", os.path.join(d, "o.xml"), "--quiet"]
    for s in sets:
        argv += ["--set", s]
    _check(d, argv, "o.xml", {"S.toml"})


VALUE = st.one_of(NUMBERS, st.sampled_from(list(GOOD.values())))


@fuzz(N_SPEC)
@given(changes=st.dictionaries(st.sampled_from(sorted(GOOD)), VALUE, min_size=1, max_size=4))
def test_fuzz_spec_values_on_build(tmp_path_factory, changes):
    d = _dir(tmp_path_factory)
    text = SPEC.format(**{**GOOD, **changes})
    with open(os.path.join(d, "F.toml"), "w", encoding="utf-8") as fh:
        fh.write(text)
    _check(d, ["build", os.path.join(d, "F.toml"), "--out", os.path.join(d, "o.xml"), "--quiet"], "o.xml",
           {"S.toml", "F.toml"})


FLAG = st.one_of(st.sampled_from(["1e-300", "1e300", "1.0", "0.001", "0", "-1", "nan", "inf", "abc", "", "1e-3",
                                  "0.002", "5e-4"]),
                 st.floats(min_value=1e-4, max_value=0.01).map(repr))


@fuzz(N_SIMULATE)
@given(flag=st.sampled_from(["--duration", "--timestep", "--sample-rate"]), value=FLAG,
       sets=st.lists(SET, max_size=1), summary=st.booleans())
def test_fuzz_short_simulations(tmp_path_factory, flag, value, sets, summary):
    d = _dir(tmp_path_factory)
    argv = ["simulate", os.path.join(d, "S.toml"), "--out", os.path.join(d, "o.csv"), flag, value, "--quiet"]
    if flag != "--duration":
        argv += ["--duration", "0.004"]
    if summary:
        argv += ["--summary", os.path.join(d, "s.json")]
    for s in sets:
        argv += ["--set", s]
    out = os.path.join(d, "o.csv")
    rc, err = _run(argv)
    assert rc in (0, 2, 3), (argv, rc, err)
    assert "Traceback" not in err, (argv, err)
    if rc == 0:
        assert os.path.isfile(out) and (not summary or os.path.isfile(os.path.join(d, "s.json")))
        for f in ("o.csv", "s.json"):
            if os.path.exists(os.path.join(d, f)):
                os.remove(os.path.join(d, f))
    assert _no_stray_files(d, {"S.toml"}) == [], (argv, rc, err)


_DIRS: dict = {}


def _dir(factory) -> str:
    """One scratch directory for all cases (hypothesis runs the examples of a test in one fixture)."""
    if "d" not in _DIRS or not os.path.isdir(_DIRS["d"]):
        d = str(factory.mktemp("fuzz"))
        with open(os.path.join(d, "S.toml"), "w", encoding="utf-8") as fh:
            fh.write(SPEC.format(**GOOD))
        _DIRS["d"] = d
    for f in os.listdir(_DIRS["d"]):
        if f not in ("S.toml",):
            os.remove(os.path.join(_DIRS["d"], f))
    return _DIRS["d"]
