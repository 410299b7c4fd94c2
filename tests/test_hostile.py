"""Hostile input and rough handling (issue 17): every example of the issue, one case each.

Each case runs ``prb_swim.cli.main.main(argv)`` in a scratch directory and checks what the README
promises: exit 2 (3 where the run diverges) with **one** error line naming the key or file, no
traceback, every input and special file left as it was, and no stray file behind (no output, no
temporary file). The references are the files' bytes before the run and the issue's expectations,
not prb_swim's own output.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import signal
import stat
import subprocess
import sys
import time

import pytest

import test_sweep as ts
from prb_swim.cli.main import main
from prb_swim.core import io as core_io
from prb_swim.core.errors import SpecError
from prb_swim.core.io import DATA_DIR, REPO_DIR
from prb_swim.core.records import load_record
from prb_swim.core.tables import read_table
from prb_swim.engine import limits
from prb_swim.engine.spec import load_spec

SPEC = """\
name = "tiny"
[rod]
length = 0.1
links = 3
section = { shape = "rectangle", width = 0.02, thickness = 0.0005 }
material = "Fiberglass"
joint_damping = 1e-4
[mount]
type = "hinge"
[motor]
kp = 2.0
amplitude_deg = 10.0
frequency = 2.0
[head]
shape = "ellipsoid"
length = 0.02
diameter = 0.01
mass = 0.01
[tip]
diameter = 0.005
mass = 0.001
[environment]
fluid = { model = "drag", density = 1000.0 }
[simulation]
timestep = 1e-3
duration = 0.02
sample_rate = 500.0
"""

RUN_CSV = "t,tip_x,tip_y,tip_z,base_x,base_y,base_z,head_x,head_y,head_z,base_fx,base_fy,base_fz,base_tx,base_ty,base_tz\n" \
          + "".join(f"{i * 0.01},0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n" for i in range(5))


def _scaled_trace(src: str, dst: str, t_scale: float, xy_scale: float) -> None:
    out = []
    for line in open(src, encoding="utf-8").read().splitlines():
        if line.startswith("#") or line.startswith("t"):
            out.append(line)
            continue
        t, x, y = (float(v) for v in line.split(",")[:3])
        out.append(f"{t * t_scale!r},{x * xy_scale!r},{y * xy_scale!r}")
    with open(dst, "w", encoding="utf-8") as fh:
        fh.write("\n".join(out) + "\n")


def _nested_toml(path: str, depth: int = 5000) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("name = \"deep\"\nx = " + "[" * depth + "]" * depth + "\n")


def _nested_json(path: str, depth: int = 100000) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("[" * depth + "]" * depth)


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    """A directory holding the inputs the cases use (the spec, a trace, a run, a video, a sweep)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "S.toml").write_text(SPEC, encoding="utf-8")
    shutil.copy(os.path.join(REPO_DIR, "models", "deflection_strip.toml"), tmp_path / "strip.toml")
    shutil.copy(os.path.join(REPO_DIR, "models", "data", "deflection_trace.csv"), tmp_path / "T.csv")
    (tmp_path / "R.csv").write_text(RUN_CSV, encoding="utf-8")
    (tmp_path / "V.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(64))
    (tmp_path / "latin1.csv").write_bytes("t,x,y\n0,1,2\n# caf\xe9\n".encode("latin-1"))
    (tmp_path / "binary.csv").write_bytes(bytes(range(256)) * 4)
    return tmp_path


def snapshot(root) -> dict:
    """Every file under ``root`` (hidden ones too) -> sha256 of its bytes, or its kind if special."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            st = os.lstat(p)
            rel = os.path.relpath(p, root)
            if stat.S_ISREG(st.st_mode):
                with open(p, "rb") as fh:
                    out[rel] = hashlib.sha256(fh.read()).hexdigest()
            else:
                out[rel] = stat.S_IFMT(st.st_mode)
    return out


# --- setups: each makes the extra files (FIFOs, links, directories) a case needs, in the scratch dir
def fifo(d):
    os.mkfifo(d / "F.toml")


def fifo_record(d):
    os.mkfifo(d / "rec.json")
    (d / "Srec.toml").write_text(SPEC.replace("joint_damping = 1e-4\n", "fit_record = \"rec.json\"\n"),
                                 encoding="utf-8")


def deep_toml(d):
    _nested_toml(str(d / "deep.toml"))


def deep_record(d):
    _nested_json(str(d / "deep.json"))
    (d / "Sdeep.toml").write_text(SPEC.replace("joint_damping = 1e-4\n", "fit_record = \"deep.json\"\n"),
                                  encoding="utf-8")


def scaled_xy(d):
    _scaled_trace(str(d / "T.csv"), str(d / "Tx.csv"), 1.0, 1e300)


def scaled_t(d):
    _scaled_trace(str(d / "T.csv"), str(d / "Tt.csv"), 1e300, 1.0)


def out_fifo(d):
    os.mkfifo(d / "out.csv")


def out_fd_link(d):
    os.symlink("/proc/self/fd/1", d / "fd1.csv")


def out_dir(d):
    (d / "d").mkdir()
    (d / "d" / "adir").mkdir()


def sweep_runpy(d):
    (d / "evil.toml").write_text('[sweep]\nsystem = "runpy:run_path"\nbase = "S.toml"\n[sweep.axes]\n'
                                 '"rod.links" = [2]\n', encoding="utf-8")


def sweep_plain(d):
    (d / "sw.toml").write_text('[sweep]\nsystem = "rod"\nbase = "S.toml"\n[sweep.axes]\n'
                               '"rod.links" = [2]\n', encoding="utf-8")


def big_spec(d):
    with open(d / "big.toml", "w", encoding="utf-8") as fh:
        fh.write(SPEC + "# " + "x" * (core_io.MAX_TEXT_BYTES + 10) + "\n")


# (id, argv, setup, expected exit codes, a fragment the one error line must hold)
CASES = [
    # 1. tracebacks instead of exit 2: MuJoCo compile errors, overflow, domain errors, huge integers
    ("rod.length=1e300", ["build", "S.toml", "--set", "rod.length=1e300", "--out", "o.xml"], None, {2}, "rod.length"),
    ("width=1e12", ["build", "S.toml", "--set", "rod.section.width=1e12", "--out", "o.xml"], None, {2},
     "rod.section.width"),
    ("motor.axis=1e300", ["build", "S.toml", "--set", "motor.axis=[1e300,0,0]", "--out", "o.xml"], None, {2},
     "motor.axis"),
    ("head.diameter=1e300", ["build", "S.toml", "--set", "head.diameter=1e300", "--out", "o.xml"], None, {2},
     "head.diameter"),
    ("width=1e300", ["build", "S.toml", "--set", "rod.section.width=1e300", "--out", "o.xml"], None, {2},
     "rod.section.width"),
    ("tip.diameter=1e300", ["build", "S.toml", "--set", "tip.diameter=1e300", "--out", "o.xml"], None, {2},
     "tip.diameter"),
    ("head.length=1e12", ["build", "S.toml", "--set", "head.length=1e12", "--out", "o.xml"], None, {2},
     "head.length"),
    ("links=1e20", ["build", "S.toml", "--set", "rod.links=99999999999999999999", "--out", "o.xml"], None, {2},
     "rod.links"),
    ("--timestep 1e-300", ["simulate", "S.toml", "--timestep", "1e-300", "--out", "o.csv"], None, {2}, "--timestep"),
    ("--duration 1e300", ["simulate", "S.toml", "--duration", "1e300", "--out", "o.csv"], None, {2}, "--duration"),
    ("duration=1e12", ["build", "S.toml", "--set", "simulation.duration=1e12", "--out", "o.xml"], None, {2},
     "simulation.duration"),
    ("deep TOML", ["build", "deep.toml", "--out", "o.xml"], deep_toml, {2}, "deep.toml"),
    ("deep fit record", ["build", "Sdeep.toml", "--out", "o.xml"], deep_record, {2}, "deep.json"),
    ("superscript index", ["build", "S.toml", "--set", "rod.segments.\u00b2.links=3", "--out", "o.xml"], None, {2},
     "rod.segments.\u00b2.links"),
    ("latin-1 wrench", ["plot", "wrench", "latin1.csv", "--out", "w.png"], None, {2}, "latin1.csv"),
    ("binary path", ["plot", "path", "binary.csv", "--out", "p.png"], None, {2}, "binary.csv"),
    ("latin-1 render --run", ["render", "S.toml", "--run", "latin1.csv", "--out", "v.mp4"], None, {2}, "latin1.csv"),
    ("fit xy x 1e300", ["fit", "deflection", "strip.toml", "Tx.csv", "--out", "rec.json"], scaled_xy, {2}, "Tx.csv"),
    ("fit t x 1e300", ["fit", "deflection", "strip.toml", "Tt.csv", "--out", "rec.json"], scaled_t, {2}, "Tt.csv"),
    ("/dev/zero spec", ["build", "/dev/zero", "--out", "o.xml"], None, {2}, "/dev/zero"),
    ("spec over the size limit", ["build", "big.toml", "--out", "o.xml"], big_spec, {2}, "big.toml"),
    # 2. a crash and hangs: no upper bound on links; a FIFO as spec or fit record
    ("links=100000", ["build", "S.toml", "--set", "rod.links=100000", "--out", "o.xml"], None, {2}, "rod.links"),
    ("links=5000", ["build", "S.toml", "--set", "rod.links=5000", "--out", "o.xml"], None, {2}, "rod.links"),
    ("links=2000", ["build", "S.toml", "--set", "rod.links=2000", "--out", "o.xml"], None, {2}, "rod.links"),
    ("links=1e6", ["build", "S.toml", "--set", "rod.links=1000000", "--out", "o.xml"], None, {2}, "rod.links"),
    ("FIFO spec", ["build", "F.toml", "--out", "o.xml"], fifo, {2}, "F.toml"),
    ("FIFO fit record", ["build", "Srec.toml", "--out", "o.xml"], fifo_record, {2}, "rec.json"),
    # 3. outputs that destroy inputs or special files
    ("simulate --out SPEC", ["simulate", "S.toml", "--out", "S.toml"], None, {2}, "S.toml"),
    ("build --out SPEC", ["build", "S.toml", "--out", "S.toml"], None, {2}, "S.toml"),
    ("fit --out TRACE", ["fit", "deflection", "strip.toml", "T.csv", "--out", "T.csv"], None, {2}, "T.csv"),
    ("plot --out RUN", ["plot", "wrench", "R.csv", "--out", "R.csv"], None, {2}, "R.csv"),
    ("track --out VIDEO", ["track", "V.mp4", "--out", "V.mp4"], None, {2}, "V.mp4"),
    ("--out X --plot X", ["simulate", "S.toml", "--out", "X.csv", "--plot", "X.csv"], None, {2}, "X.csv"),
    ("--out ./X --plot X", ["simulate", "S.toml", "--out", "./X.csv", "--plot", "X.csv"], None, {2}, "X.csv"),
    ("--out /dev/null", ["simulate", "S.toml", "--out", "/dev/null"], None, {2}, "/dev/null"),
    ("--out FIFO", ["simulate", "S.toml", "--out", "out.csv"], out_fifo, {2}, "out.csv"),
    ("--out -> /proc/self/fd/1", ["simulate", "S.toml", "--out", "fd1.csv"], out_fd_link, {2}, "fd1.csv"),
    # 4. half-done work: a directory as the second output; a missing output directory
    ("--summary a directory", ["simulate", "S.toml", "--out", "d/run.csv", "--summary", "d/adir"], out_dir, {2},
     "d/adir"),
    ("missing output dir", ["simulate", "S.toml", "--out", "run.csv", "--plot", "nodir/run.png"], None, {2},
     "nodir/run.png"),
    # 6. code from data files: both refused by default
    ("system = runpy:run_path", ["sweep", "evil.toml", "--out", "res.csv"], sweep_runpy, {2}, "--allow-code"),
    ("--scheduler", ["sweep", "sw.toml", "--out", "res.csv", "--executor", "dask", "--scheduler",
                     "tcp://127.0.0.1:1"], sweep_plain, {2}, "--scheduler"),
    # 7. messages: keys named, argparse errors one line
    ("--timestep 1.0", ["simulate", "S.toml", "--timestep", "1.0", "--out", "o.csv"], None, {2}, "--timestep"),
    ("--duration 0.001", ["simulate", "S.toml", "--duration", "0.001", "--out", "o.csv"], None, {2},
     "simulation.timestep"),
    ("--duration abc", ["simulate", "S.toml", "--duration", "abc", "--out", "o.csv"], None, {2}, "--duration"),
    ("--workers x", ["fit", "deflection", "strip.toml", "T.csv", "--out", "r.json", "--workers", "x"], None, {2},
     "--workers"),
]


@pytest.mark.parametrize("name,argv,setup,codes,fragment", CASES, ids=[c[0] for c in CASES])
def test_hostile_case(scratch, capsys, name, argv, setup, codes, fragment):
    if setup is not None:
        setup(scratch)
    before = snapshot(scratch)
    rc = main(argv)
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc in codes, err
    assert "Traceback" not in err and "usage:" not in err
    assert len(lines) == 1 and lines[0].startswith("prb-swim: error: "), err
    assert fragment in lines[0], lines[0]
    assert ".prb-tmp-" not in lines[0] and ".tmp-" not in lines[0]      # the user's path, never the temporary
    assert snapshot(scratch) == before                                   # inputs as they were, nothing added


# ----------------------------------------------------------------------------- the good paths stay good
def test_a_byte_order_mark_is_accepted_on_every_text_input(scratch, capsys):
    bom = b"\xef\xbb\xbf"
    (scratch / "B.toml").write_bytes(bom + SPEC.encode())
    assert main(["build", "B.toml", "--out", "b.xml", "--quiet"]) == 0
    (scratch / "BT.csv").write_bytes(bom + (scratch / "T.csv").read_bytes())
    assert read_table(scratch / "BT.csv", required=("t", "x", "y")).names[:3] == ["t", "x", "y"]
    (scratch / "BR.csv").write_bytes(bom + RUN_CSV.encode())
    assert main(["plot", "wrench", "BR.csv", "--out", "w.png", "--quiet"]) == 0
    rec = os.path.join(REPO_DIR, "fits")
    record = next((os.path.join(rec, f) for f in sorted(os.listdir(rec)) if f.endswith(".json")), None)
    if record is not None:
        (scratch / "brec.json").write_bytes(bom + open(record, "rb").read())
        assert load_record(scratch / "brec.json").parameters


def test_outputs_are_written_all_or_none(scratch):
    """A command's outputs land together when it succeeds, and none of them when it fails after
    writing some (the CLI runs every command in one transaction)."""
    class Boom(Exception):
        pass

    with pytest.raises(Boom):
        with core_io.transaction():
            core_io.atomic_write_text("a.txt", "first")
            assert not os.path.exists("a.txt")                          # staged, not yet in place
            core_io.atomic_write_text("b.txt", "second")
            raise Boom
    assert not [f for f in os.listdir(scratch) if f.startswith((".a.txt", ".b.txt", "a.txt", "b.txt"))]
    with core_io.transaction():
        core_io.atomic_write_text("a.txt", "first")
        core_io.atomic_write_text("a.txt", "again")                     # written twice: the later counts
        core_io.atomic_write_text("b.txt", "second")
    assert (scratch / "a.txt").read_text() == "again"
    assert (scratch / "b.txt").read_text() == "second"
    assert not [f for f in os.listdir(scratch) if ".prb-tmp-" in f]


def test_a_symlink_to_a_regular_file_is_written_through(scratch, capsys):
    (scratch / "real.xml").write_text("old", encoding="utf-8")
    os.symlink("real.xml", scratch / "link.xml")
    assert main(["build", "S.toml", "--out", "link.xml", "--quiet"]) == 0
    assert os.path.islink(scratch / "link.xml") and "<mujoco" in (scratch / "real.xml").read_text()


def test_stale_temporary_files_of_a_killed_run_are_removed(scratch, capsys):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = scratch / f".o.xml.prb-tmp-{dead}-abcd.xml"
    stale.write_text("half", encoding="utf-8")
    other = scratch / f".other.xml.prb-tmp-{dead}-abcd.xml"          # another output's: not ours to remove
    other.write_text("half", encoding="utf-8")
    assert main(["build", "S.toml", "--out", "o.xml", "--quiet"]) == 0
    assert not stale.exists() and other.exists()


def test_sigterm_and_sighup_remove_temporary_files(scratch):
    """A run killed with SIGTERM (or SIGHUP) while it writes leaves no file behind."""
    code = ("import sys, time\nfrom prb_swim.core.io import atomic_path, cleanup_on_signals\n"
            "with cleanup_on_signals(), atomic_path('out.csv') as tmp:\n"
            "    open(tmp, 'w').write('partial')\n    print('ready', flush=True)\n    time.sleep(60)\n")
    for sig in (signal.SIGTERM, signal.SIGHUP):
        p = subprocess.Popen([sys.executable, "-c", code], cwd=scratch, stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONPATH": REPO_DIR})
        assert p.stdout.readline().strip() == "ready"
        assert any(".prb-tmp-" in f for f in os.listdir(scratch))
        p.send_signal(sig)
        p.wait(timeout=30)
        assert not [f for f in os.listdir(scratch) if ".prb-tmp-" in f or f == "out.csv"], os.listdir(scratch)


def test_sweep_resume_refuses_another_fingerprint_unless_restart(scratch, capsys):
    path = ts.fake_sweep(scratch, '"geom.x" = [1.0, 4.0]', fixed='"geom.y" = 0.5')
    out = scratch / "res.csv"
    assert main(["sweep", "--allow-code", path, "--out", str(out), "--quiet"]) == 0
    first = out.read_bytes()
    assert b"# fingerprint:" in first
    text = open(path, encoding="utf-8").read().replace('"geom.y" = 0.5', '"geom.y" = 0.7')
    open(path, "w", encoding="utf-8").write(text)
    capsys.readouterr()
    assert main(["sweep", "--allow-code", path, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "sweep.fixed (geom.y: 0.5 -> 0.7)" in err and "--restart" in err and len(err.splitlines()) == 1
    assert out.read_bytes() == first                                     # left as it was
    assert main(["sweep", "--allow-code", path, "--out", str(out), "--quiet", "--restart"]) == 0
    assert out.read_bytes() != first
    base = os.path.join(scratch, "base.toml")                            # the base spec's contents count too
    with open(base, "a", encoding="utf-8") as fh:
        fh.write("# edited\n")
    assert main(["sweep", "--allow-code", path, "--out", str(out), "--quiet"]) == 2
    assert "base spec contents" in capsys.readouterr().err


def test_limits_name_the_key_in_the_library_too():
    with pytest.raises(SpecError, match="rod.links: 1001 links"):
        load_spec(os.path.join(DATA_DIR, "demo.toml"), ["rod.links=1001"])
    with pytest.raises(SpecError, match=r"simulation.duration: .*PiB"):
        load_spec(os.path.join(DATA_DIR, "demo.toml"), ["simulation.duration=1e12"])
    assert load_spec(os.path.join(DATA_DIR, "demo.toml"), ["rod.links=1000"]).n_links == 1000


@pytest.mark.slow
def test_workers_exit_when_the_parent_is_killed(tmp_path):
    """``kill -9`` of the parent only (as the OOM killer does): its pool workers are gone soon after."""
    script = tmp_path / "parent.py"
    script.write_text("import time\nfrom prb_swim.core.pool import Pool\n"
                      "def work(x):\n    open(f'started{x}', 'w').close()\n    time.sleep(120)\n"
                      "if __name__ == '__main__':\n    with Pool(2) as p:\n        p.map(work, [1, 2])\n",
                      encoding="utf-8")
    p = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path, env={**os.environ, "PYTHONPATH": REPO_DIR},
                         stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not ((tmp_path / "started1").exists() and (tmp_path / "started2").exists()):
            assert time.monotonic() < deadline and p.poll() is None
            time.sleep(0.2)
        kids = subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True, text=True).stdout.split()
        assert len(kids) >= 2
        p.kill()
        p.wait()
        deadline = time.monotonic() + 10
        alive = kids
        while alive and time.monotonic() < deadline:
            time.sleep(0.2)
            alive = [k for k in kids if os.path.exists(f"/proc/{k}") and
                     open(f"/proc/{k}/stat").read().split(") ")[1][0] not in "ZX"]
        assert not alive, alive
    finally:
        if p.poll() is None:
            p.kill()


@pytest.mark.parametrize("duration, timestep, rate, key", [
    (2.0, 1e-300, 1000.0, "kt"),     # a 2 s run at an absurd step: the step is to blame
    (1e300, 5e-5, 1000.0, "kd"),     # an absurd duration at a usual step
    (2.0, 5e-5, 1e300, "ks"),        # an absurd sample rate
])
def test_run_limits_name_the_value_out_of_its_usual_range(duration, timestep, rate, key):
    """check_run names the key whose value is out of range, not the one that happens to be large."""
    with pytest.raises(SpecError) as e:
        limits.check_run(duration, timestep, rate, keys=("kd", "kt", "ks"))
    assert str(e.value).startswith(key + ":")
