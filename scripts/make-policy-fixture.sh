#!/usr/bin/env bash
# Regenerates tests/fixtures/policy/: a small saved policy (a short f32 run of three-phase SAC on
# the microwave, 32×32 networks) and the actions scripts/load_policy.py computes with numpy for
# fixed observations, which tests/policy.rs compares with ours. Needs PyPI and a release build;
# the tests do not (the files are committed).
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${FIXTURE_VENV:-${TMPDIR:-/tmp}/kitchen-sac-fixture-venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install -q numpy==2.4.6 safetensors==0.8.0
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cat > "$work/policy-fixture.toml" <<'TOML'
preset = "paper"
tasks = ["microwave"]
seeds = [0]
[env]
max_episode_steps = 60
[sac]
hidden = [32, 32]
warmup_transitions = 100
updates_per_step = 1
[demos]
source = "scripted"
episodes = 4
[methods.three-phase]
phases = [{ episodes = 3, expert_ratio = 0.5 }]
TOML
cargo run --release --quiet -- sweep "$work/policy-fixture.toml" --out "$work/results"
out=tests/fixtures/policy
rm -rf "$out" && mkdir -p "$out"
cp "$work/results/policy-fixture/microwave/three-phase/seed-0/policy/"{policy.json,actor.safetensors} "$out/"
"$venv/bin/python" - "$out/observations.csv" <<'PY'
import sys
import numpy as np
rng = np.random.default_rng(0)
# Eight observations of the card's 61 values: around the kitchen's start state's scale.
np.savetxt(sys.argv[1], rng.normal(0.0, 0.7, size=(8, 61)), delimiter=",", fmt="%.9g")
PY
"$venv/bin/python" scripts/load_policy.py "$out" --observations "$out/observations.csv" --out "$out/actions.csv"
echo "wrote $out"
