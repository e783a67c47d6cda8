//! The sweep command end to end: configuration errors, shards, a killed and resumed sweep,
//! failures that stay local, and the output layout.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::records;

const BIN: &str = env!("CARGO_BIN_EXE_kitchen-sac");

/// A tiny kitchen sweep: 2 tasks × 2 methods × 2 seeds of 2 short episodes.
const TINY: &str = r#"
name = "tiny"
preset = "paper"
tasks = ["microwave", "slide cabinet"]
seeds = [0, 1]
[env]
max_episode_steps = 15
[sac]
hidden = [8, 8]
batch_size = 8
buffer_capacity = 5000
updates_per_step = 1
warmup_transitions = 20
[demos]
source = "scripted"
episodes = 2
[methods.sac]
phases = [{ episodes = 2, expert_ratio = 0.0 }]
[methods.three-phase]
phases = [{ episodes = 1, expert_ratio = 0.5 }, { episodes = 1, expert_ratio = 0.0 }]
"#;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kitchen-sac-sweep-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes the experiment and returns a command for `sweep` on it, with a private cache.
fn sweep_command(dir: &Path, config: &str, args: &[&str]) -> Command {
    let file = dir.join("experiment.toml");
    std::fs::write(&file, config).unwrap();
    let mut command = Command::new(BIN);
    command.arg("sweep").arg(&file).args(args).env("KITCHEN_SAC_CACHE", dir.join("cache"));
    command
}

fn run_ok(mut command: Command) -> String {
    let out = command.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stderr}");
    stderr
}

#[test]
fn two_shards_make_exactly_the_unsharded_sweep() {
    let whole = scratch("whole");
    run_ok(sweep_command(&whole, TINY, &["--out", whole.join("results").to_str().unwrap(), "--jobs", "2"]));
    let sharded = scratch("sharded");
    for shard in ["0/2", "1/2"] {
        run_ok(sweep_command(&sharded, TINY, &["--out", sharded.join("results").to_str().unwrap(), "--shard", shard]));
    }
    let a = records(&whole.join("results/tiny"));
    let b = records(&sharded.join("results/tiny"));
    assert_eq!(a.len(), 8 * 3, "8 runs × (episodes, updates, evaluations)");
    assert_eq!(a, b);
    for file in ["episodes.parquet", "updates.parquet", "evaluations.parquet", "config.json", "manifest.json", "policy/policy.json", "policy/actor.safetensors", "policy/critic.safetensors"] {
        assert!(whole.join("results/tiny/slide-cabinet/three-phase/seed-1").join(file).exists(), "{file}");
    }
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("results/tiny/slide-cabinet/three-phase/seed-1/policy/policy.json")).unwrap()).unwrap();
    assert_eq!((card["final_policy"].as_bool(), card["after_episode"].as_u64(), card["seed"].as_u64()), (Some(true), Some(2), Some(1)), "{card}");
    assert_eq!(card["observation"]["size"], 61, "59 + the slide's achieved and desired goal: {card}");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("results/tiny/microwave/three-phase/seed-0/manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["status"], "done");
    assert_eq!(manifest["demonstrations"]["synthetic"], true);
    assert_eq!(manifest["demonstrations"]["episodes"], 2);
    assert!(manifest["mujoco_version"].as_str().unwrap().starts_with("2.2.2") || manifest["mujoco_version"].as_str().unwrap().starts_with('3'));
    let summary = std::fs::read_to_string(sharded.join("results/tiny/summary.csv")).unwrap();
    assert_eq!(summary.lines().count(), 1 + 8, "the summary covers both shards:\n{summary}");
    assert_eq!(summary, std::fs::read_to_string(whole.join("results/tiny/summary.csv")).unwrap());
}

