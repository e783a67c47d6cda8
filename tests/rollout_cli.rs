//! `kitchen-sac env rollout`: replays actions from a CSV file into a per-step trace.

mod common;

use std::path::PathBuf;
use std::process::Command;

use common::*;

const BIN: &str = env!("CARGO_BIN_EXE_kitchen-sac");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kitchen-sac-rollout-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn rollout(args: &[&str], actions: &str, dir: &std::path::Path) -> (bool, String, Option<csv::Reader<std::fs::File>>) {
    let actions_path = dir.join("actions.csv");
    let out_path = dir.join("trace.csv");
    std::fs::write(&actions_path, actions).unwrap();
    let _ = std::fs::remove_file(&out_path);
    let out = Command::new(BIN)
        .args(["env", "rollout"])
        .args(args)
        .arg("--actions")
        .arg(&actions_path)
        .arg("--out")
        .arg(&out_path)
        .output()
        .unwrap();
    let reader = out_path.exists().then(|| csv::Reader::from_path(&out_path).unwrap());
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned(), reader)
}

#[test]
fn trace_matches_the_reference_rollout() {
    let reference = reference();
    let case = reference["rollouts"].as_array().unwrap().iter().find(|r| r["name"] == "sine-noisy").unwrap().clone();
    let actions: String = case["actions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| floats(a).iter().map(f64::to_string).collect::<Vec<_>>().join(",") + "\n")
        .collect();
    let dir = scratch("reference");
    let task_args = ["--task", "top-burner", "--seed", "7"];
    // The reference case observes two tasks; the command line takes one, so compare the 59
    // plain observation values and qpos, which do not depend on the task list.
    let (ok, stderr, reader) = rollout(&[&task_args[..], &["--plain-observation"]].concat(), &format!("a0,a1,a2,a3,a4,a5,a6,a7,a8\n{actions}"), &dir);
    assert!(ok, "{stderr}");
    let mut reader = reader.unwrap();
    let header: Vec<String> = reader.headers().unwrap().iter().map(String::from).collect();
    let mut expected_header: Vec<String> = ["step", "reward", "terminated", "truncated"].map(String::from).to_vec();
    expected_header.extend((0..59).map(|i| format!("obs_{i}")));
    expected_header.extend((0..30).map(|i| format!("qpos_{i}")));
    assert_eq!(header, expected_header);
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 21, "reset + 20 steps");
    for (t, row) in rows.iter().enumerate() {
        assert_eq!(row[0].parse::<usize>().unwrap(), t);
        let values: Vec<f64> = row.iter().skip(4).map(|v| v.parse().unwrap()).collect();
        let obs_diff = max_abs_diff(&values[..59], &floats(&case["obs"][t])[..59]);
        let qpos_diff = max_abs_diff(&values[59..], &floats(&case["qpos"][t]));
        let tolerance = if t == 0 { 1e-12 } else { 1e-6 };
        assert!(obs_diff <= tolerance && qpos_diff <= tolerance, "step {t}: obs {obs_diff:e}, qpos {qpos_diff:e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn paper_preset_goal_observation_has_61_columns_for_microwave() {
    let dir = scratch("paper");
    let (ok, stderr, reader) = rollout(&["--task", "microwave", "--preset", "paper"], "0,0,0,0,0,0,0,0,0\n", &dir);
    assert!(ok, "{stderr}");
    let mut reader = reader.unwrap();
    let obs_columns = reader.headers().unwrap().iter().filter(|h| h.starts_with("obs_")).count();
    assert_eq!(obs_columns, 61);
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 2);
    // The last two observation values are achieved and desired goal of the microwave door.
    assert_eq!(rows[0][4 + 60].parse::<f64>().unwrap(), -0.75);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_action_files_name_the_line_and_column() {
    let dir = scratch("bad");
    let (ok, stderr, reader) = rollout(&["--task", "microwave"], "0,0,0,0,0,0,0,0,0\n0,0,0,0,0,0,0,0\n", &dir);
    assert!(!ok && reader.is_none(), "a bad file writes no trace");
    assert!(stderr.contains("line 2") && stderr.contains("expected 9 action values, found 8"), "{stderr}");

    let (ok, stderr, _) = rollout(&["--task", "microwave"], "0,0,0,0,0,0,0,0,0\n0,0,NaN,0,0,0,0,0,0\n", &dir);
    assert!(!ok);
    assert!(stderr.contains("line 2, column 3") && stderr.contains("not a finite number"), "{stderr}");

    let (ok, stderr, _) = rollout(&["--task", "microwave"], "0,0,0,0,inf,0,0,0,0\n", &dir);
    assert!(!ok);
    assert!(stderr.contains("line 1, column 5"), "{stderr}");

    let (ok, stderr, _) = rollout(&["--task", "microwave"], "", &dir);
    assert!(!ok && stderr.contains("holds no actions"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}
