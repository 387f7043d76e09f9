"""The DDPG stage for real: torchrl's loss, buffers and collectors on the town and gym envs."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torchrl.trainers.algorithms.configs  # noqa: F401  registers torchrl's config nodes
from _conf import option
from _kill import kill_when
from _routes import SHORT_STRAIGHT
from _standing_actor import standing_checkpoint
from hydra import compose, initialize
from hydra.utils import instantiate
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import GymEnv
from torchrl.envs.utils import ExplorationType, exploration_type, set_exploration_type

from cirl_trl.checkpoints import read_checkpoint, save_checkpoint
from cirl_trl.errors import CheckpointError
from cirl_trl.models import build_actor
from cirl_trl.reinforcement import (
    PAPER_OU_MU,
    PAPER_OU_SIGMA,
    DemoKeepingWriter,
    ProportionalSampler,
    ou_exploration,
    town_networks,
    train_ddpg,
)
from cirl_trl.reinforcement.envs import make_parallel_env, make_training_env, town_overrides
from cirl_trl.reinforcement.networks import check_continuous
from cirl_trl.reinforcement.stage import PolicyCopy
from cirl_trl.reinforcement.train import STATE_KIND

ROOT = Path(__file__).resolve().parents[1]
SMALL = OmegaConf.to_container(OmegaConf.load("conf/model/cil_small.yaml"))
ENV = OmegaConf.to_container(option("env/town"))


def _cfg(*overrides: str):
    with initialize(config_path="../conf", version_base="1.3"):
        return compose("train_rl", overrides=list(overrides))


def _action_spec(n: int) -> Bounded:
    return Bounded(torch.tensor([-1.0, 0.0, 0.0]).expand(n, 3), torch.ones(n, 3), (n, 3))


def _ou_path(noise, n: int, steps: int) -> torch.Tensor:
    """The OU values x_t of ``n`` independent episodes over ``steps`` steps: (steps, n, 3)."""
    td = TensorDict({"action": torch.zeros(n, 3), "is_init": torch.zeros(n, 1, dtype=torch.bool)},
                    [n])
    values = []
    for _ in range(steps):
        td.set("action", torch.zeros(n, 3))
        td = noise(td)
        values.append(td.get("_ou_prev_noise").clone())
    return torch.stack(values)


def test_the_exploration_noise_is_the_papers_ou_process_per_dimension():
    torch.manual_seed(0)
    theta, n = 0.15, 4000
    noise = ou_exploration(_action_spec(n), 10**9, PAPER_OU_MU, PAPER_OU_SIGMA, theta=theta,
                           x0=PAPER_OU_MU)
    x = _ou_path(noise, n, 120)[40:] + torch.tensor(PAPER_OU_MU)  # stored relative to x0
    mu, sigma = torch.tensor(PAPER_OU_MU), torch.tensor(PAPER_OU_SIGMA)
    stationary_std = sigma / math.sqrt(theta * (2 - theta))
    # the episodes are independent: their time averages give a mean with a known error
    episode_means = x.mean(0)
    standard_error = episode_means.std(0) / math.sqrt(n)
    assert torch.all((episode_means.mean(0) - mu).abs() <= 5 * standard_error + 1e-7)
    assert torch.allclose(x.std((0, 1))[:2], stationary_std[:2], rtol=0.05)
    assert x[..., 2].std() == 0 and torch.allclose(x[..., 2], torch.tensor(0.5))
    lag1 = [torch.corrcoef(torch.stack([x[:-1, :, d].reshape(-1), x[1:, :, d].reshape(-1)]))[0, 1]
            for d in (0, 1)]
    assert all(abs(r - (1 - theta)) < 0.02 for r in lag1)


def test_the_noise_starts_at_x0_each_episode_and_its_rate_falls_linearly_to_zero():
    torch.manual_seed(0)
    n, frames = 8, 100
    noise = ou_exploration(_action_spec(n), frames)
    assert torch.allclose(_ou_path(noise, n, 1)[0, :, 2], torch.tensor(0.15 * 0.5))
    for done in range(0, frames, 25):
        assert noise.eps.item() == pytest.approx(1 - done / frames, abs=1e-6)
        noise.step(25)
    assert noise.eps.item() == pytest.approx(0.0, abs=1e-5)  # float32 steps of 1/100
    td = TensorDict({"action": torch.full((n, 3), 0.3), "is_init": torch.zeros(n, 1, dtype=bool)},
                    [n])
    assert torch.allclose(noise(td).get("action"), torch.full((n, 3), 0.3), atol=1e-5)


def test_the_noise_is_added_whatever_the_exploration_type():
    """The type is process-wide, and a DDPGLoss forward in the learner's thread sets it to
    deterministic while the collector's thread drives the noisy policy."""
    n = 64
    td = TensorDict({"action": torch.zeros(n, 3), "is_init": torch.ones(n, 1, dtype=torch.bool)},
                    [n])
    for exploration in (ExplorationType.DETERMINISTIC, ExplorationType.RANDOM):
        torch.manual_seed(0)
        with set_exploration_type(exploration):
            noisy = ou_exploration(_action_spec(n), 1000, sigma=0.3)(td.clone())
        assert noisy.get("action")[:, 0].abs().min() > 0, exploration  # steer: unclamped