#[test]
fn the_report_names_the_runs_of_the_grid_that_have_not_started() {
    let dir = scratch("grid");
    let out = dir.join("results");
    run_ok(sweep_command(&dir, TINY, &["--out", out.to_str().unwrap(), "--shard", "0/2"]));
    let grid: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("tiny/grid.json")).unwrap()).unwrap();
    assert_eq!(grid["runs"].as_array().unwrap().len(), 8, "the whole grid, not the shard's 4: {grid}");
    assert_eq!(grid["runs"][0], serde_json::json!({"task": "microwave", "method": "sac", "seed": 0, "episodes": 2}));

    let figures = Command::new(BIN).arg("figures").arg(out.join("tiny")).arg("--no-snapshots").output().unwrap();
    assert!(figures.status.success(), "{}", String::from_utf8_lossy(&figures.stderr));
    let report = std::fs::read_to_string(out.join("tiny/REPORT.md")).unwrap();
    assert!(report.contains("has 8 runs: 4 done, 0 unfinished (running or interrupted), 0 diverged or failed, 4 not started"), "{report}");
    // Shard 0/2 takes runs 0, 2, 4, 6 of the grid (seed, then task, then method): the sac runs.
    assert!(report.contains("- microwave/three-phase/seed-0: not started (2 episodes planned)"), "{report}");
    assert!(report.contains("| microwave | sac | 2 of 2 ended |"), "{report}");
    assert!(report.contains("| microwave | three-phase | 0 of 2 (not started) | – | – | – | – |"), "{report}");

    // One run of the grid records the whole grid as well.
    let file = dir.join("experiment.toml");
    let single = Command::new(BIN).args(["run", file.to_str().unwrap(), "--task", "slide cabinet", "--method", "sac", "--seed", "1", "--out"]).arg(dir.join("one")).env("KITCHEN_SAC_CACHE", dir.join("cache")).output().unwrap();
    assert!(single.status.success(), "{}", String::from_utf8_lossy(&single.stderr));
    let grid: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("one/tiny/grid.json")).unwrap()).unwrap();
    assert_eq!(grid["runs"].as_array().unwrap().len(), 8, "{grid}");
}

#[test]
fn a_killed_sweep_resumes_to_the_same_records() {
    let reference = scratch("uninterrupted");
    run_ok(sweep_command(&reference, TINY, &["--out", reference.join("results").to_str().unwrap(), "--jobs", "1"]));

    let dir = scratch("killed");
    let out = dir.join("results");
    let mut child = sweep_command(&dir, TINY, &["--out", out.to_str().unwrap(), "--jobs", "1"]).stderr(Stdio::null()).spawn().unwrap();
    // Kill it once the first run has ended and before the last has.
    let started = Instant::now();
    let done = |path: &Path| std::fs::read_to_string(path).map(|t| t.contains("\"done\"")).unwrap_or(false);
    loop {
        let manifests: Vec<PathBuf> = ["microwave/sac/seed-0", "microwave/sac/seed-1"].iter().map(|r| out.join("tiny").join(r).join("manifest.json")).collect();
        if manifests.iter().any(|m| done(m)) {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(120), "no run finished in time");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let finished_before = ["microwave", "slide-cabinet"]
        .iter()
        .flat_map(|t| ["sac", "three-phase"].iter().flat_map(move |m| [0, 1].map(|s| format!("{t}/{m}/seed-{s}"))))
        .filter(|r| done(&out.join("tiny").join(r).join("manifest.json")))
        .count();
    assert!(finished_before < 8, "the kill came after the sweep ended");

    let log = run_ok(sweep_command(&dir, TINY, &["--out", out.to_str().unwrap(), "--jobs", "1", "--resume"]));
    assert!(log.contains("already ended, skipped"), "{log}");
    assert_eq!(records(&out.join("tiny")), records(&reference.join("results/tiny")));
}

#[test]
fn configuration_errors_name_the_key_and_run_nothing() {
    let dir = scratch("bad-config");
    let bad = TINY.replace("{ episodes = 1, expert_ratio = 0.0 }", "{ episodes = 1, expert_ratio = -0.1 }");
    let out = sweep_command(&dir, &bad, &["--out", dir.join("results").to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("experiment.toml: `methods.three-phase.phases[1].expert_ratio`: -0.1"), "{stderr}");
    assert!(!dir.join("results").exists(), "nothing was written");

    let unknown_task = TINY.replace("\"slide cabinet\"", "\"oven\"");
    let out = sweep_command(&dir, &unknown_task, &[]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("`tasks[1]`"), "{}", String::from_utf8_lossy(&out.stderr));

    let unreadable = TINY.replace("source = \"scripted\"\nepisodes = 2", "source = \"d4rl\"\npath = \"/no/such/file.hdf5\"");
    let out = sweep_command(&dir, &unreadable, &[]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("`demos`") && String::from_utf8_lossy(&out.stderr).contains("/no/such/file.hdf5"));
}

/// Rewrites every manifest under `folder` as if `edit` had been true of the machine that ran it.
fn edit_manifests(folder: &Path, edit: impl Fn(&mut serde_json::Value)) {
    for entry in walk(folder).into_iter().filter(|p| p.file_name().is_some_and(|n| n == "manifest.json")) {
        let mut manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&entry).unwrap()).unwrap();
        edit(&mut manifest);
        std::fs::write(&entry, serde_json::to_string_pretty(&manifest).unwrap()).unwrap();
    }
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        if path.is_dir() {
            out.extend(walk(&path));
        } else {
            out.push(path);
        }
    }
    out
}

