"""Where the runs of a sweep, a tuning or a robustness study execute: dask.distributed.

    with cluster(scheduler=None, workers=None) as client:   # a LocalCluster: cores x 1 thread, processes
        records = run_tasks(run_one, tasks, client=client, journal=Path("out.jsonl"), resume=True)

- ``scheduler``: None starts a LocalCluster on this machine (one worker process per core, one
  thread each: the runs are CPU-bound Python, so threads would share one GIL); an address
  (``tcp://host:8786``) joins a running cluster (``dask scheduler`` + ``dask worker`` on each
  machine, with the same uwarm install and the config directory at the same path); ``serial``
  runs everything in this process, in order (tests, profiling, a debugger).
- **Identical results**: a run depends only on its parameters (the plant's seed is one of them),
  never on which worker, in which order, or how many at once; records come back in the tasks'
  order. The serial path and any cluster give the same records (tests/test_distributed.py).
- **Never lost**: ``run_one`` records an exception inside a run as its status (``error: ...``);
  a task that still raises, or whose worker died, is tried again (dask's ``retries``,
  ``RETRIES``), and one that failed every try is a record with status ``failed (N tries): ...``.
- **Resumable**: with ``journal``, every finished record is appended as one JSON line
  ``{"key": ..., "record": ...}`` as it arrives (flushed: a killed sweep keeps what finished);
  with ``resume``, the runs whose key is already there are not run again. The key is the task's
  parameters (canonical JSON, the config directory left out), so the order does not matter; it
  is not the code's or the files' version: resume a sweep, not a sweep of changed gains.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from uwarm_core.config import ConfigError

SERIAL = "serial"
RETRIES = 2  # a run whose worker died is tried on another worker this many more times
Task = Mapping[str, Any]
Record = dict[str, Any]


def _quiet_plant() -> None:
    # The plant's overheating warning is for a run someone reads, not for each of thousands of
    # runs in a worker's log (a worker is a fresh process: the parent's level is not inherited).
    logging.getLogger("uwarm_sim.plant").setLevel(logging.ERROR)


def _call(fn: Callable[..., Any], task: Task) -> Any:
    _quiet_plant()
    return fn(**task)


def _call_chunk(fn: Callable[..., Any], tasks: Sequence[Task]) -> list[Any]:
    """Several runs in one dask task (a run is ~0.1 s; a task's own cost, on the scheduler that shares
    the machine's cores, is not negligible next to it). A run that raises gives None: it is tried again
    alone, with the retries a single run gets."""
    _quiet_plant()
    batch = getattr(fn, "batch", None)
    if batch is not None:  # fn.batch(tasks): the chunk's runs stepped as one (uwarm_lab.offline.run_batch)
        try:
            return list(batch(tasks))
        except Exception:  # tried again one by one (run_tasks), where each run's error is recorded
            return [None] * len(tasks)
    out: list[Any] = []
    for task in tasks:
        try:
            out.append(fn(**task))
        except Exception:  # tried again on its own (run_tasks), where its error is recorded
            out.append(None)
    return out


CHUNK_MAX = 8  # runs per dask task at most: the last chunks still spread over the workers
BATCH_MAX = 40  # for a fn that steps a chunk as one batch: the per-period Python is shared by this many


def _chunks(todo: Sequence[int], workers: int, most: int = CHUNK_MAX) -> list[list[int]]:
    size = max(1, min(most, len(todo) // (8 * max(workers, 1))))
    return [list(todo[i:i + size]) for i in range(0, len(todo), size)]


def _call_one(fn: Callable[[Any], Any], x: Any) -> Any:
    _quiet_plant()
    return fn(x)


@contextlib.contextmanager
def cluster(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A dask Client (None for ``serial``): a LocalCluster of ``workers`` processes (default: the
    cores), one thread each, when ``scheduler`` is None; else the cluster at that address."""
    if scheduler == SERIAL:
        yield None
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="5s")  # a real scheduler answers in well under 1 s
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler {scheduler!r}: no dask scheduler answers there ({exc}); "
                              f"start one (dask scheduler), or omit --scheduler for a LocalCluster") from exc
        with client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    if n < 1:
        raise ConfigError(f"workers = {n}: allowed range [1, inf)")
    import dask

    # Workers forked from this process start with its imports (numpy, uwarm, dask: ~1.3 s of a
    # spawned worker's start here), and a restarted one too: the setting stays while the cluster does.
    with dask.config.set({"distributed.worker.multiprocessing-method": "fork"}), \
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, **LOCAL_CLUSTER_OPTIONS,
                         silence_logs=logging.ERROR) as lc, Client(lc) as client:
        yield client


# No dashboard (nothing reads it here); the scheduler's own HTTP server (health, metrics) on a free
# loopback port, not its default 8787, which a second cluster on the machine finds taken.
LOCAL_CLUSTER_OPTIONS: dict[str, Any] = {"dashboard_address": None,
                                         "scheduler_kwargs": {"dashboard_address": "127.0.0.1:0"}}


def task_key(task: Task) -> str:
    """A run's identity in a journal: its parameters as canonical JSON (config directory left out)."""
    return json.dumps({k: v for k, v in task.items() if k != "cfg"}, sort_keys=True, default=str)


