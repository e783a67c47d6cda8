//! `figures` on a small sweep: the expected files, decodable PNGs, the report against the
//! summary, and bad input.

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_kitchen-sac");

const SWEEP: &str = r#"
name = "fig"
preset = "paper"
tasks = ["microwave", "slide cabinet"]
seeds = [0, 1, 2]
[env]
max_episode_steps = 12
[sac]
hidden = [8, 8]
batch_size = 8
buffer_capacity = 5000
updates_per_step = 1
warmup_transitions = 20
[demos]
source = "scripted"
episodes = 2
variety = { action_noise = 0.05 }
[methods.sac]
phases = [{ episodes = 3, expert_ratio = 0.0 }]
[methods.sac-demos]
phases = [{ episodes = 3, expert_ratio = 1.0 }]
[methods.three-phase]
phases = [{ episodes = 1, expert_ratio = 0.5 }, { episodes = 1, expert_ratio = 0.25 }, { episodes = 1, expert_ratio = 0.0 }]
"#;

fn sweep(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let file = dir.join("fig.toml");
    std::fs::write(&file, SWEEP).unwrap();
    let out = Command::new(BIN)
        .arg("sweep")
        .arg(&file)
        .arg("--out")
        .arg(dir.join("results"))
        .env("KITCHEN_SAC_CACHE", dir.join("cache"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    dir.join("results/fig")
}

/// The words of an SVG's text elements in order, one space between elements (a long title
/// wraps onto several).
fn svg_text(svg: &str) -> String {
    svg.split("<text").skip(1).filter_map(|element| Some(element.split_once('>')?.1.split_once("</text>")?.0.trim())).collect::<Vec<_>>().join(" ")
}

fn figures(folder: &Path) -> std::process::Output {
    Command::new(BIN).arg("figures").arg(folder).output().unwrap()
}

#[test]
fn figures_of_a_sweep() {
    let dir = std::env::temp_dir().join(format!("kitchen-sac-figures-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let folder = sweep(&dir);
    let out = figures(&folder);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let mut expected = vec![
        "figure-3-microwave-sac",
        "figure-4-microwave-sac-demos",
        "figure-5-microwave-three-phase",
        "figure-8-slide-cabinet-three-phase",
        "training-slide-cabinet-sac",
        "training-slide-cabinet-sac-demos",
        "success-microwave",
        "success-slide-cabinet",
        "final-success",
    ];
    // The critics' values, the policy's entropy and α, one figure per (task, method).
    let critic_policy: Vec<String> = ["microwave", "slide-cabinet"]
        .iter()
        .flat_map(|t| ["sac", "sac-demos", "three-phase"].map(|m| format!("critic-policy-{t}-{m}")))
        .collect();
    expected.extend(critic_policy.iter().map(String::as_str));
    expected.sort();
    let mut found: Vec<String> = std::fs::read_dir(folder.join("figures")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    found.sort();
    let wanted: Vec<String> = expected.iter().flat_map(|s| [format!("{s}.png"), format!("{s}.svg")]).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
    assert_eq!(found, wanted);
    for name in &found {
        let path = folder.join("figures").join(name);
        if name.ends_with(".png") {
            let image = image::open(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(image.width() >= 1000 && image.height() >= 600, "{name}");
        } else {
            let svg = std::fs::read_to_string(&path).unwrap();
            assert!(svg.starts_with("<svg") && svg.contains("</svg>") && svg.contains("<text"), "{name}: text is drawn");
        }
    }

    // Titles name the scripted demonstrations only where the drawn runs learned from them.
    let svg = |stem: &str| std::fs::read_to_string(folder.join("figures").join(format!("{stem}.svg"))).unwrap();
    for stem in ["figure-4-microwave-sac-demos", "figure-5-microwave-three-phase", "critic-policy-slide-cabinet-three-phase", "success-microwave", "final-success"] {
        assert!(svg(stem).contains("synthetic scripted demonstrations"), "{stem}: its runs used scripted demonstrations");
    }
    for stem in ["figure-3-microwave-sac", "training-slide-cabinet-sac", "critic-policy-microwave-sac"] {
        assert!(!svg(stem).contains("synthetic scripted demonstrations"), "{stem}: vanilla SAC uses no demonstrations");
    }

    // The report's table: one row per (task, method), means over seeds from summary.csv.
    let report = std::fs::read_to_string(folder.join("REPORT.md")).unwrap();
    assert!(report.contains("**SYNTHETIC**"), "the demonstrations are labelled synthetic");
    assert!(report.contains("expert variety: pre-grasp jitter ±0.01 m, lead 0.035–0.045 m, step cap 0.025–0.035 m, ≤ 3 start actions within ±0.3, action noise σ = 0.05"), "the expert's variety is named: {report}");
    let summary = std::fs::read_to_string(folder.join("summary.csv")).unwrap();
    let mut lines = summary.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<String>> = lines.map(|l| l.split(',').map(String::from).collect()).collect();
    for task in ["microwave", "slide cabinet"] {
        for method in ["sac", "sac-demos", "three-phase"] {
            let seeds: Vec<&Vec<String>> = rows.iter().filter(|r| r[col("task")] == task && r[col("method")] == method).collect();
            assert_eq!(seeds.len(), 3);
            let mean = |name: &str| seeds.iter().map(|r| r[col(name)].parse::<f64>().unwrap()).sum::<f64>() / 3.0;
            let line = report.lines().find(|l| l.starts_with(&format!("| {task} | {method} |"))).unwrap_or_else(|| panic!("{task} / {method} row"));
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            assert_eq!(cells[3], "3 of 3 ended", "the seeds run of the grid's: {line}");
            assert!(cells[4].starts_with(&format!("{:.2}", mean("phase_1"))), "{line}");
            assert!(cells[7].starts_with(&format!("{:.2}", mean("last_100"))), "{line}");
        }
    }
    assert!(report.contains("| microwave | three-phase | 3 of 3 ended |") && report.contains("0.20 / 0.90 / 0.98 / 0.99"), "the paper's numbers sit beside ours");
    for stem in &expected {
        assert!(report.contains(&format!("figures/{stem}.png")), "the report links {stem}");
    }
    assert!(report.contains("None: every run folder has its files."));
    // No tiny run is evaluated after its last episode, so no snapshot figure is drawn, and why.
    assert!(report.contains("- Figure 12 (microwave): not drawn: no finished three-phase run's saved policy succeeded in its last evaluation\n"), "{report}");
    // Q and entropy per phase, one row per run: three phases for three-phase SAC, one for the others.
    let critics = report.split("## Critics and policy").nth(1).unwrap().split("\n## ").next().unwrap();
    let row = critics.lines().find(|l| l.starts_with("| microwave | three-phase | 1 |")).unwrap_or_else(|| panic!("{critics}"));
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    assert!(cells[4..7].iter().all(|c| c.split(" / ").count() == 2 && c.split(" / ").all(|v| v.parse::<f64>().is_ok())), "{row}");
    let row = critics.lines().find(|l| l.starts_with("| slide cabinet | sac | 2 |")).unwrap_or_else(|| panic!("{critics}"));
    assert!(row.ends_with("| – | – |") && !row.contains("| – | – | – |"), "one phase: {row}");
    assert_eq!(critics.lines().filter(|l| l.starts_with("| microwave |") || l.starts_with("| slide cabinet |")).count(), 18, "{critics}");
    assert!(critics.contains("9 · ln 2 = 6.24 nats") && critics.contains("= 61.8 (γ = 0.99, α fixed at 0.1)"), "{critics}");

    // Committed results keep the smoothed, thinned updates instead of the full table: the
    // figures drawn from them are the same.
    let run = folder.join("microwave/three-phase/seed-0");
    assert!(run.join("updates-smoothed.parquet").is_file() && run.join("updates-smoothed.csv").is_file());
    let before = std::fs::read(folder.join("figures/figure-5-microwave-three-phase.svg")).unwrap();
    let critic_svg = folder.join("figures/critic-policy-microwave-three-phase.svg");
    let critic_before = std::fs::read(&critic_svg).unwrap();
    std::fs::remove_file(run.join("updates.parquet")).unwrap();
    std::fs::remove_file(run.join("updates.csv")).unwrap();
    let out = figures(&folder);
    assert!(out.status.success() && !String::from_utf8_lossy(&out.stderr).contains("gap:"), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(folder.join("figures/figure-5-microwave-three-phase.svg")).unwrap(), before, "same figure from the smoothed updates");
    assert_eq!(std::fs::read(&critic_svg).unwrap(), critic_before, "same critic-policy figure from the smoothed updates");
    // A smoothed table written before α, entropy and Q were kept still draws the losses; its
    // run is left out of the critic-policy figure, which says so.
    let smoothed = run.join("updates-smoothed.parquet");
    let mut frame = kitchen_sac::metrics::read_parquet(&smoothed).unwrap().drop_many(["alpha", "entropy", "mean_q"]);
    kitchen_sac::metrics::write_table(&mut frame, &run, "updates-smoothed").unwrap();
    let out = figures(&folder);
    assert!(out.status.success() && !String::from_utf8_lossy(&out.stderr).contains("gap:"), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(folder.join("figures/figure-5-microwave-three-phase.svg")).unwrap(), before, "the losses as before");
    let svg = std::fs::read_to_string(&critic_svg).unwrap();
    assert!(svg_text(&svg).contains("2 of 3 seeds (the rest recorded no Q or entropy)"), "the figure says who is left out");
    let report = std::fs::read_to_string(folder.join("REPORT.md")).unwrap();
    let critics = report.split("## Critics and policy").nth(1).unwrap().split("\n## ").next().unwrap();
    assert!(!critics.contains("| microwave | three-phase | 0 |") && critics.contains("| microwave | three-phase | 1 |"), "{critics}");
    // Other smoothing than the file's is a gap that says why.
    let out = Command::new(BIN).arg("figures").arg(&folder).args(["--ema-alpha", "0.5"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("made with EMA α = 0.3"), "{}", String::from_utf8_lossy(&out.stderr));
    let out = figures(&folder);
    assert!(out.status.success());

    // A run still going: drawn from its live CSV tables (an unfinished last line dropped),
    // marked as running on its figure and in the report, and left out of the means over seeds
    // and of the final-success figure. Its first episode is made a success (none of the ended
    // runs' 12-step episodes is), so a mean that counted it would show.
    let running = folder.join("microwave/three-phase/seed-1");
    for table in ["episodes", "updates", "evaluations"] {
        std::fs::remove_file(running.join(format!("{table}.parquet"))).unwrap();
    }
    let episodes = std::fs::read_to_string(running.join("episodes.csv")).unwrap().replacen(",false,", ",true,", 1);
    let first_two: Vec<&str> = episodes.lines().take(3).collect();
    std::fs::write(running.join("episodes.csv"), format!("{}\n3,0.0,fal", first_two.join("\n"))).unwrap();
    let manifest_path = running.join("manifest.json");
    let manifest = std::fs::read_to_string(&manifest_path).unwrap();
    std::fs::write(&manifest_path, manifest.replace("\"status\": \"done\"", "\"status\": \"running\"")).unwrap();
    // The summary is written again (a run is unfinished); an ended run whose full update table is
    // gone, as in a clone, keeps the final losses the summary had.
    let summary_row = |summary: &str| summary.lines().find(|l| l.starts_with("slide cabinet,three-phase,0,")).unwrap().to_string();
    let ended_row = summary_row(&std::fs::read_to_string(folder.join("summary.csv")).unwrap());
    assert!(!ended_row.ends_with(",,"), "{ended_row}");
    for table in ["updates.parquet", "updates.csv"] {
        let _ = std::fs::remove_file(folder.join("slide-cabinet/three-phase/seed-0").join(table));
    }
    let out = figures(&folder);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("gap: microwave/three-phase/seed-1: unfinished (running), 2 of 3 episodes so far (drawn from its live tables)"), "{stderr}");
    let svg = std::fs::read_to_string(folder.join("figures/figure-5-microwave-three-phase.svg")).unwrap();
    assert!(svg_text(&svg).contains("UNFINISHED: seed 1 at 2/3 (running)"), "the figure marks the unfinished run");
    let success_svg = std::fs::read_to_string(folder.join("figures/success-microwave.svg")).unwrap();
    assert!(svg_text(&success_svg).contains("UNFINISHED: three-phase seed 1 at 2/3 (running)"), "so does the comparison of the methods");
    let report = std::fs::read_to_string(folder.join("REPORT.md")).unwrap();
    assert!(
        report.contains("| microwave | three-phase | 2 of 3 ended (**unfinished, not in the mean**: seed 1 at 2/3, running — so far 1.00 / 0.00 / – / 0.50) | 0.00 [0.00, 0.00] |"),
        "the report's table marks it and leaves it out of the mean: {report}"
    );
    let final_svg = std::fs::read_to_string(folder.join("figures/final-success.svg")).unwrap();
    assert!(svg_text(&final_svg).contains("ended runs only (1 unfinished left out)"), "the final-success figure says it leaves the run out");
    let summary = std::fs::read_to_string(folder.join("summary.csv")).unwrap();
    assert!(summary.lines().any(|l| l.starts_with("microwave,three-phase,1,running,2,")), "{summary}");
    assert_eq!(summary_row(&summary), ended_row, "the final losses are kept");
    // Where no run has ended, the cells pool the unfinished runs' records so far, and each run's
    // own records, of its own length, stand beside them.
    let others: Vec<(PathBuf, String)> = ["seed-0", "seed-2"]
        .iter()
        .map(|seed| {
            let path = folder.join("microwave/three-phase").join(seed).join("manifest.json");
            let text = std::fs::read_to_string(&path).unwrap();
            std::fs::write(&path, text.replace("\"status\": \"done\"", "\"status\": \"running\"")).unwrap();
            (path, text)
        })
        .collect();
    let out = figures(&folder);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // Their whole tables are still there, as a run stopped by a signal leaves them.
    assert!(stderr.contains("gap: microwave/three-phase/seed-0: unfinished (running), 3 of 3 episodes so far (drawn from its tables as it stopped)"), "{stderr}");
    let report = std::fs::read_to_string(folder.join("REPORT.md")).unwrap();
    let row = report.lines().find(|l| l.starts_with("| microwave | three-phase |")).unwrap_or_else(|| panic!("{report}"));
    assert!(row.starts_with("| microwave | three-phase | 0 of 3 ended (**unfinished**, the cells are records so far: seed 0 at 3/3, running — so far "), "{row}");
    assert!(row.contains("; seed 1 at 2/3, running — so far 1.00 / 0.00 / – / 0.50; seed 2 at 3/3, running — so far "), "{row}");
    for (path, text) in others {
        std::fs::write(path, text).unwrap();
    }
    std::fs::write(&manifest_path, manifest).unwrap();

    // A run with a missing file is a marked gap, not a silent hole.
    std::fs::remove_file(folder.join("slide-cabinet/sac/seed-2/episodes.parquet")).unwrap();
    std::fs::remove_file(folder.join("slide-cabinet/sac/seed-2/episodes.csv")).unwrap();
    let out = figures(&folder);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("gap: slide-cabinet/sac/seed-2: missing episodes.parquet"));
    let report = std::fs::read_to_string(folder.join("REPORT.md")).unwrap();
    assert!(report.contains("- slide-cabinet/sac/seed-2: missing episodes.parquet"), "{report}");
    let svg = std::fs::read_to_string(folder.join("figures/training-slide-cabinet-sac.svg")).unwrap();
    assert!(svg_text(&svg).contains("missing: seed 2"), "the figure names the missing seed");

    // The physics backend is on every title and in the report.
    let backend = format!("MuJoCo {}, f32", kitchen_sac::sim::library_version_string());
    assert!(report.contains(&format!("All 18 runs were simulated on {backend} (the MuJoCo release, then the precision")), "{report}");
    for stem in &expected {
        let svg = std::fs::read_to_string(folder.join(format!("figures/{stem}.svg"))).unwrap();
        assert!(svg_text(&svg).contains(&backend) && !svg_text(&svg).contains("MIXED"), "{stem} names {backend}");
    }

    // Runs from two backends in one folder: a warning, marked titles, and a report that says so.
    let manifest_path = folder.join("microwave/sac/seed-0/manifest.json");
    let mut manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&manifest_path).unwrap()).unwrap();
    manifest["mujoco_version"] = "0.0.1".into();
    manifest["precision"] = "bf16".into();
    std::fs::write(&manifest_path, serde_json::to_string(&manifest).unwrap()).unwrap();
    let out = figures(&folder);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("WARNING:") && stderr.contains(&format!("MIXED BACKENDS: these runs were computed with different MuJoCo releases or precisions (MuJoCo 0.0.1, bf16: 1 run, {backend}: 17 runs)")), "{stderr}");
    let report = std::fs::read_to_string(folder.join("REPORT.md")).unwrap();
    assert!(report.contains("**WARNING: MIXED BACKENDS.**") && report.contains("- MuJoCo 0.0.1, bf16: microwave / sac (seed 0)\n"), "{report}");
    assert!(report.contains("microwave / sac (seeds 1, 2); microwave / sac-demos (seeds 0, 1, 2);"), "{report}");
    assert!(report.contains(&format!("| **MIXED**: MuJoCo 0.0.1, bf16: 1 run, {backend}: 2 runs |")), "{report}");
    for (stem, mixed) in [("final-success", true), ("success-microwave", true), ("figure-3-microwave-sac", true), ("figure-4-microwave-sac-demos", false)] {
        let svg = std::fs::read_to_string(folder.join(format!("figures/{stem}.svg"))).unwrap();
        assert_eq!(svg_text(&svg).contains("MIXED BACKENDS"), mixed, "{stem}");
    }

    // A snapshot figure whose policy succeeded but whose weights are not here (a clone keeps
    // only some): said so, and a figure drawn before from those weights stays linked.
    let run = folder.join("slide-cabinet/three-phase/seed-0");
    // The tiny runs are not evaluated: a last evaluation after their last episode is written.
    std::fs::remove_file(run.join("evaluations.parquet")).unwrap();
    let header = std::fs::read_to_string(run.join("evaluations.csv")).unwrap();
    std::fs::write(run.join("evaluations.csv"), format!("{}\n3,36,5,60.0,0.6\n", header.trim_end())).unwrap();
    let mut evaluations = kitchen_sac::metrics::read_table(&run, "evaluations").unwrap();
    kitchen_sac::metrics::write_table(&mut evaluations, &run, "evaluations").unwrap();
    std::fs::remove_file(run.join("policy/actor.safetensors")).unwrap();
    let figure_11 = |report: &str| report.lines().find(|l| l.starts_with("- Figure 11 (slide cabinet)")).unwrap_or_else(|| panic!("{report}")).to_string();
    let out = figures(&folder);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report = std::fs::read_to_string(folder.join("REPORT.md")).unwrap();
    assert_eq!(figure_11(&report), "- Figure 11 (slide cabinet): not drawn: slide cabinet / three-phase / seed 0's policy weights (policy/actor.safetensors) are not in its folder");
    let earlier = folder.join("figures/figure-11-slide-cabinet-snapshots.png");
    std::fs::write(&earlier, b"drawn before").unwrap();
    std::fs::write(earlier.with_extension("txt"), "three-phase / seed 0, evaluation episode on env seed 1000001 (9 steps)").unwrap();
    let out = figures(&folder);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report = std::fs::read_to_string(folder.join("REPORT.md")).unwrap();
    assert_eq!(
        figure_11(&report),
        "- Figure 11 (slide cabinet), frames of a successful episode: [PNG](figures/figure-11-slide-cabinet-snapshots.png) — three-phase / seed 0, evaluation episode on env seed 1000001 (9 steps); drawn by an earlier `figures`, not redrawn here: slide cabinet / three-phase / seed 0's policy weights (policy/actor.safetensors) are not in its folder"
    );
    assert_eq!(std::fs::read(&earlier).unwrap(), b"drawn before", "the earlier figure is kept as it was");
}

#[test]
fn a_folder_that_is_not_a_sweep_is_an_error() {
    let dir = std::env::temp_dir().join(format!("kitchen-sac-figures-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = figures(&dir);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("not a sweep folder"), "{stderr}");
    let out = figures(Path::new("/no/such/sweep"));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no such folder"));
}