@pytest.mark.parametrize("kwargs, message", [
    ({"mu": [0.0, 0.1]}, "3 finite numbers"),
    ({"sigma": [0.1, -0.1, 0.0]}, ">= 0.0"),
    ({"theta": 0.0}, "theta"),
])
def test_bad_noise_settings_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ou_exploration(_action_spec(1), 100, **kwargs)


def _il_checkpoint(tmp_path, model=SMALL):
    torch.manual_seed(3)
    net = build_actor(model)
    with torch.no_grad():  # batch norm statistics that are not the init's
        for module in net.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.uniform_(-0.1, 0.1)
                module.running_var.uniform_(0.5, 1.5)
    return save_checkpoint(tmp_path / "il.pt", {"model_config": net.config,
                                                "state_dict": net.state_dict()}), net.eval()


@pytest.mark.parametrize("encoder", ["frozen", "finetune"])
def test_before_any_update_the_ddpg_actor_acts_as_the_imitation_actor(tmp_path, encoder):
    path, il_net = _il_checkpoint(tmp_path)
    nets = town_networks(SMALL, "il", encoder, [64], path)
    def drive(td):  # the same actions in both pipelines: half throttle, straight
        return td.set("action", torch.tensor([0.0, 0.5, 0.0]).expand(3, 3))

    def last_step(extra):
        env = make_training_env(ENV, {"num_envs": 3,
                                      "variations": [{"task": "navigation_dynamic"}]}, extra)
        env.set_seed(0)
        return env.rollout(5, drive, break_when_any_done=False)[:, -1]

    td = last_step([nets.encoder] if nets.encoder else [])
    raw = last_step([])
    with torch.no_grad():
        expected, _ = il_net(raw.get("image"), raw.get("speed"), raw.get("command"))
        acted = nets.actor(td.exclude("action")).get("action")
    assert torch.allclose(acted, expected, atol=1e-6)
    assert ("image" in td) == (encoder == "finetune")


def test_scratch_init_is_not_the_imitation_actor(tmp_path):
    path, _ = _il_checkpoint(tmp_path)
    il = town_networks(SMALL, "il", "frozen", [64], path).net
    scratch = town_networks(SMALL, "scratch", "frozen", [64]).net
    assert not torch.equal(il.branches[0][0].weight, scratch.branches[0][0].weight)


def test_bad_initialisations_fail_before_training(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        town_networks(SMALL, "il", "frozen", [64], tmp_path / "missing.pt")
    path, _ = _il_checkpoint(tmp_path)
    with pytest.raises(CheckpointError, match="another architecture: joint_fc"):
        town_networks({**SMALL, "joint_fc": [128]}, "il", "frozen", [64], path)
    with pytest.raises(ValueError, match="needs il_checkpoint"):
        town_networks(SMALL, "il", "frozen", [64])
    with pytest.raises(ValueError, match=r"rl\.encoder='half'"):
        town_networks(SMALL, "scratch", "half", [64])


def test_a_discrete_action_space_is_refused():
    with pytest.raises(ValueError, match="continuous action space"):
        check_continuous(GymEnv("CartPole-v1").action_spec)


@pytest.mark.parametrize("override, message", [
    ("rl.total_frames=0", "rl.total_frames=0: must be >= 1"),
    ("rl.total_frames=-5", "rl.total_frames=-5: must be >= 1"),
    ("rl.loss.gamma=1.0", r"rl.loss.gamma=1.0: must be in \[0.0, 1.0\)"),
    ("init=il", "init='il': a gymnasium env has no imitation actor"),
])
def test_bad_budgets_and_settings_fail_before_training(tmp_path, override, message):
    cfg = _cfg("env=gymnasium", "model=mlp", "init=scratch", override)
    with pytest.raises(ValueError, match=message):
        train_ddpg(cfg, tmp_path, progress=False)
    assert not (tmp_path / "checkpoints").exists()


def test_demo_replay_never_overwrites_a_demonstration():
    demos, capacity = 30, 100
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity),
                                    sampler=ProportionalSampler(capacity, alpha=0.6, beta=0.4),
                                    writer=DemoKeepingWriter(demos), batch_size=64)
    buffer.extend(TensorDict({"x": torch.arange(demos).float(), "demo": torch.ones(demos,
                                                                                   dtype=bool)},
                             [demos]))
    for start in range(0, 1000, 40):
        agent = torch.arange(start, start + 40).float() + 1000
        buffer.extend(TensorDict({"x": agent, "demo": torch.zeros(40, dtype=bool)}, [40]))
    stored = buffer[:]
    assert len(buffer) == capacity
    assert torch.equal(stored.get("x")[:demos], torch.arange(demos).float())
    assert stored.get("demo")[:demos].all() and not stored.get("demo")[demos:].any()
    assert torch.equal(stored.get("x")[demos:].sort().values, torch.arange(1930, 2000).float())
    # a demonstration bonus on the priorities makes demos the bulk of a batch
    index = torch.arange(capacity)
    buffer.update_priority(index, 1e-3 + stored.get("demo").float())
    sample = buffer.sample()
    assert sample.get("demo").float().mean() > 0.9


