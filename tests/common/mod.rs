//! Helpers shared by the integration tests: the reference fixture and environment builders.
#![allow(dead_code)]

use kitchen_sac::env::kitchen::{KitchenConfig, KitchenEnv, Preset, Task};
use serde_json::Value;

/// `tests/fixtures/reference.json`, written by `scripts/make-reference-fixtures.sh` from
/// Gymnasium-Robotics 1.4.2 on mujoco 3.3.7.
pub fn reference() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/reference.json");
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).expect("reference.json is valid JSON")
}

pub fn floats(value: &Value) -> Vec<f64> {
    value.as_array().expect("an array").iter().map(|v| v.as_f64().expect("a number")).collect()
}

pub fn tasks(value: &Value) -> Vec<Task> {
    value.as_array().unwrap().iter().map(|v| v.as_str().unwrap().parse().unwrap()).collect()
}

pub fn names(value: &Value) -> Vec<String> {
    value.as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect()
}

pub fn sorted_names(tasks: &[Task]) -> Vec<String> {
    let mut names: Vec<String> = tasks.iter().map(|t| t.name().to_string()).collect();
    names.sort();
    names
}

/// A gymnasium-preset environment; panics with the loader's message (which names the setup
/// script) when the model files are missing.
pub fn kitchen(config: KitchenConfig) -> KitchenEnv {
    KitchenEnv::new(config).unwrap_or_else(|e| panic!("{e}"))
}

pub fn gymnasium(tasks: Vec<Task>) -> KitchenConfig {
    KitchenConfig::preset(Preset::Gymnasium, tasks)
}

pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// Every run folder's records (CSV, wall-clock columns removed), keyed by its relative path.
pub fn records(sweep: &std::path::Path) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut stack = vec![sweep.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "csv") && path.file_name().unwrap() != "summary.csv" {
                let mut reader = csv::Reader::from_path(&path).unwrap();
                let headers = reader.headers().unwrap().clone();
                let keep: Vec<usize> = (0..headers.len()).filter(|&i| &headers[i] != "wall_seconds").collect();
                let mut text = keep.iter().map(|&i| headers[i].to_string()).collect::<Vec<_>>().join(",");
                for row in reader.records() {
                    let row = row.unwrap();
                    text += "\n";
                    text += &keep.iter().map(|&i| row[i].to_string()).collect::<Vec<_>>().join(",");
                }
                out.push((path.strip_prefix(sweep).unwrap().display().to_string(), text));
            }
        }
    }
    out.sort();
    out
}

