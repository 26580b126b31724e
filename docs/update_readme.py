"""Paste the generated results into README.md, verbatim.

Each ``docs/results/<name>/report.md`` (written by ``python -m procrl.report <runs>
--out docs/results/<name>``, or a run's ``comparison/table.md``) goes between README's
``<!-- <name>-report:start -->`` and ``<!-- <name>-report:end -->``, without the
legend paragraph that README states once; ``docs/results/summary.txt`` (what a
training run printed at its end) between ``<!-- summary:start -->`` and
``<!-- summary:end -->``.

Run: ``python docs/update_readme.py``
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
LEGEND = "mean ± 95 % confidence half-width"  # procrl.report's legend paragraph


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
        readme = paste(readme, f"{report.parent.name}-report", "\n\n".join(kept))
    summary = RESULTS / "summary.txt"
    if summary.is_file():
        readme = paste(readme, "summary", f"```\n{summary.read_text().strip()}\n```")
    (ROOT / "README.md").write_text(readme)


if __name__ == "__main__":
    main()
