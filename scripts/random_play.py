"""Random play on an ALE game: the floor a trained agent's test average is read against.

Usage (on gbac's own Python, which the examples set up on first use):

    ~/.cache/gbac/python/bin/python scripts/random_play.py SpaceInvadersNoFrameskip-v4 \
        --episodes 100 --seed 1

The game runs in gbac's own Atari stack, the one its training and tests use: the worker's
game (no-op reset of 1..=30 no-ops, max-and-skip over 4 frames) under the worker's Python
reference of the wrappers above it (episodic life, fire reset), which gbac's tests hold
equal to the Rust stack frame for frame. Each agent step takes a uniformly random action;
an episode is a whole game (all lives), scored by its unclipped game score, as the test
protocol scores it. Prints the mean and standard deviation over the episodes.
"""

import argparse
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "crates/gbac-gym/python"))
from gbac_worker import ReferenceAtari, make_game  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env_id", help="a NoFrameskip-v4 id, e.g. SpaceInvadersNoFrameskip-v4")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")

    env = ReferenceAtari(make_game({"backend": "gymnasium", "kind": "atari", "id": args.env_id}))
    actions = env.game.action["discrete"]
    rng = np.random.default_rng(args.seed)
    env.reset(args.seed)
    returns = []
    while len(returns) < args.episodes:
        episode = env.step(int(rng.integers(actions)))[3]
        if episode is not None:
            returns.append(episode[0])
    r = np.array(returns)
    print(
        f"{args.env_id}: {args.episodes} episodes of random play, seed {args.seed}: "
        f"{r.mean():.2f} +- {r.std():.2f} (min {r.min():.0f}, max {r.max():.0f})"
    )


if __name__ == "__main__":
    main()
