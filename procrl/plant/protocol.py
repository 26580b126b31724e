"""The evaluation protocols, defined once: the public test, validation, PI tuning.

Every place that scores a controller (training's evaluations, ``procrl.evaluate``, the
comparison with the baselines, ``procrl.report``, the benchmarks and the tests) reads
these definitions.

- **Public test** (:data:`TEST`): set-points 1, 2, 3, 4, 5, 0.5, 2.5, 4.5; one 200-step
  episode each from rest; the deterministic policy; scored with the fixed input-increment
  weights ``alpha = (0.01, 0.005)`` whatever reward a controller was trained with, so
  runs trained on other rewards stay comparable. Figures per episode: ``IAE = Σ_{t=1..T}
  |sp − y_t|``, ``TV = Σ_{t=0..T−1} |u_t − u_{t−1}|``, the steady-state error (mean
  ``|sp − y|`` over the last 30 samples), overshoot, settling time and the return
  ``Σ r_t``.
- **Validation** (:data:`VALIDATION`): the training distribution's integer set-points
  1…5, otherwise as the test. Training keeps the controller with the best validation
  return, so picking it never looks at the test's non-integer set-points.
- **PI tuning** (:data:`TUNING_SETPOINTS`): the tuned PI baseline minimises the summed
  episode cost over the training range's integers (0…5 for the paper's set-points).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from hydra.core.config_store import ConfigStore

from procrl.plant.disturbances import Disturbances

TEST_SETPOINTS: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0, 5.0, 0.5, 2.5, 4.5)
VALIDATION_SETPOINTS: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0, 5.0)
TUNING_SETPOINTS: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
EVAL_ALPHA: tuple[float, ...] = (0.01, 0.005)
EVAL_STEPS = 200
FIGURE_EPISODES: tuple[int, ...] = (0, 2, 4, 6)  # set-points 1, 3, 5 and 2.5 of the test
SS_SAMPLES = 30  # the steady-state error is the mean |sp - y| over an episode's last 30


@dataclass
class Protocol:
    """What controllers are scored on: set-points (or schedules), length, cost, noise.

    Also the ``protocol`` config group of ``procrl.evaluate`` (``protocol=test``), so
    every field is an override there, e.g. ``protocol.noise_std=0.05``.

    Parameters
    ----------
    name : str
        Label of the protocol in reports and folder names.
    setpoints : list of float, or list of lists of float
        One constant set-point per episode, or one schedule per episode (each value
        held ``hold`` samples) [y unit].
    hold : int >= 1
        Samples per value of a schedule.
    steps : int >= 1
        Episode length ``T`` [samples].
    alpha : list of float
        Diagonal of ``Q`` of the scoring reward.
    noise_std : float >= 0
        Std of Gaussian noise on the measured ``y`` [y unit] (the score uses the true y).
    disturbance_size : float
        Step output disturbance [y unit] from sample ``disturbance_time`` on.
    disturbance_time : int >= 0
        Sample at which the disturbance steps in.
    input_disturbance_size : float
        Unmeasured step on the applied input [u unit] from the move of sample
        ``input_disturbance_time`` on.
    input_disturbance_time : int >= 0
        Sample at which it steps in.
    figure_episodes : list of int
        The episodes drawn in the tracking figure (those the protocol has; the first
        four when it has none of them).
    load : str or None
        The parameter of an ODE plant's right-hand side that an unmeasured load steps
        (e.g. ``feed_temperature`` of ``plant=cstr``).
    load_size : float
        The load's step [parameter unit] from the move of sample ``load_time`` on; 0: off.
    load_time : int >= 0
    """

    name: str = "test"
    setpoints: list[Any] = field(default_factory=lambda: list(TEST_SETPOINTS))
    hold: int = 50
    steps: int = EVAL_STEPS
    alpha: list[float] = field(default_factory=lambda: list(EVAL_ALPHA))
    noise_std: float = 0.0
    disturbance_size: float = 0.0
    disturbance_time: int = 100
    input_disturbance_size: float = 0.0
    input_disturbance_time: int = 100
    figure_episodes: list[int] = field(default_factory=lambda: list(FIGURE_EPISODES))
    load: str | None = None
    load_size: float = 0.0
    load_time: int = 100

    def __post_init__(self) -> None:
        if not self.setpoints:
            raise ValueError("protocol.setpoints must hold at least one set-point or schedule")
        for name in ("hold", "steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"protocol.{name} must be an integer >= 1, got {value!r}")
        if not self.noise_std >= 0:
            raise ValueError(f"protocol.noise_std must be >= 0, got {self.noise_std!r}")
        # with other set-points the default episodes may not exist: draw those that do
        count = len(self.setpoints)
        shown = [e for e in self.figure_episodes if 0 <= e < count]
        self.figure_episodes = shown or list(range(min(4, count)))

    @property
    def disturbances(self) -> Disturbances:
        """The protocol's noise and fixed steps (checked by :class:`Disturbances`)."""
        return Disturbances(
            noise_std=self.noise_std,
            output_step=self.disturbance_size,
            output_step_time=self.disturbance_time,
            input_step=self.input_disturbance_size,
            input_step_time=self.input_disturbance_time,
            load=self.load,
            load_step=self.load_size,
            load_step_time=self.load_time,
        )