def read_journal(path: Path) -> dict[str, Record]:
    """The records of a journal by key; a last line cut short by a kill is ignored."""
    done: dict[str, Record] = {}
    if not path.is_file():
        return done
    for line in path.read_text().splitlines():
        try:
            entry = json.loads(line)
            done[entry["key"]] = entry["record"]
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    return done


def run_tasks(fn: Callable[..., Record], tasks: Sequence[Task], *, client: Any = None,
              journal: Path | None = None, resume: bool = False, progress: bool = False,
              describe: Callable[[Task], Record] | None = None, retries: int = RETRIES) -> list[Record]:
    """``fn(**task)`` for every task, on ``client`` (None: in this process); records in the tasks'
    order. ``describe(task)``: the record's parameters when its worker was lost (default: the task)."""
    keys = [task_key(t) for t in tasks]
    if len(set(keys)) != len(keys):
        raise ConfigError("the same run is listed twice (identical parameters); a journal could not tell them apart")
    done = read_journal(journal) if journal is not None and resume else {}
    if journal is not None:
        # Rewritten with the whole entries only: a line cut short by a kill must not swallow the next.
        journal.parent.mkdir(parents=True, exist_ok=True)
        journal.write_text("".join(json.dumps({"key": k, "record": r}, default=str) + "\n" for k, r in done.items()))
    todo = [i for i, k in enumerate(keys) if k not in done]
    results: dict[int, Record] = {}
    from tqdm import tqdm

    with contextlib.ExitStack() as stack:
        out = stack.enter_context(journal.open("a")) if journal is not None else None
        bar = stack.enter_context(tqdm(total=len(todo), desc="runs", unit="run", disable=not progress,
                                       file=sys.stderr))

        def finish(i: int, rec: Record) -> None:
            results[i] = rec
            if out is not None:
                out.write(json.dumps({"key": keys[i], "record": rec}, default=str) + "\n")
                out.flush()
            bar.update(1)

        def failed(i: int, exc: BaseException, tries: int) -> Record:
            rec = {**(describe(tasks[i]) if describe else dict(tasks[i])),
                   "status": f"failed ({tries} tries): {type(exc).__name__}: {exc}"[:300]}
            rec.pop("cfg", None)
            return rec

        if client is None:
            for i in todo:
                try:
                    rec = _call(fn, tasks[i])
                except Exception as exc:  # every run ends as a record
                    rec = failed(i, exc, 1)
                finish(i, rec)
        else:
            from distributed import as_completed

            chunks = _chunks(todo, sum(client.nthreads().values()), BATCH_MAX if hasattr(fn, "batch") else CHUNK_MAX)
            futures = client.map(_call_chunk, [fn] * len(chunks), [[tasks[i] for i in c] for c in chunks], pure=False)
            members = {f.key: c for f, c in zip(futures, chunks, strict=True)}
            alone: list[int] = []  # runs of a chunk that raised or lost its worker: each run again, on its own
            for fut in as_completed(futures):
                chunk = members[fut.key]
                try:
                    recs = fut.result()
                except Exception:  # KilledWorker, pickling: its runs are tried one by one
                    recs = [None] * len(chunk)
                for i, rec in zip(chunk, recs, strict=True):
                    if rec is None:
                        alone.append(i)
                    else:
                        finish(i, rec)
                fut.release()
            # retries: dask runs a task again when its worker died (or it raised) before giving up.
            singles = client.map(_call, [fn] * len(alone), [tasks[i] for i in alone], pure=False, retries=retries)
            index = {f.key: i for f, i in zip(singles, alone, strict=True)}
            for fut in as_completed(singles):
                i = index[fut.key]
                try:
                    rec = fut.result()
                except Exception as exc:  # every run ends as a record (KilledWorker, pickling)
                    rec = failed(i, exc, retries + 1)
                finish(i, rec)
                fut.release()
    return [done[k] if k in done else results[i] for i, k in enumerate(keys)]


def mapper(client: Any, retries: int = RETRIES) -> Callable[[Callable[[Any], Any], Sequence[Any]], list[Any]]:
    """A ``map(fn, xs)`` for scipy's ``workers=`` (differential_evolution's population): on
    ``client``'s workers, results in order; in this process when ``client`` is None."""
    def _map(fn: Callable[[Any], Any], xs: Sequence[Any]) -> list[Any]:
        xs = list(xs)
        if client is None:
            return [_call_one(fn, x) for x in xs]
        return client.gather(client.map(_call_one, [fn] * len(xs), xs, pure=False, retries=retries))
    return _map


def add_backend_args(p: argparse.ArgumentParser) -> None:
    """--jobs, --scheduler, --resume: where the runs go (uwarm_lab.distributed), shared by the subcommands."""
    p.add_argument("--jobs", type=int, default=None, help="LocalCluster worker processes (default: all cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running dask scheduler (tcp://host:8786); 'serial': in this process; "
                        "default: a LocalCluster on this machine")
    p.add_argument("--resume", action="store_true",
                   help="skip the runs already in the journal (OUT.jsonl) and run the rest")
