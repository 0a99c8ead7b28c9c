"""``assembler bench report``: every committed table and figure rebuilt from its raw files.

Each results folder names its bench in ``run.json``; the bench's ``report(folder)``
returns the table text from the raw rows alone and draws the figures into a folder.
``--check`` compares the text with the committed file instead of writing it (figures go
to a temporary folder), so a table that no longer follows from its rows fails loudly.
"""

from __future__ import annotations

import importlib
import sys
import tempfile
from pathlib import Path

from assembler_ros.bench import raw

#: bench name in run.json -> (module under assembler_ros.bench, the table file it writes)
BENCHES = {
    "poses": ("poses", "tables.md"),
    "trajectories": ("trajectories", "table3.md"),
    "optima": ("local_optima", "results.md"),
    "bent_over": ("bent_over", "results.md"),
    "locked_legs": ("locked_legs", "results.md"),
    "payload_id": ("payload_id", "results.md"),
    "identification": ("identification", "results.md"),
    "load_cells": ("load_cells", "results.md"),
}


def rebuild(folder: Path, figures_dir: Path) -> tuple[Path, str, list[Path]]:
    """(the table file, its rebuilt text, the figures drawn into ``figures_dir``) for one
    results folder."""
    meta = raw.read_meta(folder)
    if meta.get("bench") not in BENCHES:
        raise ValueError(
            f"{folder / raw.META}: bench {meta.get('bench')!r} has no report "
            f"(known: {', '.join(BENCHES)})"
        )
    module_name, table = BENCHES[meta["bench"]]
    module = importlib.import_module(f"assembler_ros.bench.{module_name}")
    if hasattr(module, "report"):
        text, figures = module.report(folder, figures_dir)
    else:  # one rows file: ROWS, its table (format_table) and figures (plot)
        text, figures = raw.rebuild(
            folder, figures_dir, module.ROWS, module.format_table, module.plot
        )
    return folder / table, text, figures


def results_folders(root: Path) -> list[Path]:
    """Every folder under ``root`` (itself included) that holds a run.json."""
    return sorted(p.parent for p in root.rglob(raw.META))


def main(folders: list[Path], check: bool) -> int:
    """Rebuild (or with ``check`` compare) each folder's table; 1 if any differs."""
    if not folders:
        print("bench report: no results folder given", file=sys.stderr)
        return 2
    differ = 0
    for folder in folders:
        if check:
            with tempfile.TemporaryDirectory() as tmp:
                table, text, _ = rebuild(folder, Path(tmp))
            same = table.is_file() and table.read_text() == text
            differ += not same
            print(f"{table}: {'identical' if same else 'DIFFERS from its raw rows'}")
        else:
            table, text, figures = rebuild(folder, folder)
            table.write_text(text)
            print(f"{table}: rebuilt; figures {', '.join(p.name for p in figures)}")
    return 1 if differ else 0
