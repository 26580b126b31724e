"""A served loop run again on its own log: ``python -m procrl_runtime.replay <serve
folder>``.

``procrl-serve`` keeps every sample in ``samples.csv`` and its settings in the folder's
``.hydra/config.yaml``. :func:`replay` hands each logged reading (the output and the
set-point read, the input the plant held, a read that failed) to a fresh supervisor
around a fresh controller, both built from those settings as ``procrl-serve`` built
them, tells it whether its input was written, and returns the input it chooses beside
the one the log holds. On the same controller file the two are the same loop: what a
target logged can be checked against the runtime of another machine (procrl's, with
torch beside it) sample by sample.

A hand-over of a new controller file during the loop (``controller_replaced``) is not
replayed: the replay refuses such a log.
"""

from __future__ import annotations

import csv
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from procrl_runtime.client import UNREACHABLE
from procrl_runtime.files import HYDRA_DIR
from procrl_runtime.loop_settings import ServeSettings, load_controller, make_supervisor
from procrl_runtime.samples import SAMPLES_FILE, columns
from procrl_runtime.supervisor import REFUSED, REPLACED, Reading

# the problems of a reading the log records as the sample's event
READ_PROBLEMS = (*UNREACHABLE, "bad_status", "not_a_number")


class ReplayError(ValueError):
    """A serve folder that cannot be replayed (missing files, a hand-over)."""


@dataclass(frozen=True)
class Replayed:
    """The inputs of every sample that chose one: ``logged`` as ``samples.csv`` holds
    them, ``replayed`` as the fresh loop chose them (``[samples, n_u]``), and ``samples``
    their sample numbers."""

    samples: np.ndarray
    logged: np.ndarray
    replayed: np.ndarray

    @property
    def largest_difference(self) -> float:
        return float(np.max(np.abs(self.logged - self.replayed), initial=0.0))


def replay(folder: str | Path, run: str | None = None) -> Replayed:
    """Run the loop of the serve ``folder`` again on its ``samples.csv``: the controller
    its settings name (``run``: another path to the same file), every setting as served."""
    folder = Path(folder)
    config, log = folder / HYDRA_DIR / "config.yaml", folder / SAMPLES_FILE
    for path in (config, log):
        if not path.is_file():
            raise ReplayError(f"{folder} is not a serve folder: no {path.relative_to(folder)}")
    cfg = OmegaConf.load(config)
    controller = load_controller(str(run if run is not None else cfg.run))
    settings = ServeSettings.from_config(cfg, controller)
    with log.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        raise ReplayError(f"{log} holds no sample")
    signals = controller.signals if controller.vector else None
    header = columns(signals, drift=controller.drift is not None)
    if list(rows[0]) != header:
        raise ReplayError(f"{log}: its columns are not this controller's ({header})")
    values = _values(signals)
    supervisor = make_supervisor(settings, controller, values(rows[0], "u_before", "u"))
    chosen, logged, replayed = [], [], []
    for row in rows:
        events = [] if row["status"] == "ok" else row["status"].split(";")
        if REPLACED in events or REFUSED in events:
            raise ReplayError(
                f"{log}: sample {row['sample']} handed the loop to a new controller file; "
                "a replay runs one controller"
            )
        problem = next((e for e in events if e in READ_PROBLEMS), None)
        reading = Reading(
            y=values(row, "y", "y"),
            setpoint=values(row, "setpoint_read", "y"),
            problem=problem,
            u=values(row, "u_before", "u"),
            y_aux=values(row, "y_aux", "y_aux") if signals and signals["y_aux"] else None,
        )
        decision = supervisor.decide(reading)
        if decision.u is not None and problem not in UNREACHABLE:
            supervisor.applied(row["written"] == "1")
        u = values(row, "u", "u")
        if u is not None and decision.u is not None:
            chosen.append(int(row["sample"]))
            logged.append(np.atleast_1d(u))
            replayed.append(np.atleast_1d(np.asarray(decision.u, float)))
    shape = (0, len(signals["u"]) if signals else 1)
    return Replayed(
        samples=np.asarray(chosen, dtype=int),
        logged=np.asarray(logged, float).reshape(-1, shape[1]) if logged else np.zeros(shape),
        replayed=np.asarray(replayed, float).reshape(-1, shape[1]) if logged else np.zeros(shape),
    )


def _values(signals):
    """``values(row, column, group)``: a column's number (one loop) or its array (one
    per signal of ``group``); None where the log holds nothing."""

    def values(row, column: str, group: str):
        if signals is None:
            text = row[column]
            return float(text) if text else None
        texts = [row[f"{column}.{name}"] for name in signals[group]]
        return np.asarray([float(t) for t in texts]) if all(texts) else None

    return values


def main(args: list[str] | None = None) -> None:
    """``python -m procrl_runtime.replay <serve folder> [run]``: the largest difference
    between the logged and the replayed inputs."""
    args = sys.argv[1:] if args is None else args
    if len(args) not in (1, 2):
        print("usage: python -m procrl_runtime.replay <serve folder> [run]", file=sys.stderr)
        sys.exit(2)
    try:
        result = replay(*args)
    except (ReplayError, ValueError) as error:
        print(f"procrl_runtime.replay: {error}", file=sys.stderr)
        sys.exit(2)
    print(
        f"{len(result.samples)} samples replayed: largest |u_logged - u_replayed| = "
        f"{result.largest_difference:.3g}"
    )


if __name__ == "__main__":
    main()
