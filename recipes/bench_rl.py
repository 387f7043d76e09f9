"""Measure the DDPG stage's update rate beside a plain PyTorch update of the same shapes.

    python recipes/bench_rl.py
    python recipes/bench_rl.py updates=30 rounds=4                   # quicker
    python recipes/bench_rl.py "train_rl=['rl.replay_buffer.batch_size=512']"
"""

from __future__ import annotations

import json
import platform
import statistics
from pathlib import Path

import hydra
import torch
import torchrl.trainers.algorithms.configs  # noqa: F401  registers torchrl's config nodes
from hydra.errors import HydraException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from cirl_trl.config import check_config, recipe
from cirl_trl.envs.throughput import pin_to_one_core
from cirl_trl.errors import ConfigError
from cirl_trl.reinforcement.learner import DDPGLearner
from cirl_trl.reinforcement.networks import town_networks
from cirl_trl.reinforcement.replay import DEMO_KEY
from cirl_trl.reinforcement.throughput import PlainDDPG, random_transitions, updates_per_s


@hydra.main(config_path="../conf", config_name="bench_rl", version_base="1.3")
@recipe("bench_rl")
def main(cfg: DictConfig) -> None:
    core = pin_to_one_core()
    try:
        stage = hydra.compose("train_rl", overrides=["init=scratch", *cfg.train_rl])
    except HydraException as err:  # a key the RL stage lacks
        raise ConfigError(f"train_rl={list(cfg.train_rl)}: {' '.join(str(err).split())}"
                          ) from None
    check_config(stage, "train_rl")
    torch.manual_seed(cfg.seed)
    torch.set_flush_denormal(True)  # as the stage runs (reinforcement/stage.py)
    # fresh weights: the rate does not depend on their values; the anchor on, as in CIRL's run
    nets = town_networks(OmegaConf.to_container(stage.model, resolve=True), "scratch",
                         stage.rl.encoder, list(stage.rl.critic_cells))
    if nets.encoder is None:
        raise ConfigError(f"rl.encoder={stage.rl.encoder!r}: the bench measures the frozen "
                         f"encoder's update (rl.encoder=frozen), the stage's default")
    learner = DDPGLearner(stage.rl, nets, stage.rl.total_frames, torch.device("cpu"),
                          imitation_start=True)
    transitions = random_transitions(nets.net.feature_dim, cfg.buffer_frames, cfg.seed)
    buffer = instantiate(stage.rl.replay_buffer)
    buffer.extend(transitions.set(DEMO_KEY, torch.zeros(cfg.buffer_frames, dtype=torch.bool)))
    # the reference's Adam is foreach, as a plain PyTorch update would write it; where the
    # stage's Adam differs, a second reference with the stage's shows what the rest costs
    stage_adam = {k: bool(stage.rl.actor_optimizer.get(k)) for k in ("foreach", "fused")
                  if stage.rl.actor_optimizer.get(k)}
    adams = {"plain": None}
    if stage_adam != {"foreach": True}:
        adams["plain_stage_adam"] = stage_adam
    updates = {"stage": lambda: learner.update(buffer, 1, train_actor=True, done=0)}
    for name, adam in adams.items():
        updates[name] = PlainDDPG(nets, learner, transitions, stage.rl.replay_buffer.batch_size,
                                  stage.rl.loss.gamma, stage.rl.target_net_updater.tau,
                                  adam).update
    rates: dict[str, list[float]] = {name: [] for name in updates}
    for k in range(cfg.rounds):
        for name, update in updates.items():
            rates[name].append(updates_per_s(update, cfg.updates))
        print(f"round {k + 1}/{cfg.rounds}: "
              + ", ".join(f"{name} {r[-1]:.1f}" for name, r in rates.items()) + " updates/s",
              flush=True)
    best = {name: max(values) for name, values in rates.items()}
    # a round's figures were measured moments apart: their ratio is robust to the machine's
    # drift, which moves a rate by up to a third between rounds here
    ratios = {name: sorted(a / b for a, b in zip(rates["stage"], rates[name], strict=True))
              for name in adams}
    ratio = {name: statistics.median(r) for name, r in ratios.items()}
    print(f"\nDDPG updates/s on one core (core {core}), batch "
          f"{stage.rl.replay_buffer.batch_size}, {platform.processor() or platform.machine()}, "
          f"best of {cfg.rounds} rounds of {cfg.updates}")
    print("| update | updates/s |\n|---|---:|")
    print(f"| the stage's (DDPGLearner: torchrl DDPGLoss, SoftUpdate, replay buffer) | "
          f"{best['stage']:,.1f} |")
    print(f"| plain PyTorch, the same shapes and work (Adam foreach) | {best['plain']:,.1f} |")
    if "plain_stage_adam" in adams:
        print(f"| plain PyTorch with the stage's Adam ({', '.join(stage_adam)}) | "
              f"{best['plain_stage_adam']:,.1f} |")
    print(f"\nstage / plain = {ratio['plain']:.2f}, the median of the rounds' ratios "
          f"({ratios['plain'][0]:.2f} - {ratios['plain'][-1]:.2f}; target >= 0.90)")
    if "plain_stage_adam" in adams:
        r = ratios["plain_stage_adam"]
        print(f"stage / plain with the stage's Adam = {ratio['plain_stage_adam']:.2f} "
              f"({r[0]:.2f} - {r[-1]:.2f}): what torchrl's loss, buffer and the guard cost")
    out = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir) / cfg.output
    out.write_text(json.dumps({"updates_per_s": rates, "best": best, "ratio": ratio["plain"],
                               "ratio_stage_adam": ratio.get("plain_stage_adam"),
                               "stage_adam": stage_adam,
                               "batch_size": stage.rl.replay_buffer.batch_size,
                               "train_rl": list(cfg.train_rl), "core": core}, indent=2))
    print(f"written {out}")


if __name__ == "__main__":
    main()
