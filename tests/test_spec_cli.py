"""Specs, bad input, the CLI and its outputs: errors name the key or file, exit 2, nothing half-written."""
from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from prb_swim.cli import main as cli
from prb_swim.engine.build import build
from prb_swim.core.errors import SpecError
from prb_swim.engine.simulate import read_csv, simulate
from prb_swim.engine.spec import load_spec, read_toml
from prb_swim.scale import design_points, load_sweep
from prb_swim.systems import registry

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = os.path.join(ROOT, "models")

STRIP = """
name = "strip"
[rod]
length = 0.1
links = 4
section = { shape = "rectangle", width = 0.01, thickness = 0.001 }
material = { youngs_modulus = 2.0e10, density = 1850.0 }
joint_damping = 0.001
[environment]
gravity = [0.0, 0.0, -9.81]
[simulation]
timestep = 1e-4
duration = 0.05
sample_rate = 1000.0
"""


def write(tmp_path, text, name="spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def run_cli(*args):
    """Run the CLI in-process (``prb_swim.cli.main.main``): returncode, stdout and stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main([str(a) for a in args])
        except SystemExit as exc:         # --help
            code = exc.code or 0
    return SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


BAD = [
    ("rod.length=-0.1", "rod.length"),
    ("rod.length=0", "rod.length"),
    ("rod.links=0", "rod.links"),
    ("rod.links=2.5", "rod.links"),
    ("rod.material.youngs_modulus=-1", "rod.material.youngs_modulus"),
    ("rod.material.density=0", "rod.material.density"),
    ("rod.colour=3", "rod.colour"),
    ('rod.material="Unobtainium"', "rod.material"),
    ('mount.type="rocket"', "mount.type"),
    ('environment.fluid.model="honey"', "environment.fluid.model"),
    ("environment.fluid.density=-1", "environment.fluid.density"),
    ('rod.section.shape="hexagon"', "rod.section.shape"),
    ("simulation.timestep=0", "simulation.timestep"),
]


@pytest.mark.parametrize("override,key", BAD)
def test_bad_values_name_their_key(tmp_path, override, key):
    spec = write(tmp_path, STRIP)
    with pytest.raises(SpecError) as exc:
        load_spec(spec, [override])
    assert str(exc.value).startswith(key)


@pytest.mark.parametrize("override,key", BAD[:4] + BAD[6:8])
def test_cli_bad_input_exit_2_one_line_no_output(tmp_path, override, key):
    spec = write(tmp_path, STRIP)
    out = tmp_path / "run.csv"
    r = run_cli("simulate", spec, "--out", str(out), "--set", override)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in r.stderr
    assert not out.exists()
    assert os.listdir(tmp_path) == ["spec.toml"]  # no temporaries left behind either


def test_cli_missing_and_broken_files(tmp_path):
    r = run_cli("build", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "m.xml"))
    assert r.returncode == 2 and "nope.toml" in r.stderr and "Traceback" not in r.stderr
    broken = write(tmp_path, "[rod\nlength = ", "broken.toml")
    r = run_cli("simulate", broken, "--out", str(tmp_path / "r.csv"))
    assert r.returncode == 2 and "broken.toml" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r.csv").exists() and not (tmp_path / "m.xml").exists()
    r = run_cli("simulate", write(tmp_path, STRIP), "--out", str(tmp_path / "no_dir" / "r.csv"))
    assert r.returncode == 2 and "no_dir" in r.stderr


def test_cli_help_lists_commands():
    r = run_cli("--help")
    assert r.returncode == 0
    for cmd in ("build", "simulate", "demo"):
        assert cmd in r.stdout
    # the installed entry point (python -m prb_swim) reaches the same parser
    r = subprocess.run([sys.executable, "-m", "prb_swim", "--help"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and "simulate" in r.stdout


def test_build_spec_option_is_a_deprecated_spelling(tmp_path):
    spec = write(tmp_path, STRIP)
    r = run_cli("build", "--spec", spec, "--out", tmp_path / "m.xml")
    assert r.returncode == 0, r.stderr
    assert "deprecated" in r.stderr and (tmp_path / "m.xml").exists()
    r = run_cli("info", spec, "--set", "rod.links=3")
    assert r.returncode == 0 and "strip: 3 links" in r.stdout


def test_overrides_reach_the_model(tmp_path):
    spec = write(tmp_path, STRIP)
    rm = build(spec, ["rod.links=7", "rod.length=0.2"])
    assert len(rm.joint_names) == 7
    assert rm.geometry.length == pytest.approx(0.2)
    with pytest.raises(SpecError):
        load_spec(spec, ["rod.links"])  # not KEY=VALUE


@pytest.mark.parametrize("name", sorted(f for f in os.listdir(MODELS) if f.endswith(".toml")))
def test_example_specs_build_to_named_deterministic_mjcf(tmp_path, name):
    path = os.path.join(MODELS, name)
    if "sweep" in read_toml(path):               # a sweep file, not a model: it must load and expand
        assert design_points(load_sweep(path))
        return
    a, b = tmp_path / "a.xml", tmp_path / "b.xml"
    assert cli.main(["build", path, "--out", str(a)]) == 0
    assert cli.main(["build", path, "--out", str(b)]) == 0
    assert a.read_text() == b.read_text()  # deterministic
    m = mujoco.MjModel.from_xml_path(str(a))  # loads as written, as in MuJoCo's own viewer
    rm = registry.system_of(path).build(path, ())
    assert m.nbody == rm.model.nbody and m.njnt == rm.model.njnt
    # every body, joint, site and sensor has a name
    root = ET.parse(a).getroot()
    for tag in ("body", "joint", "site", "freejoint"):
        for el in root.find("worldbody").iter(tag):   # (tendon paths reference sites by name)
            assert el.get("name"), f"unnamed <{tag}> in {name}"
    for el in root.find("sensor"):
        assert el.get("name")
    names = {el.get("name") for el in root.iter("body")}
    sites = {el.get("name") for el in root.iter("site")}
    # a vehicle's modules carry their name as a prefix: upper_left_rod_base, ...
    prefixes = [n[: -len("rod_base")] for n in names if n.endswith("rod_base")]
    assert prefixes and all({p + "rod_base", p + "link_00"} <= names and p + "site_tip" in sites for p in prefixes)
    # the written model is the same model: same masses and stiffnesses
    np.testing.assert_allclose(m.body_mass, rm.model.body_mass, rtol=1e-5)
    np.testing.assert_allclose(m.jnt_stiffness, rm.model.jnt_stiffness, rtol=1e-5)


def test_simulate_cli_writes_csv_with_header_units_and_joints(tmp_path):
    spec = write(tmp_path, STRIP)
    out = tmp_path / "run.csv"
    summ = tmp_path / "run.json"
    r = run_cli("simulate", spec, "--duration", "0.02", "--out", str(out), "--summary", str(summ),
                "--set", "rod.links=5")
    assert r.returncode == 0, r.stderr
    cols = read_csv(str(out))
    names = list(cols)
    assert names[0] == "t"
    for c in ("tip_x", "tip_y", "tip_z", "base_x", "base_y", "base_z"):
        assert c in names
    assert [n for n in names if n.startswith("hinge_")] == [f"hinge_{i:02d}" for i in range(5)]
    assert cols["t"][-1] == pytest.approx(0.02)
    assert cols["tip_x"][0] == pytest.approx(0.1)
    assert json.loads(summ.read_text())["samples"] == len(cols["t"])
    bom = tmp_path / "bom.csv"                  # the one table reader: a UTF-8 byte-order mark is accepted
    bom.write_bytes(b"\xef\xbb\xbf" + out.read_bytes())
    assert list(read_csv(str(bom))) == names and np.array_equal(read_csv(str(bom))["t"], cols["t"])


def test_divergence_names_time_and_warning_and_writes_nothing(tmp_path):
    # A stiff steel strip at a step 50x beyond its stable limit must stop, not return garbage.
    spec = write(tmp_path, STRIP)
    out = tmp_path / "run.csv"
    r = run_cli("simulate", spec, "--timestep", "0.01", "--duration", "1.0", "--out", str(out),
                "--set", "rod.joint_damping=0.0", "--set", 'simulation.integrator="euler"')
    assert r.returncode == 3
    msg = r.stderr.strip().splitlines()[-1]
    assert "diverged at t =" in msg and "timestep" in msg and "Traceback" not in r.stderr
    assert not out.exists()


def test_same_inputs_same_outputs(tmp_path):
    spec = write(tmp_path, STRIP)
    a = simulate(spec, 0.03, overrides=['environment.fluid={model="drag", cd=1.2, cl=0.2}'])
    b = simulate(spec, 0.03, overrides=['environment.fluid={model="drag", cd=1.2, cl=0.2}'])
    np.testing.assert_array_equal(a.qpos, b.qpos)
    np.testing.assert_array_equal(a.base_force, b.base_force)


def test_demo_runs_and_writes_csv_plot_summary(tmp_path):
    out = tmp_path / "demo"
    assert cli.main(["demo", "--out-dir", str(out), "--duration", "1.0"]) == 0
    assert (out / "demo.png").stat().st_size > 10_000
    cols = read_csv(str(out / "demo.csv"))
    assert cols["t"][-1] == pytest.approx(1.0)
    # the servo follows its 20 deg, 1 Hz command
    assert np.max(np.abs(cols["motor_angle"])) == pytest.approx(np.radians(20), rel=0.1)
