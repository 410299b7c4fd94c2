"""The dask.distributed executor of prb_swim.scale (executors.run_dask), against a real LocalCluster on loopback.

One cluster of two worker processes (one thread each, no dashboard) serves the module through its
scheduler address (the ``--scheduler`` path); one test lets run_sweep start and stop its own
LocalCluster. References: the serial executor's results file, and an uninterrupted run for a
crashed-and-resumed one. The evaluator is tests/test_sweep.py's fake (workers import it by name).
"""
from __future__ import annotations

import os

import pytest

distributed = pytest.importorskip("distributed")

import test_sweep as ts  # noqa: E402  (the fake evaluator and helpers; workers import it by name)
from prb_swim.cli.main import main  # noqa: E402
from prb_swim.core.errors import InputError  # noqa: E402
from prb_swim.scale import executors  # noqa: E402


@pytest.fixture(autouse=True)
def _reset():
    ts.CALLS.clear()                    # (test_sweep's own reset fixture serves its module only)
    ts.CRASH_AFTER = None
    yield


@pytest.fixture(scope="module")
def cluster():
    import logging

    cl = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1", silence_logs=logging.ERROR,
                                  scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
    try:
        yield cl
    finally:
        cl.close()
    assert cl.status.name == "closed"


def test_dask_gives_the_serial_results_and_records_failures(tmp_path, cluster):
    path = ts.fake_sweep(tmp_path, '"geom.x" = [1.0, "bad", 4.0, "nan", 9.0]\n"geom.y" = [0.1, 0.3]')
    serial = ts.run_sweep(path, tmp_path / "serial.csv", progress=False)
    rows = ts.run_sweep(path, tmp_path / "dask.csv", executor="dask", scheduler=cluster.scheduler_address,
                        progress=False)
    assert ts.without_wall(ts.read(tmp_path / "dask.csv")) == ts.without_wall(ts.read(tmp_path / "serial.csv"))
    assert [r["error"] for r in rows] == [r["error"] for r in serial]
    assert sum(bool(r["error"]) for r in rows) == 4 and rows[0]["b"] == serial[0]["b"]
    # the serial run called the evaluator here (10 points); the dask run's calls were in the workers
    assert len(ts.CALLS) == 10


def test_dask_resumes_after_a_crash(tmp_path, cluster):
    path = ts.fake_sweep(tmp_path, '"geom.x" = [1.0, 4.0, "crash", 9.0, 16.0, 25.0]')
    ref = tmp_path / "ref.csv"
    ts.run_sweep(path, ref, executor="dask", scheduler=cluster.scheduler_address, progress=False)
    (tmp_path / "CRASH").write_text("")
    out = tmp_path / "out.csv"
    with pytest.raises(ts.Crash):
        ts.run_sweep(path, out, executor="dask", scheduler=cluster.scheduler_address, progress=False)
    assert len(ts.read(out).splitlines()) - 1 < 6
    os.remove(tmp_path / "CRASH")
    ts.run_sweep(path, out, executor="dask", scheduler=cluster.scheduler_address, progress=False)
    assert ts.without_wall(ts.read(out)) == ts.without_wall(ts.read(ref))
    # the cluster survived the failed task and still runs work
    assert cluster.scheduler_info["workers"] and len(cluster.scheduler_info["workers"]) == 2


def test_dask_runs_the_rod_sweep_like_the_others(tmp_path, cluster):
    path = ts.rod_sweep(tmp_path)
    serial = ts.run_sweep(path, tmp_path / "serial.csv", progress=False)
    ts.run_sweep(path, tmp_path / "dask.csv", executor="dask", scheduler=cluster.scheduler_address,
                 progress=False)
    assert ts.without_wall(ts.read(tmp_path / "dask.csv")) == ts.without_wall(ts.read(tmp_path / "serial.csv"))
    assert serial[0]["power"] > 0


def test_dask_local_cluster_by_default_and_the_cli(tmp_path, capsys):
    path = ts.fake_sweep(tmp_path, '"geom.x" = [1.0, 4.0, 9.0]')
    out = tmp_path / "r.csv"
    assert main(["sweep", "--allow-code", path, "--out", str(out), "--executor", "dask", "--workers", "2"]) == 0
    cap = capsys.readouterr()
    assert "; dask: local cluster of 2 worker process(es)" in cap.err
    assert cap.out.startswith("sweep study: 3 points, 0 failed")
    ts.run_sweep(path, tmp_path / "serial.csv", progress=False)
    assert ts.without_wall(ts.read(out)) == ts.without_wall(ts.read(tmp_path / "serial.csv"))


def test_an_unreachable_scheduler_is_bad_input(tmp_path, monkeypatch):
    monkeypatch.setattr(executors, "DASK_CONNECT_TIMEOUT", "1s")
    path = ts.fake_sweep(tmp_path, '"geom.x" = [1.0]')
    with pytest.raises(InputError, match="--scheduler: cannot connect to tcp://127.0.0.1:9"):
        ts.run_sweep(path, tmp_path / "r.csv", executor="dask", scheduler="tcp://127.0.0.1:9", progress=False)
    assert not (tmp_path / "r.csv").exists()                  # nothing written
