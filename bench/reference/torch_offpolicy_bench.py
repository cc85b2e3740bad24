#!/usr/bin/python3
"""PyTorch reference for cosafe-bench's off-policy update cases (one thread).

  BM_SacUpdate  obs 8, action 2, actor and twin critics [256, 256] relu,
                Polyak target update tau = 0.005, automatic entropy tuning,
                batch 256 (items = updates). The update is Stable-Baselines3's
                SAC.train step written out: actor sample + log-prob, entropy
                coefficient loss and step, target with the target critics,
                critic loss and step, actor loss through the critics and step,
                Polyak update.
  BM_DqnUpdate  obs 4, 4 actions, [256, 256] relu, batch 64, double DQN
                target, Huber (smooth L1) loss, grad-norm clip 10, Adam
                (items = updates).

Each iteration includes drawing the minibatch from a 10,000-transition
replay buffer of random data, as the C++ side does. Prints one line per case:
name, items/s (CPU time, like Google Benchmark's default), items/s (wall
time) and the time per iteration. Choose the OpenBLAS kernel with
OPENBLAS_CORETYPE; --config prints it.
Usage: /usr/bin/python3 bench/reference/torch_offpolicy_bench.py [--min-time S] [--filter REGEX]
"""
import argparse
import os
import re
import time

import torch
import torch.nn.functional as F

torch.set_num_threads(1)
torch.set_num_interop_threads(1)

FILL = 10000


def mlp(widths):
    layers = []
    for i in range(len(widths) - 1):
        layers.append(torch.nn.Linear(widths[i], widths[i + 1]))
        if i + 2 < len(widths):
            layers.append(torch.nn.ReLU())
    return torch.nn.Sequential(*layers)


def run(fn, items_per_iter, min_time):
    for _ in range(10):  # warm-up
        fn()
    iters = 0
    c0, w0 = time.process_time(), time.perf_counter()
    while True:
        for _ in range(5):
            fn()
        iters += 5
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        if cpu >= min_time:
            break
    return iters * items_per_iter / cpu, iters * items_per_iter / wall, cpu / iters


class Buffer:
    def __init__(self, obs_dim, act_dim, discrete=False, n_actions=0):
        self.obs = torch.randn(FILL, obs_dim)
        self.next_obs = torch.randn(FILL, obs_dim)
        if discrete:
            self.actions = torch.randint(0, n_actions, (FILL, 1))
        else:
            self.actions = torch.rand(FILL, act_dim) * 2 - 1
        self.rewards = torch.randn(FILL, 1)
        self.dones = (torch.rand(FILL, 1) < 0.01).float()

    def sample(self, batch):
        i = torch.randint(0, FILL, (batch,))
        return self.obs[i], self.actions[i], self.rewards[i], self.next_obs[i], self.dones[i]


class SacActor(torch.nn.Module):
    def __init__(self, obs_dim, act_dim):
        super().__init__()
        self.latent = torch.nn.Sequential(torch.nn.Linear(obs_dim, 256), torch.nn.ReLU(),
                                          torch.nn.Linear(256, 256), torch.nn.ReLU())
        self.mu = torch.nn.Linear(256, act_dim)
        self.log_std = torch.nn.Linear(256, act_dim)

    def action_log_prob(self, obs):
        h = self.latent(obs)
        mean = self.mu(h)
        log_std = torch.clamp(self.log_std(h), -20, 2)
        std = log_std.exp()
        u = mean + std * torch.randn_like(mean)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * torch.log(torch.tensor(2 * torch.pi))).sum(1)
        logp = logp - torch.log(1 - a ** 2 + 1e-6).sum(1)
        return a, logp


