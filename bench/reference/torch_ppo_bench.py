#!/usr/bin/python3
"""PyTorch reference for cosafe-bench's BM_PpoMinibatchUpdate (one thread).

  BM_PpoMinibatchUpdate  separate actor and critic 64 -> [256, 256, 256] tanh,
                         action dim 2 with a state-independent log-std,
                         clipped surrogate + value loss + entropy bonus
                         (ent_coef 0.01, vf_coef 0.5, clip 0.2), advantage
                         normalisation, clip_grad_norm_ 0.5 over all
                         parameters, one Adam step (lr 3e-4, eps 1e-5),
                         minibatch 64 (items = samples). The same arithmetic
                         as SB3's PPO.train inner loop.

Prints the same line format as bench/reference/torch_bench.py (whose run()
and --config it reuses). Usage:
  /usr/bin/python3 bench/reference/torch_ppo_bench.py [--min-time S] [--filter REGEX] [--config]
"""
import argparse
import math
import os
import re
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_bench import mlp, print_config, run  # noqa: E402  (sets one thread too)


def bm_ppo_minibatch_update(batch=64, obs_dim=64, act_dim=2):
    torch.manual_seed(2)
    actor = mlp([obs_dim, 256, 256, 256, act_dim])
    critic = mlp([obs_dim, 256, 256, 256, 1])
    log_std = torch.nn.Parameter(torch.zeros(act_dim))
    params = list(actor.parameters()) + list(critic.parameters()) + [log_std]
    opt = torch.optim.Adam(params, lr=3e-4, eps=1e-5)
    obs = torch.randn(batch, obs_dim)
    actions = torch.randn(batch, act_dim)
    old_log_prob = -2.0 + 0.3 * torch.randn(batch)
    adv_raw = torch.randn(batch)
    returns = torch.randn(batch)
    log2pi = math.log(2 * math.pi)

    def step():
        mean = actor(obs)
        std = log_std.exp()
        log_prob = (-0.5 * ((actions - mean) / std) ** 2 - log_std - 0.5 * log2pi).sum(-1)
        entropy = (log_std + 0.5 * (1.0 + log2pi)).sum().expand(batch)
        adv = (adv_raw - adv_raw.mean()) / (adv_raw.std() + 1e-8)
        ratio = torch.exp(log_prob - old_log_prob)
        policy_loss = -torch.min(adv * ratio, adv * torch.clamp(ratio, 0.8, 1.2)).mean()
        values = critic(obs).flatten()
        value_loss = torch.nn.functional.mse_loss(returns, values)
        loss = policy_loss - 0.01 * entropy.mean() + 0.5 * value_loss
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 0.5)
        opt.step()

    return step, batch


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--min-time", type=float, default=2.0)
    ap.add_argument("--filter", default=".")
    ap.add_argument("--config", action="store_true", help="print torch/BLAS configuration")
    args = ap.parse_args()
    if args.config:
        print_config()
    if not re.search(args.filter, "BM_PpoMinibatchUpdate"):
        return
    fn, items = bm_ppo_minibatch_update()
    cpu_rate, wall_rate, sec = run(fn, items, args.min_time)
    print(f"{'BM_PpoMinibatchUpdate':<20} {cpu_rate:>14.1f} items/s(cpu) {wall_rate:>14.1f} "
          f"items/s(wall) {sec * 1e6:>10.1f} us/iter", flush=True)


if __name__ == "__main__":
    main()
