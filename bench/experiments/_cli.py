"""The experiments' shared command line: --out FILE, -n and --seed where they take them."""

from __future__ import annotations

import argparse
from pathlib import Path


def arguments(doc: str, n: int | None = None, seed: int = 1) -> argparse.Namespace:
    """Parsed arguments of an experiment whose module docstring is ``doc``; ``-n`` only
    when it samples n cases. The output file's folder is made."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="JSON Lines output")
    if n is not None:
        ap.add_argument("-n", type=int, default=n, help="cases per dataset")
    ap.add_argument("--seed", type=int, default=seed)
    args = ap.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    return args