def bm_sac_update():
    torch.manual_seed(0)
    obs_dim, act_dim, batch, tau, gamma = 8, 2, 256, 0.005, 0.99
    buf = Buffer(obs_dim, act_dim)
    actor = SacActor(obs_dim, act_dim)
    critics = [mlp([obs_dim + act_dim, 256, 256, 1]) for _ in range(2)]
    targets = [mlp([obs_dim + act_dim, 256, 256, 1]) for _ in range(2)]
    for c, t in zip(critics, targets):
        t.load_state_dict(c.state_dict())
        t.requires_grad_(False)
    critic_params = [p for c in critics for p in c.parameters()]
    actor_opt = torch.optim.Adam(actor.parameters(), lr=3e-4)
    critic_opt = torch.optim.Adam(critic_params, lr=3e-4)
    log_ent_coef = torch.zeros(1, requires_grad=True)
    ent_opt = torch.optim.Adam([log_ent_coef], lr=3e-4)
    target_entropy = -float(act_dim)

    def step():
        obs, actions, rewards, next_obs, dones = buf.sample(batch)
        actions_pi, log_prob = actor.action_log_prob(obs)
        log_prob = log_prob.reshape(-1, 1)
        ent_coef = torch.exp(log_ent_coef.detach())
        ent_loss = -(log_ent_coef * (log_prob + target_entropy).detach()).mean()
        ent_opt.zero_grad()
        ent_loss.backward()
        ent_opt.step()
        with torch.no_grad():
            next_a, next_logp = actor.action_log_prob(next_obs)
            sa_next = torch.cat([next_obs, next_a], 1)
            next_q = torch.min(targets[0](sa_next), targets[1](sa_next))
            next_q = next_q - ent_coef * next_logp.reshape(-1, 1)
            target_q = rewards + (1 - dones) * gamma * next_q
        sa = torch.cat([obs, actions], 1)
        critic_loss = 0.5 * sum(F.mse_loss(c(sa), target_q) for c in critics)
        critic_opt.zero_grad()
        critic_loss.backward()
        critic_opt.step()
        sa_pi = torch.cat([obs, actions_pi], 1)
        min_q = torch.min(critics[0](sa_pi), critics[1](sa_pi))
        actor_loss = (ent_coef * log_prob - min_q).mean()
        actor_opt.zero_grad()
        actor_loss.backward()
        actor_opt.step()
        with torch.no_grad():
            for c, t in zip(critics, targets):
                for p, tp in zip(c.parameters(), t.parameters()):
                    tp.mul_(1 - tau).add_(p, alpha=tau)

    return step, 1


def bm_dqn_update():
    torch.manual_seed(1)
    obs_dim, n_actions, batch, gamma = 4, 4, 64, 0.99
    buf = Buffer(obs_dim, 1, discrete=True, n_actions=n_actions)
    q_net = mlp([obs_dim, 256, 256, n_actions])
    q_target = mlp([obs_dim, 256, 256, n_actions])
    q_target.load_state_dict(q_net.state_dict())
    q_target.requires_grad_(False)
    opt = torch.optim.Adam(q_net.parameters(), lr=1e-4)

    def step():
        obs, actions, rewards, next_obs, dones = buf.sample(batch)
        with torch.no_grad():
            next_a = q_net(next_obs).argmax(1, keepdim=True)
            next_q = q_target(next_obs).gather(1, next_a)
            target_q = rewards + (1 - dones) * gamma * next_q
        q = q_net(obs).gather(1, actions.long())
        loss = F.smooth_l1_loss(q, target_q)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(q_net.parameters(), 10.0)
        opt.step()

    return step, 1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--min-time", type=float, default=2.0)
    ap.add_argument("--filter", default=".")
    ap.add_argument("--config", action="store_true", help="print torch/BLAS configuration")
    args = ap.parse_args()
    if args.config:
        print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
              f"OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(auto)')}")
        try:
            import ctypes
            lib = ctypes.CDLL("libblas.so.3")
            lib.openblas_get_config.restype = ctypes.c_char_p
            lib.openblas_get_corename.restype = ctypes.c_char_p
            print(f"openblas: {lib.openblas_get_config().decode()} "
                  f"core={lib.openblas_get_corename().decode()}")
        except (OSError, AttributeError) as e:
            print(f"openblas: not identified ({e})")
    cases = [("BM_SacUpdate", bm_sac_update), ("BM_DqnUpdate", bm_dqn_update)]
    for name, make in cases:
        if not re.search(args.filter, name):
            continue
        fn, items = make()
        cpu_rate, wall_rate, sec = run(fn, items, args.min_time)
        print(f"{name:<20} {cpu_rate:>14.1f} items/s(cpu) {wall_rate:>14.1f} items/s(wall) "
              f"{sec * 1e6:>10.1f} us/iter", flush=True)


if __name__ == "__main__":
    main()