def test_the_writer_needs_room_beside_the_demonstrations():
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10), writer=DemoKeepingWriter(10))
    with pytest.raises(ValueError, match=r"raise rl\.replay_buffer\.storage\.max_size"):
        buffer.extend(TensorDict({"x": torch.zeros(4)}, [4]))


def test_the_gather_storage_reads_what_torchrls_storage_reads():
    from cirl_trl.reinforcement.replay import GatherTensorStorage

    def filled(storage_class: type) -> TensorDictReplayBuffer:
        buffer = TensorDictReplayBuffer(storage=storage_class(50), batch_size=8)
        for start in (0, 30):  # part-filled, then wrapped round
            buffer.extend(TensorDict({"x": torch.arange(start, start + 30).float(),
                                      "next": {"y": torch.arange(30)[:, None].expand(30, 2)}},
                                     [30]))
        return buffer

    torchrls, gather = filled(LazyTensorStorage), filled(GatherTensorStorage)
    for index in (torch.tensor([0, 49, 7, 7]), torch.arange(50), slice(3, 9), 5):
        expected, got = torchrls._storage.get(index), gather._storage.get(index)
        assert (expected == got).all() and expected.batch_size == got.batch_size
    torch.manual_seed(0)
    expected = torchrls.sample()
    torch.manual_seed(0)
    got = gather.sample()
    assert (expected == got).all() and set(got.keys(True, True)) == set(expected.keys(True, True))
    half = TensorDictReplayBuffer(storage=GatherTensorStorage(50))
    half.extend(TensorDict({"x": torch.arange(10).float()}, [10]))
    with pytest.raises(IndexError):  # beyond what was written, as torchrl's refuses it
        half._storage.get(torch.tensor([3, 12]))


PENDULUM = ("env=gymnasium", "env.id=Pendulum-v1", "model=mlp", "init=scratch", "rl.workers=1",
            "rl.steps_per_batch=50", "rl.updates_per_frame=1", "rl.replay_buffer.batch_size=128",
            "rl.actor_optimizer.lr=1e-3", "rl.critic_warmup_frames=0", "rl.loss.gamma=0.98",
            "rl.target_net_updater.tau=0.005", "rl.exploration.sigma=0.3",
            "rl.eval.episodes=3", "rl.lr_decay=none")


@pytest.mark.slow
def test_ddpg_learns_the_pendulum(tmp_path):
    """Swing-up from scratch: a random policy scores about -1,200 a 200-step episode."""
    torch.manual_seed(0)
    summary = train_ddpg(_cfg(*PENDULUM, "rl.total_frames=6000", "rl.warmup_frames=1000",
                              "rl.eval.every_frames=3000"), tmp_path, progress=False)
    first, last = summary["history"][0], summary["history"][-1]
    assert summary["frames"] == 6000 and last["frames"] == 6000
    # two runs of one commit scored -624 and -651 (the run is not bit-reproducible here)
    assert last["eval/mean_return"] > -700, summary["history"]
    assert last["eval/mean_return"] > first["eval/mean_return"] + 200


