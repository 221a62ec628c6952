#!/usr/bin/env python3
"""The paper's own networks timed on the shapes of `cargo bench --bench networks`.

For each of the paper's Atari agents (GBAC 3p x 40, PPO+LSTM on the full 210x160 frame and
PPO on 4 x 84 x 84, from a clone of the paper's code given with --paper-repo), in the
paper's PyTorch code and on the CPU:

- a rollout step for 8 envs: `get_action_and_value` on one observation per env, without
  gradients, as the scripts' rollout loop calls it;
- a training minibatch of 2 envs x 128 steps: `get_action_and_value` on the minibatch with
  its actions (and locations), the scripts' PPO loss (clipped policy, clipped value,
  entropy; GBAC's location term too), `zero_grad`, `backward`, `clip_grad_norm_(0.5)` and
  an Adam step;

and the projected PPO compute rate of the paper's Atari setting (8 envs x 128 steps,
4 minibatches x 4 epochs), `1024 / (128 * rollout + 16 * minibatch)` env-steps/s: the
figure the networks bench prints for gbac's models. Every agent's parameter count is
checked against gbac's (docs/networks.md), so both sides time the same network.

The paper's scripts import gym, stable-baselines3, torchvision, imageio and plotly at the
top; only gym and torch are needed here, the rest are replaced by empty modules before the
import (they serve the env wrappers, videos and plots, which are not timed).

    python -m venv /tmp/torchenv
    /tmp/torchenv/bin/pip install torch numpy gym==0.26.2
    git clone https://github.com/GonQue/gbac /tmp/paper-gbac
    /tmp/torchenv/bin/python scripts/paper_networks_speed.py --paper-repo /tmp/paper-gbac

Run it beside `cargo bench --bench networks` (one after the other, nothing else running):
the ratio of the two projected rates is gbac's speed against the paper's code.
"""

import argparse
import contextlib
import importlib.util
import io
import statistics
import sys
import time
import types
from pathlib import Path

import numpy as np
import torch

# gbac's counts for the same networks (docs/networks.md, "Shapes and parameter counts").
EXPECTED_PARAMS = {
    "gbac 3p x 40": 1_729_449,
    "ppo-lstm 210x160": 2_031_175,
}
NUM_ACTIONS = 6  # Pong
ENVS, STEPS = 8, 128  # the paper's Atari rollout
MB_ENVS = 2  # 8 envs in 4 minibatches


def stub_modules():
    """Empty stand-ins for the scripts' imports that only the untimed parts use."""
    names = {
        "stable_baselines3": [],
        "stable_baselines3.common": [],
        "stable_baselines3.common.atari_wrappers": [
            "NoopResetEnv",
            "MaxAndSkipEnv",
            "EpisodicLifeEnv",
            "FireResetEnv",
            "ClipRewardEnv",
        ],
        "imageio": [],
        "imageio.v2": [],
        "torchvision": [],
        "torchvision.utils": ["draw_bounding_boxes", "make_grid"],
        "plotly": [],
        "plotly.express": [],
        "torch.utils.tensorboard": ["SummaryWriter"],
    }
    for name, attrs in names.items():
        if name in sys.modules:
            continue
        module = types.ModuleType(name)
        for attr in attrs:
            setattr(module, attr, object)
        sys.modules[name] = module
    sys.modules["imageio"].v2 = sys.modules["imageio.v2"]
    sys.modules["plotly"].express = sys.modules["plotly.express"]


