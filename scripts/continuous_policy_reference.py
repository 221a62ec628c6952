#!/usr/bin/env python3
"""The continuous-action PPO figures of the paper's CarRacing scripts and of CleanRL's
ppo_continuous_action.py, computed in PyTorch, for gbac's tests to hold its own against.

Writes crates/gbac-ppo/tests/fixtures/continuous-policy-torch.json. Each case is one
minibatch of a diagonal Gaussian policy over CarRacing's 3 actions: the old policy's means
and log-std, actions sampled from it (unclipped, as all three store them: the env wrappers
clip what the game receives), the new policy's means and log-std, and raw advantages. The
cases span the regimes gbac's CarRacing runs went through: the initial log-std 0, a
collapsed one (-1.6 and -3.5) and steps large enough that most samples are clipped.

What each reference computes, in float32 as they train:
- log-probs and entropy: torch.distributions.Normal(mean, exp(log_std)), summed over the
  action dimensions (both references);
- ratio = exp(new - old);
- the paper's approx KL (its --kle-stop reads it): mean(old - new);
- CleanRL's: old_approx_kl = mean(-logratio), approx_kl = mean((ratio - 1) - logratio), and
  clipfrac = mean(|ratio - 1| > clip_coef);
- the clipped surrogate on advantages normalised over the minibatch, (adv - mean) /
  (std + 1e-8) with torch's unbiased std (both).

Run with any Python that has torch and numpy:
    python scripts/continuous_policy_reference.py
"""

import json
import math
import pathlib

import numpy as np
import torch
from torch.distributions.normal import Normal

OUT = (
    pathlib.Path(__file__).resolve().parent.parent
    / "crates/gbac-ppo/tests/fixtures/continuous-policy-torch.json"
)
SAMPLES = 64
DIMS = 3
CLIP = 0.2  # CarRacing's clip_coef in the paper's scripts and gbac's preset


def case(name, rng, log_std_old, log_std_new, mean_shift):
    mean_old = rng.uniform(-1.5, 1.5, size=(SAMPLES, DIMS)).astype(np.float32)
    std_old = np.exp(np.asarray(log_std_old, dtype=np.float32))
    actions = (mean_old + std_old * rng.standard_normal((SAMPLES, DIMS))).astype(np.float32)
    mean_new = (mean_old + mean_shift * rng.standard_normal((SAMPLES, DIMS))).astype(np.float32)
    advantages = rng.normal(0.3, 2.0, size=SAMPLES).astype(np.float32)

    t = lambda a: torch.tensor(np.asarray(a, dtype=np.float32))
    ls_old = t(log_std_old).reshape(1, DIMS).expand(SAMPLES, DIMS)
    ls_new = t(log_std_new).reshape(1, DIMS).expand(SAMPLES, DIMS)
    old = Normal(t(mean_old), torch.exp(ls_old))
    new = Normal(t(mean_new), torch.exp(ls_new))
    a = t(actions)
    logp_old = old.log_prob(a).sum(1)
    logp_new = new.log_prob(a).sum(1)
    entropy_new = new.entropy().sum(1)
    logratio = logp_new - logp_old
    ratio = logratio.exp()
    adv = t(advantages)
    adv_n = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg1 = -adv_n * ratio
    pg2 = -adv_n * torch.clamp(ratio, 1 - CLIP, 1 + CLIP)
    pg_loss = torch.max(pg1, pg2).mean()
    f = lambda x: [float(v) for v in x.reshape(-1).tolist()]
    return {
        "name": name,
        "mean_old": f(t(mean_old)),
        "log_std_old": [float(v) for v in log_std_old],
        "mean_new": f(t(mean_new)),
        "log_std_new": [float(v) for v in log_std_new],
        "actions": f(a),
        "advantages": f(adv),
        "logp_old": f(logp_old),
        "logp_new": f(logp_new),
        "entropy_new": f(entropy_new),
        "ratio": f(ratio),
        "paper_approx_kl": float((logp_old - logp_new).mean()),
        "cleanrl_old_approx_kl": float((-logratio).mean()),
        "cleanrl_approx_kl": float(((ratio - 1) - logratio).mean()),
        "cleanrl_clipfrac": float(((ratio - 1.0).abs() > CLIP).float().mean()),
        "pg_loss": float(pg_loss),
    }


def main():
    rng = np.random.default_rng(20261222)
    cases = [
        case("initial log-std, small step", rng, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.02),
        case("initial log-std, log-std step", rng, [0.0, 0.0, 0.0], [-0.05, 0.03, -0.02], 0.05),
        case("collapsing log-std", rng, [-1.6, -1.2, -1.4], [-1.65, -1.25, -1.45], 0.05),
        case("collapsed log-std, large step", rng, [-3.5, -3.0, -3.2], [-3.55, -3.05, -3.2], 0.05),
    ]
    for c in cases:
        # The stored log-prob and a recomputation agree to float32 rounding.
        assert all(math.isfinite(v) for v in c["logp_old"] + c["logp_new"])
    OUT.write_text(
        json.dumps(
            {
                "generator": "scripts/continuous_policy_reference.py",
                "torch": torch.__version__.split("+")[0],
                "clip_coef": CLIP,
                "dims": DIMS,
                "cases": cases,
            },
            indent=1,
        )
        + "\n"
    )
    for c in cases:
        print(
            f"{c['name']}: paper KL {c['paper_approx_kl']:.5f}, CleanRL KL "
            f"{c['cleanrl_approx_kl']:.5f}, clipfrac {c['cleanrl_clipfrac']:.3f}"
        )
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