TEST = Protocol()
VALIDATION = Protocol(
    name="validation",
    setpoints=list(VALIDATION_SETPOINTS),
    figure_episodes=[0, 2, 4],
)


def range_protocols(low: float, high: float, n_y: int) -> tuple[Protocol, Protocol]:
    """Validation and test of a plant that is not the paper's SISO one: set-points placed
    in the training range ``[low, high]`` of each tracked output, the test's held out.

    - validation: constant set-points, every output at 25 % or 75 % of the range
      (``2**n_y`` episodes, at most 8; one output: 10, 30, 50, 70 and 90 %);
    - test: 6 constant set-point vectors drawn once (seed 0) in the middle 90 % of the
      range, then 2 schedules of 4 values held 50 samples, each change moving one output
      while the others are held.
    """
    span = high - low

    def at(fractions: Sequence[float]) -> list[float] | float:
        values = [round(low + f * span, 6) for f in fractions]
        return values[0] if n_y == 1 else values

    if n_y == 1:
        corners = [[f] for f in (0.1, 0.3, 0.5, 0.7, 0.9)]
    else:
        corners = [[0.25 if (k >> i) & 1 == 0 else 0.75 for i in range(n_y)] for k in range(2**n_y)]
    generator = torch.Generator().manual_seed(0)
    drawn = (
        (0.05 + 0.9 * torch.rand(6, n_y, generator=generator)).mul(100).round().div(100).tolist()
    )
    schedules = []
    for start in ((0.5,) * n_y, (0.3,) * n_y):
        point, schedule = list(start), [at(start)]
        for change in range(3):
            output = change % n_y
            point[output] = 0.8 if point[output] < 0.5 else 0.2
            schedule.append(at(point))
        schedules.append(schedule)
    validation = Protocol(
        name="validation",
        setpoints=[at(c) for c in corners[:8]],
        figure_episodes=list(range(min(4, len(corners)))),
    )
    test = Protocol(
        name="test",
        setpoints=[*(at(f) for f in drawn), *schedules],
        figure_episodes=[0, 2, 6, 7],
    )
    return validation, test


def tuning_setpoints(low: float | None, high: float | None) -> tuple[float, ...]:
    """The set-points the PI is tuned on: the integers of the training range ``[low,
    high]`` (0…5 for the paper's set-points; :data:`TUNING_SETPOINTS` when unknown)."""
    if low is None or high is None:
        return TUNING_SETPOINTS
    values = tuple(float(v) for v in range(int(-(-low // 1)), int(high // 1) + 1))
    return values or (float(low), float(high))


def register_configs() -> None:
    """Make the protocols hydra config options (``protocol=test``) for procrl.reports.evaluate."""
    ConfigStore.instance().store(group="protocol", name="test", node=Protocol)
