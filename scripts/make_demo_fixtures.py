"""Writes the demonstration fixtures of tests/fixtures/demos from one expert episode.

Usage: make_demo_fixtures.py EXPERT_MAIN_DATA_HDF5 OUT_DIR

Every file is written with h5py / numpy in the layout the real datasets use (see
the module docs of src/demos), so the Rust readers are tested against those layouts, not
against our own writer. The expert episode is read with h5py, which also checks that our Minari
files open in Python.
"""

import json
import os
import struct
import sys

import h5py
import numpy as np

# kitchen_env.py's init_qpos (the reset state).
INIT_QPOS = [
    1.48388023e-01, -1.76848573e00, 1.84390296e00, -2.47685760e00, 2.60252026e-01, 7.12533105e-01,
    1.59515394e00, 4.79267505e-02, 3.71350919e-02, -2.66279850e-04, -5.18043486e-05, 3.12877220e-05,
    -4.51199853e-05, -3.90842156e-06, -4.22629655e-05, 6.28065475e-05, 4.04984708e-05, 4.62730939e-04,
    -2.26906415e-04, -4.65501369e-04, -6.44129196e-03, -1.77048263e-03, 1.08009684e-03, -2.69397440e-01,
    3.50383255e-01, 1.61944683e00, 1.00618764e00, 4.06395120e-03, -6.62095997e-03, -2.68278933e-04,
]
NQ, NV, NU = 30, 29, 9
MICROWAVE_GOAL = [-0.75]
KETTLE_GOAL = [-0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06]


def read_expert(path):
    with h5py.File(path, "r") as f:
        ep = f["episode_0"]
        return {
            "observation": ep["observations/observation"][()],
            "achieved": ep["observations/achieved_goal/microwave"][()],
            "desired": ep["observations/desired_goal/microwave"][()],
            "actions": ep["actions"][()],
            "rewards": ep["rewards"][()],
            "terminations": ep["terminations"][()],
        }


def write_minari(expert, out):
    """A D4RL/kitchen-v2-style dataset: four tasks per episode; episode 1 never opens the microwave."""
    data = os.path.join(out, "minari", "data")
    os.makedirs(data, exist_ok=True)
    steps = len(expert["actions"])
    with h5py.File(os.path.join(data, "main_data.hdf5"), "w") as f:
        episodes = []
        # Episode 0: the expert's microwave episode, then 3 more steps (the dataset goes on to
        # other tasks); the reader must stop at the completing step.
        extra = 3
        obs = np.concatenate([expert["observation"], np.repeat(expert["observation"][-1:], extra, axis=0)])
        microwave = np.concatenate([expert["achieved"], np.repeat(expert["achieved"][-1:], extra, axis=0)])
        actions = np.concatenate([expert["actions"], np.zeros((extra, 9))])
        episodes.append((obs, microwave, actions))
        # Episode 1: five steps that leave the microwave shut.
        episodes.append((np.tile(expert["observation"][:1], (6, 1)), np.zeros((6, 1)), np.full((5, 9), 0.25)))
        for i, (obs, microwave, actions) in enumerate(episodes):
            g = f.create_group(f"episode_{i}")
            g.attrs["id"] = i
            g.attrs["total_steps"] = len(actions)
            g.attrs["seed"] = 100 + i
            rows = len(obs)
            g["observations/observation"] = obs
            kettle = np.tile(np.array(INIT_QPOS[23:30]), (rows, 1))
            g["observations/achieved_goal/microwave"] = microwave
            g["observations/achieved_goal/kettle"] = kettle
            g["observations/achieved_goal/light switch"] = np.zeros((rows, 2))
            g["observations/achieved_goal/slide cabinet"] = np.zeros((rows, 1))
            g["observations/desired_goal/microwave"] = np.tile(MICROWAVE_GOAL, (rows, 1))
            g["observations/desired_goal/kettle"] = np.tile(KETTLE_GOAL, (rows, 1))
            g["observations/desired_goal/light switch"] = np.tile([-0.69, -0.05], (rows, 1))
            g["observations/desired_goal/slide cabinet"] = np.tile([0.37], (rows, 1))
            g["actions"] = actions
            g["rewards"] = np.arange(len(actions), dtype=np.float64) / 100.0
            g["terminations"] = np.zeros(len(actions), dtype=bool)
            truncations = np.zeros(len(actions), dtype=bool)
            truncations[-1] = True
            g["truncations"] = truncations
        total = sum(len(a) for _, _, a in episodes)
    box = lambda n: {"type": "Box", "dtype": "float64", "shape": [n], "low": [-1e9] * n, "high": [1e9] * n}
    metadata = {
        "dataset_id": "D4RL/kitchen/fixture-v2",
        "total_episodes": 2,
        "total_steps": total,
        "data_format": "hdf5",
        "observation_space": {"type": "Dict", "subspaces": {"observation": box(59)}},
        "action_space": box(9),
        "env_spec": json.dumps({"id": "FrankaKitchen-v1", "kwargs": {"tasks_to_complete": ["microwave", "kettle", "light switch", "slide cabinet"]}}),
    }
    with open(os.path.join(data, "metadata.json"), "w") as f:
        json.dump(metadata, f, indent=1)
    print(f"minari: 2 episodes; episode 0 completes microwave after {steps} steps")


