//! `verify RUN_DIR`: a run's first episodes, rerun from its config.json, give its records bit
//! for bit — its full tables, or the smoothed updates that committed results keep — and one
//! changed value in the folder is found and named.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_kitchen-sac");

/// Updates from the second episode on, an evaluation every 2 episodes.
const ONE_RUN: &str = r#"
name = "verify"
preset = "paper"
tasks = ["microwave"]
seeds = [3]
[env]
max_episode_steps = 25
[sac]
hidden = [16, 16]
batch_size = 8
warmup_transitions = 30
updates_per_step = 1
[run]
evaluate_every = 2
evaluation_episodes = 2
[demos]
source = "scripted"
episodes = 1
[methods.three-phase]
phases = [{ episodes = 3, expert_ratio = 0.5 }, { episodes = 3, expert_ratio = 0.0 }]
"#;

fn trained_run(name: &str) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("kitchen-sac-verify-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("verify.toml"), ONE_RUN).unwrap();
    let out = Command::new(BIN).arg("sweep").arg(dir.join("verify.toml")).arg("--out").arg(dir.join("results")).env("KITCHEN_SAC_CACHE", dir.join("cache")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let run = dir.join("results/verify/microwave/three-phase/seed-3");
    (dir, run)
}

fn verify(dir: &Path, run: &Path, episodes: &str) -> (Output, String) {
    let out = Command::new(BIN).arg("verify").arg(run).args(["--episodes", episodes]).env("KITCHEN_SAC_CACHE", dir.join("cache")).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out, text)
}

#[test]
fn the_first_episodes_rerun_give_the_same_records_and_a_changed_value_is_named() {
    let (dir, run) = trained_run("full");
    let (out, text) = verify(&dir, &run, "4");
    assert!(out.status.success(), "{text}");
    assert!(text.contains("microwave / three-phase / seed 3: its first 4 of 6 recorded episodes"), "{text}");
    for table in ["demonstrations", "episodes", "evaluations", "updates"] {
        assert!(text.lines().any(|l| l.trim_start().starts_with(table) && l.contains(": identical")), "{table}: {text}");
    }
    // 4 episodes of 25 steps, updates once the buffer holds 30 transitions (25 of them the
    // demonstration's): 2 evaluations, updates from the second episode on.
    assert!(text.contains("episodes                  4 rows"), "{text}");
    assert!(text.contains("evaluations               2 rows"), "{text}");
    assert!(text.contains("reproduced: every compared value is equal, bit for bit"), "{text}");

    // One return changed in the folder's episode table (the CSV, once the Parquet is gone).
    std::fs::remove_file(run.join("episodes.parquet")).unwrap();
    let csv = std::fs::read_to_string(run.join("episodes.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(str::to_string).collect();
    let mut fields: Vec<String> = lines[3].split(',').map(str::to_string).collect();
    fields[1] = format!("{}", fields[1].parse::<f64>().unwrap() + 0.5);
    lines[3] = fields.join(",");
    std::fs::write(run.join("episodes.csv"), lines.join("\n") + "\n").unwrap();
    let (out, text) = verify(&dir, &run, "4");
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(text.contains("episodes                  4 rows × 8 columns: DIFFERENT: row 2 (episode 2), episode_return: recorded"), "{text}");
    assert!(text.contains("1 value(s) differ in all"), "{text}");
    assert!(text.contains("NOT reproduced"), "{text}");

    // The manifest names the kernel of the run's products; a CPU that picks another is refused
    // up front, not reported as a thousand differences.
    let manifest_path = run.join("manifest.json");
    let mut manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&manifest_path).unwrap()).unwrap();
    assert!(!manifest["product_kernel"].as_str().unwrap_or_default().is_empty(), "{manifest}");
    manifest["product_kernel"] = "brg:some_other_isa".into();
    std::fs::write(&manifest_path, serde_json::to_string_pretty(&manifest).unwrap()).unwrap();
    let (out, text) = verify(&dir, &run, "4");
    assert!(!out.status.success() && text.contains("oneDNN's products ran in `brg:some_other_isa`"), "{text}");
    // A `brg:` kernel names the instruction set it is generated for, so the same one on a CPU
    // with other extensions is checked, and said; `gemm:jit` is named alike for every one, so
    // only its full description counts.
    let here = text.split("on this one they run in `").nth(1).and_then(|rest| rest.split('`').next()).expect("the refusal names the kernel here").to_string();
    let code = here.split(" on ").next().unwrap().to_string();
    manifest["product_kernel"] = format!("{code} on some_other_cpu").into();
    std::fs::write(&manifest_path, serde_json::to_string_pretty(&manifest).unwrap()).unwrap();
    let (out, text) = verify(&dir, &run, "4");
    if code.starts_with("brg:") {
        // Rerun and compared (the return changed above still differs).
        assert!(out.status.code() == Some(1) && text.contains("NOT reproduced"), "{text}");
        assert!(text.contains(&format!("note: recorded where oneDNN's products ran in `{code} on some_other_cpu`, rerun in `{here}`: the same kernel code")), "{text}");
    } else {
        assert!(!out.status.success() && text.contains("on this one they run in"), "{text}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_folder_that_keeps_only_smoothed_updates_is_checked_on_them() {
    let (dir, run) = trained_run("smoothed");
    // `figures` writes updates-smoothed; committed results keep it instead of the full table.
    let out = Command::new(BIN).arg("figures").arg(dir.join("results/verify")).arg("--no-snapshots").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for file in ["updates.csv", "updates.parquet"] {
        std::fs::remove_file(run.join(file)).unwrap();
    }
    let (out, text) = verify(&dir, &run, "100");
    assert!(out.status.success(), "{text}");
    assert!(text.contains("its first 6 of 6 recorded episodes"), "{text}");
    assert!(text.lines().any(|l| l.trim_start().starts_with("updates-smoothed") && l.contains(": identical") && l.contains("smoothed and thinned as the table was: EMA α = 0.3, a row per 1 update(s)")), "{text}");
    assert!(!text.contains("not in the recorded table"), "every column of the table is compared: {text}");
    // A table written before α, entropy and Q were kept: the columns it has are compared, and
    // the report names those it lacks.
    let mut frame = kitchen_sac::metrics::read_parquet(&run.join("updates-smoothed.parquet")).unwrap().drop_many(["alpha", "entropy", "mean_q"]);
    kitchen_sac::metrics::write_table(&mut frame, &run, "updates-smoothed").unwrap();
    let (out, text) = verify(&dir, &run, "100");
    assert!(out.status.success(), "{text}");
    assert!(text.lines().any(|l| l.trim_start().starts_with("updates-smoothed") && l.contains("× 7 columns: identical") && l.contains("not in the recorded table, not compared: alpha, entropy, mean_q")), "{text}");

    // Not a run folder: named, with what was expected.
    let (out, text) = verify(&dir, &dir, "4");
    assert!(!out.status.success());
    assert!(text.contains("config.json") && text.contains("expected a run folder"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
