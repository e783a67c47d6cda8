#!/usr/bin/env bash
# Spreads a sweep over a Slurm job array: task i of N runs shard i/N of the grid into the same
# results folder (a shared file system). scripts/slurm-submit.sh submits it with a dependent job
# that draws the figures once every shard has ended; by hand:
#
#   sbatch --array=0-7 scripts/slurm-array.sh experiments/all.toml [RESULTS_DIR]
#   sbatch --dependency=afterany:<array job id> --wrap "target/release/kitchen-sac figures results/all"
#
# Each shard takes every N-th run of the grid from i (a fixed split), skips runs that already
# ended and continues unfinished ones from their checkpoints, so a resubmitted array picks up
# where it stopped. Build once on the login node (`scripts/setup.sh && cargo build --release`)
# so the array tasks do not compile.
#
# Resources: two CPUs per task run two runs side by side, one thread each (the fastest layout
# measured: `bench train`, README "Speed"); memory: a run with the paper's 10⁶-transition buffer
# holds ~550 MB of buffer plus networks and demonstrations, so 4 GB covers two. A full-length
# run is hours (`sweep --dry-run` estimates the grid); a shard longer than the time limit is
# checkpointed and requeued:
# - Slurm sends USR1 to this script 5 minutes before the time limit (--signal=B:USR1@300); the
#   script passes SIGTERM to the sweep, which ends each run's current episode, checkpoints it,
#   marks it interrupted and exits 75; the script then requeues its own job, which resumes.
# - `scancel` (SIGTERM to the sweep directly) checkpoints the same way but is not requeued:
#   resubmit the array to go on.
#SBATCH --job-name=kitchen-sac
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=24:00:00
#SBATCH --signal=B:USR1@300
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=slurm-%A_%a.out
set -uo pipefail

config="${1:?usage: sbatch --array=0-(N-1) scripts/slurm-array.sh EXPERIMENT.toml [RESULTS_DIR]}"
out="${2:-results}"
index="${SLURM_ARRAY_TASK_ID:?run this script as a Slurm array job (sbatch --array=...)}"
count="${SLURM_ARRAY_TASK_COUNT:?run this script as a Slurm array job (sbatch --array=...)}"
cd "${SLURM_SUBMIT_DIR:-$(dirname "$0")/..}"
binary="${KITCHEN_SAC_BIN:-target/release/kitchen-sac}"
test -x "$binary" || { echo "build first: scripts/setup.sh && cargo build --release" >&2; exit 1; }

requeue=0
sweep_pid=""
on_time_limit() {
  requeue=1
  echo "kitchen-sac: time limit near: checkpointing and requeueing" >&2
  [ -n "$sweep_pid" ] && kill -TERM "$sweep_pid" 2>/dev/null
}
trap on_time_limit USR1
# scancel sends SIGTERM to the sweep and to this shell: the shell must outlive the sweep's
# checkpoint (the job's leftover processes are killed when the script ends).
on_cancel() {
  echo "kitchen-sac: cancelled: checkpointing (resubmit the array to go on)" >&2
  [ -n "$sweep_pid" ] && kill -TERM "$sweep_pid" 2>/dev/null
}
trap on_cancel TERM

# One sweep per array task, on the task's CPUs; in the background, so this shell can take USR1.
"$binary" sweep "$config" --shard "$index/$count" --jobs "${SLURM_CPUS_PER_TASK:-1}" --out "$out" &
sweep_pid=$!
status=0
# `wait` returns early when a trapped signal arrives: wait again until the sweep has exited.
while kill -0 "$sweep_pid" 2>/dev/null; do
  wait "$sweep_pid"
  status=$?
done
if [ "$status" -eq 75 ] && [ "$requeue" -eq 1 ]; then
  scontrol requeue "${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}"
fi
exit "$status"
