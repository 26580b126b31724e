"""Run an exported controller against a plant over OPC UA: ``procrl-serve``.

``procrl-serve run=<run dir or .onnx> endpoint=opc.tcp://HOST:PORT/PATH
nodes.y=<id> nodes.setpoint=<id> nodes.u=<id> period=<s> [steps=N]`` (hydra config
``serve``). Every ``period`` it reads ``y`` and the set-point, asks
:class:`procrl_runtime.supervisor.Supervisor` for the input (the ONNX controller, the held input
or the tuned PI) and writes ``u``. A controller of several outputs or inputs takes a
list of node ids per key, in the order of its ``signals`` (and ``nodes.y_aux`` for its
measured outputs without a set-point). Every sample goes to ``samples.csv`` in its run folder
(hydra's, ``outputs/serve/<date>/<time>/``), events to ``serve.log`` there, and a line a
minute to the console.

The connection is asyncua's client with its supervisor's reconnection (exponential
back-off up to ``reconnect_max_delay``); procrl adds the sample clock, the read
timeouts and the checks at start: every node exists and holds a number, the input
nodes are writable. SIGINT and SIGTERM end the loop after the current sample, writing
``safe_u`` if it is set; SIGHUP (or ``watch=true`` and a changed file) reads the
controller file again and hands the loop to it (:mod:`procrl_runtime.handover`). Imports
no torch: on a target, procrl with numpy,
onnxruntime, asyncua and hydra-core is enough.

Exit codes: 0 when the loop ends (steps done or a signal), 1 when the server cannot be
reached at start, 2 for bad input (a setting, a node id, a certificate, credentials).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import signal
import sys
from collections import Counter
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from procrl_runtime.client import PROG, UNREACHABLE, PlantClient, ServeError
from procrl_runtime.controller import OnnxController
from procrl_runtime.files import CONF_DIR, HYDRA_DIR, remove_unused_run_dir
from procrl_runtime.handover import Handover
from procrl_runtime.loop_settings import ServeSettings, load_controller, make_supervisor
from procrl_runtime.opcua import (
    OpcUaSettingsError,
    check_command_line,
    stop_on_signals,
)
from procrl_runtime.samples import SAMPLES_FILE, SampleLog, identify_command
from procrl_runtime.supervisor import (
    REFUSED,
    REPLACED,
    Supervisor,
)

LOG_FILE = "serve.log"
SAFE_U_TRIES_S = 5.0  # how long the end of the loop tries to write safe_u
log = logging.getLogger(PROG)


async def serve(
    settings: ServeSettings,
    controller: OnnxController,
    run_dir: Path,
    stop: asyncio.Event | None = None,
    handover: Handover | None = None,
) -> Counter[str]:
    """Run the loop until ``settings.steps`` samples or ``stop``; returns the counts of
    sources and faulty samples. ``handover``: where a new controller comes from while
    the loop runs (on SIGHUP, or its file watched)."""
    stop = stop or asyncio.Event()
    stop_on_signals(stop)
    if handover is not None:
        with contextlib.suppress(AttributeError, NotImplementedError, RuntimeError, ValueError):
            # no SIGHUP on Windows, none outside the main thread: watch=true there
            asyncio.get_running_loop().add_signal_handler(signal.SIGHUP, handover.request)
    plant = PlantClient(settings)
    await plant.connect()
    try:
        u_start = await plant.check_nodes()
        supervisor = make_supervisor(settings, controller, u_start)
        samples = SampleLog(
            run_dir / SAMPLES_FILE,
            settings.report_every,
            settings.signals,
            drift=controller.drift is not None,
            identify=identify_command(run_dir / SAMPLES_FILE, controller.metadata),
        )
        started = (
            f"serving {settings.endpoint}: y {settings.y_nodes}, setpoint "
            f"{settings.setpoint_nodes}, u {settings.u_nodes}"
            f"{f', y_aux {list(settings.y_aux_nodes)}' if settings.y_aux_nodes else ''} every "
            f"{settings.period:g} s; samples: {samples.path}; events: {run_dir / LOG_FILE}"
        )
        log.info("%s", started)
        print(f"{PROG}: {started}", flush=True)  # the console's log handler shows warnings only
        try:
            await _run(settings, plant, supervisor, samples, stop, handover)
        finally:
            samples.close()
        if settings.safe_u is not None:
            written = await _write_for(plant, settings.safe_u, SAFE_U_TRIES_S)
            safe_u = _shown(settings.safe_u)
            log.warning(
                "loop ended: u = safe_u = %s %s",
                safe_u,
                "written" if written else f"NOT written (tried for {SAFE_U_TRIES_S:g} s)",
            )
            if not written:
                raise ServeError(
                    f"the loop ended but safe_u={safe_u} could not be written "
                    f"in {SAFE_U_TRIES_S:g} s: the plant holds its last input",
                    code=3,
                )
        else:
            log.info("loop ended: u left at %s", supervisor.u_applied)
        return samples.totals
    finally:
        await plant.close()


def _shown(u) -> str:
    """An input as the log shows it: ``%g``, a list of them for several inputs."""
    if isinstance(u, float | int):
        return f"{u:g}"
    return "[" + ", ".join(f"{float(v):g}" for v in u) + "]"


async def _write_for(plant: PlantClient, u, seconds: float) -> bool:
    """Write ``u`` until it lands or ``seconds`` pass (the connection may be coming back)."""
    deadline = asyncio.get_running_loop().time() + seconds
    while not await plant.write(u):
        if asyncio.get_running_loop().time() > deadline:
            return False
        await asyncio.sleep(0.2)
    return True


async def _run(
    settings: ServeSettings,
    plant: PlantClient,
    supervisor: Supervisor,
    samples: SampleLog,
    stop: asyncio.Event,
    handover: Handover | None = None,
) -> None:
    loop = asyncio.get_running_loop()
    start = tick = loop.time()
    sample = 0
    while settings.steps is None or sample < settings.steps:
        if stop.is_set():  # a signal during the start: not one more write
            log.warning("stopped by a signal before sample %d", sample)
            return
        # a new controller file is loaded before the sample is read: the reading is fresh
        event = _take_over(supervisor, handover, sample) if handover is not None else None
        read_at, elapsed = datetime.now(UTC), loop.time() - start
        reading = await plant.read()
        decision = supervisor.decide(reading)
        if event is not None:
            decision.events.append(event)
        # the held input is written again after a bad value (the plant may have lost
        # it, e.g. a restarted server), not while the connection itself is in trouble
        written = False
        if decision.u is not None and reading.problem not in UNREACHABLE:
            written = await plant.write(decision.u)
            supervisor.applied(written)
        samples.write(sample, read_at, elapsed, reading, decision, written)
        sample += 1
        tick += settings.period
        if loop.time() > tick:  # overran: the next sample at the next tick, on the clock
            skipped = math.ceil((loop.time() - tick) / settings.period)
            log.warning("sample %d overran the period: %d tick(s) skipped", sample - 1, skipped)
            tick += skipped * settings.period
        try:
            await asyncio.wait_for(stop.wait(), max(0.0, tick - loop.time()))
            log.warning("stopped by a signal after sample %d", sample - 1)
            return
        except TimeoutError:
            pass


def _take_over(supervisor: Supervisor, handover: Handover, sample: int) -> str | None:
    """The new controller file, where one is due, checked and taken over before this
    sample (its event), or refused with the running one kept (its event); None: none."""
    if not handover.due():
        return None
    new = handover.load(supervisor.controller)
    if isinstance(new, str):
        log.warning("sample %d: %s: %s; the running controller goes on", sample, REFUSED, new)
        return REFUSED
    supervisor.replace(new, new.tuned_pi())
    log.warning(
        "sample %d: %s: %s takes over from the input the plant holds (%s)",
        sample,
        REPLACED,
        handover.path,
        "unknown" if supervisor.u_applied is None else _shown(supervisor.u_applied),
    )
    return REPLACED


def _forget_unstarted(run_dir: Path, handler: logging.Handler) -> None:
    """A loop that never sampled leaves no run folder (its one line is on the console)."""
    for name in (PROG, "asyncua"):
        logging.getLogger(name).removeHandler(handler)
    handler.close()
    remove_unused_run_dir(run_dir, {HYDRA_DIR, LOG_FILE})


def _setup_logging(run_dir: Path) -> logging.Handler:
    handler = logging.FileHandler(run_dir / LOG_FILE)
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    handler.setLevel(logging.INFO)
    logging.getLogger(PROG).addHandler(handler)
    logging.getLogger(PROG).setLevel(logging.INFO)
    # asyncua reports every reconnect attempt and teardown error: the log file's business
    library = logging.getLogger("asyncua")
    library.addHandler(handler)
    library.setLevel(logging.WARNING)
    library.propagate = False
    # a request that timed out here and is answered later: our timeout already counted it
    logging.getLogger("asyncua.client.ua_client.UASocketProtocol").setLevel(logging.ERROR)
    return handler


def _interrupted(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt  # SIGTERM as SIGINT before the loop takes over the signals


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="serve")
def main(cfg: DictConfig) -> None:
    """Hydra entry point of the loop."""
    from hydra.core.hydra_config import HydraConfig

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    signal.signal(signal.SIGTERM, _interrupted)  # until the loop's own handlers
    try:
        if OmegaConf.is_missing(cfg, "run"):
            raise ServeError(
                "run=<run dir or .onnx file> is required: export the run first "
                "(python -m procrl.export run=<run dir>)"
            )
        controller = load_controller(str(cfg.run))
        settings = ServeSettings.from_config(cfg, controller)
        if not isinstance(cfg.watch, bool):
            raise ServeError(f"watch={cfg.watch!r} must be true or false")
        handover = Handover(cfg.run, watch=cfg.watch)
    except (ServeError, OpcUaSettingsError, OmegaConfBaseException) as error:
        remove_unused_run_dir(run_dir, {HYDRA_DIR})  # nothing happened: no folder left
        print(f"{PROG}: {error}", file=sys.stderr)
        sys.exit(getattr(error, "code", 2))
    except KeyboardInterrupt:
        remove_unused_run_dir(run_dir, {HYDRA_DIR})
        print(f"{PROG}: stopped before connecting; nothing written", file=sys.stderr)
        sys.exit(0)
    handler = _setup_logging(run_dir)
    try:
        totals = asyncio.run(serve(settings, controller, run_dir, handover=handover))
    except KeyboardInterrupt:  # a signal while connecting: nothing was written
        _forget_unstarted(run_dir, handler)
        print(f"{PROG}: stopped while connecting; nothing written", file=sys.stderr)
        sys.exit(0)
    except (ServeError, OpcUaSettingsError) as error:
        log.propagate = False  # a loop that ran keeps why it stopped in serve.log; the
        log.error("%s", error)  # console gets the one line below
        _forget_unstarted(run_dir, handler)
        print(f"{PROG}: {error}", file=sys.stderr)
        sys.exit(getattr(error, "code", 2))
    print(
        f"{PROG}: {sum(totals[s] for s in ('rl', 'pi', 'hold'))} samples (rl {totals['rl']}, "
        f"pi {totals['pi']}, hold {totals['hold']}, faulty {totals['faults']}); "
        f"log: {run_dir / SAMPLES_FILE}"
    )


def unquoted_node_id(args: Sequence[str]) -> str | None:
    """The message for ``nodes.y=ns=2;s=y`` (hydra needs the node id quoted)."""
    for arg in args:
        key, _, value = arg.partition("=")
        if key.startswith("nodes.") and "=" in value and value[:1] not in ("'", '"', "["):
            return (
                f"{arg}: quote the node id for hydra, quotes included on the shell: "
                f"\"{key}='{value}'\""
            )
    return None


def cli(args: Sequence[str] | None = None) -> None:
    """``procrl-serve``: refuses secrets, unquoted node ids and mistyped keys,
    then hydra."""
    args = list(sys.argv[1:] if args is None else args)
    check_command_line(PROG, "serve", args, unquoted_node_id)
    main()


if __name__ == "__main__":
    cli()