def test_a_run_writes_eval_json_a_checkpoint_that_reloads_and_resumes(tmp_path):
    cfg = _cfg(*PENDULUM, "rl.total_frames=600", "rl.warmup_frames=200",
               "rl.eval.every_frames=300", "rl.eval.episodes=1", "rl.lr_decay=linear")
    summary = train_ddpg(cfg, tmp_path, progress=False)
    written = json.loads((tmp_path / "eval.json").read_text())
    assert written["frames"] == 600 and written["metric"] == "mean_return"
    assert [h["frames"] for h in written["history"]] == [300, 600]
    state = read_checkpoint(tmp_path / "checkpoints" / "last.pt", STATE_KIND)
    # one update per frame collected after warmup_frames
    assert state["frames"] == 600 and state["updates"] == summary["updates"] == 400
    # actor, critic and both targets, as torchrl's DDPGLoss holds them
    groups = {key.split(".")[0] for key in state["loss"]}
    assert {"actor_network_params", "value_network_params", "target_actor_network_params",
            "target_value_network_params"} <= groups
    online = state["loss"]["value_network_params.module.0.weight"]
    target = state["loss"]["target_value_network_params.module.0.weight"]
    assert not torch.equal(online, target)
    assert state["exploration"]["eps"].item() == pytest.approx(0.0, abs=1e-5)
    assert [s["last_epoch"] for s in state["schedulers"]] == [400, 400]
    # learning and exploration rates fall linearly to zero over the run
    scalars = tmp_path / "logs" / "ddpg" / "scalars" / "train"

    def logged(name):
        rows = [line.split(",") for line in (scalars / f"{name}.csv").read_text().splitlines()]
        return [(int(frames), float(value)) for frames, value in rows]

    assert all(eps == pytest.approx(1 - frames / 600, abs=1e-5)
               for frames, eps in logged("exploration_rate"))
    before, lrs = [(f, v) for f, v in logged("actor_lr") if f <= 200], [
        (f, v) for f, v in logged("actor_lr") if f > 200]
    assert all(v == 1e-3 for _, v in before)  # no update before warmup_frames
    assert lrs[0][1] == pytest.approx(1e-3 * (1 - 50 / 400))  # one batch of updates done
    assert lrs[-1][1] == pytest.approx(0.0, abs=1e-12)
    steps = [b - a for (_, a), (_, b) in itertools.pairwise(lrs)]
    assert max(steps) == pytest.approx(min(steps), rel=1e-4)  # the same fall every batch
    # rebuilt from the file, a loss module holds exactly the saved tensors
    from cirl_trl.reinforcement.train import _networks

    env_cfg = OmegaConf.to_container(cfg.env, resolve=True)
    nets, probe = _networks(cfg, env_cfg, town_overrides(env_cfg, 1, [], [], 1))
    probe.close()
    loss = instantiate(cfg.rl.loss, actor_network=nets.actor, value_network=nets.critic)
    loss.load_state_dict(state["loss"])
    assert torch.equal(loss.state_dict()["target_value_network_params.module.0.weight"], target)
    # a rerun in the same directory resumes: the budget is spent, nothing more is collected
    again = train_ddpg(cfg, tmp_path, progress=False)
    assert again["frames"] == 600 and again["frames_this_run"] == 0
    with pytest.raises(ValueError, match="written by another run: total_frames"):
        train_ddpg(_cfg(*PENDULUM, "rl.total_frames=900"), tmp_path, progress=False)


def test_collecting_during_updates_is_one_run_per_seed_and_not_the_serial_one(tmp_path):
    """The next batch is collected in a thread while this one's updates run, by the weights
    from before them: two runs of a seed end with the same weights and scores whatever the
    threads' timing, and not with those of a run that collects, then updates (so the
    collector did drive weights one batch behind)."""
    args = (*PENDULUM, "rl.total_frames=400", "rl.warmup_frames=100", "rl.eval.every_frames=200",
            "rl.eval.episodes=1")
    runs = {}
    # under a type neither the collector nor DDPGLoss sets: the stage must leave the
    # process-wide exploration type as it found it, though its two threads each set it
    with set_exploration_type(ExplorationType.MEAN):
        for name, during in (("first", "true"), ("again", "true"), ("serial", "false")):
            summary = train_ddpg(_cfg(*args, f"rl.collect_during_updates={during}"),
                                 tmp_path / name, progress=False)
            state = read_checkpoint(tmp_path / name / "checkpoints" / "last.pt", STATE_KIND)
            runs[name] = summary["history"], state["loss"]
            assert exploration_type() == ExplorationType.MEAN, name
    (first, first_loss), (again, again_loss), (serial, serial_loss) = runs.values()
    assert first == again and first_loss.keys() == again_loss.keys()
    assert all(torch.equal(first_loss[k], again_loss[k]) for k in first_loss)
    assert [h["updates"] for h in first] == [h["updates"] for h in serial] == [100, 300]
    assert not all(torch.equal(first_loss[k], serial_loss[k]) for k in first_loss)


def test_the_collecting_copy_keeps_its_weights_until_synced():
    actor = build_actor(SMALL)
    policy_copy = PolicyCopy(actor)
    before = {k: v.clone() for k, v in actor.state_dict().items()}
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(1.0)
    copied = policy_copy.actor.state_dict()
    assert all(torch.equal(copied[k], before[k]) for k in before)
    assert not any(p.requires_grad for p in policy_copy.actor.parameters())
    policy_copy.sync()
    copied = policy_copy.actor.state_dict()
    assert all(torch.equal(copied[k], v) for k, v in actor.state_dict().items())


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from cirl_trl.data.collect import collect_demos

    path = tmp_path_factory.mktemp("demos") / "d"
    collect_demos(path, 200, {"town": "town1"}, [{"task": "navigation"}], {"fraction": 0.15},
                  workers=1, envs_per_worker=2, steps_per_batch=50, progress=False)
    return path


