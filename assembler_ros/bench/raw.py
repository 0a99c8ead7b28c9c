"""Raw per-case results: what every committed table and figure is recomputed from.

A results folder holds ``run.json`` (the run's scalar facts: the bench, the command line,
the machine, wall time, settings) and one or more ``*.jsonl.gz`` files of one JSON object
per case (goal, pair, start). ``assembler bench report`` rebuilds the tables from these
alone, so a table is a pure function of its raw files.

The comparison with the paper uses two-sample tests at 95 %: a share k1 / n1 matches the
paper's p2 (out of n2) when |p1 - p2| <= 1.96 sqrt(p1 q1 / n1 + p2 q2 / n2); a mean of
per-case values (sample sd s, n1 cases) matches the paper's mean (n2 cases, sd unknown,
taken equal to ours) when |m1 - m2| <= 1.96 s sqrt(1 / n1 + 1 / n2).
"""

from __future__ import annotations

import gzip
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable

from assembler_ros.bench import machine_line
from assembler_ros.core.config import AssemblerConfig

Z_95 = 1.96  # two-sided 95 % normal quantile
META = "run.json"


def write_rows(path: Path, rows: Iterable[dict[str, Any]]) -> Path:
    """``path`` (.jsonl.gz), one JSON object per line; no name and mtime 0 in the gzip
    header, so equal rows give equal bytes."""
    with open(path, "wb") as raw, gzip.GzipFile("", "wb", fileobj=raw, mtime=0) as f:
        for row in rows:
            f.write((json.dumps(row) + "\n").encode())
    return path


def read_rows(path: Path) -> list[dict[str, Any]]:
    with gzip.open(path, "rt") as f:
        return [json.loads(line) for line in f]


def started() -> tuple[float, tuple[float, float, float]]:
    """(time.perf_counter(), os.getloadavg()) at a run's start, for :func:`run_meta`."""
    return time.perf_counter(), os.getloadavg()


def run_meta(
    bench: str,
    command: str,
    where: str,
    start: tuple[float, tuple[float, float, float]],
    config: AssemblerConfig,
    **facts: Any,
) -> dict[str, Any]:
    """run.json's facts: the bench, its command line, the machine and its load, where the
    work ran, the wall time since ``start`` (:func:`started`), the load case and the
    bench's own ``facts``."""
    started_at, load_before = start
    return {
        "bench": bench,
        "command": command,
        "machine": machine_line(load_before),
        "where": where,
        "wall_time_s": time.perf_counter() - started_at,
        "payload_kg": config.payload_mass,
        "force_max_n": config.force_max,
        **facts,
    }


def write_table(path: Path, text: str, figures: list[Path]) -> None:
    """A run's table: printed, written to ``path``; its figures named on stderr."""
    print(text)
    path.write_text(text)
    for figure in figures:
        print(f"[bench] wrote {figure}", file=sys.stderr)


def write_meta(out_dir: Path, meta: dict[str, Any]) -> Path:
    path = out_dir / META
    path.write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    return path


def read_meta(out_dir: Path) -> dict[str, Any]:
    return json.loads((out_dir / META).read_text())


def open_results(out_dir: Path, figures_dir: Path) -> dict[str, Any]:
    """A rebuild's start: ``out_dir``'s run facts, with ``figures_dir`` made."""
    figures_dir.mkdir(parents=True, exist_ok=True)
    return read_meta(out_dir)


#: a bench's table from run.json's facts and its raw rows; its figures drawn into a folder
Table = Callable[[dict[str, Any], list[dict[str, Any]]], str]
Figures = Callable[[list[dict[str, Any]], Path], list[Path]]


def rebuild(
    out_dir: Path, figures_dir: Path, rows_file: str, table: Table, figures: Figures
) -> tuple[str, list[Path]]:
    """A one-rows-file bench's ``report``: its table from ``out_dir``'s run.json and
    ``rows_file``, its figures into ``figures_dir``."""
    meta = open_results(out_dir, figures_dir)
    rows = read_rows(out_dir / rows_file)
    return table(meta, rows), figures(rows, figures_dir)


def save_run(
    out_dir: Path,
    meta: dict[str, Any],
    rows_file: str,
    rows: list[dict[str, Any]],
    table_file: str,
    table: Table,
    figures: Figures,
) -> None:
    """A finished run: run.json, the raw rows, then the table and figures made from them."""
    write_meta(out_dir, meta)
    write_rows(out_dir / rows_file, rows)
    meta = read_meta(out_dir)  # the table sees what a rebuild will (JSON-typed facts)
    write_table(out_dir / table_file, table(meta, rows), figures(rows, out_dir))


def share_halfwidth(p1: float, n1: int, p2: float, n2: int) -> float:
    """95 % half-width of p1 - p2 for two independent binomial shares (fractions)."""
    return Z_95 * math.sqrt(p1 * (1 - p1) / n1 + p2 * (1 - p2) / n2)


def share_verdict(k1: int, n1: int, p2_pct: float, n2: int) -> str:
    """'yes' when our k1 / n1 and the paper's p2_pct % (of n2) differ by no more than the
    95 % half-width, else the difference in points and the half-width."""
    p1, p2 = k1 / n1, p2_pct / 100
    half = 100 * share_halfwidth(p1, n1, p2, n2)
    diff = 100 * p1 - p2_pct
    return "yes" if abs(diff) <= half else f"no ({diff:+.1f} +- {half:.1f})"


def mean_verdict(mean1: float, sd1: float, n1: int, mean2: float, n2: int) -> str:
    """As :func:`share_verdict` for a mean of per-case values (the paper's sd taken as ours)."""
    half = Z_95 * sd1 * math.sqrt(1 / n1 + 1 / n2)
    diff = mean1 - mean2
    return "yes" if abs(diff) <= half else f"no ({diff:+.1f} +- {half:.1f})"