#[test]
fn a_folder_is_not_continued_on_another_backend() {
    let dir = scratch("backends");
    let out_dir = dir.join("results");
    let out = out_dir.to_str().unwrap();
    let folder = out_dir.join("tiny");
    // Seed 0 "ran on another machine": its manifests name another MuJoCo release.
    run_ok(sweep_command(&dir, &TINY.replace("seeds = [0, 1]", "seeds = [0]"), &["--out", out]));
    edit_manifests(&folder, |m| m["mujoco_version"] = "0.0.1".into());

    let refused = sweep_command(&dir, TINY, &["--out", out]).output().unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "{stderr}");
    assert!(stderr.contains("its runs were computed on MuJoCo 0.0.1, f32 (4 runs), and this machine would compute the 4 run(s) left on MuJoCo"), "{stderr}");
    assert!(stderr.contains("--allow-mixed-backends"), "{stderr}");
    assert!(!folder.join("microwave/sac/seed-1").exists(), "nothing ran");
    let dry = Command::new(BIN).arg("sweep").arg(dir.join("experiment.toml")).args(["--out", out, "--dry-run"]).output().unwrap();
    assert!(String::from_utf8_lossy(&dry.stdout).contains("would stop before it starts: "), "the dry run says so too");
    run_ok(sweep_command(&dir, TINY, &["--out", out, "--allow-mixed-backends"]));
    assert!(folder.join("microwave/sac/seed-1/episodes.parquet").exists());

    // A run checkpointed on another machine is not continued here, even where mixing is allowed.
    let run = folder.join("microwave/sac/seed-1");
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("manifest.json")).unwrap()).unwrap();
    let mut elsewhere = manifest.clone();
    elsewhere["status"] = "interrupted".into();
    elsewhere["mujoco_version"] = "0.0.1".into();
    std::fs::write(run.join("manifest.json"), serde_json::to_string_pretty(&elsewhere).unwrap()).unwrap();
    std::fs::write(run.join("checkpoint.bin"), b"made elsewhere").unwrap();
    let refused = sweep_command(&dir, TINY, &["--out", out, "--allow-mixed-backends"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "{stderr}");
    assert!(stderr.contains("1 unfinished run(s) were started on another backend") && stderr.contains("microwave / sac / seed 1: 2 episodes on MuJoCo 0.0.1"), "{stderr}");
    assert_eq!(std::fs::read(run.join("checkpoint.bin")).unwrap(), b"made elsewhere", "the checkpoint is left as it was");
    // Without its checkpoint it starts again from its beginning, which mixes nothing within it.
    std::fs::remove_file(run.join("checkpoint.bin")).unwrap();
    run_ok(sweep_command(&dir, TINY, &["--out", out, "--allow-mixed-backends"]));
    let rerun: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("manifest.json")).unwrap()).unwrap();
    assert_eq!((&rerun["status"], &rerun["mujoco_version"]), (&manifest["status"], &manifest["mujoco_version"]));
}

