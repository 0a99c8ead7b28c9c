"""The one seam for many-goal commands: run a task over goals somewhere, results as they finish.

Where (``--scheduler``, :func:`parse_scheduler`):

- default (or ``pool``): a local process pool of ``--workers`` processes, nothing to set up;
  one worker runs in this process;
- ``local:N``: an embedded Dask distributed ``LocalCluster`` of N worker processes;
- ``tcp://HOST:PORT``: a running Dask scheduler (``dask scheduler``, ``dask worker``).

A task is a module-level function ``task(config, item) -> result`` (picklable by
reference). Goals go out in chunks (:func:`chunk_size`) so scheduling costs a few per
cent of the solve time; each chunk runs with this process's one copy of the config
(:func:`worker_config`), so the solver models, cached per config object, are built
once per worker process and not per task.

Results stream: :func:`run` yields ``(index, result)`` as chunks finish, and the
commands write each row with its ``index`` at once (:func:`open_rows`), so a killed run
keeps what it finished and ``--resume`` completes the file, every goal exactly once.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import functools
import hashlib
import json
import logging
import math
import os
import re
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence, TextIO

import numpy as np
import yaml

from assembler_ros.core.config import AssemblerConfig, default_config_path

CONNECT_TIMEOUT = 4.0  # s: a --scheduler nobody answers is an error well within 10 s
TASK_RETRIES = 2  # Dask re-runs a chunk whose worker died this many times more
CHUNKS_PER_SLOT = 8  # enough chunks per worker that the last ones finish together
MAX_CHUNK = 16  # goals: a killed run loses at most this many per worker in flight


_TCP = re.compile(r"^tcp://(?P<host>[^\s:/]+|\[[0-9A-Fa-f:.]+\]):(?P<port>\d{1,5})$")


class BatchError(ValueError):
    """A bad --scheduler, or a results file that cannot be resumed: a one-line error."""


@dataclasses.dataclass(frozen=True)
class Scheduler:
    """Where a batch runs. kind: "pool", "local" or "tcp"; workers: processes of a pool
    or LocalCluster (0 for tcp: the cluster's own); address: a tcp scheduler's."""

    kind: str
    workers: int
    address: str = ""

    def describe(self) -> str:
        if self.kind == "pool":
            return (
                f"local process pool of {self.workers} workers"
                if self.workers > 1
                else "this process"
            )
        if self.kind == "local":
            return f"Dask LocalCluster of {self.workers} worker processes"
        return f"Dask scheduler {self.address}"


def parse_scheduler(spec: str | None, workers: int) -> Scheduler:
    """``--scheduler`` (None or "pool": the process pool of ``workers``) as a Scheduler."""
    if workers < 1:
        raise BatchError(f"--workers: need at least 1, got {workers}")
    if spec is None or spec == "pool":
        return Scheduler("pool", workers)
    if spec.startswith("local:"):
        n = spec[len("local:") :]
        if not n.isdigit() or int(n) < 1:
            raise BatchError(f"--scheduler {spec}: local:N needs N >= 1 worker processes")
        return Scheduler("local", int(n))
    m = _TCP.match(spec)
    if m is None or not 1 <= int(m["port"]) <= 65535:
        raise BatchError(f"--scheduler {spec!r}: expected pool, local:N or tcp://HOST:PORT")
    return Scheduler("tcp", 0, spec)


# --- worker side ---------------------------------------------------------------

_CONFIGS: dict[str, AssemblerConfig] = {}


def config_key(config: AssemblerConfig) -> str:
    """A digest of a config's values (configs compare by identity, so equal copies differ)."""
    h = hashlib.sha256()
    for f in dataclasses.fields(config):
        v = np.asarray(getattr(config, f.name), dtype=float)
        h.update(f.name.encode() + repr(v.shape).encode() + v.tobytes())
    return h.hexdigest()


def worker_config(config: AssemblerConfig) -> AssemblerConfig:
    """This process's first copy of a config equal to ``config``: every later task of the
    process hits the same solver-model caches (keyed by config object)."""
    return _CONFIGS.setdefault(config_key(config), config)


def _run_chunk(
    task: Callable[[AssemblerConfig, Any], Any],
    config: AssemblerConfig,
    chunk: list[tuple[int, Any]],
) -> list[tuple[int, Any]]:
    config = worker_config(config)
    return [(k, task(config, item)) for k, item in chunk]


# --- the cluster ---------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Cluster:
    """An open place to run calls. map_unordered(fn, [args, ...]) yields each call's
    result as it finishes; slots: worker processes (for chunk sizing)."""

    map_unordered: Callable[[Callable, list[tuple]], Iterator[Any]]
    slots: int


def _inline(fn: Callable, argsets: list[tuple]) -> Iterator[Any]:
    return (fn(*args) for args in argsets)


def _futures(
    submit: Callable, completed: Callable
) -> Callable[[Callable, list[tuple]], Iterator[Any]]:
    def map_unordered(fn: Callable, argsets: list[tuple]) -> Iterator[Any]:
        futures = [submit(fn, *args) for args in argsets]
        try:
            for f in completed(futures):
                yield f.result()
        finally:  # stopped early (an error, Ctrl-C): drop what has not started
            for f in futures:
                f.cancel()

    return map_unordered


@contextlib.contextmanager
def connect(scheduler: Scheduler) -> Iterator[Cluster]:
    """Open the scheduler's cluster for the duration of the block.

    Raises BatchError when a tcp scheduler does not answer within CONNECT_TIMEOUT.
    """
    if scheduler.kind == "pool":
        if scheduler.workers == 1:
            yield Cluster(_inline, 1)
            return
        pool = cf.ProcessPoolExecutor(scheduler.workers)
        try:
            yield Cluster(_futures(pool.submit, cf.as_completed), scheduler.workers)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    import dask
    import distributed  # only a --scheduler run needs Dask

    cluster = None
    if scheduler.kind == "local":
        # Loopback only, no dashboard (it would want bokeh and another port); one thread
        # per process: IPOPT runs single-threaded and models are per process.
        with dask.config.set(worker_settings()):
            cluster = distributed.LocalCluster(
                n_workers=scheduler.workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
        address = cluster.scheduler_address
    else:
        address = scheduler.address
    try:
        try:
            client = distributed.Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
        except (OSError, TimeoutError) as e:
            raise BatchError(
                f"--scheduler {address}: no Dask scheduler answered within "
                f"{CONNECT_TIMEOUT:g} s ({type(e).__name__})"
            ) from None
        try:
            slots = scheduler.workers or max(1, sum(client.nthreads().values()))
            submit = functools.partial(client.submit, pure=False, retries=TASK_RETRIES)
            # not the default client
            completed = functools.partial(distributed.as_completed, loop=client.loop)
            yield Cluster(_futures(submit, completed), slots)
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


def worker_settings() -> dict[str, Any]:
    """config/dask.yaml as dotted Dask keys (``dask.config.set`` replaces a nested value whole)."""
    flat: dict[str, Any] = {}

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(f"{prefix}.{key}" if prefix else str(key), value)
        else:
            flat[prefix] = node

    walk("", yaml.safe_load(default_config_path().with_name("dask.yaml").read_text()))
    return flat


def chunk_size(n: int, slots: int) -> int:
    """Goals per task: CHUNKS_PER_SLOT tasks per worker, at most MAX_CHUNK goals."""
    return max(1, min(MAX_CHUNK, math.ceil(n / (CHUNKS_PER_SLOT * max(1, slots)))))


def run(
    cluster: Cluster,
    task: Callable[[AssemblerConfig, Any], Any],
    config: AssemblerConfig,
    items: Sequence[tuple[int, Any]],
) -> Iterator[tuple[int, Any]]:
    """``task(config, item)`` for every ``(index, item)``; yields ``(index, result)`` as
    chunks finish (any order, each index once)."""
    items = list(items)
    size = chunk_size(len(items), cluster.slots)
    chunks = [(task, config, items[i : i + size]) for i in range(0, len(items), size)]
    for done in cluster.map_unordered(_run_chunk, chunks):
        yield from done


def run_ordered(
    cluster: Cluster,
    task: Callable[[AssemblerConfig, Any], Any],
    config: AssemblerConfig,
    items: Sequence[Any],
    progress=None,
) -> list[Any]:
    """Results of ``task(config, item)`` for every item, in item order (benchmarks).
    progress: optional object with update(k), told of every finished item."""
    out: list[Any] = [None] * len(items)
    for k, result in run(cluster, task, config, list(enumerate(items))):
        out[k] = result
        if progress is not None:
            progress.update(1)
    return out


# --- result rows -----------------------------------------------------------------


def read_rows(path: str | os.PathLike) -> dict[int, dict]:
    """The rows of a results file by index. A torn last line (a killed run's) is cut off
    the file so that appending continues it; a bad row anywhere else is an error."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return {}
    except OSError as e:
        raise BatchError(f"{path}: cannot read ({e.strerror})") from None
    end = data.rfind(b"\n") + 1
    rows: dict[int, dict] = {}
    for k, line in enumerate(data[:end].splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise BatchError(f"{path}:{k}: not JSON ({e.msg}); cannot resume") from None
        if not isinstance(row, dict) or not isinstance(row.get("index"), int):
            raise BatchError(f"{path}:{k}: a row without an integer 'index'; cannot resume")
        if row["index"] in rows:
            raise BatchError(f"{path}:{k}: index {row['index']} appears twice; cannot resume")
        rows[row["index"]] = row
    if end < len(data):
        with open(path, "r+b") as f:
            f.truncate(end)
    return rows


def open_rows(path: str | os.PathLike, resume: bool) -> tuple[TextIO, dict[int, dict]]:
    """(file to append rows to, rows already finished): with resume, the file's rows
    (see :func:`read_rows`); without, an emptied file and no rows."""
    done = read_rows(path) if resume else {}
    try:
        return open(path, "a" if resume else "w"), done
    except OSError as e:
        raise BatchError(f"{path}: cannot write ({e.strerror})") from None


def write_row(out: TextIO, index: int, row: dict) -> None:
    """One JSON Lines row, ``index`` first, flushed so a killed run keeps it."""
    out.write(json.dumps({"index": index, **row}) + "\n")
    out.flush()


def check_goal(row: dict, goal: np.ndarray, where: str) -> None:
    """A resumed row must be for the goal its index has now (JSON round-trips floats exactly)."""
    got = row.get("goal")
    if not (
        isinstance(got, list)
        and len(got) == 6
        and np.array_equal(np.asarray(got, dtype=float), goal)
    ):
        raise BatchError(
            f"{where}: row {row['index']} has goal {got}, expected {goal.tolist()}: "
            f"the file was made from other goals; cannot resume"
        )
