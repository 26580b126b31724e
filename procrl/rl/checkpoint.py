"""Checkpoints of a run, stopping at one on SIGINT or SIGTERM, resuming from them after
a crash or a kill, and starting a new run from a trained one's networks (``init=``).

A checkpoint holds the networks and their targets (the loss module's state), both
optimisers, the exploration noise's annealing state, the actor's average and the run's
counters (:class:`Progress`). It does **not** hold the replay buffer, the
plants' states or the random generators: a resumed run refills its buffer from fresh
episodes and is not bit-identical to an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
from collections.abc import Iterator
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from procrl.config import load_run_config, retire
from procrl.files import BEST_FILE, CHECKPOINT_FILE, CONFIG_FILE
from procrl.rl.controller import Controller, save_atomic
from procrl.rl.networks import ACTOR_UNNAMED, Dims, NetworkSpec


class ResumeError(ValueError):
    """A run that cannot be resumed (no checkpoint, another layout, no config)."""


@dataclass
class Progress:
    """Counters of a run (what a checkpoint records besides the weights)."""

    frames: int = 0
    updates: int = 0
    update_credit: float = 0.0  # fractional updates carried to the next batch
    next_eval: int = 0
    next_figure: int = 0
    next_checkpoint: int = 0
    best_validation_return: float = -math.inf
    best_frames: int = 0  # the frame of the best validation return
    annealed_frames: int = 0  # frames the exploration noise has annealed over
    latest_validation_return: float = math.nan
    episode_return: float = math.nan


def save_checkpoint(path: Path, progress: Progress, modules: dict[str, object]) -> None:
    """Write ``progress`` and the ``state_dict()`` of each of ``modules`` atomically."""
    state = {name: module.state_dict() for name, module in modules.items()}
    save_atomic({"format": "procrl.checkpoint", "progress": asdict(progress), **state}, path)


def read_checkpoint(run_dir: Path) -> dict:
    """The run's checkpoint as saved (read once: its counters size the collector before
    anything is built, and :func:`load_checkpoint` restores the modules from it)."""
    path = run_dir / CHECKPOINT_FILE
    if not path.is_file():
        raise ResumeError(
            f"{run_dir}: no {CHECKPOINT_FILE} there (the run was killed before its "
            "first checkpoint, or this is not a procrl run dir): start it anew"
        )
    try:
        content = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise ResumeError(f"{path} cannot be read ({type(error).__name__}): start anew") from None
    if not isinstance(content, dict) or content.get("format") != "procrl.checkpoint":
        raise ResumeError(f"{path} is not a procrl checkpoint")
    return content


def _mismatch(module: object, state: object, error: Exception) -> str:
    """The first missing and unexpected names of a state that ``module`` refuses."""
    if isinstance(module, torch.nn.Module) and isinstance(state, dict):
        own, saved = set(module.state_dict()), set(state)
        found = [
            f"{label} {sorted(names)[0]!r}"
            for label, names in (("missing", own - saved), ("unexpected", saved - own))
            if names
        ]
        if found:
            return ", ".join(found)
    return f"{type(error).__name__}: {str(error).strip().splitlines()[0][:200]}"


def _controllers_note(run_dir: Path) -> str:
    """Whether the run's controller still loads without its checkpoint."""
    best = run_dir / BEST_FILE
    try:
        Controller.load(best)
    except (OSError, ValueError):  # missing or unreadable: say nothing about it
        return ""
    return f" ({best} still loads: procrl.evaluate run={run_dir})"


def load_checkpoint(
    run_dir: Path, modules: dict[str, object], content: dict | None = None
) -> Progress:
    """Restore ``modules`` from the run's checkpoint (``content``, when already read by
    :func:`read_checkpoint`); return its counters.

    The best validation return is the larger of the checkpoint's and that of the best
    controller on disk (which may have been saved after the last checkpoint).
    """
    if content is None:
        content = read_checkpoint(run_dir)
    for name, module in modules.items():
        try:
            module.load_state_dict(content[name])
        except (KeyError, RuntimeError, ValueError) as error:  # another layout or version
            raise ResumeError(
                f"{run_dir / CHECKPOINT_FILE}: its {name!r} state does not fit the modules "
                f"this config builds ({_mismatch(module, content.get(name), error)}): it was "
                "written by another procrl version, or config.yaml was edited since. The run "
                f"cannot be resumed: start it anew{_controllers_note(run_dir)}"
            ) from None
    progress = Progress(**content["progress"])
    best_file = run_dir / BEST_FILE
    if best_file.is_file():
        saved = Controller.load(best_file).metadata.get("validation_return", -math.inf)
        progress.best_validation_return = max(progress.best_validation_return, saved)
    return progress


