"""Sweeps and tuning on dask.distributed (uwarm_lab.distributed), with a LocalCluster of 2 workers:
the same records as the serial path, failed runs recorded, worker loss retried, resume from the
journal, --scheduler ADDRESS."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

import cloudpickle
import pytest

from uwarm_lab import distributed, experiment, tuning

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
SHORT = {"duration_s": 4.0}  # past the 3 s transient, still quick
# This module's functions run on the workers, which cannot import tests/: send them by value.
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def _no_wall(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in records]


def test_a_sweep_gives_the_same_records_on_a_local_cluster_as_serially(dask_client: Any) -> None:
    grid = (["adrc", "pd_fl"], ["paper_disturbance"], [0.7, 1.3], [20.0], [0, 1])
    serial = experiment.sweep(*grid, CONFIG, progress=False, sim_overrides={**SHORT, "sensors.enabled": True},
                              scheduler=distributed.SERIAL)
    spread = experiment.sweep(*grid, CONFIG, progress=False, sim_overrides={**SHORT, "sensors.enabled": True},
                              client=dask_client)
    assert len(serial) == 8 and all(r["status"] == "ok" for r in serial)
    assert _no_wall(spread) == _no_wall(serial)
    assert [(r["controller"], r["rho"], r["seed"]) for r in spread][:3] == [("adrc", 0.7, 0), ("adrc", 0.7, 1),
                                                                         ("adrc", 1.3, 0)]


def _raises_on_two(x: int) -> dict[str, Any]:
    if x == 2:
        raise RuntimeError("a bug in run 2")
    return {"x": x, "status": "ok"}


def test_an_exception_in_a_run_is_a_record_on_either_backend(dask_client: Any) -> None:
    tasks = [{"x": i} for i in range(4)]
    for client in (None, dask_client):
        recs = distributed.run_tasks(_raises_on_two, tasks, client=client, retries=1)
        assert [r["x"] for r in recs] == [0, 1, 2, 3]
        assert recs[2]["status"].startswith("failed (") and "RuntimeError: a bug in run 2" in recs[2]["status"]
        assert [r["status"] for r in recs[:2] + recs[3:]] == ["ok"] * 3
    # Inside run_one, an unexpected exception is the run's status (the sweep goes on).
    rec = experiment.run_one("paper_nominal", "pd_fl", 20.0, sim_overrides={**SHORT, "physics_dt": "fast"})
    assert rec["status"].startswith(("error: ", "refused: ")) and rec["controller"] == "pd_fl"


def test_resume_after_a_partial_output_gives_the_same_table(dask_client: Any, tmp_path: Path) -> None:
    address = dask_client.scheduler.address  # --scheduler: the cluster this test session started
    argv = ["sweep", "--controllers", "adrc,csmc", "--scenarios", "paper_nominal", "--rho", "0.7,1,1.3",
            "--seeds", "0", "--scheduler", address, "--no-progress", "--sim-set", "duration_s=4.0"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert experiment.main([*argv, "--out", str(full)]) == 0
    lines = experiment.journal_path(full).read_text().splitlines()
    assert len(lines) == 6 and all(json.loads(ln)["record"]["status"] == "ok" for ln in lines)
    # A sweep killed after 2 runs, the third record cut mid-line.
    experiment.journal_path(part).write_text("\n".join(lines[:2]) + "\n" + lines[2][:40])
    assert experiment.main([*argv, "--out", str(part), "--resume"]) == 0
    assert (part.with_suffix(".md")).read_text() == (full.with_suffix(".md")).read_text()
    assert (part.with_suffix(".csv")).read_text() == (full.with_suffix(".csv")).read_text()
    kept = [json.loads(ln) for ln in lines[:2]]
    again = distributed.read_journal(experiment.journal_path(part))
    assert len(again) == 6 and all(again[e["key"]] == e["record"] for e in kept)  # not run again (same wall_s)
    # --resume with everything there runs nothing and writes the same table.
    before = experiment.journal_path(part).read_text()
    assert experiment.main([*argv, "--out", str(part), "--resume"]) == 0
    assert experiment.journal_path(part).read_text() == before


def test_an_address_with_no_scheduler_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = experiment.main(["sweep", "--controllers", "pd_fl", "--scheduler", "tcp://127.0.0.1:9", "--no-progress",
                          "--out", str(tmp_path / "x"), "--sim-set", "duration_s=0.5"])
    assert rc == 2 and "--scheduler 'tcp://127.0.0.1:9': no dask scheduler answers there" in capsys.readouterr().err


def test_tuning_gives_the_same_optimum_on_a_cluster_as_serially(dask_client: Any) -> None:
    # a training set of 4 (the procedure's is 40): the same machinery, a tenth of the runs
    a = tuning.tune("pd_fl", CONFIG, seed=5, population=5, generations=1, scheduler=distributed.SERIAL, n_train=4)
    b = tuning.tune("pd_fl", CONFIG, seed=5, population=5, generations=1, client=dask_client, n_train=4)
    # The same seed gives the same optimum on any backend: the tuning is reproducible.
    assert a["gains"] == b["gains"] and a["best_cost"] == b["best_cost"] and a["evaluations"] == 10
    assert b["workers"] == 2
    assert a["training"]["n"] == 4 and len(a["training"]["costs"]) == 4


# Last: it kills a worker, whose restart the tests after it would wait for.
def _dies_once(marker: str) -> dict[str, Any]:
    # The first try kills its worker process outright (as an OOM kill or a lost machine would).
    path = Path(marker)
    if not path.exists():
        path.write_text(str(os.getpid()))
        os._exit(1)
    return {"status": "ok", "first_pid": int(path.read_text()), "pid": os.getpid()}


def test_a_run_whose_worker_dies_is_retried(dask_client: Any, tmp_path: Path) -> None:
    (rec,) = distributed.run_tasks(_dies_once, [{"marker": str(tmp_path / "died")}], client=dask_client, retries=2)
    assert rec["status"] == "ok" and rec["pid"] != rec["first_pid"]
    dask_client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed one
