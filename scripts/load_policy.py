#!/usr/bin/env python3
"""Loads a policy that kitchen-sac saved and computes its actions, with numpy and safetensors only.

A run folder (results/<sweep>/<task>/<method>/seed-<k>/) holds policy/policy.json (the card: what the
observation holds, the action bounds, the network sizes) and policy/actor.safetensors (f32 tensors,
weights as torch.nn.Linear stores them: (out_features, in_features), y = x W^T + b). The deterministic
action is tanh(mean(x)), with ReLU after every layer of the trunk.

    pip install numpy safetensors
    python scripts/load_policy.py results/results/microwave/three-phase/seed-0          # the card
    python scripts/load_policy.py RUN_DIR --observations obs.csv --out actions.csv    # one row each

In PyTorch the same tensors load with safetensors.torch.load_file into nn.Linear layers.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
from safetensors import safe_open

FORMAT = "kitchen-sac policy 1"


class Policy:
    def __init__(self, folder):
        folder = Path(folder)
        if not (folder / "policy.json").exists():
            folder = folder / "policy"
        card_path = folder / "policy.json"
        if not card_path.exists():
            sys.exit(f"{card_path}: no saved policy (expected a run folder whose policy/ holds policy.json)")
        self.card = json.loads(card_path.read_text())
        if self.card.get("format") != FORMAT:
            sys.exit(f"{card_path}: format {self.card.get('format')!r}; expected {FORMAT!r}")
        actor_path = folder / self.card["actor"]["file"]
        with safe_open(actor_path, framework="np") as f:
            saved_at = (f.metadata() or {}).get("after_episode")
            if saved_at != str(self.card["after_episode"]):
                sys.exit(f"{actor_path}: saved after episode {saved_at}, the card says {self.card['after_episode']}")
            tensors = {name: f.get_tensor(name) for name in f.keys()}
        layers = len(self.card["actor"]["hidden"])
        self.trunk = [(tensors[f"trunk.{i}.weight"], tensors[f"trunk.{i}.bias"]) for i in range(layers)]
        self.mean = (tensors["mean.weight"], tensors["mean.bias"])
        if self.trunk[0][0].shape[1] != self.card["observation"]["size"]:
            sys.exit(f"{actor_path}: trunk.0.weight is {self.trunk[0][0].shape}, the card's observation has {self.card['observation']['size']} values")

    def act(self, observations):
        """Deterministic actions for one observation (a vector) or a batch (rows), in f32."""
        x = np.asarray(observations, dtype=np.float32)
        for weight, bias in self.trunk:
            x = np.maximum(x @ weight.T + bias, 0.0)
        weight, bias = self.mean
        return np.tanh(x @ weight.T + bias)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", help="a run folder, or its policy/ folder")
    parser.add_argument("--observations", help="CSV file, one observation per row (no header)")
    parser.add_argument("--out", help="CSV file for the actions (default: standard output)")
    args = parser.parse_args()
    policy = Policy(args.run_dir)
    if args.observations is None:
        card = policy.card
        print(f"{card['task']} / {card['method']} / seed {card['seed']}, saved after episode {card['after_episode']} ({card['env_steps']} env steps)")
        for part in card["observation"]["parts"]:
            print(f"  observation: {part['size']:3d}  {part['name']}")
        print(f"  action: {card['action']['size']} values in [{card['action']['low']}, {card['action']['high']}]")
        print("  action for the zero observation:", np.array2string(policy.act(np.zeros(card["observation"]["size"])), precision=4))
        return
    observations = np.loadtxt(args.observations, delimiter=",", ndmin=2)
    actions = policy.act(observations)
    if args.out:
        np.savetxt(args.out, actions, delimiter=",", fmt="%.9g")
    else:
        np.savetxt(sys.stdout, actions, delimiter=",", fmt="%.9g")


if __name__ == "__main__":
    main()
