#!/usr/bin/env bash
# Submits a sweep as a Slurm job array of N shards (scripts/slurm-array.sh) and a job that
# depends on it and draws the figures and REPORT.md once every shard has ended (done, failed or
# cancelled: the figures mark what is missing). Prints both job ids.
#
#   scripts/slurm-submit.sh experiments/all.toml 8 [RESULTS_DIR]
set -euo pipefail
config="${1:?usage: scripts/slurm-submit.sh EXPERIMENT.toml SHARDS [RESULTS_DIR]}"
shards="${2:?usage: scripts/slurm-submit.sh EXPERIMENT.toml SHARDS [RESULTS_DIR]}"
out="${3:-results}"
cd "$(dirname "$0")/.."
binary="${KITCHEN_SAC_BIN:-target/release/kitchen-sac}"
test -x "$binary" || { echo "build first: scripts/setup.sh && cargo build --release" >&2; exit 1; }
# The sweep's folder, as the program names it (validates the file before anything is queued).
folder="$("$binary" sweep "$config" --out "$out" --dry-run | sed -n '1s/.* into //p')"
array=$(sbatch --parsable --array=0-$((shards - 1)) scripts/slurm-array.sh "$config" "$out")
figures=$(sbatch --parsable --dependency=afterany:"$array" --job-name=kitchen-sac-figures --output=slurm-%j-figures.out \
  --cpus-per-task=1 --mem=2G --time=1:00:00 --wrap "$binary figures $folder")
echo "array $array ($shards shards into $folder), figures $figures"