def test_demonstrations_become_transitions_with_the_next_frames_features(demos):
    from cirl_trl.data import load_demos
    from cirl_trl.reinforcement import demo_transitions
    from cirl_trl.reinforcement.encoder import FrozenEncoder
    from cirl_trl.transforms import CommandOneHot, CropResize

    net = build_actor(SMALL).eval()
    transforms = [instantiate(ENV["transforms"]["image"]), CropResize(0, 0, 64, 96),
                  CommandOneHot(), FrozenEncoder(net.config, net.state_dict())]
    keys = ["features", "command", "command_onehot", "action", ("next", "features"),
            ("next", "command"), ("next", "command_onehot"), ("next", "reward"),
            ("next", "done"), ("next", "terminated")]
    transitions = demo_transitions(demos, transforms, keys)
    frames, _ = load_demos(demos)
    episode = frames.get("episode")
    cut = (episode[1:] != episode[:-1]).sum().item() + 1  # the last frame of every episode
    assert len(transitions) == len(frames) - cut
    assert transitions.get("demo").all()
    # the first transition's o' is the second frame
    with torch.no_grad():
        second = frames[1:2].to_tensordict()
        for transform in transforms:
            second = transform(second)
    assert torch.allclose(transitions.get(("next", "features"))[0], second.get("features")[0])
    assert torch.equal(transitions.get("action")[0], frames.get("action")[0])


TINY_TOWN = ("init=scratch", "rl.total_frames=160", "rl.warmup_frames=40", "rl.workers=1",
             "rl.envs_per_worker=2", "rl.steps_per_batch=20", "rl.critic_warmup_frames=80",
             "rl.replay_buffer.batch_size=16", "rl.replay_buffer.storage.max_size=4000",
             "rl.eval.every_frames=160", f"rl.eval.poses=[{SHORT_STRAIGHT}]",
             "rl.eval.tasks=[straight]",
             "tasks=[navigation]", "weathers=[ClearNoon]")


def test_demo_replay_trains_on_demonstrations_beside_the_agents_transitions(demos, tmp_path):
    cfg = _cfg(*TINY_TOWN, "+ablation=demo_replay", f"rl.demo_replay.data_path={demos}")
    summary = train_ddpg(cfg, tmp_path, progress=False)
    assert summary["frames"] == 160 and summary["metric"] == "success_rate"
    demo_fraction = (tmp_path / "logs" / "ddpg" / "scalars" / "train" / "demo_fraction.csv")
    fractions = [float(line.split(",")[1]) for line in demo_fraction.read_text().splitlines()]
    # prioritised replay draws demonstrations beside the agent's transitions, though not
    # in every batch: the agent's larger TD errors can outweigh the demonstrations' bonus
    assert fractions and all(0.0 <= f <= 1.0 for f in fractions)
    assert max(fractions) > 0.0 and min(fractions) < 1.0


def test_demonstrations_are_replayed_with_the_stages_reward_not_the_collections(demos,
                                                                                 tmp_path):
    from cirl_trl.data import load_demos

    cfg = _cfg(*TINY_TOWN, "+ablation=demo_replay", f"rl.demo_replay.data_path={demos}",
               "env.transforms.reward.scale=10")
    train_ddpg(cfg, tmp_path, progress=False)
    (dump,) = tmp_path.glob("checkpoints/replay_*")
    storage = LazyTensorStorage(cfg.rl.replay_buffer.storage.max_size)
    buffer = TensorDictReplayBuffer(storage=storage)
    buffer.loads(dump)
    stored = buffer.storage.get(torch.arange(len(buffer)))
    replayed = stored[stored.get("demo").reshape(-1)].get(("next", "reward")).reshape(-1)
    frames, _ = load_demos(demos)
    episode = frames.get("episode").reshape(-1)
    # a transition for every frame with a next frame in its episode, and every ending one
    same_episode_next = torch.cat([episode[1:] == episode[:-1], torch.zeros(1, dtype=torch.bool)])
    usable = same_episode_next | frames.get(("next", "terminated")).reshape(-1)
    collected = frames.get(("next", "reward")).reshape(-1)[usable]
    # the collection's steer term (the paper's dead band, 0) and the stage's (0.2) differ on
    # a slight wrong-way steer under a turn; every other frame scores 10 x the collection's
    same_steer = frames.get(("next", "reward_terms", "steer")).reshape(-1)[usable] == 0
    assert len(replayed) == len(collected) and same_steer.sum() > 0
    assert collected[same_steer].abs().sum() > 0
    assert torch.allclose(replayed[same_steer], 10 * collected[same_steer])


@pytest.mark.parametrize("encoder", ["frozen", "finetune"])
def test_the_encoder_mode_decides_what_ddpg_trains(tmp_path, encoder):
    from cirl_trl.models.checkpoint import load_actor

    cfg = _cfg(*TINY_TOWN, f"rl.encoder={encoder}", "rl.critic_warmup_frames=0",
               "rl.actor_optimizer.lr=1e-3")
    summary = train_ddpg(cfg, tmp_path, progress=False)
    assert summary["updates"] > 0
    net, payload = load_actor(tmp_path / "checkpoints" / "actor.pt")
    assert payload["method"] == "rl_scratch"
    torch.manual_seed(cfg.rl.seed)  # the run's initial weights, drawn the same way
    start = town_networks(SMALL, "scratch", encoder, [64]).net
    # only the branches of the commands the sampled batches held get gradients
    assert any(not torch.equal(branch[0].weight, first[0].weight)
               for branch, first in zip(net.branches, start.branches, strict=True))
    conv_moved = not torch.equal(net.image_conv[0].weight, start.image_conv[0].weight)
    assert conv_moved == (encoder == "finetune")


