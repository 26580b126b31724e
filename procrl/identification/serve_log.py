"""``samples.csv`` of a ``procrl.serve`` run read as a record: the loop's own log, where
the operator's set-point changes are the excitation (identification in closed loop).

Recognised by its header (``time_utc``, ``elapsed_s``, ``sample``, ``written``,
``source``, ``status``). Per row, the input the plant held from that sample
to the next is ``u`` where it was written, else ``u_before`` (a failed write leaves the
plant at that); ``y`` is the output read. A row is a gap where the loop did not act on
the plant with a trusted reading: the held input (``source`` hold), a fault of the
reading or the write (any event but those of a good sample,
:data:`GOOD_EVENTS`), and the row before an operator moved the input (``u_changed``:
what the plant held then is unknown). ``elapsed_s`` gives the gaps in time (ticks the
loop skipped); the sampling period is the deployed controller's.

The deployed controller is found from the serve run folder (``.hydra/config.yaml``'s
``run=``, relative to the folder serve ran in): its training run gives the actuator's
limits, the set-points it was trained for and its operating point, so that the
controller can be fine-tuned on the model identified here (``init=``).

Output error is consistent in closed loop for a strictly proper plant with white
measurement noise: the noise of a sample reaches the inputs after it, never the model's
prediction of that sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from procrl.files import BEST_FILE, CONFIG_FILE, HYDRA_DIR
from procrl.identification.reader import DataError, Table, at_lines, count
from procrl.identification.record import Record, sampling, split_at_gaps

# the columns a serve log has whatever its controller (procrl_runtime.samples.COLUMNS
# without the per-signal ones, which a log of several loops names per signal)
HEADER = ("time_utc", "elapsed_s", "sample", "written", "source", "status")
# events of a sample whose reading and input can be trusted: the set-point clipped, the
# PI acting outside the trained range, the controller resuming, the drift monitor's flag
# (procrl_runtime.supervisor's names: identify does not import the loop's modules)
GOOD_EVENTS = frozenset(
    {"ok", "setpoint_clipped", "y_outside_training", "resumed", "model_drift"}
    | {"controller_replaced", "controller_refused"}  # a hand-over (procrl_runtime.handover)
)
MIN_SETPOINT_CHANGES = 2  # responses in the log: one cannot tell the gain from a disturbance


@dataclass(frozen=True)
class Deployed:
    """The training run of the controller a serve log ran, as identify needs it.

    Parameters
    ----------
    run : Path
        The training run folder (``config.yaml``, ``controller.pt``): ``init=`` of the
        fine-tune.
    dt : float
        Its plant's sampling period [time unit].
    u_min, u_max : float
        The actuator's limits [u unit].
    setpoint : dict
        Its ``setpoint`` section (``low``, ``high``, ``integer``): the fine-tune trains
        for the same (its networks are scaled by that range).
    operating_point : dict or None
        Its plant's operating point (u, y, names, units); None: deviation variables.
    """

    run: Path
    dt: float
    u_min: float
    u_max: float
    setpoint: dict
    operating_point: dict | None

    @property
    def u0(self) -> float:
        return float(self.operating_point["u"]) if self.operating_point else 0.0


def is_serve_log(path: str | Path) -> bool:
    """Whether the CSV at ``path`` is a ``samples.csv`` of ``procrl.serve`` (its header)."""
    try:
        with Path(path).open(encoding="utf-8-sig") as file:
            first = file.readline()
    except (OSError, UnicodeDecodeError):
        return False
    return set(HEADER) <= {name.strip() for name in first.split(",")}


def deployed_run(path: str | Path, init: str | Path | None = None) -> Deployed | None:
    """The training run of the controller the serve log at ``path`` ran: ``init`` where
    given, else the one its serve run folder names (``run=`` of ``.hydra/config.yaml``: a
    run folder, or a ``.onnx`` file in one); None where neither names one."""
    if init is not None:
        run = Path(str(init)).expanduser()
        where = f"init={init}"
    else:
        found = _served(Path(path).resolve().parent)
        if found is None:
            return None
        run, where = found, f"the serve run's run={found}"
    run = _training_run(run.resolve())
    config = run / CONFIG_FILE
    if not (config.is_file() and (run / BEST_FILE).is_file()):
        raise DataError(
            f"{where}: {run} holds no trained run ({CONFIG_FILE} and {BEST_FILE}); give the "
            "training run of the deployed controller: init=<run dir>"
        )
    cfg = yaml.safe_load(config.read_text())
    plant, point = cfg.get("plant") or {}, (cfg.get("plant") or {}).get("operating_point")
    if "num" not in plant or "u_min" not in plant:
        raise DataError(
            f"{where}: {run} was trained on a plant that is not one transfer function "
            f"(plant {plant.get('_target_', '?')}): identify fits one input to one output"
        )
    u0 = float(point["u"]) if point else 0.0
    return Deployed(
        run=run,
        dt=float(plant["dt"]),
        u_min=float(plant["u_min"]) + u0,
        u_max=float(plant["u_max"]) + u0,
        setpoint={k: cfg["setpoint"][k] for k in ("low", "high", "integer")},
        operating_point=point,
    )


def _training_run(run: Path) -> Path:
    """The training run of a run folder or an exported ``.onnx`` file: the folder it
    lies in, or the one its metadata names (``procrl.source_run``) where onnxruntime
    reads it."""
    if run.suffix != ".onnx" or (run.parent / CONFIG_FILE).is_file():
        return run.parent if run.suffix == ".onnx" else run
    try:
        from procrl_runtime import META_RUN, OnnxController

        source = OnnxController.load(run).metadata.get(META_RUN)
    except (ImportError, OSError, ValueError, RuntimeError):
        source = None
    return Path(source) if source else run.parent


def _served(folder: Path) -> Path | None:
    """``run=`` of the serve run in ``folder``, resolved where serve ran."""
    config, hydra = folder / HYDRA_DIR / "config.yaml", folder / HYDRA_DIR / "hydra.yaml"
    if not config.is_file():
        return None
    run = yaml.safe_load(config.read_text()).get("run")
    if not run or run == "???":
        return None
    run = Path(str(run)).expanduser()
    if not run.is_absolute() and hydra.is_file():
        cwd = (yaml.safe_load(hydra.read_text()) or {}).get("hydra", {}).get("runtime", {})
        run = Path(cwd.get("cwd", ".")) / run
    return run


def read_serve_log(
    path: str | Path,
    *,
    dt: float | None,
    jitter: float,
    gap: float,
    min_segment: int,
    names: dict | None = None,
) -> Record:
    """The record of the serve log at ``path`` (module docstring), sampled at ``dt`` (the
    deployed controller's period; None: the log's median time step, in seconds).
    ``names``: the deployed plant's operating point, for the signals' names and units.

    Raises
    ------
    DataError
        For a log of several loops, one without a trusted sample, or one whose operator
        moved the set-point fewer than :data:`MIN_SETPOINT_CHANGES` times.
    """
    path = Path(path)
    try:
        frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as error:
        reason = " ".join(str(error).split())
        raise DataError(f"data={path}: not readable as serve's samples.csv ({reason})") from None
    several = [c for c in frame.columns if c.startswith(("y.", "u."))]
    if several:
        raise DataError(
            f"data={path} is the log of a controller of several loops ({', '.join(several)}): "
            "identify fits one input to one output"
        )
    missing = [c for c in ("y", "u", "u_before", "setpoint") if c not in frame.columns]
    if missing:
        raise DataError(
            f"data={path} has serve's header without its column(s) {', '.join(missing)}: give "
            "the samples.csv as serve wrote it"
        )
    number = {
        c: pd.to_numeric(frame[c], errors="coerce").to_numpy(float)
        for c in ("elapsed_s", "y", "u", "u_before", "written", "setpoint")
    }
    written = number["written"] == 1
    held = np.where(written, number["u"], number["u_before"])
    events = frame["status"].str.split(";")
    good = events.map(lambda e: set(e) <= GOOD_EVENTS).to_numpy() & (frame["source"] != "hold")
    changed = events.map(lambda e: "u_changed" in e).to_numpy()
    good[:-1] &= ~changed[1:]  # what the plant held before an operator's move is unknown
    good &= np.isfinite(held) & np.isfinite(number["y"])
    point = names or {}
    table = Table(
        time=number["elapsed_s"],
        u=np.where(good, held, np.nan),
        y=np.where(good, number["y"], np.nan),
        lines=np.arange(len(frame)) + 2,
        names={"time": "elapsed_s", "u": point.get("u_name") or "u"}
        | {"y": point.get("y_name") or "y"},
        units={"time": "s", "u": point.get("u_unit", ""), "y": point.get("y_unit", "")},
    )
    bad = int((~good).sum())
    if bad:
        table.notes.append(
            f"{count(bad, 'row')} of the loop not acting on a trusted reading (held input, "
            f"faults, an operator's move) read as gaps ({at_lines(table.lines[~good])})"
        )
    period, gaps = sampling(table, None, jitter, gap)
    u, y, segments, rows = split_at_gaps(table, gaps, int(min_segment))
    if table.problems:
        raise DataError(f"data={path}: " + "; ".join(table.problems))
    changes = sum(
        int(np.count_nonzero(np.diff(number["setpoint"][rows[start:stop]])))
        for start, stop in segments
    )
    if changes < MIN_SETPOINT_CHANGES:
        raise DataError(
            f"data={path}: the input did not move enough to identify: the log holds "
            f"{count(changes, 'set-point change')} in its trusted samples, identification "
            f"in closed loop needs the responses to at least {MIN_SETPOINT_CHANGES}; serve "
            "on while the operator moves the set-point, or record a step test"
        )
    if dt is not None:
        table.notes.append(
            f"the loop's period {period:g} s read as the deployed controller's sampling "
            f"period {dt:g}"
        )
    return Record(
        u,
        y,
        float(dt if dt is not None else period),
        path.name,
        segments,
        u_name=table.names["u"],
        y_name=table.names["y"],
        u_unit=table.units["u"],
        y_unit=table.units["y"],
        time_unit=point.get("time_unit", "") if dt is not None else "s",
        notes=tuple(table.notes),
    )
