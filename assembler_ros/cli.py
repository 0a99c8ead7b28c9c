"""``assembler``: the offline command line for the Assembler core.

Goals are TAA end-effector poses in the base frame: X Y Z (m) RX RY RZ (rad).
Pose documents (msg_docs/pose_document.md) go to stdout or ``-o``; progress and
summaries go to stderr. Bad input exits with status 2 and a one-line error.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, TextIO

import numpy as np
from tqdm import tqdm

from assembler_ros.core import datasets
from assembler_ros.core.config import AssemblerConfig, ConfigError, load_config
from assembler_ros.core.evaluation import PoseReport, evaluate
from assembler_ros.core.pose_document import DocumentError, parse_goal, plates_from_document, to_document
from assembler_ros.core.same_sp import same_sp_init
from assembler_ros.core.sik import sik_init
from assembler_ros.core.transforms import taa_to_transform

#: The demo's bent-over goal: end effector facing down beside the base. It is the
#: same-SP stack of four 45 deg tilts about x, so the initialiser reaches it exactly.
BENT_OVER_GOAL = (0.2104, -1.1687, 0.4985, math.pi, 0.0, 0.0)

INITIALISERS: dict[str, Callable[[AssemblerConfig, np.ndarray], Any]] = {
    "same": same_sp_init,
    "sik": sik_init,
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


def _progress(items: list, desc: str) -> Iterable:
    return tqdm(items, desc=desc, file=sys.stderr, disable=len(items) < 2, leave=False)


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


def cmd_init(args: argparse.Namespace, config: AssemblerConfig) -> int:
    initialise = INITIALISERS[args.method]
    goals = _goals_from_args(args)

    def docs() -> Iterator[dict]:
        for goal in _progress(goals, f"init {args.method}"):
            result = initialise(config, goal)
            yield to_document(evaluate(config, result.T_base_plate, _goal_matrix(goal)))

    _write_lines(args.output, docs())
    return 0


def cmd_dataset(args: argparse.Namespace, config: AssemblerConfig) -> int:
    if args.n < 1:
        raise UsageError(f"-n: need at least 1 stack, got {args.n}")

    def bar(total: int, desc: str) -> tqdm:
        return tqdm(total=total, desc=desc, file=sys.stderr, leave=False)

    stacks, summary = datasets.generate(config, args.kind, args.n, args.seed, bar)
    records = (
        {"index": k, "kind": summary.kind.value, "goal": goal.tolist(),
         "gen": to_document(evaluate(config, plates))}
        for k, (goal, plates) in enumerate(stacks)
    )
    _write_lines(args.output, records)
    print(summary.describe(), file=sys.stderr)
    return 0


def _print_report(name: str, report: PoseReport, config: AssemblerConfig, note: str) -> None:
    print(f"\n{name} ({note})")
    print(f"  valid: {report.valid}   force-valid: {report.force_valid}   "
          f"max |force|: {report.max_force:.2f} N (limit {config.force_max:.2f} N)")
    for i, (lengths, forces) in enumerate(zip(report.leg_lengths, report.leg_forces)):
        print(f"  SP {i}: legs " + " ".join(f"{x * 1000:6.1f}" for x in lengths)
              + " mm | forces " + " ".join(f"{f:8.2f}" for f in forces) + " N")
    kinematic = [v for v in report.violations if v.constraint != "leg_force"]
    if kinematic:
        shown = ", ".join(
            f"SP {v.sp} leg {v.leg} {v.constraint} {v.margin:+.4f}" if v.leg is not None
            else f"{'SP %d ' % v.sp if v.sp is not None else ''}{v.constraint} {v.margin:+.4f}"
            for v in kinematic[:4]
        )
        more = f" (+{len(kinematic) - 4} more)" if len(kinematic) > 4 else ""
        print(f"  violations: {shown}{more}")


def cmd_demo(args: argparse.Namespace, config: AssemblerConfig) -> int:
    goal = np.array(BENT_OVER_GOAL)
    T_goal = _goal_matrix(goal)
    print(f"Assembler: {config.num_sps} SPs, payload {config.payload_mass:g} kg, "
          f"f_max {config.force_max:g} N")
    print("rest stack:")
    _print_report("rest", evaluate(config, config.rest_plates()), config, "all legs at mid-stroke")
    print(f"\nbent-over goal (x y z m, rx ry rz rad): {' '.join(f'{v:.4f}' for v in goal)}")
    same = same_sp_init(config, goal)
    _print_report("same-SP initialiser", evaluate(config, same.T_base_plate, T_goal), config,
                  f"{'reflected' if same.reflected else 'first'} try, "
                  f"{'accepted' if same.accepted else 'rejected by the 60 deg test'}")
    sik = sik_init(config, goal)
    _print_report("SIK initialiser", evaluate(config, sik.T_base_plate, T_goal), config,
                  f"recourse rescaled SPs {list(sik.rescaled)}, could not fix {list(sik.unfixable)}")
    print("\nThe initialisers reach the goal but overload the bottom SP: force-optimal pose "
          "optimisation (OPT) is what brings the forces under f_max.")
    return 0


# --- parser ------------------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    # SUPPRESS: the options may stand before or after the command without the
    # subcommand's defaults overwriting a value given before it.
    common = argparse.ArgumentParser(add_help=False, argument_default=argparse.SUPPRESS)
    common.add_argument("--config", metavar="FILE", help="Assembler parameter file (default: the packaged config/assembler.yaml)")
    common.add_argument("--payload", metavar="KG", type=float, help="payload mass at the end effector, kg (overrides the config)")
    p = argparse.ArgumentParser(prog="assembler", description=__doc__.splitlines()[0], parents=[common])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    c = sub.add_parser("check", parents=[common], help="validity, leg lengths and forces of pose documents")
    c.add_argument("file", metavar="FILE", help="a pose document, JSON Lines of them, or a dataset file ('-' = stdin)")
    c.add_argument("-o", "--output", metavar="FILE")
    c.set_defaults(run=cmd_check)

    i = sub.add_parser("init", parents=[common], help="an initialiser's pose for a goal")
    g = i.add_mutually_exclusive_group(required=True)
    g.add_argument("--goal", nargs=6, type=float, metavar=("X", "Y", "Z", "RX", "RY", "RZ"))
    g.add_argument("--goals", metavar="FILE", help="JSON Lines, each record with a 'goal' key")
    i.add_argument("--method", choices=sorted(INITIALISERS), default="same")
    i.add_argument("-o", "--output", metavar="FILE")
    i.set_defaults(run=cmd_init)

    d = sub.add_parser("dataset", parents=[common], help="generate a Uniform, Extreme or Repeated pose dataset")
    d.add_argument("--kind", choices=[k.value for k in datasets.Kind], required=True)
    d.add_argument("-n", type=int, required=True, metavar="N", help="number of stacks")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("-o", "--output", metavar="FILE", required=True)
    d.set_defaults(run=cmd_dataset)

    m = sub.add_parser("demo", parents=[common], help="the main job: rest and bent-over stacks, checked")
    m.set_defaults(run=cmd_demo)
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
    args = _parser().parse_args(argv)
    try:
        return args.run(args, _config(args))
    except (UsageError, ConfigError, DocumentError) as e:
        print(f"assembler: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("assembler: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
