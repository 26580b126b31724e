"""Paste the generated results into README.md, verbatim.

Each ``docs/results/<name>/report.md`` (written by ``python -m procrl.report <runs>
--out docs/results/<name>``, or a run's ``comparison/table.md``) goes between README's
``<!-- <name>-report:start -->`` and ``<!-- <name>-report:end -->``, without the
legend paragraph that README states once (a report without a block in README stays in
docs); ``docs/results/robustness/robustness_axes.md`` (written by
``python -m procrl.robustness_report <roots> --out docs/results/robustness``) between
``<!-- robustness-report:start -->`` and ``<!-- robustness-report:end -->`` of
``docs/experiments.md``, without its legend and the runs left out; each
``docs/results/<name>/conditions.md`` (written by ``python benchmarks/plant_conditions.py
<runs> --markdown docs/results/<name>/conditions.md``) between ``<!-- <name>-conditions:start -->``
and ``<!-- <name>-conditions:end -->`` of ``docs/experiments.md``.

Run: ``python docs/update_readme.py``; ``--check`` changes nothing and exits 1, naming
the blocks, when README.md's results differ from the generated reports (a test runs it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
LEGEND = "mean ± 95 % confidence half-width"  # procrl.report's legend paragraph
DOCUMENTS = [ROOT / "README.md", ROOT / "docs" / "experiments.md"]  # the pages with blocks
ROBUSTNESS_LEGEND = ("return: procrl's mean", "No robustness evaluation")


def paste(readme: str, name: str, text: str) -> str:
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if start not in readme or end not in readme:
        raise SystemExit(f"README.md has no {start} … {end} block for {name}")
    head, rest = readme.split(start)
    _, tail = rest.split(end)
    return f"{head}{start}\n{text.strip()}\n{end}{tail}"


def generated(readme: str) -> str:
    """``readme`` with every results block replaced by its generated report."""
    for report in sorted(RESULTS.glob("*/report.md")):
        paragraphs = report.read_text().strip().split("\n\n")
        kept = [p for p in paragraphs if not p.startswith(LEGEND)]
        name = f"{report.parent.name}-report"
        if f"<!-- {name}:start -->" in readme:  # docs/results/claims stays in docs
            readme = paste(readme, name, "\n\n".join(kept))
    for table in sorted(RESULTS.glob("*/conditions.md")):  # benchmarks/plant_conditions.py
        name = f"{table.parent.name}-conditions"
        if f"<!-- {name}:start -->" in readme:
            readme = paste(readme, name, table.read_text())
    robustness = RESULTS / "robustness" / "robustness_axes.md"
    if robustness.is_file() and "<!-- robustness-report:start -->" in readme:
        paragraphs = robustness.read_text().strip().split("\n\n")
        kept = [p for p in paragraphs if not p.startswith(ROBUSTNESS_LEGEND)]
        readme = paste(readme, "robustness-report", "\n\n".join(kept))
    return readme


def blocks(readme: str) -> dict[str, str]:
    """The text of each ``<!-- <name>:start -->`` … ``<!-- <name>:end -->`` block."""
    found = {}
    for piece in readme.split("<!-- ")[1:]:
        name, _, rest = piece.partition(":start -->")
        if rest:
            found[name] = rest.split(f"<!-- {name}:end -->")[0].strip()
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 on a difference")
    parser.add_argument("--readme", type=Path, nargs="*", default=DOCUMENTS)
    args = parser.parse_args(argv)
    stale = []
    for document in args.readme:
        text = document.read_text()
        wanted = generated(text)
        if not args.check:
            document.write_text(wanted)
            continue
        have, want = blocks(text), blocks(wanted)
        for name in sorted(name for name in want if have.get(name) != want[name]):
            print(f"{document}: the {name} block differs from docs/results (run without --check)")
            stale.append(name)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
