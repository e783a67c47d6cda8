#!/usr/bin/env bash
# Regenerates tests/fixtures/demos/: small files in the exact Minari, D4RL, paper `.npz` and
# Relay `.mjl` layouts, written with h5py and numpy (not by our own writers), from one episode
# of our scripted expert. Needs PyPI and a release build; the tests do not (the files are
# committed).
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${FIXTURE_VENV:-${TMPDIR:-/tmp}/kitchen-sac-fixture-venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q h5py==3.16.0 numpy==2.4.6 minari==0.5.4 pillow
fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# Episode 0 of a set generated with seed 0 runs on environment seed episode_seed(0, 0), the
# seed the D4RL and .mjl readers replay their first episode with: the replays retrace it.
cargo run --release --quiet -- demos generate --task microwave --episodes 1 --seed 0 --preset gymnasium --out "$work/expert"
"$venv/bin/python" scripts/make_demo_fixtures.py "$work/expert/data/main_data.hdf5" tests/fixtures/demos
# Our writer's output must open in Minari itself: load it by id from a datasets folder.
mkdir -p "$work/datasets/kitchen-sac"
cp -r "$work/expert" "$work/datasets/kitchen-sac/scripted-microwave-v0"
MINARI_DATASETS_PATH="$work/datasets" "$venv/bin/python" - <<'PY'
import minari
ds = minari.load_dataset("kitchen-sac/scripted-microwave-v0")
episode = next(ds.iterate_episodes())
assert episode.observations["observation"].shape[1] == 59
assert episode.observations["achieved_goal"]["microwave"].shape[1] == 1
assert episode.actions.shape == (len(episode.rewards), 9) and episode.terminations[-1]
assert ds.storage.metadata["description"].startswith("SYNTHETIC")
print(f"minari {minari.__version__} loads our dataset: {ds.total_episodes} episode(s), {ds.total_steps} steps")
PY
echo "wrote tests/fixtures/demos"
