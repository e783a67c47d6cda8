#!/usr/bin/env bash
# Spreads a sweep over a Slurm job array: task i of N runs shard i/N of the grid into the same
# results folder (a shared file system), and the last step prints the summary of the union.
#
#   sbatch --array=0-7 scripts/slurm-array.sh experiments/all.toml          # 8 shards
#   sbatch --dependency=afterany:<jobid> --wrap "target/release/kitchen-sac sweep experiments/all.toml --dry-run"
#
# Each shard takes every N-th run of the grid from i (a fixed, deterministic split), skips runs
# that already ended (so a resubmitted array picks up where it stopped), and writes
# results/<sweep>/summary.csv from every run folder it finds. Build once on the login node
# (`scripts/setup.sh && cargo build --release`) so the array tasks do not compile.
#SBATCH --job-name=kitchen-sac
#SBATCH --cpus-per-task=2
#SBATCH --mem=8G
#SBATCH --time=24:00:00
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail

config="${1:?usage: sbatch --array=0-(N-1) scripts/slurm-array.sh EXPERIMENT.toml [RESULTS_DIR]}"
out="${2:-results}"
index="${SLURM_ARRAY_TASK_ID:?run this script as a Slurm array job (sbatch --array=...)}"
count="${SLURM_ARRAY_TASK_COUNT:?run this script as a Slurm array job (sbatch --array=...)}"
cd "${SLURM_SUBMIT_DIR:-$(dirname "$0")/..}"
binary=target/release/kitchen-sac
test -x "$binary" || { echo "build first: scripts/setup.sh && cargo build --release" >&2; exit 1; }
# One sweep job per array task, using the task's CPUs.
exec "$binary" sweep "$config" --shard "$index/$count" --jobs "${SLURM_CPUS_PER_TASK:-1}" --out "$out"