def _replay_length(path) -> int:
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(300_000))
    buffer.loads(path)
    return len(buffer)


@pytest.mark.slow
@pytest.mark.parametrize("during", ["false", "true"])
def test_a_run_killed_with_sigkill_ends_like_one_never_killed(tmp_path, during):
    """A subprocess killed after its first checkpoint, rerun in its directory: the frames,
    evaluations, updates and replay buffer of a run never killed (fixed by the budget:
    600 frames, evaluations at 200/400/600, one update per frame after 100), collecting
    during the updates or not."""
    args = [sys.executable, "recipes/train_rl.py", *PENDULUM, "rl.total_frames=600",
            "rl.warmup_frames=100", "rl.eval.every_frames=200", "rl.eval.episodes=1",
            f"rl.collect_during_updates={during}"]
    run = tmp_path / "run"
    last = run / "checkpoints" / "last.pt"
    kill_when([*args, f"hydra.run.dir={run}"], last.exists, "checkpoint")
    killed_at = read_checkpoint(last, STATE_KIND)["frames"]
    assert 200 <= killed_at < 600
    result = subprocess.run([*args, f"hydra.run.dir={run}"], cwd=ROOT, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    resumed = json.loads((run / "eval.json").read_text())
    assert resumed["frames"] == 600 and resumed["updates"] == 500
    assert [h["frames"] for h in resumed["history"]] == [200, 400, 600]
    assert resumed["frames_this_run"] == 600 - killed_at  # it went on, not from zero
    (dump,) = run.glob("checkpoints/replay_*")
    assert dump.name == "replay_600" and _replay_length(dump) == 600  # nothing refilled


def test_a_demo_replay_buffer_dumps_and_loads_whole(tmp_path):
    """What a resumed demo-replay run reads back: the transitions, the kept demonstrations,
    the writer's count and the priorities."""
    def buffer():
        return TensorDictReplayBuffer(
            storage=LazyTensorStorage(100), writer=DemoKeepingWriter(30),
            sampler=ProportionalSampler(100, alpha=0.6, beta=0.4), batch_size=16)

    first = buffer()
    first.extend(TensorDict({"x": torch.arange(30).float(), "demo": torch.ones(30, dtype=bool)},
                            [30]))
    for start in range(0, 200, 40):
        first.extend(TensorDict({"x": torch.arange(start, start + 40).float() + 1000,
                                 "demo": torch.zeros(40, dtype=bool)}, [40]))
    first.update_priority(torch.arange(100), torch.linspace(0.1, 5.0, 100))
    first.dumps(tmp_path / "replay")
    second = buffer()
    second.loads(tmp_path / "replay")
    assert torch.equal(first[:].get("x"), second[:].get("x"))
    assert second._writer._written == first._writer._written == 230
    assert torch.equal(first._sampler.state_dict()["priority"],
                       second._sampler.state_dict()["priority"])
    torch.manual_seed(3)
    a = first.sample().get("x")
    torch.manual_seed(3)
    assert torch.equal(a, second.sample().get("x"))
    with pytest.raises(ValueError, match="keeps 30 demonstrations, this run 10"):
        TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=DemoKeepingWriter(10),
                               sampler=ProportionalSampler(100)).loads(tmp_path / "replay")


def _branch_shift(tmp_path, il_path, il_net, anchor_weight: float) -> float:
    """How far a short DDPG run with a large actor learning rate moves the branches."""
    from cirl_trl.models.checkpoint import load_actor

    cfg = _cfg(*TINY_TOWN, "init=il", f"il_checkpoint={il_path}", "rl.critic_warmup_frames=0",
               "rl.actor_optimizer.lr=1e-3", f"rl.anchor_weight={anchor_weight}")
    run_dir = tmp_path / f"anchor_{anchor_weight}"
    train_ddpg(cfg, run_dir, progress=False)
    net, _ = load_actor(run_dir / "checkpoints" / "actor.pt")
    return sum(float((a - b).detach().abs().sum()) for a, b in zip(
        net.branches.parameters(), il_net.branches.parameters(), strict=True))


def test_the_imitation_anchor_holds_the_actor_near_its_imitation_start(tmp_path):
    il_path, il_net = _il_checkpoint(tmp_path)
    free, anchored = (_branch_shift(tmp_path, il_path, il_net, w) for w in (0.0, 50.0))
    assert anchored < 0.5 * free, (free, anchored)
    logged = tmp_path / "anchor_50.0" / "logs" / "ddpg" / "scalars" / "train" / "loss_anchor.csv"
    assert logged.is_file()


