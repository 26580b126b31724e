"""Copy procrl.report's claims table (docs/claims_report.md) into README.md verbatim.

Run: python docs/update_readme_claims.py   (after copying the sweep's report.md there)
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
START, END = "<!-- claims-report:start -->", "<!-- claims-report:end -->"

readme = (ROOT / "README.md").read_text()
table = (ROOT / "docs" / "claims_report.md").read_text().strip()
head, rest = readme.split(START)
_, tail = rest.split(END)
(ROOT / "README.md").write_text(f"{head}{START}\n{table}\n{END}{tail}")
