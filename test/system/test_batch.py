"""The batch seam (assembler_ros/batch.py): schedulers, chunks, streamed rows and --resume.

Tests that start a Dask cluster open sockets, so they run only inside the private network
namespace of scripts/test.sh (ASSEMBLER_NETNS=1) and skip elsewhere.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import psutil
import pytest

from assembler_ros import batch
from assembler_ros.cli import _init_task, main
from assembler_ros.core import datasets

needs_netns = pytest.mark.skipif(
    os.environ.get("ASSEMBLER_NETNS") != "1",
    reason="starts a Dask cluster (sockets): run via scripts/test.sh (private network namespace)",
)
FORCE_TOL = 1e-9  # N: the same goal solved in another process gives the same answer
RUN_TIMEOUT = 300  # s, a whole CLI run on a busy 2-core machine


@pytest.fixture(scope="module")
def goals_file(tmp_path_factory, config):
    """40 Extreme-dataset goals as a --goals file (and the goals)."""
    stacks, _ = datasets.generate(config, "extreme", 40, 11)
    path = tmp_path_factory.mktemp("goals") / "goals.jsonl"
    path.write_text("".join(json.dumps({"goal": g.tolist()}) + "\n" for g, _ in stacks))
    return path, [g for g, _ in stacks]


def cli(*argv, **kwargs):
    return subprocess.Popen(
        [sys.executable, "-m", "assembler_ros.cli", *map(str, argv)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def finish(proc, timeout=RUN_TIMEOUT):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def rows_of(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def wait_rows(path, n, proc, timeout=120):
    """Poll until the file holds at least n complete rows (or the run ended)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_text().count("\n") >= n:
            return
        time.sleep(0.02)
    assert proc.poll() is None, (
        f"the run ended (exit {proc.returncode}) before {n} rows: {proc.stderr.read()}"
    )


def assert_each_once(path, n):
    indices = sorted(r["index"] for r in rows_of(path))
    assert indices == list(range(n)), f"indices {indices}"


# --- schedulers and chunks ---------------------------------------------------------


def test_parse_scheduler():
    assert batch.parse_scheduler(None, 3) == batch.Scheduler("pool", 3)
    assert batch.parse_scheduler("pool", 1) == batch.Scheduler("pool", 1)
    assert batch.parse_scheduler("local:2", 7) == batch.Scheduler("local", 2)
    assert batch.parse_scheduler("tcp://127.0.0.1:8786", 1) == batch.Scheduler(
        "tcp", 0, "tcp://127.0.0.1:8786"
    )
    assert batch.parse_scheduler("tcp://node-3.lan:9000", 1).address == "tcp://node-3.lan:9000"
    for bad in (
        "bogus",
        "local:0",
        "local:x",
        "local:",
        "tcp://host",
        "tcp://host:0",
        "tcp://host:70000",
        "tls://host:1",
        "tcp://:1",
        "127.0.0.1:8786",
    ):
        with pytest.raises(batch.BatchError, match="--scheduler"):
            batch.parse_scheduler(bad, 1)
    with pytest.raises(batch.BatchError, match="--workers"):
        batch.parse_scheduler(None, 0)