def d4rl_observation(obs59):
    """D4RL's 60 values: robot qpos 9, object qpos 21, goal 30 (qpos indexing)."""
    goal = np.zeros(30)
    goal[22] = MICROWAVE_GOAL[0]
    return np.concatenate([obs59[:9], obs59[18:39], goal])


def write_d4rl(expert, out):
    """Flat arrays, gzip-compressed: the expert episode (terminal at its end), then 4 steps that time out."""
    obs = np.array([d4rl_observation(o) for o in expert["observation"][:-1]] + [d4rl_observation(expert["observation"][0])] * 4, dtype=np.float32)
    actions = np.concatenate([expert["actions"], np.zeros((4, 9))]).astype(np.float32)
    n = len(actions)
    terminals = np.zeros(n, dtype=bool)
    terminals[len(expert["actions"]) - 1] = True
    timeouts = np.zeros(n, dtype=bool)
    timeouts[-1] = True
    with h5py.File(os.path.join(out, "d4rl_kitchen.hdf5"), "w") as f:
        for name, value in [("observations", obs), ("actions", actions), ("rewards", np.zeros(n, dtype=np.float32)),
                            ("terminals", terminals), ("timeouts", timeouts)]:
            f.create_dataset(name, data=value, compression="gzip")
        f.create_dataset("infos/qpos", data=np.zeros((n, 30), dtype=np.float32), compression="gzip")
    # A file with a 59-wide observation: the wrong width for D4RL.
    with h5py.File(os.path.join(out, "d4rl_wrong_width.hdf5"), "w") as f:
        f["observations"] = obs[:, :59]
        f["actions"] = actions
        f["terminals"] = terminals
    print(f"d4rl: {n} rows, 2 episodes")


def write_npz(expert, out):
    """The paper's buffer: the expert episode (done at its end), then 3 transitions cut by the time limit."""
    full = np.concatenate([expert["observation"], expert["achieved"], expert["desired"]], axis=1)
    state, next_state = full[:-1], full[1:]
    action, reward = expert["actions"], expert["rewards"]
    done = expert["terminations"].astype(np.float64)
    tail = np.tile(full[:1], (4, 1)) + np.arange(4)[:, None] * 1e-3
    state = np.concatenate([state, tail[:-1]])
    next_state = np.concatenate([next_state, tail[1:]])
    action = np.concatenate([action, np.full((3, 9), -0.5)])
    reward = np.concatenate([reward, np.zeros(3)])
    done = np.concatenate([done, np.zeros(3)])
    np.savez(os.path.join(out, "human_memory_microwave.npz"), state=state, action=action, reward=reward, next_state=next_state, done=done)
    bad = action.copy()
    bad[2, 4] = np.nan
    np.savez(os.path.join(out, "human_memory_nan.npz"), state=state, action=bad, reward=reward, next_state=next_state, done=done)
    print(f"npz: {len(state)} transitions")


def write_mjl(expert, out):
    """A Relay log: INIT_QPOS at rest, then each step's control (the environment's target)
    held for 40 records of 0.002 s."""
    nmocap, nsensor, nuser = 2, 3, 0
    name = b"kitchen_relax"
    header = struct.pack("<7i", NQ, NV, NU, nmocap, nsensor, nuser, len(name)) + name
    obs = expert["observation"]
    records = []
    qpos = np.array(INIT_QPOS)
    qvel = np.zeros(NV)
    for t, action in enumerate(expert["actions"]):
        ctrl = obs[t, :9] + 2.0 * np.clip(action, -1, 1) * 0.08
        for j in range(40):
            time = (40 * t + j) * 0.002
            record = np.concatenate([[time], qpos, qvel, ctrl, np.zeros(7 * nmocap), np.zeros(nsensor)])
            records.append(record)
    body = np.array(records, dtype="<f4").tobytes()
    with open(os.path.join(out, "microwave.mjl"), "wb") as f:
        f.write(header + body)
    with open(os.path.join(out, "truncated.mjl"), "wb") as f:
        # 100 whole records and most of the next one.
        f.write(header + body[: 4 * 86 * 100 + 300])
    print(f"mjl: {len(records)} records of {1 + NQ + NV + NU + 7 * nmocap + nsensor} values")


def main():
    expert = read_expert(sys.argv[1])
    out = sys.argv[2]
    os.makedirs(out, exist_ok=True)
    write_minari(expert, out)
    write_d4rl(expert, out)
    write_npz(expert, out)
    write_mjl(expert, out)
    # The expert's own actions, for the tests to compare replays with.
    np.savetxt(os.path.join(out, "expert_actions.csv"), expert["actions"], delimiter=",", fmt="%.17g")
    with open(os.path.join(out, "truncated.hdf5"), "wb") as f, open(os.path.join(out, "d4rl_kitchen.hdf5"), "rb") as g:
        content = g.read()
        f.write(content[: len(content) // 2])


if __name__ == "__main__":
    main()
