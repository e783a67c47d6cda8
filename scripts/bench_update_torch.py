#!/usr/bin/env python3
"""Times the SAC gradient update of `kitchen-sac bench update` in PyTorch on the CPU.

Same networks (actor obs->512->512->(mean, log_std) 9; two critics obs+9->512->512->1, ReLU),
same batch (64), same step: target from the target critics and a fresh policy sample, critic
loss mse(q1,y)+mse(q2,y) with one Adam, actor loss mean(alpha*logp - min q) with another, fixed
alpha 0.1, rewards x100, the paper's state/action augmentation, soft update tau=0.005.

    python3 -m venv V && V/bin/pip install torch
    V/bin/python scripts/bench_update_torch.py --threads 1,2 --updates 200
"""
import argparse
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


def mlp(sizes):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i + 2 < len(sizes):
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    def __init__(self, obs, act, hidden):
        super().__init__()
        self.trunk = nn.Sequential(mlp([obs] + hidden), nn.ReLU())
        self.mean = nn.Linear(hidden[-1], act)
        self.log_std = nn.Linear(hidden[-1], act)

    def sample(self, s):
        h = self.trunk(s)
        mean, log_std = self.mean(h), self.log_std(h).clamp(-20, 2)
        eps = torch.randn_like(mean)
        u = mean + log_std.exp() * eps
        a = torch.tanh(u)
        logp = (-0.5 * eps.pow(2) - log_std - 0.9189385332046727 - torch.log(1 - a.pow(2) + 1e-6)).sum(1, keepdim=True)
        return a, logp


class Twin(nn.Module):
    def __init__(self, obs, act, hidden):
        super().__init__()
        self.q1, self.q2 = mlp([obs + act] + hidden + [1]), mlp([obs + act] + hidden + [1])

    def forward(self, s, a):
        x = torch.cat([s, a], 1)
        return self.q1(x), self.q2(x)


def augment(x):
    return x + torch.randn_like(x) * (0.1 * x.abs().mean())


def sac_step(actor, critic, target, actor_opt, critic_opt, s, a, r, s2, m, alpha=0.1, gamma=0.99, tau=0.005):
    """One gradient step on a sampled batch, as `Sac::update`: augmentation, rewards x100, the
    critics, the actor, the soft target update. Returns the critic and actor losses."""
    s, a, r = augment(s), augment(a), r * 100
    with torch.no_grad():
        a2, logp2 = actor.sample(s2)
        q1t, q2t = target(s2, a2)
        y = r + m * gamma * (torch.min(q1t, q2t) - alpha * logp2)
    q1, q2 = critic(s, a)
    critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
    critic_opt.zero_grad()
    critic_loss.backward()
    critic_opt.step()
    pi, logp = actor.sample(s)
    q1p, q2p = critic(s, pi)
    actor_loss = (alpha * logp - torch.min(q1p, q2p)).mean()
    actor_opt.zero_grad()
    actor_loss.backward()
    actor_opt.step()
    with torch.no_grad():
        for t, p in zip(target.parameters(), critic.parameters()):
            t.mul_(1 - tau).add_(p, alpha=tau)
    return critic_loss, actor_loss


def networks(obs, act, hidden):
    """Actor, critics, target critics and the two Adam optimisers of the paper (lr 1e-4)."""
    actor, critic, target = Actor(obs, act, hidden), Twin(obs, act, hidden), Twin(obs, act, hidden)
    target.load_state_dict(critic.state_dict())
    return actor, critic, target, torch.optim.Adam(actor.parameters(), lr=1e-4), torch.optim.Adam(critic.parameters(), lr=1e-4)


def bench(threads, updates, warmup, obs=63, act=9, hidden=(512, 512), batch=64):
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    nets = networks(obs, act, list(hidden))
    n = 10_000
    S, A, S2 = torch.rand(n, obs) * 2 - 1, torch.rand(n, act) * 2 - 1, torch.rand(n, obs) * 2 - 1
    R = (torch.rand(n, 1) < 0.1).float()
    M = 1 - R

    def update():
        idx = torch.randint(0, n, (batch,))
        sac_step(*nets, S[idx], A[idx], R[idx], S2[idx], M[idx])

    for _ in range(warmup):
        update()
    start = time.perf_counter()
    for _ in range(updates):
        update()
    return updates / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=20)
    args = parser.parse_args()
    print(f"torch {torch.__version__}")
    print("threads  updates/s")
    for threads in [int(t) for t in args.threads.split(",")]:
        print(f"{threads:>7}  {bench(threads, args.updates, args.warmup):>9.1f}")


if __name__ == "__main__":
    main()
