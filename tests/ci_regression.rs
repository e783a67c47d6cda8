//! CI's regression check: `sweep experiments/ci.toml` must reproduce the committed summary
//! `experiments/ci-reference.csv` (or its AVX2 twin, below).
//!
//! Runs are deterministic (same binary, same CPU kind: bit-identical records), so text and
//! integer columns must be equal and success rates exactly equal; float columns (mean return,
//! final losses) are compared with a relative tolerance of 1e-6. A CPU with other vector units
//! makes oneDNN pick other matrix-multiply kernels, whose rounding differs by more than that
//! (AVX2 against AVX-512: final losses 2e-5 to 3e-5 apart, success rates and returns equal), so
//! each vector-unit family has its reference: `experiments/ci-reference.csv` (AVX-512, the Intel
//! Xeon these were first made on) and `experiments/ci-reference-avx2.csv` (AVX2 without AVX-512,
//! e.g. AMD EPYC Zen 3). A change that alters learning moves these numbers far more than either
//! gap. After an intended change, regenerate the reference of this machine's family with
//! `KITCHEN_SAC_UPDATE_CI_REFERENCE=1 cargo test --release --test ci_regression`, and the other's
//! on a machine of that family.
//!
//! The reference belongs to the default backend (Debian's MuJoCo 2.2.2): physics, and so
//! learning, differ between MuJoCo releases. On another backend the sweep and `figures` still
//! run and are checked, the comparison with the reference is skipped (and says so), and the
//! reference cannot be rewritten.

use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_kitchen-sac");
const FLOAT_COLUMNS: [&str; 3] = ["mean_return", "final_critic_1_loss", "final_actor_loss"];
const RELATIVE_TOLERANCE: f64 = 1e-6;
/// The backend the CI references were made on (`kitchen_sac::sim::backend()`).
const REFERENCE_BACKEND: &str = "MuJoCo 2.2.2 (Debian libmujoco-dev)";

/// The reference of this CPU's vector-unit family (the kernels oneDNN dispatches to), if it has
/// one: AVX-512 (oneDNN's `avx512_core`: F, BW, VL and DQ) or AVX2 with FMA.
fn reference_name() -> Option<&'static str> {
    #[cfg(target_arch = "x86_64")]
    {
        use std::is_x86_feature_detected as has;
        if has!("avx512f") && has!("avx512bw") && has!("avx512vl") && has!("avx512dq") {
            return Some("ci-reference.csv");
        }
        if has!("avx2") && has!("fma") {
            return Some("ci-reference-avx2.csv");
        }
    }
    None
}

fn table(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap_or_default().split(',').map(String::from).collect();
    (header, lines.map(|l| l.split(',').map(String::from).collect()).collect())
}

