"""Random play on an ALE game: the floor a trained agent's test average is read against.

Usage (on gbac's own Python, which the examples set up on first use):

    ~/.cache/gbac/python/bin/python scripts/random_play.py SpaceInvadersNoFrameskip-v4 \
        --episodes 100 --seed 1

Each episode is a whole game (all lives), as the test protocol scores it: up to 30 no-ops
after the reset (1..=30, drawn uniformly, as the noop-reset wrapper does), then a uniformly
random action held for 4 frames (the max-and-skip wrapper's frame skip) until the game ends.
Prints the mean and standard deviation of the episodes' returns (unclipped game score).
"""

import argparse

import ale_py
import gymnasium as gym
import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env_id", help="a NoFrameskip-v4 id, e.g. SpaceInvadersNoFrameskip-v4")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")

    gym.register_envs(ale_py)
    env = gym.make(args.env_id)
    rng = np.random.default_rng(args.seed)
    env.reset(seed=args.seed)
    returns = []
    for episode in range(args.episodes):
        if episode:
            env.reset()
        for _ in range(rng.integers(1, 31)):
            env.step(0)
        total, done = 0.0, False
        while not done:
            action = rng.integers(env.action_space.n)
            for _ in range(4):
                _, reward, terminated, truncated, _ = env.step(action)
                total += reward
                done = terminated or truncated
                if done:
                    break
        returns.append(total)
    r = np.array(returns)
    print(
        f"{args.env_id}: {args.episodes} episodes of random play, seed {args.seed}: "
        f"{r.mean():.2f} +- {r.std():.2f} (min {r.min():.0f}, max {r.max():.0f})"
    )


if __name__ == "__main__":
    main()
