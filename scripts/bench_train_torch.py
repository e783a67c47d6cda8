#!/usr/bin/env python3
"""Times the training loop of `kitchen-sac bench train` in PyTorch on Gymnasium-Robotics.

The same loop as the Rust bench: FrankaKitchen-v1 with the microwave task and the paper's
episode length and gravity (500 steps, (0, 0, -1)), the paper's networks (512x2), batch 64,
4 gradient updates before every env step, half of each mini-batch from a demonstration store
(phase I of three-phase SAC), the replay buffer pre-filled with random transitions past the
64,000-transition warm-up so that every timed step updates, the stochastic policy acting. The
update is `bench_update_torch.py`'s. Prints env steps/s and where the time goes (physics,
updates, buffer sampling, acting, records), for one process with THREADS torch threads; run two
processes at once (one thread each, `taskset -c 0` / `-c 1`) for the side-by-side layout.

    python3 -m venv V && V/bin/pip install torch gymnasium-robotics==1.4.2 mujoco==3.3.7
    V/bin/python scripts/bench_train_torch.py --threads 1 --steps 200
"""
import argparse
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_update_torch import networks, sac_step  # noqa: E402


def make_env(steps):
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make("FrankaKitchen-v1", tasks_to_complete=["microwave"], max_episode_steps=steps)
    # The paper's code ran with gravity (0, 0, -1).
    env.unwrapped.model.opt.gravity[:] = [0.0, 0.0, -1.0]
    return env


def observation(obs):
    # The paper's observation: the 59 robot and object values, then the task's achieved and
    # desired goal (microwave: one joint each), 61 values; the bench's sizes use 63 (two-joint
    # tasks) in bench update, here the true size of the microwave task.
    return np.concatenate([obs["observation"], obs["achieved_goal"]["microwave"], obs["desired_goal"]["microwave"]]).astype(np.float32)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    env = make_env(args.steps + 1)
    obs, _ = env.reset(seed=0)
    s = observation(obs)
    obs_size, act_size, hidden, batch = s.size, 9, [512, 512], 64
    nets = networks(obs_size, act_size, hidden)
    actor = nets[0]

    # Expert store past the warm-up (random values: they do not change the cost) and an agent
    # store of the buffer's capacity.
    expert_n, capacity = 64_000 + batch, 1_000_000
    expert = [torch.from_numpy(rng.uniform(-1, 1, (expert_n, k)).astype(np.float32)) for k in (obs_size, act_size, 1, obs_size, 1)]
    agent = [np.zeros((capacity, k), np.float32) for k in (obs_size, act_size, 1, obs_size, 1)]
    agent_n = 0

    def sample():
        half = batch // 2
        ei = torch.randint(0, expert_n, (half,))
        ai = rng.integers(0, agent_n, batch - half)
        parts = [torch.cat([e[ei], torch.from_numpy(a[ai])]) for e, a in zip(expert, agent)]
        return parts

    def update(parts):
        critic_loss, actor_loss = sac_step(*nets, *parts)
        return critic_loss.item(), actor_loss.item()

    times = dict(physics=0.0, updates=0.0, sampling=0.0, acting=0.0, records=0.0)
    records = []
    start = time.perf_counter()
    for step in range(args.steps):
        if agent_n > 0:
            for _ in range(4):
                t0 = time.perf_counter()
                parts = sample()
                t1 = time.perf_counter()
                losses = update(parts)
                t2 = time.perf_counter()
                records.append(losses)
                times["sampling"] += t1 - t0
                times["updates"] += t2 - t1
                times["records"] += time.perf_counter() - t2
        t0 = time.perf_counter()
        with torch.no_grad():
            a, _ = actor.sample(torch.from_numpy(s).unsqueeze(0))
        action = a[0].numpy()
        t1 = time.perf_counter()
        obs, reward, terminated, truncated, _ = env.step(action)
        t2 = time.perf_counter()
        s2 = observation(obs)
        for store, value in zip(agent, (s, action, [reward], s2, [0.0 if terminated else 1.0])):
            store[agent_n] = value
        agent_n += 1
        s = s2
        times["acting"] += t1 - t0
        times["physics"] += t2 - t1
        times["records"] += time.perf_counter() - t2
    seconds = time.perf_counter() - start
    print(f"torch {torch.__version__}, {args.threads} thread(s): {args.steps / seconds:.1f} env steps/s, "
          f"{len(records) / seconds:.1f} updates/s, {args.steps} steps in {seconds:.1f} s")
    other = seconds - sum(times.values())
    print("  time per env step: " + ", ".join(f"{k} {1e3 * v / args.steps:.2f} ms ({100 * v / seconds:.0f} %)" for k, v in times.items())
          + f", other {1e3 * other / args.steps:.2f} ms ({100 * other / seconds:.0f} %)")


if __name__ == "__main__":
    main()
