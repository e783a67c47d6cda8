//! The Slurm job array on a real Slurm: a one-node cluster on this machine
//! (`scripts/slurm-local.sh`, Debian's slurm-wlm 22.05 and munge, installed when missing).
//! The array's shards fill one folder with exactly the unsharded sweep, `figures` draws it; an
//! array cancelled in the middle of its runs and submitted again, and one warned of its time
//! limit (which requeues itself), each end with the records of an uninterrupted sweep.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::records;

const BIN: &str = env!("CARGO_BIN_EXE_kitchen-sac");
const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The local cluster while a test uses it: stopped at the end if this test started it.
struct Cluster {
    conf: String,
    started_here: bool,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        if self.started_here {
            let _ = Command::new(format!("{ROOT}/scripts/slurm-local.sh")).arg("stop").status();
        }
    }
}

/// Starts the local cluster (or finds it running).
fn cluster() -> Cluster {
    let out = Command::new(format!("{ROOT}/scripts/slurm-local.sh")).arg("start").output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the local Slurm cluster did not start:\n{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let conf = stdout.lines().find_map(|l| l.strip_prefix("export SLURM_CONF=")).unwrap_or_else(|| panic!("no SLURM_CONF in {stdout}")).to_string();
    Cluster { conf, started_here: !stderr.contains("already running") }
}

fn slurm(conf: &str, program: &str, args: &[&str]) -> String {
    let out = Command::new(program).args(args).current_dir(ROOT).env("SLURM_CONF", conf).env("KITCHEN_SAC_BIN", BIN).output().unwrap();
    assert!(out.status.success(), "{program} {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// Submits `sbatch --array=0-(shards-1) scripts/slurm-array.sh CONFIG OUT`, its logs into `logs`.
fn submit(conf: &str, config: &Path, out: &Path, shards: usize, logs: &Path) -> String {
    let output = format!("--output={}/slurm-%A_%a.out", logs.display());
    let array = format!("--array=0-{}", shards - 1);
    slurm(conf, "sbatch", &["--parsable", &array, &output, "scripts/slurm-array.sh", config.to_str().unwrap(), out.to_str().unwrap()])
}

fn wait_for(conf: &str, job: &str, limit: Duration) {
    let started = Instant::now();
    while !slurm(conf, "squeue", &["-h", "-j", job]).is_empty() {
        assert!(started.elapsed() < limit, "job {job} still queued or running after {limit:?}: {}", slurm(conf, "squeue", &[]));
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// Waits until the run in `run_dir` has `episodes` rows in its live episode table.
fn wait_for_episodes(conf: &str, run_dir: &Path, episodes: usize) {
    let started = Instant::now();
    while std::fs::read_to_string(run_dir.join("episodes.csv")).map_or(0, |t| t.lines().count()) < 1 + episodes {
        assert!(started.elapsed() < Duration::from_secs(600), "the array did not start in time: {}", slurm(conf, "squeue", &[]));
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kitchen-sac-slurm-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn unsharded(config: &Path, out: &Path) {
    let run = Command::new(BIN).arg("sweep").arg(config).arg("--out").arg(out).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

fn logs_text(logs: &Path) -> String {
    let mut text = String::new();
    for entry in std::fs::read_dir(logs).unwrap().flatten() {
        text += &std::fs::read_to_string(entry.path()).unwrap_or_default();
    }
    text
}

#[test]
fn a_job_array_makes_the_unsharded_sweep_and_survives_cancellation() {
    let cluster = cluster();
    let conf = cluster.conf.clone();
    let ci = Path::new(ROOT).join("experiments/ci.toml");

    // 1. The CI grid in 4 shards, against the unsharded sweep.
    let dir = scratch("array");
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let job = submit(&conf, &ci, &dir.join("sharded"), 4, &logs);
    unsharded(&ci, &dir.join("whole"));
    wait_for(&conf, &job, Duration::from_secs(900));
    let log = logs_text(&logs);
    let grid = kitchen_sac::experiment::Experiment::load(&ci).unwrap();
    for spec in &grid.runs {
        let ran = log.matches(&format!("{}: Done after", spec.label())).count();
        assert_eq!(ran, 1, "{} ran {ran} times:\n{log}", spec.label());
    }
    let summary = |root: &Path| std::fs::read_to_string(root.join("ci/summary.csv")).unwrap();
    // The last shard to end wrote the summary of every run folder.
    let (sharded, whole) = (summary(&dir.join("sharded")), summary(&dir.join("whole")));
    assert_eq!(sharded.lines().count(), 1 + grid.runs.len(), "{sharded}");
    assert_eq!(sharded, whole, "the shards add up to the unsharded sweep");
    let figures = Command::new(BIN).arg("figures").arg(dir.join("sharded/ci")).arg("--no-snapshots").output().unwrap();
    assert!(figures.status.success(), "{}", String::from_utf8_lossy(&figures.stderr));
    assert!(dir.join("sharded/ci/REPORT.md").exists());

    // 2. Cancelled in the middle of its runs (SIGTERM: each run checkpoints at the end of its
    //    episode), then submitted again: the records of an uninterrupted sweep.
    let long = dir.join("long.toml");
    std::fs::write(
        &long,
        r#"
name = "long"
preset = "paper"
tasks = ["microwave", "slide cabinet"]
seeds = [1]
[env]
max_episode_steps = 25
[sac]
hidden = [16, 16]
batch_size = 8
buffer_capacity = 5000
updates_per_step = 1
warmup_transitions = 20
[run]
checkpoint_every = 4
[demos]
source = "scripted"
episodes = 2
[methods.three-phase]
phases = [{ episodes = 4, expert_ratio = 0.5 }, { episodes = 4, expert_ratio = 0.25 }, { episodes = 22, expert_ratio = 0.0 }]
"#,
    )
    .unwrap();
    unsharded(&long, &dir.join("long-whole"));
    let logs = dir.join("long-logs");
    std::fs::create_dir_all(&logs).unwrap();
    let out = dir.join("long-sharded");
    let job = submit(&conf, &long, &out, 2, &logs);
    let run_dir = out.join("long/microwave/three-phase/seed-1");
    wait_for_episodes(&conf, &run_dir, 6);
    slurm(&conf, "scancel", &[&job]);
    wait_for(&conf, &job, Duration::from_secs(120));
    let manifest = std::fs::read_to_string(run_dir.join("manifest.json")).unwrap();
    assert!(manifest.contains("\"interrupted\""), "cancelled mid-run: {manifest}\n{}", logs_text(&logs));
    assert!(run_dir.join("checkpoint.bin").exists());

    let job = submit(&conf, &long, &out, 2, &logs);
    wait_for(&conf, &job, Duration::from_secs(600));
    let log = logs_text(&logs);
    assert!(log.contains("microwave / three-phase / seed 1: resuming from its checkpoint"), "{log}");
    assert_eq!(records(&out.join("long")), records(&dir.join("long-whole/long")), "{log}");

    // 3. The time limit's warning (what `--signal=B:USR1@300` sends the script): the task
    //    checkpoints, requeues itself and resumes on its own, to the same records.
    let logs = dir.join("limit-logs");
    std::fs::create_dir_all(&logs).unwrap();
    let out = dir.join("limit-sharded");
    let job = submit(&conf, &long, &out, 2, &logs);
    let run_dir = out.join("long/microwave/three-phase/seed-1");
    wait_for_episodes(&conf, &run_dir, 6);
    // Shard 0 runs the microwave (the grid's first run).
    slurm(&conf, "scancel", &["--batch", "--signal=USR1", &format!("{job}_0")]);
    wait_for(&conf, &job, Duration::from_secs(600));
    let log = logs_text(&logs);
    assert!(log.contains("time limit near: checkpointing and requeueing"), "{log}");
    assert!(log.contains("microwave / three-phase / seed 1: resuming from its checkpoint"), "requeued and resumed: {log}");
    assert_eq!(records(&out.join("long")), records(&dir.join("long-whole/long")), "{log}");
}