#[test]
fn ci_sweep_reproduces_the_reference_summary() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::env::temp_dir().join(format!("kitchen-sac-ci-sweep-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let status = Command::new(BIN)
        .args(["sweep", "experiments/ci.toml", "--fresh", "--out"])
        .arg(&out)
        .env("KITCHEN_SAC_CACHE", out.join("cache"))
        .current_dir(root)
        .status()
        .unwrap();
    assert!(status.success(), "the CI sweep failed");
    let produced = std::fs::read_to_string(out.join("ci/summary.csv")).unwrap();
    let backend = kitchen_sac::sim::backend();
    let Some(reference_name) = reference_name() else {
        eprintln!("SKIPPED the comparison with the CI reference: this CPU has neither AVX-512 nor AVX2, and no reference was made on one like it");
        check_figures(&out);
        return;
    };
    let reference_path = root.join("experiments").join(reference_name);
    if backend != REFERENCE_BACKEND {
        assert!(
            std::env::var_os("KITCHEN_SAC_UPDATE_CI_REFERENCE").is_none(),
            "the CI reference belongs to {REFERENCE_BACKEND}; this build runs on {backend}: rewrite it from a default build"
        );
        eprintln!("SKIPPED the comparison with {}: it belongs to {REFERENCE_BACKEND}, this build runs on {backend}", reference_path.display());
    } else if std::env::var_os("KITCHEN_SAC_UPDATE_CI_REFERENCE").is_some() {
        std::fs::write(&reference_path, &produced).unwrap();
        eprintln!("rewrote {}", reference_path.display());
        return;
    } else {
        compare_with_reference(&produced, &reference_path);
    }
    check_figures(&out);
}

fn compare_with_reference(produced: &str, reference_path: &Path) {
    let reference = std::fs::read_to_string(reference_path).unwrap_or_else(|e| panic!("{}: {e} (see this file's docs)", reference_path.display()));
    let (header, rows) = table(produced);
    let (reference_header, reference_rows) = table(&reference);
    assert_eq!(header, reference_header, "summary columns changed");
    assert_eq!(rows.len(), reference_rows.len(), "number of runs changed");
    let mut differences = Vec::new();
    for (row, expected) in rows.iter().zip(&reference_rows) {
        for (i, column) in header.iter().enumerate() {
            let (got, want) = (&row[i], &expected[i]);
            let equal = if FLOAT_COLUMNS.contains(&column.as_str()) && !got.is_empty() && !want.is_empty() {
                let (g, w): (f64, f64) = (got.parse().unwrap(), want.parse().unwrap());
                (g - w).abs() <= RELATIVE_TOLERANCE * w.abs().max(1e-12)
            } else {
                got == want
            };
            if !equal {
                differences.push(format!("{} / {} / seed {}: {column} = {got}, reference {want}", row[0], row[1], row[2]));
            }
        }
    }
    assert!(differences.is_empty(), "the CI sweep's summary differs from {}:\n{}", reference_path.display(), differences.join("\n"));
}

fn check_figures(out: &Path) {
    // `figures` on the CI sweep: every expected file, each PNG decodable, the report complete.
    let status = Command::new(BIN).arg("figures").arg(out.join("ci")).status().unwrap();
    assert!(status.success(), "figures on the CI sweep failed");
    let mut stems: Vec<String> = vec!["final-success".into()];
    for task in ["microwave", "top-burner", "hinge-cabinet", "slide-cabinet"] {
        stems.push(format!("success-{task}"));
    }
    stems.extend(
        ["figure-3-microwave-sac", "figure-4-microwave-sac-demos", "figure-5-microwave-three-phase", "figure-6-top-burner-three-phase"]
            .iter()
            .chain(&["figure-7-hinge-cabinet-three-phase", "figure-8-slide-cabinet-three-phase"])
            .map(|s| s.to_string()),
    );
    for task in ["top-burner", "hinge-cabinet", "slide-cabinet"] {
        for method in ["sac", "sac-demos"] {
            stems.push(format!("training-{task}-{method}"));
        }
    }
    for task in ["microwave", "top-burner", "hinge-cabinet", "slide-cabinet"] {
        for method in ["sac", "sac-demos", "three-phase"] {
            stems.push(format!("critic-policy-{task}-{method}"));
        }
    }
    let figures = out.join("ci/figures");
    let count = std::fs::read_dir(&figures).unwrap().count();
    assert_eq!(count, 2 * stems.len(), "PNG and SVG of {} figures", stems.len());
    for stem in &stems {
        image::open(figures.join(format!("{stem}.png"))).unwrap_or_else(|e| panic!("{stem}.png: {e}"));
        assert!(figures.join(format!("{stem}.svg")).exists(), "{stem}.svg");
    }
    let report = std::fs::read_to_string(out.join("ci/REPORT.md")).unwrap();
    let section = |title: &str| report.split(title).nth(1).unwrap_or_else(|| panic!("{title}: {report}")).split("\n## ").next().unwrap().to_string();
    let rows = |text: &str| text.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| task")).count();
    assert_eq!(rows(&section("## Success rates")), 12, "a row per (task, method)");
    assert_eq!(rows(&section("## Critics and policy")), 24, "a row per run");
    let backend = format!("All 24 runs were simulated on MuJoCo {}, f32 (", kitchen_sac::sim::library_version_string());
    assert!(report.contains(&backend), "the report names the backend: {report}");
}