def test_chunks_keep_every_worker_busy_and_bounded():
    assert batch.chunk_size(1, 2) == 1
    assert batch.chunk_size(40, 2) == 3  # 14 tasks: 7 per worker
    assert batch.chunk_size(10_000, 2) == batch.MAX_CHUNK
    for n in (1, 7, 40, 1000):
        size = batch.chunk_size(n, 2)
        assert 1 <= size <= batch.MAX_CHUNK and (
            size == batch.MAX_CHUNK or -(-n // size) >= min(n, 2)
        )


def test_worker_config_is_one_object_per_equal_config(config):
    copy = config.replace()  # equal values, another object
    assert copy is not config and batch.config_key(copy) == batch.config_key(config)
    assert batch.worker_config(copy) is batch.worker_config(config)
    heavier = config.replace(payload_mass=config.payload_mass + 1)
    assert batch.config_key(heavier) != batch.config_key(config)
    assert batch.worker_config(heavier) is not batch.worker_config(config)


def _model_builds(config, goal):
    """A batch task: solve, then say which process did and how many OPT models it has built."""
    from assembler_ros.core import multistart, opt

    multistart.solve(config, multistart.PoseRequest(goal))
    return os.getpid(), opt.reduced_model.cache_info().misses


def test_models_are_built_once_per_worker_process_not_per_task(config, goals_file):
    _, goals = goals_file
    with batch.connect(batch.parse_scheduler(None, 2)) as cluster:
        assert (
            batch.chunk_size(len(goals), cluster.slots) < len(goals) // 2
        )  # many tasks per process
        seen = batch.run_ordered(cluster, _model_builds, config.replace(), goals)
    builds = {}
    for pid, misses in seen:
        builds.setdefault(pid, set()).add(misses)
    assert all(len(m) == 1 for m in builds.values()), (
        builds
    )  # no task after a process's first built one


def _worker_settings(config, item):
    import dask

    return os.environ.get("MALLOC_TRIM_THRESHOLD_"), dask.config.get(
        "distributed.worker.profile.enabled"
    )


@needs_netns
def test_local_cluster_workers_run_with_glibcs_adaptive_malloc_and_no_profiler(config):
    # a fixed trim threshold made every MUMPS work array an mmap: solves 25 % slower than in the
    # pool
    with batch.connect(batch.parse_scheduler("local:2", 2)) as cluster:
        seen = batch.run_ordered(cluster, _worker_settings, config, list(range(4)))
    assert set(seen) == {(None, False)}
    assert (
        "MALLOC_TRIM_THRESHOLD_" not in os.environ
    )  # the nanny sets its spawn environment here too


@pytest.mark.parametrize("workers", [1, 2])
def test_run_yields_every_index_once(config, goals_file, workers):
    _, goals = goals_file
    items = [(k, ("sik", g)) for k, g in enumerate(goals[:10])]
    with batch.connect(batch.parse_scheduler(None, workers)) as cluster:
        got = dict(batch.run(cluster, _init_task, config, items))
        ordered = batch.run_ordered(cluster, _init_task, config, [item for _, item in items])
    assert sorted(got) == list(range(10))
    expected = [_init_task(config, item) for _, item in items]
    assert [got[k]["max_force"] for k in range(10)] == [d["max_force"] for d in expected]
    assert [d["max_force"] for d in ordered] == [d["max_force"] for d in expected]


# --- rows and resume -----------------------------------------------------------------


def test_read_rows_cuts_a_torn_last_line(tmp_path):
    path = tmp_path / "rows.jsonl"
    path.write_text('{"index": 0, "a": 1}\n{"index": 2, "a": 3}\n{"index": 1, "a"')
    assert sorted(batch.read_rows(path)) == [0, 2]
    assert path.read_text().endswith('"a": 3}\n')
    out, done = batch.open_rows(path, resume=True)
    with out:
        batch.write_row(out, 1, {"a": 2})
    assert sorted(r["index"] for r in rows_of(path)) == [0, 1, 2]
    assert batch.read_rows(tmp_path / "missing.jsonl") == {}


@pytest.mark.parametrize(
    "text, needle",
    [
        ('{"index": 0}\nnot json\n{"index": 1}\n', "not JSON"),
        ('{"index": 0}\n{"a": 1}\n', "without an integer 'index'"),
        ('{"index": 0}\n{"index": 0}\n', "appears twice"),
    ],
)
def test_read_rows_refuses_a_file_it_cannot_resume(tmp_path, text, needle):
    path = tmp_path / "rows.jsonl"
    path.write_text(text)
    with pytest.raises(batch.BatchError, match=needle):
        batch.read_rows(path)


def test_resume_refuses_rows_of_other_goals(capsys, tmp_path, goals_file):
    path, goals = goals_file
    out = tmp_path / "init.jsonl"
    out.write_text(json.dumps({"index": 0, "goal": (goals[0] + 0.01).tolist()}) + "\n")
    code = main(["init", "--goals", str(path), "--method", "sik", "-o", str(out), "--resume"])
    err = capsys.readouterr().err
    assert code == 2 and "other goals" in err and len(err.splitlines()) == 1


def test_init_streams_rows_with_index_and_resumes(capsys, tmp_path, goals_file):
    path, goals = goals_file
    out = tmp_path / "init.jsonl"
    assert (
        main(["init", "--goals", str(path), "--method", "sik", "-o", str(out), "--workers", "2"])
        == 0
    )
    full = {r["index"]: r for r in rows_of(out)}
    assert sorted(full) == list(range(len(goals)))
    assert all(full[k]["goal"] == goals[k].tolist() for k in full)
    kept = out.read_text().splitlines()[:15]
    out.write_text(
        "\n".join(kept) + "\n" + kept[15 % len(kept)][:30]
    )  # a killed run's torn last row
    assert main(["init", "--goals", str(path), "--method", "sik", "-o", str(out), "--resume"]) == 0
    again = rows_of(out)
    assert out.read_text().splitlines()[:15] == kept  # finished rows stay as they were
    assert_each_once(out, len(goals))
    assert all(r["max_force"] == full[r["index"]]["max_force"] for r in again)
    capsys.readouterr()


@pytest.mark.slow
def test_pose_run_killed_midway_then_resumed_holds_every_goal_once(tmp_path, goals_file):
    path, goals = goals_file
    out = tmp_path / "pose.jsonl"
    proc = cli("pose", "--goals", path, "-o", out, "--workers", "2", start_new_session=True)
    wait_rows(out, 6, proc)
    os.killpg(proc.pid, signal.SIGKILL)  # the run and its pool, as a kill -9 of the job would
    proc.communicate(timeout=30)
    before = out.read_text()
    assert 6 <= before.count("\n") < len(goals), (
        "the run finished before the kill; nothing to resume"
    )
    code, _, err = finish(cli("pose", "--goals", path, "-o", out, "--workers", "2", "--resume"))
    assert code == 0, err
    assert out.read_text().startswith(before[: before.rfind("\n") + 1])
    assert_each_once(out, len(goals))


# --- Dask ------------------------------------------------------------------------------


@needs_netns
@pytest.mark.slow
def test_pose_pool_and_local_dask_give_identical_answers(tmp_path, goals_file):
    path, goals = goals_file
    runs = {}
    for name, extra in (("pool", []), ("dask", ["--scheduler", "local:2"])):
        out = tmp_path / f"{name}.jsonl"
        code, _, err = finish(cli("pose", "--goals", path, "-o", out, *extra))
        assert code == 0, err
        assert_each_once(out, len(goals))
        runs[name] = {r["index"]: r for r in rows_of(out)}
    for k in range(len(goals)):
        a, b = runs["pool"][k], runs["dask"][k]
        assert a["status"] == b["status"], k
        assert a["pose"]["max_force"] == pytest.approx(
            b["pose"]["max_force"], abs=FORCE_TOL, rel=0
        ), k


@needs_netns
@pytest.mark.slow
def test_dask_worker_killed_mid_run_still_leaves_every_goal_done(tmp_path, goals_file):
    path, goals = goals_file
    out = tmp_path / "pose.jsonl"
    proc = cli("pose", "--goals", path, "-o", out, "--scheduler", "local:2")
    wait_rows(out, 1, proc)
    workers = [
        c
        for c in psutil.Process(proc.pid).children(recursive=True)
        if any("spawn_main" in part for part in c.cmdline())
    ]
    assert len(workers) == 2, [c.cmdline() for c in workers]
    workers[0].kill()
    assert out.read_text().count("\n") < len(goals), "the run finished before the kill"
    code, _, err = finish(proc)
    assert code == 0, err
    assert_each_once(out, len(goals))


@needs_netns
def test_scheduler_nobody_listens_is_exit_2_within_10_s(tmp_path, goals_file):
    path, _ = goals_file
    with socket.socket() as s:  # a loopback port that was free a moment ago
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "never.jsonl"
    t0 = time.monotonic()
    code, stdout, err = finish(
        cli("pose", "--goals", path, "-o", out, "--scheduler", f"tcp://127.0.0.1:{port}"),
        timeout=30,
    )
    assert time.monotonic() - t0 < 10.0
    assert code == 2 and stdout == "" and not out.exists()
    assert err.startswith("assembler: error: --scheduler") and len(err.splitlines()) == 1, err


@pytest.mark.parametrize("spec", ["bogus", "local:0", "tcp://127.0.0.1", "tcp://127.0.0.1:99999"])
@pytest.mark.usefixtures("no_stray_output")
def test_malformed_scheduler_is_exit_2(capsys, tmp_path, goals_file, spec):
    path, _ = goals_file
    t0 = time.monotonic()
    code = main(
        ["pose", "--goals", str(path), "-o", str(tmp_path / "x.jsonl"), "--scheduler", spec]
    )
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and time.monotonic() - t0 < 10.0
    assert err.startswith("assembler: error: --scheduler") and len(err.splitlines()) == 1


@needs_netns
def test_bench_batch_compares_pool_and_dask(config, tmp_path):
    from assembler_ros.bench import batch as batch_bench

    code = batch_bench.main(
        config,
        n=6,
        seed=1,
        workers=2,
        schedulers=["pool", "local:2"],
        repeats=1,
        out_dir=tmp_path,
        data_dir=None,
        command="test",
    )
    assert code == 0
    runs = rows_of(tmp_path / "runs.jsonl")
    assert [r["scheduler"] for r in runs] == ["pool", "local:2"]
    assert all(r["goals_per_s"] > 0 and r["status_differences"] == 0 for r in runs)
    assert np.max([r["max_force_difference"] for r in runs]) <= FORCE_TOL
    assert len(rows_of(tmp_path / "goals.jsonl")) == 12
    assert "goals/s" in (tmp_path / "results.md").read_text()
