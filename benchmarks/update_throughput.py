"""Gradient updates per second of procrl's full update step against plain torch.

procrl's step (``procrl.rl.train.update``, as the training loop runs it): a replay sample
(``buffer.sample()``), TorchRL's ``DDPGLoss`` (critic TD(0) loss through the target
actor and critic, actor loss through the critic with its weights detached, each network
called through TorchRL's functional parameter swap), one backward pass of the summed
losses, gradient clipping, two Adam steps, TorchRL's soft target update and the actor's
moving average (torch's ``AveragedModel``; ``algo.policy_average`` is on by default).
The plain torch step does the same arithmetic by hand on the same networks and the same
batch: the floor any framework overhead is measured against.

Both sides use torch's fused Adam; ``--stock-adam`` also times the plain step with
torch's CPU default Adam, what a plain torch script gets without asking.

Run: ``python benchmarks/update_throughput.py [--hidden 150] [--batch 128] [--threads 1]
[--stock-adam]``
"""

from __future__ import annotations

import argparse
import copy
import resource
import statistics
import time

import torch
from hydra import compose, initialize_config_dir

from procrl.config import Settings
from procrl.files import CONF_DIR
from procrl.rl.data import transitions
from procrl.rl.pipeline import setup
from procrl.rl.train import update


def procrl_setup(hidden: int, batch: int, cell: str):
    """procrl's training setup with 2000 random frames in its buffer."""
    overrides = [
        "run_dir=/tmp/procrl-update-benchmark",
        f"network.hidden_size={hidden}",
        f"network={cell}",  # lstm or gru
        f"algo.batch_size={batch}",
    ]
    fill = ["algo.init_random_frames=2000", "algo.frames_per_batch=2000"]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, *fill])
    s = setup(cfg, Settings.from_config(cfg))
    collected = next(iter(s.collector))  # 2000 frames of random inputs
    s.buffer.extend(transitions(collected, s.d_a, 0.1))
    s.collector.shutdown()
    return s


def training_step(s):
    """procrl's update as its training loop runs it: a replay sample, then one step."""

    def step() -> None:
        update(s, s.buffer.sample(), True)

    return step


def plain_step_factory(
    s, gamma: float = 0.95, tau: float = 0.005, decay: float = 0.999, fused: bool = True
):
    """The DDPG update written directly in torch on copies of procrl's networks, with the
    fused Adam procrl uses or (``fused=False``) torch's CPU default, a per-tensor loop."""
    loss = s.objective.loss
    actor = copy.deepcopy(s.actor)
    # the critic's two stages (procrl.rl.agents.make_critic): state encoder, value head
    critic = torch.nn.ModuleList([copy.deepcopy(m.module) for m in loss.value_network.module])
    actor_target, critic_target = copy.deepcopy(actor), copy.deepcopy(critic)
    # the shipped actor's moving average, when procrl keeps one (algo.policy_average)
    average = copy.deepcopy(actor) if s.average is not None else None
    adam = {"fused": True} if fused else {}
    optim_actor = torch.optim.Adam(actor.parameters(), lr=1e-4, **adam)
    optim_critic = torch.optim.Adam(critic.parameters(), lr=1e-3, **adam)
    sample = s.buffer.sample()
    state = (sample["window"], sample["u_history"])
    next_state = (sample["next", "window"], sample["next", "u_history"])
    action, reward = sample["action"], sample["next", "reward"]
    not_terminated = (~sample["next", "terminated"]).float()

    def step() -> None:
        with torch.no_grad():
            encoder_target, head_target = critic_target
            next_encoding = encoder_target(next_state[0])
            next_q = head_target(actor_target(*next_state), next_encoding, *next_state[1:])
            target_q = reward + gamma * not_terminated * next_q
        encoder, head = critic
        encoding = encoder(state[0])  # once for both losses, as procrl's loss does
        critic_loss = (head(action, encoding, *state[1:]) - target_q).square().mean()
        actor_loss = -head(actor(*state), encoding.detach(), *state[1:]).mean()
        optim_critic.zero_grad()
        optim_actor.zero_grad()
        critic_loss.backward(inputs=list(critic.parameters()))
        actor_loss.backward(inputs=list(actor.parameters()))
        torch.nn.utils.clip_grad_norm_(critic.parameters(), 10.0)
        torch.nn.utils.clip_grad_norm_(actor.parameters(), 10.0)
        optim_critic.step()
        optim_actor.step()
        with torch.no_grad():
            for net, target in ((actor, actor_target), (critic, critic_target)):
                for p, p_target in zip(net.parameters(), target.parameters(), strict=True):
                    p_target.lerp_(p, tau)
            if average is not None:
                for p, p_average in zip(actor.parameters(), average.parameters(), strict=True):
                    p_average.lerp_(p, 1 - decay)

    return step


def rates(ours, plain, updates: int, repeats: int = 5) -> tuple[float, float, float]:
    """Median updates/s of each, and the median of the per-round ratios: the two run in
    alternating blocks, so a change of machine speed (another process, clock) hits both."""
    for _ in range(10):
        ours()
        plain()
    ours_rates, plain_rates = [], []
    for _ in range(repeats):
        for step, out in ((ours, ours_rates), (plain, plain_rates)):
            start = time.perf_counter()
            for _ in range(updates):
                step()
            out.append(updates / (time.perf_counter() - start))
    ratios = [o / p for o, p in zip(ours_rates, plain_rates, strict=True)]
    return statistics.median(ours_rates), statistics.median(plain_rates), statistics.median(ratios)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hidden", type=int, nargs="+", default=[150, 64])
    parser.add_argument("--batch", type=int, nargs="+", default=[128, 64])
    parser.add_argument("--cell", default="lstm")
    parser.add_argument("--updates", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--stock-adam",
        action="store_true",
        help="also time the plain step with torch's default CPU Adam (a per-tensor loop) "
        "instead of the fused Adam procrl uses",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(
        f"updates per second, torch threads {args.threads}, median of 5 alternating blocks "
        f"of {args.updates}"
    )
    print(f"{'hidden':>6} {'batch':>5} {'procrl/s':>9} {'plain/s':>8} {'ratio':>6}")
    for hidden in args.hidden:
        for batch in args.batch:
            s = procrl_setup(hidden, batch, args.cell)
            ours, plain, ratio = rates(training_step(s), plain_step_factory(s), args.updates)
            print(f"{hidden:>6} {batch:>5} {ours:>9.1f} {plain:>8.1f} {ratio:>6.2f}")
            if args.stock_adam:
                ours, plain, ratio = rates(
                    training_step(s),
                    plain_step_factory(s, fused=False),
                    args.updates,
                )
                print(
                    f"{'':>12} against the plain step with torch's default (per-tensor) "
                    f"Adam: {ours:.1f} against {plain:.1f} updates/s, ratio {ratio:.2f}"
                )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory of this process: {peak:.0f} MiB")


if __name__ == "__main__":
    main()
