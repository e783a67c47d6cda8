//! `evaluate RUN_DIR`: a run's saved policy on given seeds reproduces the run's own last
//! evaluation; its tables are written; bad input is named.

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_kitchen-sac");

/// One short run whose last evaluation comes after its last episode (the saved policy's).
const ONE_RUN: &str = r#"
name = "eval"
preset = "paper"
tasks = ["slide cabinet"]
seeds = [4]
[env]
max_episode_steps = 25
[sac]
hidden = [16, 16]
batch_size = 8
warmup_transitions = 20
updates_per_step = 1
[run]
evaluate_every = 2
evaluation_episodes = 3
[demos]
source = "scripted"
episodes = 2
[methods.three-phase]
phases = [{ episodes = 2, expert_ratio = 0.5 }, { episodes = 2, expert_ratio = 0.0 }]
"#;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kitchen-sac-evaluate-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn trained_run(dir: &Path) -> PathBuf {
    std::fs::write(dir.join("eval.toml"), ONE_RUN).unwrap();
    let out = Command::new(BIN).arg("sweep").arg(dir.join("eval.toml")).arg("--out").arg(dir.join("results")).env("KITCHEN_SAC_CACHE", dir.join("cache")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    dir.join("results/eval/slide-cabinet/three-phase/seed-4")
}

fn evaluate(args: &[&str]) -> std::process::Output {
    Command::new(BIN).arg("evaluate").args(args).output().unwrap()
}

fn csv_rows(path: &Path) -> Vec<csv::StringRecord> {
    csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).records().map(|r| r.unwrap()).collect()
}

#[test]
fn the_saved_policy_on_the_training_evaluation_seeds_gives_the_same_numbers() {
    let dir = scratch("same");
    let run = trained_run(&dir);
    // The run evaluated on 4 + 1,000,003 + i after its last episode, with the saved policy.
    let out = evaluate(&[run.to_str().unwrap(), "--seeds", "1000007,1000008,1000009"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("slide cabinet / three-phase / seed 4: the policy saved after episode 4, 3 episodes"), "{stdout}");
    assert!(stdout.contains("95 % bootstrap interval"), "{stdout}");

    let last = csv_rows(&run.join("evaluations.csv")).pop().unwrap();
    let summary = csv_rows(&run.join("policy/evaluation-summary.csv"));
    assert_eq!((&summary[0][0], &summary[1][0]), ("success_rate", "mean_return"));
    let number = |s: &str| s.parse::<f64>().unwrap();
    // evaluations.csv: after_episode, env_steps, episodes, mean_return, success_rate.
    assert_eq!(number(&last[0]), 4.0);
    assert_eq!(number(&summary[0][1]), number(&last[4]), "success rate");
    assert_eq!(number(&summary[1][1]), number(&last[3]), "mean return");
    let episodes = csv_rows(&run.join("policy/evaluation.csv"));
    assert_eq!(episodes.len(), 3);
    assert_eq!(episodes.iter().map(|e| e[0].to_string()).collect::<Vec<_>>(), ["1000007", "1000008", "1000009"]);
    assert!(run.join("policy/evaluation.parquet").exists());

    // Fresh seeds by default, and the same numbers whatever the threads.
    let a = dir.join("a/eval.csv");
    let b = dir.join("b/eval.csv");
    assert!(evaluate(&[run.to_str().unwrap(), "--episodes", "4", "--out", a.to_str().unwrap()]).status.success());
    let one_thread = Command::new(BIN).env("RAYON_NUM_THREADS", "1").args(["evaluate", run.to_str().unwrap(), "--episodes", "4", "--out", b.to_str().unwrap()]).output().unwrap();
    assert!(one_thread.status.success());
    assert_eq!(std::fs::read_to_string(&a).unwrap(), std::fs::read_to_string(&b).unwrap());
    assert!(std::fs::read_to_string(&a).unwrap().contains("2000000003"), "seeds 2,000,000,000 + i");
}

#[test]
fn bad_run_folders_are_named() {
    let dir = scratch("bad");
    let out = evaluate(&[dir.to_str().unwrap()]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("config.json") && stderr.contains("expected a run folder"), "{stderr}");

    let run = trained_run(&dir);
    std::fs::remove_dir_all(run.join("policy")).unwrap();
    let out = evaluate(&[run.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("policy/policy.json") && stderr.contains("saved policy"), "{stderr}");

    // A policy whose observation does not fit the run's environment (a plain 59-value layout).
    std::fs::remove_dir_all(dir.join("results")).unwrap();
    let run = trained_run(&dir);
    let config = std::fs::read_to_string(run.join("config.json")).unwrap();
    assert!(config.contains("\"observation\": \"goal-conditioned\""), "{config}");
    std::fs::write(run.join("config.json"), config.replace("\"observation\": \"goal-conditioned\"", "\"observation\": \"plain\"")).unwrap();
    let out = evaluate(&[run.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("observations of 61") && stderr.contains("59"), "{stderr}");
}