#[test]
fn a_failed_run_is_recorded_and_the_sweep_goes_on() {
    let dir = scratch("failure");
    // Two demonstration episodes do not fit a 50-transition buffer: the demo runs fail.
    let config = TINY.replace("buffer_capacity = 5000", "buffer_capacity = 50");
    let out = sweep_command(&dir, &config, &["--out", dir.join("results").to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success(), "a failed run makes the exit status non-zero");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("failed: microwave / three-phase / seed 0"), "{stderr}");
    let failed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results/tiny/microwave/three-phase/seed-0/manifest.json")).unwrap()).unwrap();
    assert_eq!(failed["status"], "failed");
    assert!(failed["reason"].as_str().unwrap().contains("no room"), "{failed}");
    let fine: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("results/tiny/microwave/sac/seed-0/manifest.json")).unwrap()).unwrap();
    assert_eq!(fine["status"], "done");
}

#[test]
fn dry_run_prints_the_grid_and_the_work() {
    let dir = scratch("dry");
    let out = sweep_command(&dir, TINY, &["--dry-run", "--out", dir.join("results").to_str().unwrap()]).output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("8 runs"), "{text}");
    assert!(text.contains("slide cabinet / three-phase / seed 1"), "{text}");
    assert!(text.contains("slide cabinet: 2 scripted (synthetic) episodes, seed 0 (to generate into"), "{text}");
    assert!(text.contains("work (upper bound"), "{text}");
    assert!(!dir.join("results").exists());
}

/// One longer run that checkpoints and evaluates its policy every 2 episodes.
const LONG_RUN: &str = r#"
name = "long"
preset = "paper"
tasks = ["microwave"]
seeds = [3]
[env]
max_episode_steps = 25
[sac]
hidden = [16, 16]
batch_size = 8
buffer_capacity = 5000
updates_per_step = 1
warmup_transitions = 20
[run]
checkpoint_every = 2
evaluate_every = 2
evaluation_episodes = 1
[demos]
source = "scripted"
episodes = 2
[methods.three-phase]
phases = [{ episodes = 4, expert_ratio = 0.5 }, { episodes = 4, expert_ratio = 0.25 }, { episodes = 6, expert_ratio = 0.0 }]
"#;