def resume_config(run_dir: str | Path) -> DictConfig:
    """The config a run was started with (its ``config.yaml``), to continue it unchanged."""
    run_dir = Path(run_dir)
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise ResumeError(
            f"resume={run_dir}: no {CONFIG_FILE} there; give the directory of a procrl.train run"
        )
    changed = retire(OmegaConf.load(path))
    if changed:
        raise ResumeError(
            f"resume={run_dir}: the run was trained with {changed[0]}, a setting procrl "
            "no longer has, so it cannot go on as it began: start it anew (procrl.evaluate "
            f"run={run_dir} still judges its controllers)"
        )
    cfg = load_run_config(path)
    cfg.run_dir = str(run_dir)
    cfg.resume = str(run_dir)
    if "network" in cfg and "actor" not in cfg.network:
        cfg.network.actor = ACTOR_UNNAMED
    if "structure" not in cfg:  # runs from before the structure option had the actor alone
        cfg.structure = {"_target_": "procrl.plant.structure.StructureSpec", "kind": "none"}
    return cfg


def load_networks(
    run_dir: Path, loss: torch.nn.Module, network: dict, state: dict, *, dims: Dims
) -> None:
    """Start ``loss`` from the actor, critic and targets of the run in ``run_dir``
    (``init=``; the trained actor itself, not its average). ``network`` and ``state``:
    this config's sections, which must equal the run's (the weights have their shapes);
    ``dims``: this config's scaling, which must equal the run's controller's (the
    networks read their inputs and write ``u`` in those units)."""
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise ResumeError(f"init={run_dir}: no {CONFIG_FILE} there; give a procrl.train run dir")
    trained = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    trained.setdefault("network", {}).setdefault("actor", ACTOR_UNNAMED)
    # NetworkSpec's defaults for the fields a section leaves out (network=lstm names no cell)
    spec = {f.name: f.default for f in fields(NetworkSpec) if f.default is not MISSING}
    trained["network"], network = {**spec, **trained["network"]}, {**spec, **network}
    for section, here in (("network", network), ("state", state)):
        there = trained.get(section, {})
        differ = sorted(k for k in set(here) | set(there) if here.get(k) != there.get(k))
        if differ:
            key = differ[0]
            raise ResumeError(
                f"init={run_dir} was trained with {section}.{key}={there.get(key)!r}, this "
                f"config has {section}.{key}={here.get(key)!r}: its networks do not fit; "
                f"set {section}.{key}={there.get(key)!r} to fine-tune it"
            )
    trained_dims = Controller.load(run_dir / BEST_FILE).dims
    for name, hint in (
        ("u_min", "plant.u_min"),
        ("u_max", "plant.u_max"),
        ("y_scale", "the set-point range (setpoint.low, setpoint.high)"),
    ):
        there, here = getattr(trained_dims, name), getattr(dims, name)
        if there != here:
            raise ResumeError(
                f"init={run_dir} scales its networks with {name}={there:g}, this config "
                f"with {name}={here:g}: keep {hint} as that run had it to fine-tune it"
            )
    content = read_checkpoint(run_dir)
    try:
        loss.load_state_dict(content["loss"])
    except (KeyError, RuntimeError) as error:
        raise ResumeError(
            f"init={run_dir}: its networks do not fit this config's "
            f"({_mismatch(loss, content.get('loss'), error)})"
        ) from None


class TrainingInterrupted(RuntimeError):
    """SIGINT (Ctrl-C) or SIGTERM: the run stopped after the batch in hand and wrote its
    checkpoint, so ``resume=<run dir>`` continues it."""


@contextlib.contextmanager
def stop_on_signals() -> Iterator[list[str]]:
    """SIGINT and SIGTERM ask the loop to stop at the end of the batch in hand, where the
    networks, optimisers and counters agree (a second Ctrl-C stops at once, losing
    what the last checkpoint does not hold). Yields the names of the signals received."""
    received: list[str] = []
    if threading.current_thread() is not threading.main_thread():  # no handlers there
        yield received
        return

    def ask(signum: int, _frame: object) -> None:
        if received and signum == signal.SIGINT:
            raise KeyboardInterrupt
        received.append(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, ask) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield received
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def carried_gain(run_dir: Path, plant: object) -> float:
    """``Dims.u_gain`` of a fine-tune of the run in ``run_dir`` on ``plant``: the ratio of
    ``plant``'s static gain to the one the run's networks were trained for (its plant's,
    over its own ``u_gain``); 1 where either plant is not one transfer function."""
    from procrl.plant.build import make_plant  # the plant builders: not for checkpoints alone
    from procrl.plant.spec import PlantSpec

    trained = make_plant(load_run_config(Path(run_dir) / CONFIG_FILE).plant)
    if not (isinstance(trained, PlantSpec) and isinstance(plant, PlantSpec)):
        return 1.0
    before = trained.steady_state_gain / Controller.load(Path(run_dir) / BEST_FILE).dims.u_gain
    return float(plant.steady_state_gain / before)


def trained_window(run_dir: Path) -> int:
    """The past inputs the networks of the run in ``run_dir`` read (``state.d_a`` as it
    resolved there): a fine-tune with ``state.d_a=null`` keeps them, whatever dead time
    the new plant has, since they fix the networks' shape; a dead time longer by ``k``
    samples leaves its ``k`` oldest inputs in flight to the internal model's output."""
    return int(Controller.load(Path(run_dir) / BEST_FILE).dims.d_a)
