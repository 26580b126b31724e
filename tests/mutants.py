"""Mutants the test suite must kill: ``python tests/mutants.py [--full] [NAME ...]``.

Each mutant is a small, plausible bug written as exact replacements in procrl's source:
an optimizer that never steps, a trim that never moves, a window in reverse order, a
supervisor that writes a non-finite input, an exported graph without its input clamp,
a critic target without its bootstrap. Each is applied to a fresh copy of this
checkout (the checkout itself is never touched), and the tests named as its killers run
there and must fail; they first run on the unmutated copy and must pass, so a kill is
the mutant's doing. A killer is a test of the README's full command, so a killed mutant
fails that command too; ``--full`` runs the full command itself on each mutant instead
(minutes each), stopping at its first failure, and names the test that failed.

Exit status 0 when every mutant asked for was killed, 1 when one survived.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the README's full command, as CI runs it (tests/test_docs.py holds README to it)
FULL = 'pytest -x -n 2 -m "not realtime" && pytest -x -m realtime'


@dataclass(frozen=True)
class Mutant:
    """A bug: ``edits`` (file, the text as it is, the text of the bug), and the tests
    that must fail on it (pytest node ids)."""

    what: str
    edits: tuple[tuple[str, str, str], ...]
    killers: tuple[str, ...]


MUTANTS = {
    "optimizer-never-steps": Mutant(
        "the actor's and the critic's optimizers never step: nothing is learnt",
        (
            ("procrl/rl/train.py", "    optim.critic.step()\n", "    pass\n"),
            ("procrl/rl/train.py", "        optim.actor.step()\n", "        pass\n"),
        ),
        (
            "tests/test_learning.py::test_a_small_fixed_seed_run_learns_to_track",
            "tests/test_train.py::test_td3_steps_the_actor_and_the_targets_every_second_update",
        ),
    ),
    "critic-without-bootstrap": Mutant(
        "the critic's TD target drops Q' (gamma 0): it learns the reward alone",
        (
            (
                "procrl/rl/losses.py",
                "gamma=gamma)\n    return Objective(loss, SoftUpdate(loss, tau=tau), critic",
                "gamma=0.0)\n    return Objective(loss, SoftUpdate(loss, tau=tau), critic",
            ),
        ),
        ("tests/test_learning.py::test_a_small_fixed_seed_run_learns_to_track",),
    ),
    "trim-never-moves": Mutant(
        "the internal model's trim stays at zero, in training and in the deployed runtime",
        (
            (
                "procrl/plant/structure.py",
                "        trim = torch.where(pushing, trim, trim + increment)\n",
                "        trim = torch.where(pushing, trim, trim + 0 * increment)\n",
            ),
            (
                "runtime/procrl_runtime/linear_model.py",
                "            self.trim += self.trim_gain * min(max(error, -band), band)\n",
                "            self.trim += 0.0 * min(max(error, -band), band)\n",
            ),
        ),
        (
            "tests/test_structure.py::test_the_batched_transform_steps_as_a_numpy_loop_on_every_copy",
            "tests/test_structure.py::test_every_rest_point_inside_the_bounds_is_on_the_setpoint_for_any_actor",
        ),
    ),
    "window-reversed": Mutant(
        "the deployed controller's window holds the newest sample first",
        (
            (
                "runtime/procrl_runtime/window.py",
                "            window[:-1] = window[1:]\n        window[-1] = sample\n",
                "            window[1:] = window[:-1].copy()\n        window[0] = sample\n",
            ),
        ),
        ("tests/test_train.py::test_controller_returns_what_the_trained_actor_returns",),
    ),
    "supervisor-writes-nonfinite": Mutant(
        "the supervisor passes a non-finite input of the controller on to the plant",
        (
            (
                "runtime/procrl_runtime/supervisor.py",
                "every input from here\n        if not finite(u):\n",
                "every input from here\n        if False:\n",
            ),
        ),
        ("tests/test_supervisor.py",),
    ),
    "export-drops-clamp": Mutant(
        "the exported graph returns the actor's output unclipped to the input bounds (the "
        "export's own clamp and the velocity actor's, which is its anti-windup)",
        (
            (
                "procrl/deploy/export.py",
                "        return self.actor(*inputs).clamp(self.u_min, self.u_max)\n",
                "        return self.actor(*inputs)\n",
            ),
            (
                "procrl/rl/velocity_actor.py",
                "        return u.clamp(self.u_min, self.u_max)\n",
                "        return u\n",
            ),
        ),
        ("tests/test_export.py::test_the_exported_graph_clips_its_output_to_the_input_bounds",),
    ),
}


def copy_checkout(target: Path) -> Path:
    """The checkout's files (no git, caches or run outputs) in ``target``."""
    ignore = shutil.ignore_patterns(
        ".git", "__pycache__", "*.egg-info", ".pytest_cache", ".ruff_cache", "outputs", "build"
    )
    shutil.copytree(ROOT, target, ignore=ignore, symlinks=True)
    return target