#[test]
fn a_run_killed_mid_way_continues_from_its_checkpoint() {
    let reference = scratch("long-uninterrupted");
    run_ok(sweep_command(&reference, LONG_RUN, &["--out", reference.join("results").to_str().unwrap()]));
    let run_dir = |root: &Path| root.join("results/long/microwave/three-phase/seed-3");
    assert!(!run_dir(&reference).join("checkpoint.bin").exists(), "an ended run keeps no checkpoint");

    let dir = scratch("long-killed");
    let mut child = sweep_command(&dir, LONG_RUN, &["--out", dir.join("results").to_str().unwrap()]).stderr(Stdio::null()).spawn().unwrap();
    let started = Instant::now();
    // The live episode table's whole rows (a reader drops an unfinished last line).
    let live_rows = |root: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(run_dir(root).join("episodes.csv")).unwrap_or_default();
        let whole = text.rfind('\n').map_or("", |i| &text[..i]);
        whole.lines().skip(1).map(String::from).collect()
    };
    // Kill between two checkpoints (they come every 2 episodes): after a checkpoint, with an
    // odd number of episodes in the live table, before the run ends.
    let seen = loop {
        let checkpointed = std::fs::metadata(run_dir(&dir).join("checkpoint.bin")).is_ok();
        let rows = live_rows(&dir);
        if checkpointed && rows.len() % 2 == 1 && rows.len() >= 3 {
            break rows;
        }
        assert!(started.elapsed() < Duration::from_secs(120), "no checkpoint in time");
        std::thread::sleep(Duration::from_millis(2));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    let manifest = std::fs::read_to_string(run_dir(&dir).join("manifest.json")).unwrap();
    assert!(manifest.contains("\"running\""), "killed before the run ended: {manifest}");
    // The live rows are the finished run's first rows (the same episode numbers and successes).
    let finished = records(&reference.join("results/long"));
    let reference_episodes = &finished.iter().find(|(path, _)| path.ends_with("episodes.csv")).unwrap().1;
    for (i, row) in seen.iter().enumerate() {
        let live: Vec<&str> = row.split(',').collect();
        let whole: Vec<&str> = reference_episodes.lines().nth(i + 1).unwrap().split(',').collect();
        assert_eq!((live[0], live[2]), (whole[0], whole[2]), "episode {i}: {row}");
        assert_eq!(live[1].parse::<f64>().unwrap(), whole[1].parse::<f64>().unwrap(), "episode {i}'s return");
    }
    assert!(live_rows(&dir).len() < 14, "the live table stops where the run was killed");

    // `tables` gives the killed run the Parquet tables it never wrote, from its live CSV ones:
    // the finished run's first rows, the same values and types (its own clock).
    let tables = |folder: &Path| Command::new(BIN).arg("tables").arg(folder).output().unwrap();
    let out = tables(&dir.join("results/long"));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let killed_rows = live_rows(&dir);
    assert!(text.contains(&format!("seed-3: wrote episodes.parquet ({} rows), evaluations.parquet (", killed_rows.len())), "{text}");
    let parquet = |root: &Path, table: &str| kitchen_sac::metrics::read_parquet(&run_dir(root).join(format!("{table}.parquet"))).unwrap();
    let (sealed, whole) = (parquet(&dir, "episodes"), parquet(&reference, "episodes"));
    assert_eq!(sealed.schema(), whole.schema());
    assert!(sealed.drop("wall_seconds").unwrap().equals_missing(&whole.drop("wall_seconds").unwrap().head(Some(killed_rows.len()))), "{sealed}\n{whole}");
    let clock: Vec<f64> = killed_rows.iter().map(|row| row.split(',').nth(8).unwrap().parse().unwrap()).collect();
    assert_eq!(sealed.column("wall_seconds").unwrap().f64().unwrap().into_no_null_iter().collect::<Vec<f64>>(), clock);
    let (sealed, whole) = (parquet(&dir, "evaluations"), parquet(&reference, "evaluations"));
    assert!(sealed.height() > 0 && sealed.equals_missing(&whole.head(Some(sealed.height()))), "{sealed}\n{whole}");
    let again = String::from_utf8_lossy(&tables(&dir.join("results/long")).stdout).into_owned();
    assert!(again.contains("seed-3: has its Parquet tables"), "{again}");

    let log = run_ok(sweep_command(&dir, LONG_RUN, &["--out", dir.join("results").to_str().unwrap()]));
    assert!(log.contains("resuming from its checkpoint after episode"), "{log}");
    assert!(log.contains("phase 3/3, success") && log.contains("env steps/s, ETA"), "the progress line says how learning goes: {log}");
    assert_eq!(records(&dir.join("results/long")), finished);
    // The manifest's time is the whole run's, both processes' (the last episode's clock), not
    // only the resumed process's.
    let episodes = std::fs::read_to_string(run_dir(&dir).join("episodes.csv")).unwrap();
    let last_episode_seconds: f64 = episodes.lines().last().unwrap().split(',').nth(8).unwrap().parse().unwrap();
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run_dir(&dir).join("manifest.json")).unwrap()).unwrap();
    let manifest_seconds = manifest["wall_seconds"].as_f64().unwrap();
    let killed_process_seconds: f64 = seen.last().unwrap().split(',').nth(8).unwrap().parse().unwrap();
    assert!((manifest_seconds - last_episode_seconds).abs() <= 1e-6 * last_episode_seconds, "manifest {manifest_seconds} s, last episode {last_episode_seconds} s");
    assert!(manifest_seconds > killed_process_seconds, "manifest {manifest_seconds} s, the killed process's last episode {killed_process_seconds} s");

    // What `tables` cannot read it names, and it writes nothing in its place.
    let out = tables(&dir.join("cache"));
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("cache: no run folder (one with a manifest.json) under it"), "{out:?}");
    let episodes_csv = run_dir(&reference).join("episodes.csv");
    let text = std::fs::read_to_string(&episodes_csv).unwrap();
    std::fs::write(&episodes_csv, text.replacen("\n3,", "\n3x,", 1)).unwrap();
    std::fs::remove_file(run_dir(&reference).join("episodes.parquet")).unwrap();
    let out = tables(&reference.join("results"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("seed-3/episodes.csv: ") && stderr.contains("line: 5"), "{stderr}");
    assert!(!run_dir(&reference).join("episodes.parquet").exists());
}

