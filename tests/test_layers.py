"""The package's layers (pyproject's ``[tool.importlinter]``): the contract ``lint-imports``
checks in CI holds for procrl and its runtime as they are, and fails on a deliberate
upward import, on torch in the runtime and on the runtime importing procrl."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def lint_imports(tree: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` on the procrl package under ``tree`` with the project's contract."""
    return subprocess.run(
        [str(LINT_IMPORTS), "--config", str(tree / "pyproject.toml"), "--no-cache"],
        cwd=tree,
        env={"PYTHONPATH": str(tree), "PATH": str(LINT_IMPORTS.parent)},
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def copy(tmp_path_factory) -> Path:
    """procrl's and the runtime's sources and pyproject.toml in a folder of their own, to
    break at will."""
    tree = tmp_path_factory.mktemp("layers")
    shutil.copytree(ROOT / "procrl", tree / "procrl", ignore=shutil.ignore_patterns("conf"))
    runtime = ROOT / "runtime" / "procrl_runtime"
    shutil.copytree(runtime, tree / "procrl_runtime", ignore=shutil.ignore_patterns("conf"))
    shutil.copy(ROOT / "pyproject.toml", tree / "pyproject.toml")
    return tree


def test_the_layers_hold_for_the_package_as_it_is(copy):
    result = lint_imports(copy)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 kept, 0 broken" in result.stdout


def test_an_upward_import_breaks_the_contract(copy, tmp_path):
    tree = tmp_path / "tree"
    shutil.copytree(copy, tree)
    protocol = tree / "procrl" / "plant" / "protocol.py"
    protocol.write_text(protocol.read_text() + "\nfrom procrl.reports import comparison  # noqa\n")
    result = lint_imports(tree)
    assert result.returncode == 1
    assert "procrl.plant is not allowed to import procrl.reports" in result.stdout
    assert "procrl.plant.protocol -> procrl.reports.comparison" in result.stdout


@pytest.mark.parametrize(
    ("line", "broken"),
    [
        ("import torch", "procrl_runtime.files -> torch"),
        ("import procrl.files", "procrl_runtime.files -> procrl.files"),
    ],
)
def test_torch_or_procrl_in_the_runtime_breaks_the_contract(copy, tmp_path, line, broken):
    tree = tmp_path / "tree"
    shutil.copytree(copy, tree)
    files = tree / "procrl_runtime" / "files.py"
    files.write_text(files.read_text() + f"\n{line}  # noqa\n")
    result = lint_imports(tree)
    assert result.returncode == 1
    assert broken in result.stdout


def test_no_module_imports_itself_back():
    graph = grimp.build_graph("procrl", "procrl_runtime", exclude_type_checking_imports=True)
    cycles = sorted(
        (a, b)
        for a in graph.modules
        for b in graph.find_modules_directly_imported_by(a)
        if graph.find_shortest_chain(importer=b, imported=a)
    )
    assert cycles == []