def apply(mutant: Mutant, tree: Path) -> None:
    for path, old, new in mutant.edits:
        file = tree / path
        text = file.read_text()
        if text.count(old) != 1:
            raise SystemExit(
                f"mutants.py: {path} no longer holds the line the mutant edits: {old!r}"
            )
        file.write_text(text.replace(old, new))


def run(command: str, tree: Path) -> tuple[int, str]:
    """``command`` in the copy, importing procrl and its runtime from it (PYTHONPATH
    before the installs of the checkout)."""
    paths = [str(tree), str(tree / "runtime"), os.environ.get("PYTHONPATH", "")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}
    result = subprocess.run(command, shell=True, cwd=tree, env=env, capture_output=True, text=True)
    return result.returncode, result.stdout + result.stderr


def failed_tests(output: str) -> list[str]:
    return sorted(set(re.findall(r"^(?:FAILED|ERROR) (\S+)", output, flags=re.MULTILINE)))


def pytest_command(tests: tuple[str, ...]) -> str:
    quoted = " ".join(f"'{t}'" for t in tests)
    return f"{sys.executable} -m pytest -q -p no:cacheprovider -n 2 {quoted}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "names", nargs="*", help=f"mutants to run (default: all): {', '.join(MUTANTS)}"
    )
    parser.add_argument("--full", action="store_true", help="run the README's full command on each")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.names) - set(MUTANTS))
    if unknown:
        parser.error(f"no mutant {unknown}: choose from {', '.join(MUTANTS)}")
    chosen = {name: MUTANTS[name] for name in args.names or MUTANTS}
    survived = []
    with tempfile.TemporaryDirectory(prefix="procrl-mutants-") as scratch:
        if not args.full:  # the killers must pass on the code as it is
            killers = tuple(dict.fromkeys(t for m in chosen.values() for t in m.killers))
            code, output = run(pytest_command(killers), copy_checkout(Path(scratch) / "clean"))
            if code != 0:
                print(output[-3000:])
                print("mutants.py: the killers fail on the unmutated code: fix that first")
                return 1
        for name, mutant in chosen.items():
            tree = copy_checkout(Path(scratch) / name)
            apply(mutant, tree)
            command = FULL if args.full else pytest_command(mutant.killers)
            started = time.monotonic()
            code, output = run(command, tree)
            seconds = time.monotonic() - started
            failed = failed_tests(output)
            if code != 0 and failed:
                print(
                    f"killed    {name} ({seconds:.0f} s): {mutant.what}; by {', '.join(failed)}",
                    flush=True,
                )
            else:
                survived.append(name)
                print(f"SURVIVED  {name} ({seconds:.0f} s): {mutant.what}", flush=True)
            shutil.rmtree(tree, ignore_errors=True)
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