#[test]
fn run_runs_one_run_of_the_grid() {
    let dir = scratch("single");
    let file = dir.join("experiment.toml");
    std::fs::write(&file, TINY).unwrap();
    let run = |args: &[&str]| {
        Command::new(BIN).arg("run").arg(&file).args(args).arg("--out").arg(dir.join("results")).env("KITCHEN_SAC_CACHE", dir.join("cache")).output().unwrap()
    };
    let out = run(&["--task", "slide-cabinet", "--method", "three-phase", "--seed", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let manifest = std::fs::read_to_string(dir.join("results/tiny/slide-cabinet/three-phase/seed-1/manifest.json")).unwrap();
    assert!(manifest.contains("\"done\""));
    assert!(!dir.join("results/tiny/microwave").exists(), "only the one run");
    // One run on the whole machine: its pool has every core.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let manifest: serde_json::Value = serde_json::from_str(&manifest).unwrap();
    assert_eq!(manifest["threads"], cores, "{manifest}");
    // Run again, it is skipped; --fresh runs it again.
    let again = run(&["--task", "slide-cabinet", "--method", "three-phase", "--seed", "1"]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("already ended, skipped"), "{}", String::from_utf8_lossy(&again.stderr));
    let fresh = run(&["--task", "slide-cabinet", "--method", "three-phase", "--seed", "1", "--fresh"]);
    assert!(fresh.status.success() && !String::from_utf8_lossy(&fresh.stderr).contains("already ended"), "{}", String::from_utf8_lossy(&fresh.stderr));
    let out = run(&["--task", "microwave", "--method", "sac-demos", "--seed", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("has no run microwave / sac-demos / seed 0"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn overrides_are_recorded_and_a_folder_refuses_another_configuration() {
    let dir = scratch("overrides");
    let out = dir.join("results");
    let single = ["--out", out.to_str().unwrap(), "--set", "tasks=[\"microwave\"]", "--set", "seeds=[0]", "--set", "methods.sac.phases=[{ episodes = 1, expert_ratio = 0.0 }]"];
    let with_hidden: Vec<&str> = single.iter().copied().chain(["--set", "sac.hidden=[4, 4]"]).collect();
    run_ok(sweep_command(&dir, TINY, &with_hidden));
    let config = std::fs::read_to_string(out.join("tiny/microwave/sac/seed-0/config.json")).unwrap();
    let config: serde_json::Value = serde_json::from_str(&config).unwrap();
    assert_eq!(config["run"]["sac"]["hidden"], serde_json::json!([4, 4]), "the override is in config.json");
    assert_eq!(config["run"]["schedule"][0]["episodes"], 1);

    // The same folder under the file's own hidden sizes: refused before anything runs.
    let before = records(&out.join("tiny"));
    let refused = sweep_command(&dir, TINY, &single).output().unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "{stderr}");
    assert!(stderr.contains("microwave / sac / seed 0: run.sac.hidden[0]: 4 → 8; run.sac.hidden[1]: 4 → 8"), "{stderr}");
    assert!(stderr.contains("--fresh"), "{stderr}");
    assert_eq!(records(&out.join("tiny")), before, "nothing was touched");

    // A bad override is named like a bad key in the file.
    let bad = sweep_command(&dir, TINY, &["--out", out.to_str().unwrap(), "--set", "sac.hiden=[4]"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && stderr.contains("`sac.hiden`: unknown") && stderr.contains("(from --set sac.hiden=[4])"), "{stderr}");
}

/// Sends `signal` to a sweep in the middle of its run, then checks what it left and that the
/// same command finishes it with the records of an uninterrupted sweep. With `block_parquet`,
/// the stopped run cannot write its episode table's Parquet file (a directory where its temporary
/// file goes, as a full disk would refuse it): it still stops as it should, keeping CSV tables
/// that `tables` completes.
fn stopped_by(signal: &str, name: &str, block_parquet: bool) {
    let reference = scratch(&format!("{name}-uninterrupted"));
    run_ok(sweep_command(&reference, LONG_RUN, &["--out", reference.join("results").to_str().unwrap()]));
    let run_dir = |root: &Path| root.join("results/long/microwave/three-phase/seed-3");

    let dir = scratch(name);
    let child = sweep_command(&dir, LONG_RUN, &["--out", dir.join("results").to_str().unwrap()]).stderr(Stdio::piped()).spawn().unwrap();
    let started = Instant::now();
    // Between two regular checkpoints (every 2 episodes): 3 episodes done.
    while std::fs::read_to_string(run_dir(&dir).join("episodes.csv")).map_or(0, |t| t.lines().count()) < 1 + 3 {
        assert!(started.elapsed() < Duration::from_secs(120), "no episodes in time");
        std::thread::sleep(Duration::from_millis(2));
    }
    let blocker = run_dir(&dir).join(format!(".episodes.parquet.tmp-{}", child.id()));
    if block_parquet {
        std::fs::create_dir(&blocker).unwrap();
    }
    assert!(Command::new("kill").args([signal, &child.id().to_string()]).status().unwrap().success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(75), "{stderr}");
    assert_eq!(stderr.contains("its whole tables were not written"), block_parquet, "{stderr}");
    assert!(stderr.contains("stopped by a signal") && stderr.contains("interrupted: microwave / three-phase / seed 3"), "{stderr}");
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run_dir(&dir).join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["status"], "interrupted", "{manifest}");
    let episodes = manifest["episodes"].as_u64().unwrap() as usize;
    assert!((3..14).contains(&episodes), "{manifest}");
    assert!(run_dir(&dir).join("checkpoint.bin").exists(), "a checkpoint where it stopped");
    let rows = std::fs::read_to_string(run_dir(&dir).join("episodes.csv")).unwrap().lines().count() - 1;
    assert_eq!(rows, episodes, "no episode after the checkpoint");
    if block_parquet {
        assert!(stderr.contains("`kitchen-sac tables` writes their Parquet copies"), "{stderr}");
        assert!(!run_dir(&dir).join("episodes.parquet").exists() && !run_dir(&dir).join("evaluations.parquet").exists());
        std::fs::remove_dir(&blocker).unwrap();
        let tables = Command::new(BIN).arg("tables").arg(dir.join("results")).output().unwrap();
        let text = String::from_utf8_lossy(&tables.stdout);
        assert!(tables.status.success() && text.contains(&format!("seed-3: wrote episodes.parquet ({episodes} rows)")), "{text}");
    }
    // A stopped run's whole tables, as an ended run has them: the Parquet ones hold the CSV's rows.
    for table in ["episodes", "evaluations"] {
        let csv_rows = std::fs::read_to_string(run_dir(&dir).join(format!("{table}.csv"))).unwrap().lines().count() - 1;
        let frame = kitchen_sac::metrics::read_parquet(&run_dir(&dir).join(format!("{table}.parquet"))).unwrap();
        assert_eq!(frame.height(), csv_rows, "{table}.parquet of a stopped run");
    }
    if signal == "-TERM" {
        // `bench train --from` times the unfinished run from its checkpoint and only reads the
        // folder: the resume below still gives the uninterrupted records.
        let bench = Command::new(BIN).args(["bench", "train", "--from"]).arg(run_dir(&dir)).args(["--episodes", "2"]).output().unwrap();
        let text = String::from_utf8_lossy(&bench.stdout);
        assert!(bench.status.success(), "{}", String::from_utf8_lossy(&bench.stderr));
        assert!(text.contains(&format!("microwave / three-phase / seed 3, from its checkpoint after episode {episodes}")), "{text}");
        assert!(text.contains("1 thread): ") && text.contains("updates/s") && text.contains("time per env step: physics"), "{text}");
        // `probe` reads the same checkpoint: the buffer's make-up, a mini-batch of the phase,
        // the critics on both stores.
        let probe = Command::new(BIN).arg("probe").arg(run_dir(&dir)).args(["--rows", "16"]).output().unwrap();
        let text = String::from_utf8_lossy(&probe.stdout);
        assert!(probe.status.success(), "{}", String::from_utf8_lossy(&probe.stderr));
        assert!(text.contains(&format!("microwave / three-phase / seed 3: its checkpoint after episode {episodes}")), "{text}");
        assert!(text.contains("demonstration transitions") && text.contains("of 8 rows from the demonstrations"), "{text}");
        let q_line = text.lines().find(|l| l.trim_start().starts_with("mean min Q(s, a)")).unwrap_or_else(|| panic!("{text}"));
        assert_eq!(q_line.split_whitespace().filter(|w| w.parse::<f64>().is_ok()).count(), 2, "a value for each store: {q_line}");
        let entropy_line = text.lines().find(|l| l.trim_start().starts_with("policy entropy")).unwrap_or_else(|| panic!("{text}"));
        let entropies: Vec<f64> = entropy_line.split_whitespace().filter_map(|w| w.parse::<f64>().ok()).collect();
        assert!(entropies.len() == 2 && entropies.iter().all(|h| h.is_finite()), "an entropy for each store: {entropy_line}");
    }

    let log = run_ok(sweep_command(&dir, LONG_RUN, &["--out", dir.join("results").to_str().unwrap()]));
    assert!(log.contains(&format!("resuming from its checkpoint after episode {episodes}")), "{log}");
    assert_eq!(records(&dir.join("results/long")), records(&reference.join("results/long")));
}

#[test]
fn a_run_another_process_is_running_is_skipped() {
    let dir = scratch("locked");
    let long = LONG_RUN.replace("{ episodes = 6, expert_ratio = 0.0 }", "{ episodes = 400, expert_ratio = 0.0 }");
    let out = dir.join("results");
    let mut first = sweep_command(&dir, &long, &["--out", out.to_str().unwrap()]).stderr(Stdio::null()).spawn().unwrap();
    let episodes = out.join("long/microwave/three-phase/seed-3/episodes.csv");
    let started = Instant::now();
    while std::fs::read_to_string(&episodes).map_or(0, |t| t.lines().count()) < 2 {
        assert!(started.elapsed() < Duration::from_secs(120), "no episodes in time");
        std::thread::sleep(Duration::from_millis(5));
    }
    // A second sweep on the folder leaves the run to the first and ends at once.
    let second = run_ok(sweep_command(&dir, &long, &["--out", out.to_str().unwrap()]));
    assert!(second.contains("microwave / three-phase / seed 3: being run by another process on this folder, skipped"), "{second}");
    assert!(second.contains("0 runs ran") && second.contains("not run here: microwave / three-phase / seed 3"), "{second}");
    // `tables` leaves its live tables to it.
    let tables = Command::new(BIN).arg("tables").arg(&out).output().unwrap();
    let text = String::from_utf8_lossy(&tables.stdout);
    assert!(tables.status.success() && text.contains("seed-3: being run by another process, left alone"), "{text}");
    assert!(!episodes.with_file_name("episodes.parquet").exists());
    assert!(first.try_wait().unwrap().is_none(), "the first sweep is still running");
    assert!(Command::new("kill").args(["-TERM", &first.id().to_string()]).status().unwrap().success());
    assert_eq!(first.wait().unwrap().code(), Some(75));
    // Its lock went with it: the same command resumes the run.
    let mut resumed = sweep_command(&dir, &long, &["--out", out.to_str().unwrap()]).stderr(Stdio::piped()).spawn().unwrap();
    let started = Instant::now();
    let mut log = String::new();
    while !log.contains("resuming from its checkpoint") {
        assert!(started.elapsed() < Duration::from_secs(60), "not resumed: {log}");
        std::thread::sleep(Duration::from_millis(50));
        // The log so far: stop the resumed sweep once it has said where it resumed.
        if let Some(stderr) = resumed.stderr.as_mut() {
            let mut chunk = [0u8; 4096];
            if let Ok(n) = std::io::Read::read(stderr, &mut chunk) {
                log.push_str(&String::from_utf8_lossy(&chunk[..n]));
            }
        }
    }
    resumed.kill().unwrap();
    resumed.wait().unwrap();
}

#[test]
fn sigterm_checkpoints_the_running_runs_and_exits_for_a_requeue() {
    stopped_by("-TERM", "sigterm", false);
}

#[test]
fn ctrl_c_stops_a_sweep_the_same_way_even_where_its_tables_cannot_be_written() {
    stopped_by("-INT", "sigint", true);
}
