"""The margin over the nominal-tuned PI on the robustness grid, per evaluation.

Reads the ``robustness.json`` that ``python -m procrl.evaluate run=<run dir>
protocol=robustness [protocol.name=<name>] [structure=…]`` wrote in each folder given
(or the newest ``<run>/evaluation/<name>-*/`` of each run directory given with
``--name``) and prints one line per evaluation: how many cells procrl beats the PI in,
the worst cell's return against the PI [% of the PI's return; + is worse] and which
cell it is, the worst steady-state error, and the nominal cell's return. A last line per
``--name`` gives the median worst margin over the folders.

Run: ``python benchmarks/robustness_margin.py outputs/results/imc/*/ --name robustness``
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

NOMINAL = "gain ×1, time constant ×1, dead time +0"


def newest(run_dir: Path, name: str) -> Path | None:
    folders = sorted((run_dir / "evaluation").glob(f"{name}-2*"))
    return folders[-1] if folders else None


def margins(folder: Path) -> dict:
    result = json.loads((folder / "robustness.json").read_text())
    cells = result["cells"]
    gaps = [(c["gap_to_pi_pct"], c["cell"]) for c in cells if c["gap_to_pi_pct"] is not None]
    worst_gap, worst_cell = max(gaps)
    nominal = next(c for c in cells if c["cell"] == NOMINAL)
    return {
        "beats": sum(gap < 0 for gap, _ in gaps),
        "cells": len(gaps),
        "worst_gap": worst_gap,
        "worst_cell": worst_cell,
        "ss_err": max(c["controllers"]["procrl"]["ss_err"] for c in cells),
        "nominal": nominal["controllers"]["procrl"]["return"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+", type=Path, help="evaluation folders or run dirs")
    parser.add_argument("--name", default=None, help="the protocol.name to take in run dirs")
    args = parser.parse_args()
    worst = []
    for path in args.paths:
        folder = newest(path, args.name) if args.name else path
        if folder is None or not (folder / "robustness.json").is_file():
            print(f"{path}: no robustness.json")
            continue
        m = margins(folder)
        worst.append(m["worst_gap"])
        print(
            f"{folder}: beats the PI in {m['beats']} of {m['cells']} cells; worst "
            f"{m['worst_gap']:+.1f} % ({m['worst_cell']}); worst ss err {m['ss_err']:.3f}; "
            f"nominal {m['nominal']:.2f}"
        )
    if worst:
        print(f"median worst margin over {len(worst)}: {statistics.median(worst):+.1f} %")


if __name__ == "__main__":
    main()