def test_a_scratch_run_has_no_imitation_to_be_anchored_to(tmp_path):
    train_ddpg(_cfg(*TINY_TOWN, "rl.anchor_weight=4.0", "rl.critic_warmup_frames=0"), tmp_path,
               progress=False)
    scalars = tmp_path / "logs" / "ddpg" / "scalars" / "train"
    assert (scalars / "loss_actor.csv").is_file()
    assert not (scalars / "loss_anchor.csv").exists()


def test_a_fresh_actor_releases_its_brake_so_its_car_moves():
    nets = town_networks(SMALL, "scratch", "frozen", [64])
    env = make_training_env(ENV, {"num_envs": 2, "variations": [{"task": "straight"}]},
                            [nets.encoder])
    env.set_seed(0)
    with torch.no_grad():
        rollout = env.rollout(30, nets.actor, break_when_any_done=False)
    assert float(rollout.get("action")[..., 2].max()) < 0.1
    assert float(rollout.get(("next", "speed")).max()) > 5.0  # km/h


def test_the_frozen_encoder_gives_cil_rules_the_speed_head_and_they_restart_the_car(tmp_path):
    from tensordict.nn import TensorDictSequential

    from cirl_trl.models import CILControl

    nets = town_networks(SMALL, "il", "frozen", [64], standing_checkpoint(tmp_path / "standing.pt"))
    env = make_training_env(ENV, {"num_envs": 2, "variations": [{"task": "straight"}]},
                            [nets.encoder])
    speeds = {}
    for name, policy in (("raw", nets.actor),
                         ("cil", TensorDictSequential(nets.actor, CILControl()))):
        env.set_seed(0)
        with torch.no_grad():
            rollout = env.rollout(30, policy, break_when_any_done=False)
        torch.testing.assert_close(rollout.get("speed_pred"), torch.full((2, 30, 1), 30.0))
        speeds[name] = float(rollout.get(("next", "speed")).max())
    assert speeds["raw"] < 0.1 and speeds["cil"] > 3.0, speeds


@pytest.mark.parametrize("control", ["raw", "cil"])
def test_the_rl_stage_collects_and_evaluates_as_the_agent_scoring_drives(tmp_path, control):
    standing = standing_checkpoint(tmp_path / "standing.pt")
    cfg = _cfg(*TINY_TOWN, "init=il", f"il_checkpoint={standing}", f"rl.control={control}")
    train_ddpg(cfg, tmp_path / "run", progress=False)
    (dump,) = (tmp_path / "run").glob("checkpoints/replay_*")
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(4000))
    buffer.loads(dump)
    brake = buffer[:].get("action")[..., 2]  # the actor's 4.5e-5, under noise of sigma 0
    speed_kmh = json.loads((tmp_path / "run" / "eval.json").read_text())["history"][-1][
        "eval/average_speed_kmh"]
    if control == "cil":  # a faint brake released, the standing car restarted
        assert bool((brake == 0).all()) and speed_kmh > 3.0
    else:
        assert bool((brake > 0).all()) and speed_kmh < 0.1


def test_the_anchor_pulls_only_on_the_actions_it_is_weighted_for(tmp_path):
    from cirl_trl.reinforcement.learner import ImitationAnchor

    il_path, _ = _il_checkpoint(tmp_path)
    nets = town_networks(SMALL, "il", "frozen", [64], il_path)
    anchors = {w: ImitationAnchor(nets.actor, 1.0, w) for w in ((1, 0, 1), (0, 1, 0))}
    with torch.no_grad():  # the actor's throttle moves away from the imitation actor's
        for branch in nets.net.branches:
            branch[-1].bias[1] += 2.0
    sample = TensorDict({"features": torch.randn(32, nets.net.feature_dim),
                         "command": torch.arange(32) % 4}, [32])
    q = torch.ones(32, 1)
    action = nets.actor(sample.copy()).get("action")
    assert float(anchors[(1, 0, 1)].loss(sample, action, q)) == 0.0
    assert float(anchors[(0, 1, 0)].loss(sample, action, q)) > 0.01


WEATHERS4 = ["ClearNoon", "WetNoon", "HardRainNoon", "ClearSunset"]
TASKS4 = ["straight", "one_turn", "navigation", "navigation_dynamic"]


def test_the_towns_of_all_workers_together_drive_every_training_task_and_weather(caplog):
    both = town_overrides(ENV, 8, WEATHERS4, TASKS4, 2)
    conditions = [(v["task"], v["weather"]) for o in both for v in o["variations"]]
    assert sorted(conditions) == sorted(itertools.product(TASKS4, WEATHERS4))
    assert not caplog.records
    # one worker of eight towns: every task, under the first two weathers, and the log says
    (alone,) = town_overrides(ENV, 8, WEATHERS4, TASKS4, 1)
    assert sorted({v["task"] for v in alone["variations"]}) == sorted(TASKS4)
    assert "not trained on: straight/HardRainNoon" in caplog.text


