"""The settings of ``procrl-serve``, checked before anything connects: the endpoint,
nodes, period, timeouts, ranges, start, fallback and security (``ServeSettings``), and
the exported controller they run."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from procrl_runtime.client import PROG, ServeError
from procrl_runtime.controller import OnnxController
from procrl_runtime.opcua import (
    ANY_SERVER,
    OpcUaSettingsError,
    Security,
    check_endpoint,
    node_ids,
)
from procrl_runtime.supervisor import (
    FALLBACKS,
    PLAUSIBLE_MARGIN,
    TRAINED_MARGIN,
    Supervisor,
    widened,
)

log = logging.getLogger(PROG)
REPORT_EVERY = 60.0  # [s] between console lines of a loop that runs for minutes or longer
REPORTS_PER_RUN = 10  # console lines of a loop of ``steps`` samples shorter than that


@dataclass(frozen=True)
class ServeSettings:
    """The ``serve`` config, checked (see ``conf/serve.yaml`` for each field)."""

    endpoint: str
    y_nodes: list[str]
    setpoint_nodes: list[str]
    u_nodes: list[str]
    period: float
    steps: int | None
    start: str
    fallback: str
    safe_u: Any  # a number, a list for several inputs, or None
    y_range: tuple[float, float]
    setpoint_range: tuple[float, float]
    trained_range: tuple[float, float]
    read_timeout: float
    reconnect_max_delay: float
    report_every: float
    security: Security
    y_aux_nodes: tuple[str, ...] = ()  # measured outputs without a set-point
    signals: dict[str, list[str]] | None = None  # several loops: the controller's names

    @classmethod
    def from_config(cls, cfg: DictConfig, controller: OnnxController) -> ServeSettings:
        """The ``serve`` config checked against the exported ``controller``: a
        ``ServeError`` on the first setting that does not fit."""
        y, sp, u, aux, security = _nodes_and_security(cfg, controller)
        period = _positive("period", cfg.period)
        steps = _steps(cfg.steps)
        _check_start_and_fallback(cfg, controller)
        safe_u = cfg.safe_u
        safe_u = _safe_u(
            OmegaConf.to_container(safe_u) if OmegaConf.is_list(safe_u) else safe_u, controller
        )
        trained = controller.setpoint_range
        setpoint_range = _setpoint_range(cfg.setpoint_range, trained)
        trusted = trained or setpoint_range  # the set-points the controller is trusted on
        y_range = _range("y_range", cfg.y_range) or widened(trusted, PLAUSIBLE_MARGIN)
        read_timeout = cfg.read_timeout
        read_timeout = (
            0.5 * period if read_timeout is None else _positive("read_timeout", read_timeout)
        )
        return cls(
            endpoint=str(cfg.endpoint),
            y_nodes=y,
            setpoint_nodes=sp,
            u_nodes=u,
            period=period,
            steps=steps,
            start=cfg.start,
            fallback=cfg.fallback,
            safe_u=safe_u,
            y_range=y_range,
            setpoint_range=setpoint_range,
            trained_range=widened(trusted, TRAINED_MARGIN),
            read_timeout=read_timeout,
            reconnect_max_delay=_positive("reconnect_max_delay", cfg.reconnect_max_delay),
            report_every=_report_every(cfg.report_every, period, steps),
            security=security,
            y_aux_nodes=tuple(aux),
            signals=controller.signals if controller.vector else None,
        )


def _report_every(value: object, period: float, steps: int | None) -> float:
    """Seconds between the console's progress lines: ``report_every``, or, when null,
    :data:`REPORT_EVERY`, or a tenth of a run of ``steps`` samples that is shorter."""
    if value is not None:
        return _positive("report_every", value)
    if steps is None:
        return REPORT_EVERY
    return min(REPORT_EVERY, steps * period / REPORTS_PER_RUN)


def _nodes_and_security(
    cfg: DictConfig, controller: OnnxController
) -> tuple[list[str], list[str], list[str], list[str], Security]:
    """The endpoint checked, the node ids of y, the set-point, u and y_aux (one per
    output, input and extra measurement of the controller), and the security settings."""
    try:
        check_endpoint(str(cfg.endpoint))
    except OpcUaSettingsError as error:
        raise ServeError(str(error)) from None
    nodes = cfg.get("nodes")
    nodes = OmegaConf.to_container(nodes, resolve=True) if OmegaConf.is_dict(nodes) else nodes
    if not isinstance(nodes, dict) or not {"y", "setpoint", "u"} <= set(nodes):
        raise ServeError(f"nodes={nodes!r}: give nodes.y, nodes.setpoint and nodes.u (node ids)")
    try:
        y, sp, u = (node_ids(k, nodes[k]) for k in ("y", "setpoint", "u"))
        aux = nodes.get("y_aux") or []
        aux = node_ids("y_aux", aux) if aux else []
        security = Security.from_config(OmegaConf.to_container(cfg.security, resolve=True))
    except OpcUaSettingsError as error:
        raise ServeError(str(error)) from None
    if security.secure and security.server_certificate is None:
        raise ServeError(
            "security.server_certificate=<file> is required: the server's certificate "
            "(procrl-plant-server's is the .der given to it), or "
            f"security.server_certificate={ANY_SERVER} to accept whichever the server "
            "presents (its fingerprint is printed)"
        )
    signals = controller.signals
    what = {"y": "output", "setpoint": "output", "u": "input", "y_aux": "extra measurement"}
    names = {"y": signals["y"], "setpoint": signals["y"], "u": signals["u"]}
    names["y_aux"] = signals["y_aux"]
    for name, ids in (("y", y), ("setpoint", sp), ("u", u), ("y_aux", aux)):
        size = len(names[name])
        if len(ids) != size:
            labels = ", ".join(names[name]) if controller.vector else ""
            served = " ".join(
                f"'ns=2;s={name + '.' if name == 'setpoint' else ''}{n}'" for n in names[name]
            )
            hint = (
                f" ({labels}; procrl-plant-server serves them as {served})"
                if controller.vector and size
                else ""
            )
            raise ServeError(
                f"nodes.{name} lists {len(ids)} node ids; the controller has {size} "
                f"{what[name]}{'s' if size != 1 else ''}{hint}: give {size}"
                + (f", as a list: nodes.{name}=[…]" if size > 1 else "")
            )
    return y, sp, u, aux, security


def _steps(steps: Any) -> int | None:
    """The number of samples to run, None to run until stopped."""
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        raise ServeError(
            f"steps={steps!r} must be a whole number >= 1, or null (run until stopped)"
        )
    return steps


def _check_start_and_fallback(cfg: DictConfig, controller: OnnxController) -> None:
    """``start`` and ``fallback`` are known, and the file holds the PI ``fallback=pi`` needs."""
    if cfg.start not in ("bumpless", "rest"):
        raise ServeError(f"start={cfg.start!r} must be bumpless or rest")
    if cfg.fallback not in FALLBACKS:
        raise ServeError(f"fallback={cfg.fallback!r} must be one of {', '.join(FALLBACKS)}")
    if cfg.fallback == "pi" and controller.pi_gains is None:
        raise ServeError(
            "fallback=pi: the exported file holds no tuned PI (the run has no "
            "comparison in metrics.json, or the file was exported by an older procrl): "
            "export the run again, or use fallback=hold"
        )


def _safe_u(safe_u: Any, controller: OnnxController) -> Any:
    """The input written when the loop ends, inside the controller's input range (a
    list of one per input for several)."""
    if safe_u is None:
        return None
    if controller.vector:
        values = list(safe_u) if isinstance(safe_u, list | tuple) else None
        if values is None or len(values) != controller.n_u:
            raise ServeError(
                f"safe_u={safe_u!r}: give one input per actuator ({controller.n_u}, "
                f"{', '.join(controller.signals['u'])}), e.g. safe_u=[…]"
            )
        values = np.array([_number("safe_u", v) for v in values])
        if not np.all((controller.u_min <= values) & (values <= controller.u_max)):
            raise ServeError(
                f"safe_u={values.tolist()} is outside the controller's input ranges "
                f"{controller.u_min.tolist()} … {controller.u_max.tolist()}"
            )
        return values
    safe_u = _number("safe_u", safe_u)
    if not controller.u_min <= safe_u <= controller.u_max:
        raise ServeError(
            f"safe_u={safe_u} is outside the controller's input range "
            f"[{controller.u_min}, {controller.u_max}]"
        )
    return safe_u


def _setpoint_range(value: Any, trained: tuple[float, float] | None) -> tuple[float, float]:
    """The set-points the loop accepts: ``value``, or the ones the controller was trained
    for; a warning when ``value`` goes beyond those."""
    setpoint_range = _range("setpoint_range", value) or trained
    if setpoint_range is None:
        raise ServeError(
            "the exported file does not say which set-points the controller was trained "
            "for (exported without the run's config.yaml): give setpoint_range=[low,high]"
        )
    if (
        trained is not None
        and not trained[0] <= setpoint_range[0] <= setpoint_range[1] <= trained[1]
    ):
        log.warning(
            "setpoint_range=%s goes beyond the set-points the controller was trained for, %s",
            list(setpoint_range),
            list(trained),
        )
    return setpoint_range


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ServeError(f"{name}={value!r} must be a finite number")
    return float(value)


def _positive(name: str, value: Any) -> float:
    value = _number(name, value)
    if value <= 0:
        raise ServeError(f"{name}={value} must be > 0 [seconds]")
    return value


def _range(name: str, value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        low, high = (_number(name, v) for v in value)
    except (TypeError, ValueError):
        raise ServeError(f"{name}={value!r} must be [low, high]") from None
    if not low < high:
        raise ServeError(f"{name}=[{low}, {high}]: low must be below high")
    return low, high


def load_controller(run: str) -> OnnxController:
    """The exported controller of a run directory, or an ``.onnx`` file."""
    try:
        return OnnxController.load(run)
    except (FileNotFoundError, ValueError, ImportError) as error:
        raise ServeError(f"run={run}: {error}") from None


def make_supervisor(settings: ServeSettings, controller: OnnxController, u_start) -> Supervisor:
    """The supervisor of the loop these settings describe, around ``controller``, from
    the input the plant holds at the start (``u_start``; None: unknown)."""
    return Supervisor(
        controller,
        y_range=settings.y_range,
        setpoint_range=settings.setpoint_range,
        trained_range=settings.trained_range,
        fallback=settings.fallback,
        pi=controller.tuned_pi(),
        u_start=u_start,
        start=settings.start,
    )
