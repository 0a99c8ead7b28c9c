"""``assembler``: the offline command line for the Assembler core.

Goals are TAA end-effector poses in the base frame: X Y Z (m) RX RY RZ (rad).
Pose documents (msg_docs/pose_document.md) go to stdout or ``-o``; progress and
summaries go to stderr. Bad input exits with status 2 and a one-line error.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, TextIO

import numpy as np
from tqdm import tqdm

from assembler_ros import batch
from assembler_ros.core import datasets, payload_id
from assembler_ros.core.config import AssemblerConfig, ConfigError, load_config
from assembler_ros.core.evaluation import PoseReport, evaluate
from assembler_ros.core.joints import joint_names
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.locks import LegLocks
from assembler_ros.core.methods import Formulation, Initialiser, Method, values
from assembler_ros.core.pose_document import (
    DocumentError,
    parse_goal,
    plates_from_document,
    to_document,
)
from assembler_ros.core.same_sp import BENT_OVER_GOAL, same_sp_init
from assembler_ros.core.sik import sik_init
from assembler_ros.core.transforms import taa_to_transform

INITIALISERS: dict[str, Callable[[AssemblerConfig, np.ndarray], Any]] = {
    Initialiser.SAME: same_sp_init,
    Initialiser.SIK: sik_init,
}


class UsageError(ValueError):
    """Bad command-line input; reported as a one-line error with exit status 2."""


# --- input -------------------------------------------------------------------


def _read_text(path: str) -> str:
    if path == "-":
        return sys.stdin.read()
    try:
        return Path(path).read_text()
    except OSError as e:
        raise UsageError(f"{path}: cannot read ({e.strerror})") from None


def read_json_documents(path: str) -> list[tuple[int, Any]]:
    """One JSON document, or JSON Lines: [(line number, value), ...]."""
    text = _read_text(path)
    if not text.strip():
        raise UsageError(f"{path}: empty file, expected JSON")
    try:
        return [(1, json.loads(text))]
    except json.JSONDecodeError:
        pass
    out = []
    for k, line in enumerate(text.splitlines(), 1):
        if line.strip():
            try:
                out.append((k, json.loads(line)))
            except json.JSONDecodeError as e:
                raise UsageError(f"{path}:{k}: not JSON ({e.msg})") from None
    return out


def read_goals(path: str) -> list[np.ndarray]:
    """Goals from JSON Lines records, each with a ``"goal": [6 numbers]`` key."""
    goals = []
    for k, record in read_json_documents(path):
        if not isinstance(record, dict) or "goal" not in record:
            raise UsageError(f"{path}:{k}: expected an object with a 'goal' key")
        try:
            goals.append(parse_goal(record["goal"]))
        except DocumentError as e:
            raise UsageError(f"{path}:{k}: {e}") from None
    return goals


def _goal_matrix(goal: np.ndarray) -> np.ndarray:
    return taa_to_transform(goal)


# --- output ------------------------------------------------------------------


def _open_out(path: str | None) -> TextIO:
    if path is None or path == "-":
        return sys.stdout
    try:
        return open(path, "w")
    except OSError as e:
        raise UsageError(f"{path}: cannot write ({e.strerror})") from None


def _write_lines(path: str | None, docs: Iterable[dict]) -> None:
    out = _open_out(path)
    try:
        for doc in docs:
            out.write(json.dumps(doc) + "\n")
            out.flush()
    finally:
        if out is not sys.stdout:
            out.close()


def _command_line(fallback: str) -> str:
    """The command as typed (for a report's header), else ``fallback`` (called from Python)."""
    return "assembler " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("assembler") else fallback


# --- commands ----------------------------------------------------------------


def cmd_check(args: argparse.Namespace, config: AssemblerConfig) -> int:
    def docs() -> Iterator[dict]:
        for k, record in read_json_documents(args.file):
            goal = None
            if isinstance(record, dict) and "gen" in record:  # a dataset record
                goal, record = record.get("goal"), record["gen"]
            try:
                plates = plates_from_document(record, config.num_sps)
                T_goal = None if goal is None else _goal_matrix(parse_goal(goal))
            except DocumentError as e:
                raise UsageError(f"{args.file}:{k}: {e}") from None
            yield to_document(evaluate(config, plates, T_goal))

    _write_lines(args.output, docs())
    return 0


def _goals_from_args(args: argparse.Namespace) -> list[np.ndarray]:
    if args.goals is not None:
        return read_goals(args.goals)
    try:
        return [parse_goal(list(args.goal), "--goal")]
    except DocumentError as e:
        raise UsageError(str(e)) from None


def _init_task(config: AssemblerConfig, item: tuple[str, np.ndarray]) -> dict:
    """A batch task: (method, goal) -> the initialiser's pose document."""
    method, goal = item
    result = INITIALISERS[method](config, goal)
    return to_document(evaluate(config, result.T_base_plate, _goal_matrix(goal)))


def _run_goals(
    args: argparse.Namespace,
    config: AssemblerConfig,
    task: Callable,
    goals: list[np.ndarray],
    items: list,
    row: Callable[[np.ndarray, Any], dict],
    desc: str,
) -> None:
    """Many goals through the batch seam: ``row(goal, task result)`` to the output as each
    finishes, with its ``index``; ``--resume`` keeps the rows already there."""
    scheduler = batch.parse_scheduler(args.scheduler, args.workers)
    if args.resume and args.output in (None, "-"):
        raise UsageError("--resume: needs -o FILE (the file to complete)")
    with batch.connect(
        scheduler
    ) as cluster:  # first: a bad --scheduler leaves the output untouched
        done: dict[int, dict]
        if args.output in (None, "-"):
            out, done = sys.stdout, {}
        else:
            out, done = batch.open_rows(args.output, args.resume)
        try:
            for k, r in done.items():
                if k >= len(goals):
                    raise UsageError(
                        f"{args.output}: row index {k} but only {len(goals)} goals; cannot resume"
                    )
                batch.check_goal(r, goals[k], args.output)
            todo = [(k, item) for k, item in enumerate(items) if k not in done]
            with tqdm(
                total=len(items),
                initial=len(done),
                desc=desc,
                file=sys.stderr,
                disable=len(items) < 2,
                leave=False,
            ) as bar:
                for k, result in batch.run(cluster, task, config, todo):
                    batch.write_row(out, k, row(goals[k], result))
                    bar.update(1)
        finally:
            if out is not sys.stdout:
                out.close()


def cmd_init(args: argparse.Namespace, config: AssemblerConfig) -> int:
    goals = _goals_from_args(args)
    if args.goals is None:
        _write_lines(args.output, [_init_task(config, (args.method, goals[0]))])
        return 0
    _run_goals(
        args,
        config,
        _init_task,
        goals,
        [(args.method, g) for g in goals],
        lambda goal, doc: {"goal": goal.tolist(), **doc},
        f"init {args.method}",
    )
    return 0


def cmd_dataset(args: argparse.Namespace, config: AssemblerConfig) -> int:
    if args.n < 1:
        raise UsageError(f"-n: need at least 1 stack, got {args.n}")

    def bar(total: int, desc: str) -> tqdm:
        return tqdm(total=total, desc=desc, file=sys.stderr, leave=False)

    stacks, summary = datasets.generate(config, args.kind, args.n, args.seed, bar)
    records = (
        {
            "index": k,
            "kind": summary.kind.value,
            "goal": goal.tolist(),
            "gen": to_document(evaluate(config, plates)),
        }
        for k, (goal, plates) in enumerate(stacks)
    )
    _write_lines(args.output, records)
    print(summary.describe(), file=sys.stderr)
    return 0


def lock_lengths(items: list[str] | None) -> dict[str, float | None]:
    """--lock NAME[=LENGTH] values: joint name -> length (m), None where none was given;
    UsageError for a repeated name or a length that is not a number."""
    held: dict[str, float | None] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if name in held:
            raise UsageError(f"--lock {name}: given more than once")
        try:
            held[name] = float(value) if sep else None
        except ValueError:
            raise UsageError(f"--lock {item}: the length must be a number (m)") from None
    return held


def leg_locks(
    config: AssemblerConfig, lengths: dict[str, float | None], default: np.ndarray
) -> LegLocks:
    """The locks, a leg without a length held at its length in ``default`` ((N, 6) m);
    UsageError for a bad name or a length outside the stroke."""
    from assembler_ros.core.joints import joint_index

    try:
        resolved = {
            name: float(default.ravel()[joint_index(name, config.num_sps)])
            if length is None
            else length
            for name, length in lengths.items()
        }
        return LegLocks.of(config, resolved)
    except (KeyError, ValueError) as e:
        raise UsageError(f"--lock: {e.args[0]}") from None


def cmd_pose(args: argparse.Namespace, config: AssemblerConfig) -> int:
    from assembler_ros.core import multistart  # casadi: loaded only by the commands that optimise
    from assembler_ros.core.opt import OptOptions

    if args.starts < 1:
        raise UsageError(f"--starts: need at least 1, got {args.starts}")
    if args.workers < 1:
        raise UsageError(f"--workers: need at least 1, got {args.workers}")
    goals = _goals_from_args(args)
    locks = leg_locks(  # a leg without a length keeps its rest length
        config, lock_lengths(args.lock), chain_leg_lengths(config, config.rest_plates())
    )
    if locks and args.formulation != Formulation.REDUCED.value:
        raise UsageError("--lock: locked legs need --formulation reduced")
    options = OptOptions(enforce_force_max=args.enforce_force_max, locks=locks)
    requests = [
        multistart.PoseRequest(g, args.init, args.starts, args.formulation, options, seed=k)
        for k, g in enumerate(goals)
    ]
    if args.goals is None:  # one goal: its starts in parallel
        _write_lines(
            args.output,
            [
                multistart.solve_parallel_starts(config, requests[0], args.workers).to_document(
                    goals[0]
                )
            ],
        )
        return 0
    _run_goals(
        args,
        config,
        multistart.solve,
        goals,
        requests,
        lambda goal, r: r.to_document(goal),
        "pose",
    )
    return 0


def cmd_identify(args: argparse.Namespace, config: AssemblerConfig) -> int:
    from assembler_ros.core.recording import RecordingError, parse_recording

    if args.goals_at is not None:
        if args.recording is not None:
            raise UsageError("identify: give a recording or --goals-at, not both")
        T = taa_to_transform(parse_goal(args.goals_at, "--goals-at"))
        try:
            goals = payload_id.identification_goals(T, args.tilt, config.gravity)
        except ValueError as e:
            raise UsageError(f"--tilt: {e}") from None
        _write_lines(args.output, ({"goal": g.tolist()} for g in goals))
        return 0
    if args.recording is None:
        raise UsageError("identify: give a recording FILE (or --goals-at X Y Z RX RY RZ)")
    try:
        rec = parse_recording(read_json_documents(args.recording), config.num_sps)
    except RecordingError as e:
        raise UsageError(f"{args.recording}: {e}") from None
    offsets = None
    if args.calibration is not None:
        from assembler_ros.core.calibration import CalibrationError, load_calibration

        try:
            offsets = load_calibration(args.calibration, joint_names(config.num_sps)).offsets
        except (CalibrationError, OSError) as e:
            raise UsageError(f"--calibration: {e}") from None
    try:
        held = payload_id.held_poses(
            config,
            rec.stamps,
            rec.lengths,
            rec.forces,
            offsets,
            args.length_tol,
            args.settle,
            args.min_hold,
        )
        estimate = payload_id.identify_payload(config, held, args.prior)
    except ValueError as e:
        raise UsageError(f"{args.recording}: {e}") from None
    ignored = f" ({rec.ignored} with non-finite values ignored)" if rec.ignored else ""
    print(
        f"identify: {len(held)} holds in {len(rec.stamps)} readings{ignored}: "
        f"{estimate.status}: {estimate.message}",
        file=sys.stderr,
    )
    _write_lines(args.output, [estimate.to_document(held)])
    return 0 if estimate.ok else 1


def cmd_trajectory(args: argparse.Namespace, config: AssemblerConfig) -> int:
    from assembler_ros.core import multistart
    from assembler_ros.core.opt import OptOptions
    from assembler_ros.core.plan_document import to_trajectory_document
    from assembler_ros.core.planner import PlanSettings, plan

    try:
        start = parse_goal(list(args.start), "--start")
        goal = parse_goal(list(args.goal), "--goal")
    except DocumentError as e:
        raise UsageError(str(e)) from None
    settings = PlanSettings(
        method=args.method, scene=_scene(args.scene), clearance_min=args.clearance_min
    )
    lengths = lock_lengths(args.lock)
    if lengths:  # a leg without a length keeps its length in the (unlocked) OPT start pose
        options = OptOptions(cosine_margin=settings.trust.cosine_margin)
        free_start = multistart.solve(config, multistart.PoseRequest(start, options=options))
        locks = leg_locks(config, lengths, free_start.report.leg_lengths)
        settings = dataclasses.replace(settings, locks=locks)
        print(f"locked legs: {locks.describe(config.num_sps)}", file=sys.stderr)
    result = plan(config, goal, start, settings)  # the start re-optimised with the locks
    doc = to_trajectory_document(result, start, goal)
    out = _open_out(args.output)
    try:
        json.dump(doc, out)
        out.write("\n")
    finally:
        if out is not sys.stdout:
            out.close()
    m = result.metrics
    summary = (
        f"{result.method}: {result.status.value} ({result.reason}) in {result.planning_time:.2f} s"
    )
    if m is not None:
        summary += (
            f"; max force {m.max_force:.1f} N (ends {m.max_force_ends:.1f} N), "
            f"behaved {m.behaved}, "
            f"force-valid {m.force_valid}, energy {m.energy:.1f} J"
        )
    if result.timing is not None:
        summary += f", duration {result.timing.duration:.1f} s"
    print(summary, file=sys.stderr)
    if args.plot:
        if result.path is None:
            raise UsageError(f"--plot: no path to plot ({result.status.value}: {result.reason})")
        from assembler_ros.plotting import plot_trajectory

        print(f"plot: {plot_trajectory(config, result, args.plot)}", file=sys.stderr)
    return 0 if result.status.value == "ok" else 1


def _scene(path: str | None):
    """The scene file of --scene (core.scene), or None without one."""
    if path is None:
        return None
    from assembler_ros.core.scene import SceneError, load_scene

    try:
        return load_scene(path)
    except SceneError as e:
        raise UsageError(f"--scene: {e}") from None


def _clearance(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite distance >= 0 m, got {text}")
    return value


def cmd_rom(args: argparse.Namespace, config: AssemblerConfig) -> int:
    from assembler_ros import rom  # casadi: loaded only by the commands that optimise

    settings = rom.RomSettings(
        args.shells,
        args.points,
        args.orientations,
        args.perturbation,
        tuple(args.centre),
        args.radius,
        args.alpha,
        tuple(sorted(set(args.payloads))),
        leg_locks(  # a leg without a length keeps its rest length
            config, lock_lengths(args.lock), chain_leg_lengths(config, config.rest_plates())
        ),
    )
    try:
        settings.check()
    except ValueError as e:
        raise UsageError(str(e)) from None
    return rom.main(
        config,
        settings,
        Path(args.out),
        batch.parse_scheduler(args.scheduler, args.workers),
        args.resume,
        _command_line("assembler rom"),
    )


def cmd_bench(args: argparse.Namespace, config: AssemblerConfig) -> int:
    for name in ("n", "starts", "workers"):
        if getattr(args, name, 1) < 1:
            raise UsageError(f"--{name}: need at least 1, got {getattr(args, name)}")
    command = _command_line(f"assembler bench {args.bench}")
    data_dir = Path(args.datasets) if args.datasets else None
    if args.bench == "poses":
        from assembler_ros.bench import poses

        return poses.main(
            config,
            args.n,
            args.seed,
            args.starts,
            args.workers,
            args.literal_n,
            Path(args.out),
            data_dir,
            command,
            args.scheduler,
            not args.no_interpreter,
        )
    if args.bench == "batch":
        from assembler_ros.bench import batch as batch_bench

        if args.repeats < 1:
            raise UsageError(f"--repeats: need at least 1, got {args.repeats}")
        return batch_bench.main(
            config,
            args.n,
            args.seed,
            args.workers,
            args.schedulers,
            args.repeats,
            Path(args.out),
            data_dir,
            command,
        )
    if args.bench == "locked-legs":
        from assembler_ros.bench import locked_legs

        where = batch.parse_scheduler(args.scheduler, args.workers)
        return locked_legs.main(
            config, Path(args.out), command, args.n, args.seed, where, data_dir
        )
    if args.bench == "payload-id":
        from assembler_ros.bench import payload_id as payload_bench

        where = batch.parse_scheduler(args.scheduler, args.workers)
        return payload_bench.main(
            config, Path(args.out), command, args.n, args.seed, where, data_dir
        )
    from assembler_ros.bench import trajectories

    return trajectories.main(
        config, args.n, args.seed, args.workers, Path(args.out), data_dir, command, args.scheduler
    )


def cmd_bench_report(args: argparse.Namespace, config: AssemblerConfig) -> int:
    from assembler_ros.bench import report

    folders = args.folders or report.results_folders(Path("bench/results"))
    try:
        return report.main(folders, args.check)
    except (OSError, ValueError, KeyError) as e:
        raise UsageError(f"bench report: {e}") from None


def cmd_bench_optima(args: argparse.Namespace, config: AssemblerConfig) -> int:
    from assembler_ros.bench import local_optima

    if args.starts < 1:
        raise UsageError(f"--starts: need at least 1, got {args.starts}")
    command = _command_line("assembler bench optima")
    return local_optima.main(config, args.out, command, args.starts, args.seed)


def cmd_bench_bent_over(args: argparse.Namespace, config: AssemblerConfig) -> int:
    from assembler_ros.bench import bent_over

    return bent_over.main(config, args.out, _command_line("assembler bench bent-over"))


def _print_report(name: str, report: PoseReport, config: AssemblerConfig, note: str) -> None:
    print(f"\n{name} ({note})")
    print(
        f"  valid: {report.valid}   force-valid: {report.force_valid}   "
        f"max |force|: {report.max_force:.2f} N (limit {config.force_max:.2f} N)"
    )
    for i, (lengths, forces) in enumerate(zip(report.leg_lengths, report.leg_forces)):
        print(
            f"  SP {i}: legs "
            + " ".join(f"{x * 1000:6.1f}" for x in lengths)
            + " mm | forces "
            + " ".join(f"{f:8.2f}" for f in forces)
            + " N"
        )
    kinematic = [v for v in report.violations if v.constraint != "leg_force"]
    if kinematic:
        shown = ", ".join(
            f"SP {v.sp} leg {v.leg} {v.constraint} {v.margin:+.4f}"
            if v.leg is not None
            else f"{'SP %d ' % v.sp if v.sp is not None else ''}{v.constraint} {v.margin:+.4f}"
            for v in kinematic[:4]
        )
        more = f" (+{len(kinematic) - 4} more)" if len(kinematic) > 4 else ""
        print(f"  violations: {shown}{more}")


def cmd_demo(args: argparse.Namespace, config: AssemblerConfig) -> int:
    goal = np.array(BENT_OVER_GOAL)
    T_goal = _goal_matrix(goal)
    print(
        f"Assembler: {config.num_sps} SPs, payload {config.payload_mass:g} kg, "
        f"f_max {config.force_max:g} N"
    )
    print("rest stack:")
    _print_report("rest", evaluate(config, config.rest_plates()), config, "all legs at mid-stroke")
    print(f"\nbent-over goal (x y z m, rx ry rz rad): {' '.join(f'{v:.4f}' for v in goal)}")
    same = same_sp_init(config, goal)
    _print_report(
        "same-SP initialiser",
        evaluate(config, same.T_base_plate, T_goal),
        config,
        f"{'reflected' if same.reflected else 'first'} try, "
        f"{'accepted' if same.accepted else 'rejected by the 60 deg test'}",
    )
    sik = sik_init(config, goal)
    _print_report(
        "SIK initialiser",
        evaluate(config, sik.T_base_plate, T_goal),
        config,
        f"recourse rescaled SPs {list(sik.rescaled)}, could not fix {list(sik.unfixable)}",
    )
    from assembler_ros.core.opt import optimise  # casadi: loaded only where it is used

    result = optimise(config, goal, same.T_base_plate, start="same")
    _print_report(
        "OPT, force-optimal pose",
        result.report,
        config,
        f"{result.status.value} from the same-SP start: {result.iterations} IPOPT iterations, "
        f"{1e3 * result.solve_time:.0f} ms",
    )
    print(
        f"\nOPT moves the interior plates so the largest leg force drops from "
        f"{evaluate(config, same.T_base_plate).max_force:.1f} N to {result.max_force:.1f} N "
        f"with the end effector still at the goal."
    )
    return 0


def cmd_warmup(args: argparse.Namespace, config: AssemblerConfig) -> int:
    from assembler_ros.core import compiled  # casadi: loaded only by the commands that optimise
    from assembler_ros.core.warmup import warmup

    why = compiled.unavailable()
    if why is not None:
        print(
            f"warmup: nothing to build, the solvers run on the interpreter: {why}", file=sys.stderr
        )
        return 0 if not compiled.enabled() else 1
    for path in warmup(config):
        print(path)
    failed = compiled.failures()
    for reason in failed.values():
        print(f"warmup: not built, its solver runs on the interpreter: {reason}", file=sys.stderr)
    print(f"warmup: cache {compiled.cache_dir()}", file=sys.stderr)
    return 1 if failed else 0


# --- parser ------------------------------------------------------------------


def _lock_option(parser: argparse.ArgumentParser, default: str) -> None:
    parser.add_argument(
        "--lock",
        action="append",
        metavar="NAME[=LENGTH]",
        help=f"hold leg NAME (sp<i>_leg<j>, 0-based) at LENGTH m, or at {default} without "
        "one; repeat for more legs",
    )


def _goal_options(parser: argparse.ArgumentParser) -> None:
    g = parser.add_mutually_exclusive_group(required=True)
    g.add_argument("--goal", nargs=6, type=float, metavar=("X", "Y", "Z", "RX", "RY", "RZ"))
    g.add_argument("--goals", metavar="FILE", help="JSON Lines, each record with a 'goal' key")


SCHEDULER_HELP = (
    "where many goals run: local:N (an embedded Dask cluster of N worker processes) or "
    "tcp://HOST:PORT (a running Dask scheduler); default: a process pool of --workers"
)


def _batch_options(parser: argparse.ArgumentParser, resume: bool = True) -> None:
    parser.add_argument("--scheduler", metavar="SPEC", help=SCHEDULER_HELP)
    if resume:
        parser.add_argument(
            "--resume",
            action="store_true",
            help="keep the rows already in the output file, run only the missing goals",
        )


def _parser() -> argparse.ArgumentParser:
    # SUPPRESS: the options may stand before or after the command without the
    # subcommand's defaults overwriting a value given before it.
    common = argparse.ArgumentParser(add_help=False, argument_default=argparse.SUPPRESS)
    common.add_argument(
        "--config",
        metavar="FILE",
        help="Assembler parameter file (default: the packaged config/assembler.yaml)",
    )
    common.add_argument(
        "--payload",
        metavar="KG",
        type=float,
        help="payload mass at the end effector, kg (overrides the config)",
    )
    p = argparse.ArgumentParser(
        prog="assembler", description=__doc__.splitlines()[0], parents=[common]
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    c = sub.add_parser(
        "check", parents=[common], help="validity, leg lengths and forces of pose documents"
    )
    c.add_argument(
        "file",
        metavar="FILE",
        help="a pose document, JSON Lines of them, or a dataset file ('-' = stdin)",
    )
    c.add_argument("-o", "--output", metavar="FILE")
    c.set_defaults(run=cmd_check)

    i = sub.add_parser("init", parents=[common], help="an initialiser's pose for a goal")
    _goal_options(i)
    i.add_argument("--method", choices=values(Initialiser), default=Initialiser.SAME.value)
    i.add_argument(
        "--workers", type=int, default=1, help="processes over the goals of a file (default: 1)"
    )
    _batch_options(i)
    i.add_argument("-o", "--output", metavar="FILE")
    i.set_defaults(run=cmd_init)

    d = sub.add_parser(
        "dataset", parents=[common], help="generate a Uniform, Extreme or Repeated pose dataset"
    )
    d.add_argument("--kind", choices=[k.value for k in datasets.Kind], required=True)
    d.add_argument("-n", type=int, required=True, metavar="N", help="number of stacks")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("-o", "--output", metavar="FILE", required=True)
    d.set_defaults(run=cmd_dataset)

    o = sub.add_parser("pose", parents=[common], help="force-optimal pose (OPT) for goals")
    _goal_options(o)
    o.add_argument(
        "--init",
        choices=values(Initialiser),
        default=Initialiser.SAME.value,
        help="the first start",
    )
    o.add_argument(
        "--starts",
        type=int,
        default=1,
        metavar="K",
        help="starts in all: init, the other same-SP reflection, SIK, random perturbations",
    )
    o.add_argument("--formulation", choices=values(Formulation), default=Formulation.REDUCED.value)
    o.add_argument(
        "--enforce-force-max", action="store_true", help="constrain max |force| <= f_max (M18)"
    )
    _lock_option(o, "its rest length")
    o.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="processes: over goals for a file, over starts for one goal (default: all cores)",
    )
    _batch_options(o)
    o.add_argument("-o", "--output", metavar="FILE")
    o.set_defaults(run=cmd_pose)

    t = sub.add_parser(
        "trajectory", parents=[common], help="plan a trajectory between two end-effector poses"
    )
    t.add_argument(
        "--start", nargs=6, type=float, required=True, metavar=("X", "Y", "Z", "RX", "RY", "RZ")
    )
    t.add_argument(
        "--goal", nargs=6, type=float, required=True, metavar=("X", "Y", "Z", "RX", "RY", "RZ")
    )
    t.add_argument("--method", choices=values(Method), default=Method.AUTO.value)
    _lock_option(t, "its length in the start pose")
    t.add_argument(
        "--scene",
        metavar="FILE",
        help="obstacles and ground (YAML, msg_docs/scene.md): every pose and waypoint is "
        "checked by the collision library, self-collision included",
    )
    t.add_argument(
        "--clearance-min",
        type=_clearance,
        default=0.0,
        metavar="M",
        help="with --scene: the least distance kept between any two bodies (m, default 0)",
    )
    t.add_argument(
        "--plot", metavar="FILE.png", help="max leg force and distance to the goal along the path"
    )
    t.add_argument(
        "-o", "--output", metavar="FILE", help="the trajectory document (default: stdout)"
    )
    t.set_defaults(run=cmd_trajectory)

    pid = sub.add_parser(
        "identify",
        parents=[common],
        help="payload mass and centre of mass from the holds of a joint-state recording",
    )
    pid.add_argument(
        "recording",
        nargs="?",
        metavar="FILE",
        help="JSON Lines of /joint_states messages (msg_docs/payload_id.md; '-' = stdin)",
    )
    pid.add_argument(
        "--goals-at",
        nargs=6,
        type=float,
        metavar=("X", "Y", "Z", "RX", "RY", "RZ"),
        help="instead: the three goals to hold for an identification at this end-effector "
        "pose (JSON Lines, input of assembler pose --goals)",
    )
    pid.add_argument(
        "--tilt",
        type=float,
        default=payload_id.DEFAULT_TILT,
        metavar="RAD",
        help=f"of --goals-at's tilted goals (default: {payload_id.DEFAULT_TILT:g})",
    )
    pid.add_argument(
        "--calibration",
        metavar="FILE",
        help="load-cell offsets to subtract from the readings (the calibration file)",
    )
    pid.add_argument(
        "--prior",
        nargs=3,
        type=float,
        metavar=("X", "Y", "Z"),
        help="centre of mass along what the holds cannot see, m, end-effector frame "
        "(default: the config's payload point)",
    )
    pid.add_argument(
        "--settle",
        type=float,
        default=payload_id.HOLD_SETTLE,
        metavar="S",
        help=f"s dropped at each hold's start (default: {payload_id.HOLD_SETTLE:g})",
    )
    pid.add_argument(
        "--min-hold",
        type=float,
        default=payload_id.HOLD_MIN_DURATION,
        metavar="S",
        help=f"s a hold must last after the settle (default: {payload_id.HOLD_MIN_DURATION:g})",
    )
    pid.add_argument(
        "--length-tol",
        type=float,
        default=payload_id.HOLD_LENGTH_TOL,
        metavar="M",
        help="a hold ends where a leg moves more than this from its first length "
        f"(default: {payload_id.HOLD_LENGTH_TOL:g})",
    )
    pid.add_argument("-o", "--output", metavar="FILE", help="the estimate (default: stdout)")
    pid.set_defaults(run=cmd_identify)

    r = sub.add_parser(
        "rom",
        parents=[common],
        help="range of motion (Section 5.4): SIK and OPT on shells of "
        "goals, reachable volumes, payload capacity",
    )
    r.add_argument(
        "--shells", type=int, default=6, help="concentric spheres of positions (default: 6)"
    )
    r.add_argument(
        "--points",
        type=int,
        default=300,
        help="positions on the outermost sphere; inner ones in proportion to their area "
        "(default: 300)",
    )
    r.add_argument(
        "--orientations",
        type=int,
        default=3,
        help="orientations per position: the nominal one and perturbations of it (default: 3)",
    )
    r.add_argument(
        "--perturbation",
        type=float,
        default=0.35,
        metavar="RAD",
        help="angle of the perturbed orientations from the nominal one (default: 0.35)",
    )
    r.add_argument(
        "--centre",
        nargs=3,
        type=float,
        default=[0.0, 0.0, 0.0],
        metavar=("X", "Y", "Z"),
        help="centre of the spheres, m, base frame (default: the base origin)",
    )
    r.add_argument(
        "--radius", type=float, metavar="M", help="outermost sphere (default: the whole reach)"
    )
    r.add_argument(
        "--alpha",
        type=float,
        metavar="M",
        help="alpha-shape radius (default: 1.5 sample spacings)",
    )
    r.add_argument(
        "--payloads",
        nargs="+",
        type=float,
        default=[],
        metavar="KG",
        help="OPT again under each payload mass: the payload-capacity curve",
    )
    _lock_option(r, "its rest length")
    r.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1, help="processes (default: all cores)"
    )
    _batch_options(r)
    r.add_argument(
        "--out",
        metavar="DIR",
        default="rom",
        help="rom.jsonl, summary.json/.md, PNGs (default: rom)",
    )
    r.set_defaults(run=cmd_rom)

    b = sub.add_parser(
        "bench", parents=[common], help="benchmarks that reproduce the paper's tables"
    )
    bsub = b.add_subparsers(dest="bench", required=True, metavar="BENCH")
    benches = {
        "poses": (
            "Tables 1-2, Figures 7-8: GEN, SIK and OPT on the datasets",
            "goals per dataset",
        ),
        "trajectories": (
            "Table 3, Figures 10-11: trust region vs naive on consecutive dataset poses",
            "poses (= start/goal pairs) per dataset",
        ),
        "batch": (
            "goals/s of the batch seam: the default process pool vs a Dask LocalCluster, "
            "same goals",
            "Uniform goals",
        ),
        "locked-legs": (
            "OPT with failed (locked) legs: one leg, two, a whole SP, against the unlocked "
            "baseline, on Uniform and Extreme goals",
            "goals per dataset",
        ),
        "payload-id": (
            "payload identification from simulated holds at OPT poses of Uniform goals: "
            "mass and centre-of-mass errors by hold, tilt, noise, offsets and model error",
            "Uniform goals",
        ),
    }
    for name, (text, n_help) in benches.items():
        bp = bsub.add_parser(name, parents=[common], help=text)
        bp.add_argument("-n", type=int, default=1000, help=n_help)
        bp.add_argument("--seed", type=int, default=1, help="dataset seed")
        bp.add_argument("--workers", type=int, default=os.cpu_count() or 1)
        bp.add_argument(
            "--datasets", metavar="DIR", help="read <kind>.jsonl from DIR instead of generating"
        )
        bp.add_argument("--out", metavar="DIR", default=f"bench/results/{name.replace('-', '_')}")
        bp.set_defaults(run=cmd_bench)
        if name == "poses":
            bp.add_argument(
                "--starts",
                type=int,
                default=4,
                help="multi-start size for goals one start leaves over f_max",
            )
            bp.add_argument(
                "--literal-n",
                type=int,
                default=100,
                help="goals per dataset solved with both formulations",
            )
            bp.add_argument(
                "--no-interpreter",
                action="store_true",
                help="skip the one-start OPT on the interpreter-only build (CasADi's "
                "interpreter instead of the compiled NLP library) beside the compiled one",
            )
        if name == "batch":
            bp.add_argument(
                "--schedulers",
                nargs="+",
                default=["pool", "local:2"],
                metavar="SPEC",
                help="pool (the default process pool of --workers), local:N or tcp://HOST:PORT",
            )
            bp.add_argument(
                "--repeats", type=int, default=1, help="runs per scheduler, taken in turn"
            )
        else:
            _batch_options(bp, resume=False)
    rp = bsub.add_parser(
        "report",
        parents=[common],
        help="rebuild every committed table and figure from its raw rows",
    )
    rp.add_argument(
        "folders",
        nargs="*",
        type=Path,
        metavar="DIR",
        help="results folders (default: every folder under bench/results with a run.json)",
    )
    rp.add_argument(
        "--check",
        action="store_true",
        help="compare each table with its raw rows' rebuild instead of writing; exit 1 if "
        "any differs",
    )
    rp.set_defaults(run=cmd_bench_report)
    op = bsub.add_parser(
        "optima", parents=[common], help="Section 2.5 / Figure 4: local optima of a 2-SP stack"
    )
    op.add_argument("--starts", type=int, default=100, help="random middle-plate starts")
    op.add_argument("--seed", type=int, default=1)
    op.add_argument("--out", metavar="DIR", type=Path, default=Path("bench/results/optima"))
    op.set_defaults(run=cmd_bench_optima)
    bo = bsub.add_parser(
        "bent-over",
        parents=[common],
        help="Figure 9: trust region (and naive) from a bent-over pose to the opposite one",
    )
    bo.add_argument("--out", metavar="DIR", type=Path, default=Path("bench/results/bent_over"))
    bo.set_defaults(run=cmd_bench_bent_over)
    # listed for --help; main() hands `bench driver ...` to bench.driver before parsing
    bsub.add_parser(
        "driver",
        help="leg driver + simulator cycle timing at 100 and 200 Hz "
        "(options: assembler bench driver --help)",
    )
    bsub.add_parser(
        "soak",
        help="random motions of the simulated robot, every safety stop counted "
        "(options: assembler bench soak --help)",
    )
    bsub.add_parser(
        "load-cells",
        help="the state node's load-cell checks on the simulated robot: time to flag an "
        "offset step and to stop on a contact (options: assembler bench load-cells --help)",
    )
    bsub.add_parser(
        "identification",
        help="payload identification end to end on the simulated robot, 0-20 kg "
        "(options: assembler bench identification --help)",
    )

    m = sub.add_parser(
        "demo", parents=[common], help="the main job: rest and bent-over stacks, checked"
    )
    m.set_defaults(run=cmd_demo)

    w = sub.add_parser(
        "warmup",
        parents=[common],
        help="compile every NLP library the solvers need into the cache "
        "($ASSEMBLER_CACHE_DIR, default ~/.cache/assembler_ros/casadi)",
    )
    w.set_defaults(run=cmd_warmup)
    return p


def _config(args: argparse.Namespace) -> AssemblerConfig:
    config = load_config(getattr(args, "config", None))
    if getattr(args, "payload", None) is not None:
        try:
            config = config.replace(payload_mass=args.payload)
        except ConfigError as e:
            raise UsageError(f"--payload: {e}") from None
    return config


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:2] == [
        "bench",
        "driver",
    ]:  # its own options (argparse's REMAINDER drops a leading one)
        from assembler_ros.bench import driver

        return driver.main(argv[2:])
    if argv[:2] == ["bench", "soak"]:  # its own options, as bench driver
        from assembler_ros.bench import soak

        return soak.main(argv[2:])
    if argv[:2] == ["bench", "load-cells"]:
        from assembler_ros.bench import load_cells

        return load_cells.main(argv[2:])
    if argv[:2] == ["bench", "identification"]:
        from assembler_ros.bench import identification

        return identification.main(argv[2:])
    args = _parser().parse_args(argv)
    try:
        return args.run(args, _config(args))
    except (UsageError, ConfigError, DocumentError, batch.BatchError) as e:
        print(f"assembler: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("assembler: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
