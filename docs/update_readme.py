"""Paste the generated results into README.md, verbatim.

Each ``docs/results/<name>/report.md`` (written by ``python -m procrl.report <runs>
--out docs/results/<name>``, or a run's ``comparison/table.md``) goes between README's
``<!-- <name>-report:start -->`` and ``<!-- <name>-report:end -->``, without the
legend paragraph that README states once (a report without a block in README stays in
docs); ``docs/results/robustness/robustness_axes.md`` (written by
``python -m procrl.robustness_report <roots> --out docs/results/robustness``) between
``<!-- robustness-report:start -->`` and ``<!-- robustness-report:end -->``, without
its legend and the runs left out.

Run: ``python docs/update_readme.py``
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
LEGEND = "mean ± 95 % confidence half-width"  # procrl.report's legend paragraph
ROBUSTNESS_LEGEND = ("return: procrl's mean", "No robustness evaluation")


def paste(readme: str, name: str, text: str) -> str:
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if start not in readme or end not in readme:
        raise SystemExit(f"README.md has no {start} … {end} block for {name}")
    head, rest = readme.split(start)
    _, tail = rest.split(end)
    return f"{head}{start}\n{text.strip()}\n{end}{tail}"


def main() -> None:
    readme = (ROOT / "README.md").read_text()
    for report in sorted(RESULTS.glob("*/report.md")):
        paragraphs = report.read_text().strip().split("\n\n")
        kept = [p for p in paragraphs if not p.startswith(LEGEND)]
        name = f"{report.parent.name}-report"
        if f"<!-- {name}:start -->" in readme:  # docs/results/claims stays in docs
            readme = paste(readme, name, "\n\n".join(kept))
    robustness = RESULTS / "robustness" / "robustness_axes.md"
    if robustness.is_file():
        paragraphs = robustness.read_text().strip().split("\n\n")
        kept = [p for p in paragraphs if not p.startswith(ROBUSTNESS_LEGEND)]
        readme = paste(readme, "robustness-report", "\n\n".join(kept))
    (ROOT / "README.md").write_text(readme)


if __name__ == "__main__":
    main()