def test_each_worker_process_drives_its_own_share_of_the_conditions():
    env = make_parallel_env(ENV, town_overrides(ENV, 2, ["ClearNoon", "WetNoon"],
                                                ["straight", "navigation_dynamic"], 2), [])
    try:
        td = env.reset()
    finally:
        env.close()
    drawn = set(zip(td["task_id"].reshape(-1).tolist(), td["weather_id"].reshape(-1).tolist(),
                    strict=True))
    assert len(drawn) == 4  # 2 tasks x 2 weathers over 2 workers x 2 towns


def test_the_plain_pytorch_reference_computes_the_stages_losses():
    # the bench compares the two rates; it is a fair comparison only if they do the same work
    from cirl_trl.reinforcement.learner import DDPGLearner
    from cirl_trl.reinforcement.throughput import PlainDDPG, random_transitions

    cfg = _cfg("init=scratch")
    nets = town_networks(SMALL, "scratch", "frozen", [64])
    learner = DDPGLearner(cfg.rl, nets, 1000, torch.device("cpu"), imitation_start=True)
    transitions = random_transitions(nets.net.feature_dim, 64)
    plain = PlainDDPG(nets, learner, transitions, 64, cfg.rl.loss.gamma,
                      cfg.rl.target_net_updater.tau)
    with torch.no_grad():  # the actor moves off its imitation start, so the anchor pulls
        for branch in nets.net.branches:
            branch[-1].bias += 0.3
        for branch in plain.actor:
            branch[-1].bias += 0.3
    index = torch.arange(64)
    with learner.anchor.actions_with_gradients() as actions:  # as the learner computes it
        stage = learner.loss(transitions.clone())
    assert len(actions) == 1 and actions[0].shape == (64, 3)
    anchor = learner.anchor.loss(transitions.clone(), actions[0], stage["pred_value"])
    critic, actor, plain_anchor = plain.losses(index)
    torch.testing.assert_close(critic, stage["loss_value"])
    torch.testing.assert_close(actor, stage["loss_actor"])
    torch.testing.assert_close(plain_anchor, anchor)
    assert float(anchor) > 0


def test_the_flat_soft_update_moves_the_targets_as_torchrls_soft_update():
    from torchrl.objectives import DDPGLoss, SoftUpdate

    from cirl_trl.reinforcement.learner import FlatSoftUpdate

    def loss() -> DDPGLoss:
        torch.manual_seed(0)
        nets = town_networks(SMALL, "scratch", "frozen", [64])
        return DDPGLoss(nets.actor, nets.critic, delay_actor=True, delay_value=True)

    ours, torchrls = loss(), loss()
    flat, reference = FlatSoftUpdate(ours, tau=0.1), SoftUpdate(torchrls, tau=0.1)
    for _ in range(3):
        for module in (ours, torchrls):  # the same move of every source parameter
            with torch.no_grad():
                for p in module.actor_network_params.values(True, True):
                    p.add_(0.5)
                for p in module.value_network_params.values(True, True):
                    p.mul_(1.5)
        flat.step()
        reference.step()
    for name in ("target_actor_network_params", "target_value_network_params"):
        mine, theirs = getattr(ours, name), getattr(torchrls, name)
        assert (mine != getattr(ours, name.removeprefix("target_"))).any()  # not just copied
        torch.testing.assert_close(mine.to_dict(), theirs.to_dict())


def test_a_critic_warm_up_update_trains_the_critic_alone():
    from cirl_trl.reinforcement.learner import DDPGLearner
    from cirl_trl.reinforcement.replay import DEMO_KEY
    from cirl_trl.reinforcement.throughput import random_transitions

    cfg = _cfg("init=scratch")
    nets = town_networks(SMALL, "scratch", "frozen", [64])
    learner = DDPGLearner(cfg.rl, nets, 1000, torch.device("cpu"), imitation_start=True)
    buffer = instantiate(cfg.rl.replay_buffer)
    buffer.extend(random_transitions(nets.net.feature_dim, 256).set(
        DEMO_KEY, torch.zeros(256, dtype=torch.bool)))
    actor = learner.loss.actor_network_params.clone()
    critic = learner.loss.value_network_params.clone()
    metrics = learner.update(buffer, 3, train_actor=False, done=0)
    assert metrics["updates"] == 3 and "train/loss_actor" not in metrics
    assert math.isfinite(metrics["train/loss_critic"]) and math.isfinite(metrics["train/q"])
    assert (learner.loss.actor_network_params == actor).all()
    assert not (learner.loss.value_network_params == critic).all()
    metrics = learner.update(buffer, 1, train_actor=True, done=3)
    assert math.isfinite(metrics["train/loss_actor"])
    assert not (learner.loss.actor_network_params == actor).all()
