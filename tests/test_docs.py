"""README's generated results agree with the reports in docs/results, and the check that
says so fails on a figure edited by hand."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
UPDATE = ROOT / "docs" / "update_readme.py"


def check(*documents: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(UPDATE), "--check", *(f"--readme={d}" for d in documents)],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_the_results_in_readme_and_docs_are_the_generated_reports():
    result = check()  # README.md and docs/experiments.md
    assert result.returncode == 0, result.stdout + result.stderr
    docs = (ROOT / "docs" / "experiments.md").read_text()
    assert "<!-- robustness-report:start -->" in docs  # the robustness table is checked


def test_a_robustness_figure_edited_by_hand_in_the_docs_fails_the_check(tmp_path):
    docs = (ROOT / "docs" / "experiments.md").read_text()
    start = docs.index("<!-- robustness-report:start -->")
    cell = docs.index("| ", docs.index("\n|---", start) + 1)  # the first row of the table
    (tmp_path / "experiments.md").write_text(docs[: cell + 2] + "edited " + docs[cell + 2 :])
    result = check(tmp_path / "experiments.md")
    assert result.returncode == 1
    assert "the robustness-report block differs" in result.stdout


def test_a_figure_edited_by_hand_fails_the_check(tmp_path):
    readme = (ROOT / "README.md").read_text()
    start = readme.index("<!-- default-report:start -->")
    row = readme.index("| (all alike) |", start)  # the default's row of the seed table
    figure = readme.index("-14.", row)
    edited = readme[:figure] + "-13." + readme[figure + 4 :]
    (tmp_path / "README.md").write_text(edited)
    result = check(tmp_path / "README.md")
    assert result.returncode == 1
    assert "the default-report block differs" in result.stdout
    assert (tmp_path / "README.md").read_text() == edited  # --check writes nothing


def test_ci_runs_the_test_command_readme_gives_and_every_test_runs_in_it():
    """.ci/run's last line is README's "as CI runs it" command, whose two pytest calls
    split the suite by the realtime marker: no test is left out of both."""
    readme = (ROOT / "README.md").read_text().splitlines()
    given = next(line for line in readme if line.endswith("# all, as CI runs it"))
    command = given.removesuffix("# all, as CI runs it").strip()
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci == command
    runs = [part.strip() for part in command.split("&&") if part.strip().startswith("pytest")]
    assert runs == ['pytest -n 2 -m "not realtime"', "pytest -m realtime"]
