"""``procrl.serve``'s loop run against a simulated plant, in process and as fast as it
computes: the same :class:`procrl_runtime.supervisor.Supervisor` and the same
``samples.csv`` (:class:`procrl_runtime.samples.SampleLog`), with the OPC UA client
replaced by a transfer function stepped sample by sample.

For what a serve run's log is used for before a plant has one: the drift monitor's
delay, the identification from the loop's own log, the fine-tune after it
(``benchmarks/model_maintenance.py``, the tests). The folder it writes holds what a
serve run's does for ``procrl.identify``: ``samples.csv`` and ``.hydra/config.yaml``
naming the controller (``run=``) and the period.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import yaml

from procrl.files import HYDRA_DIR
from procrl.plant.spec import PlantSpec
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl_runtime import OnnxController
from procrl_runtime.samples import SAMPLES_FILE, SampleLog
from procrl_runtime.supervisor import PLAUSIBLE_MARGIN, Reading, Supervisor, widened

START = datetime(2026, 1, 1, tzinfo=UTC)  # the log's first time stamp


@dataclass
class Disturbances:
    """What happens to the simulated plant beside the controller.

    Parameters
    ----------
    noise_std : float
        Gaussian noise on the measured output [y unit].
    output_step, load_step : (sample, size) or None
        An unmeasured step on the output [y unit] or on the input the plant gets
        [u unit] from that sample on.
    faults : mapping of sample -> problem
        Samples whose reading fails (``read_timeout``, …): the loop holds its input.
    skipped : mapping of sample -> ticks
        Ticks the loop misses before that sample (an overrun, a pause): its time stamps
        jump, the plant runs on at the held input meanwhile.
    """

    noise_std: float = 0.0
    output_step: tuple[int, float] | None = None
    load_step: tuple[int, float] | None = None
    faults: Mapping[int, str] = field(default_factory=dict)
    skipped: Mapping[int, int] = field(default_factory=dict)


def simulate_serve(
    controller: OnnxController,
    plant: PlantSpec,
    setpoint: np.ndarray,
    folder: Path,
    *,
    disturbances: Disturbances | None = None,
    seed: int = 0,
    period: float = 1.0,
    run: Path | None = None,
) -> Path:
    """Run the loop of ``controller`` on ``plant`` (the truth, in the controller's units:
    deviations from its operating point) for ``len(setpoint)`` samples, the operator's
    set-point ``setpoint[k]`` [y unit] at sample ``k``; write ``folder/samples.csv`` (and
    ``folder/.hydra/config.yaml`` naming ``run``, the controller's run, where given) and
    return the log's path. The plant starts at rest at the operating point; the loop
    bumplessly, at the input the plant has."""
    d = disturbances or Disturbances()
    rng = np.random.default_rng(seed)
    point = controller.operating_point
    u_op, y_op = (point.u, point.y) if point is not None else (0.0, 0.0)
    truth = make_internal_model(plant, StructureSpec())  # steps by its state space
    u_plant = u_op
    trained = controller.setpoint_range
    supervisor = Supervisor(
        controller,
        y_range=widened(trained, PLAUSIBLE_MARGIN),
        setpoint_range=trained,
        u_start=u_plant,
    )
    folder.mkdir(parents=True, exist_ok=True)
    if run is not None:
        (folder / HYDRA_DIR).mkdir(exist_ok=True)
        config = {"run": str(run), "period": period}
        (folder / HYDRA_DIR / "config.yaml").write_text(yaml.safe_dump(config))
    log = SampleLog(
        folder / SAMPLES_FILE, period, drift=controller.drift is not None, console=False
    )
    tick = 0
    try:
        for k in range(setpoint.size):
            for _ in range(d.skipped.get(k, 0)):  # the plant runs on at the held input
                truth.hold(u_plant - u_op + _load(d, k))
                tick += 1
            y = y_op + truth.y_model + (rng.normal(0.0, d.noise_std) if d.noise_std else 0.0)
            if d.output_step is not None and k >= d.output_step[0]:
                y += d.output_step[1]
            problem = d.faults.get(k)
            reading = (
                Reading(problem=problem, u=u_plant)
                if problem
                else Reading(y=float(y), setpoint=float(setpoint[k]), u=u_plant)
            )
            decision = supervisor.decide(reading)
            written = decision.u is not None
            if written:
                u_plant = float(decision.u)
            supervisor.applied(written)
            elapsed = tick * period
            log.write(k, START + timedelta(seconds=elapsed), elapsed, reading, decision, written)
            truth.hold(u_plant - u_op + _load(d, k))
            tick += 1
    finally:
        log.close()
    return folder / SAMPLES_FILE


def _load(d: Disturbances, k: int) -> float:
    return d.load_step[1] if d.load_step is not None and k >= d.load_step[0] else 0.0


def operator_setpoints(
    samples: int,
    low: float,
    high: float,
    rng: np.random.Generator,
    *,
    hold: tuple[int, int] = (100, 250),
    rest: int = 50,
    integer: bool = True,
) -> np.ndarray:
    """An operator's set-points: ``low`` for ``rest`` samples, then a new level in
    ``[low, high]`` (whole numbers where ``integer``) every ``hold`` samples (drawn)."""
    sp, t, level = np.full(samples, float(low)), rest, float(low)
    while t < samples:
        if integer:
            levels = [v for v in range(int(np.ceil(low)), int(np.floor(high)) + 1) if v != level]
            level = float(rng.choice(levels))
        else:
            level = float(rng.uniform(low, high))
        length = int(rng.integers(hold[0], hold[1] + 1))
        sp[t : t + length] = level
        t += length
    return sp