def load(repo: Path, script: str, **args):
    """The paper's script as a module, its global `args` and `device` set."""
    sys.path.insert(0, str(repo))
    spec = importlib.util.spec_from_file_location(script.removesuffix(".py"), repo / script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.args = argparse.Namespace(**args)
    module.device = torch.device("cpu")
    return module


class FakeEnvs:
    """What the agents read of their vector env: the spaces' shapes."""

    def __init__(self, obs_shape):
        self.single_observation_space = types.SimpleNamespace(shape=obs_shape)
        self.single_action_space = types.SimpleNamespace(n=NUM_ACTIONS)


def lstm_state(agent_lstm, batch):
    h = agent_lstm.hidden_size
    return (torch.zeros(1, batch, h), torch.zeros(1, batch, h))


def frames(n, shape, rng):
    return torch.tensor(rng.integers(0, 256, size=(n, *shape)), dtype=torch.float32)


def ppo_loss(new_logprob, entropy, new_value, batch, clip=0.1):
    """The scripts' PPO loss on a minibatch of `batch` (advantages normalised)."""
    logratio = new_logprob - batch["logprob"]
    ratio = logratio.exp()
    adv = batch["adv"]
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = torch.max(-adv * ratio, -adv * torch.clamp(ratio, 1 - clip, 1 + clip)).mean()
    value = new_value.view(-1)
    clipped = batch["value"] + torch.clamp(value - batch["value"], -clip, clip)
    v_loss = 0.5 * torch.max((value - batch["ret"]) ** 2, (clipped - batch["ret"]) ** 2).mean()
    return pg - 0.01 * entropy.mean() + 0.5 * v_loss, adv


def minibatch_common(n, rng):
    return {
        "actions": torch.tensor(rng.integers(0, NUM_ACTIONS, size=n)),
        "logprob": torch.full((n,), -np.log(NUM_ACTIONS), dtype=torch.float32),
        "adv": torch.tensor(rng.normal(size=n), dtype=torch.float32),
        "value": torch.tensor(rng.normal(size=n), dtype=torch.float32),
        "ret": torch.tensor(rng.normal(size=n), dtype=torch.float32),
        "dones": torch.tensor((rng.random(n) < 0.01).astype(np.float32)),
    }


def step_optimizer(agent, optimizer, loss):
    optimizer.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
    optimizer.step()


def ppo_84(repo, rng):
    m = load(repo, "ppo_atari.py", resize=True)
    agent = m.Agent(FakeEnvs((4, 84, 84)))
    optimizer = torch.optim.Adam(agent.parameters(), lr=2.5e-4, eps=1e-5)
    obs8 = frames(ENVS, (4, 84, 84), rng)
    n = MB_ENVS * STEPS
    obs = frames(n, (4, 84, 84), rng)
    batch = minibatch_common(n, rng)

    def rollout():
        with torch.no_grad():
            agent.get_action_and_value(obs8)

    def minibatch():
        _, logprob, entropy, value = agent.get_action_and_value(obs, batch["actions"])
        loss, _ = ppo_loss(logprob, entropy, value, batch)
        step_optimizer(agent, optimizer, loss)

    return agent, rollout, minibatch


def ppo_lstm(repo, rng):
    m = load(repo, "ppo_atari_lstm.py", resize=False)
    shape = (1, 210, 160)
    agent = m.Agent(FakeEnvs(shape))
    optimizer = torch.optim.Adam(agent.parameters(), lr=2.5e-4, eps=1e-5)
    obs8 = frames(ENVS, shape, rng)
    done8 = torch.zeros(ENVS)
    state8 = lstm_state(agent.lstm, ENVS)
    n = MB_ENVS * STEPS
    obs = frames(n, shape, rng)
    batch = minibatch_common(n, rng)
    state = lstm_state(agent.lstm, MB_ENVS)

    def rollout():
        with torch.no_grad():
            agent.get_action_and_value(obs8, state8, done8)

    def minibatch():
        _, logprob, entropy, value, _ = agent.get_action_and_value(
            obs, state, batch["dones"], batch["actions"]
        )
        loss, _ = ppo_loss(logprob, entropy, value, batch)
        step_optimizer(agent, optimizer, loss)

    return agent, rollout, minibatch


def gbac(repo, rng):
    m = load(repo, "ppo_atari_gbac.py", loc_variance=0.1, resize=False)
    shape = (1, 210, 160)
    # 3 patches of 40 at scale 2, h_g 384 (gbac's Atari preset), h_l 256, LSTMs of 128.
    agent = m.Agent(FakeEnvs(shape), 384, 256, 1, 40, 40, 3, 2, 1, 128)
    optimizer = torch.optim.Adam(agent.parameters(), lr=2.5e-4, eps=1e-5)
    obs8 = frames(ENVS, shape, rng)
    done8 = torch.zeros(ENVS)
    loc8 = torch.zeros(ENVS, 1, 2)
    states8 = (lstm_state(agent.glimpse_lstm, ENVS), lstm_state(agent.loc_lstm, ENVS))
    n = MB_ENVS * STEPS
    obs = frames(n, shape, rng)
    batch = minibatch_common(n, rng)
    prev_locs = torch.tensor(rng.uniform(-0.9, 0.9, size=(n, 1, 2)), dtype=torch.float32)
    locs = torch.tensor(rng.uniform(-0.9, 0.9, size=(n, 1, 2)), dtype=torch.float32)
    loc_logprob = torch.zeros(n)
    states = (lstm_state(agent.glimpse_lstm, MB_ENVS), lstm_state(agent.loc_lstm, MB_ENVS))

    def rollout():
        with torch.no_grad():
            agent.get_action_and_value(obs8, states8[0], states8[1], loc8, done8)

    def minibatch():
        out = agent.get_action_and_value(
            obs, states[0], states[1], prev_locs, batch["dones"], batch["actions"], locs
        )
        _, logprob, entropy, _, new_loc_logprob, _, value, _, _, _ = out
        loss, adv = ppo_loss(logprob, entropy, value, batch)
        # The location term as the script has it: the minibatch's mean log-ratio, clip 0.2.
        loc_ratio = (new_loc_logprob - loc_logprob).mean().exp()
        loc_pg = torch.max(-adv * loc_ratio, -adv * torch.clamp(loc_ratio, 0.8, 1.2)).mean()
        step_optimizer(agent, optimizer, loss + loc_pg)

    return agent, rollout, minibatch


def median_ms(f, repeats, warmup):
    for _ in range(warmup):
        f()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--paper-repo", type=Path, required=True, help="a clone of the paper's code")
    parser.add_argument("--threads", type=int, default=2, help="torch's intra-op threads")
    parser.add_argument("--rollout-repeats", type=int, default=100)
    parser.add_argument("--minibatch-repeats", type=int, default=10)
    cli = parser.parse_args()
    torch.set_num_threads(cli.threads)
    stub_modules()
    print(
        f"the paper's networks on PyTorch {torch.__version__}, {cli.threads} threads "
        f"({torch.backends.cpu.get_cpu_capability()})"
    )
    print("| model | parameters | rollout step, 8 envs | minibatch 2x128 fwd+bwd+Adam | projected env-steps/s |")
    print("|---|---:|---:|---:|---:|")
    for name, build in [
        ("gbac 3p x 40", gbac),
        ("ppo-lstm 210x160", ppo_lstm),
        ("ppo 4x84x84", ppo_84),
    ]:
        rng = np.random.default_rng(0)
        torch.manual_seed(0)
        # The scripts print their layers' sizes as they build them.
        with contextlib.redirect_stdout(io.StringIO()):
            agent, rollout, minibatch = build(cli.paper_repo, rng)
        params = sum(p.numel() for p in agent.parameters())
        expected = EXPECTED_PARAMS.get(name)
        if expected is not None and params != expected:
            sys.exit(f"{name}: {params} parameters, gbac's has {expected}: not the same network")
        r = median_ms(rollout, cli.rollout_repeats, warmup=5)
        mb = median_ms(minibatch, cli.minibatch_repeats, warmup=2)
        rate = 1024 / ((128 * r + 16 * mb) / 1e3)
        print(f"| {name} | {params:,} | {r:.2f} ms | {mb:.1f} ms | {rate:.0f} |")


if __name__ == "__main__":
    main()
