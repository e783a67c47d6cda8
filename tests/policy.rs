//! Saved policies read by other code: the actions `scripts/load_policy.py` computes with numpy
//! from a saved actor (tests/fixtures/policy, written by scripts/make-policy-fixture.sh) equal
//! ours from the same files.

use std::path::Path;

use kitchen_sac::policy::Policy;

fn rows(path: &Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines().map(|line| line.split(',').map(|v| v.trim().parse().unwrap()).collect()).collect()
}

#[test]
fn numpy_reads_our_actor_as_we_do() {
    let fixture = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/policy"));
    let policy = Policy::load(fixture).unwrap();
    assert_eq!(policy.card.precision, "f32", "the fixture is compared at f32's resolution");
    let observations = rows(&fixture.join("observations.csv"));
    let expected = rows(&fixture.join("actions.csv"));
    assert_eq!((observations.len(), expected.len()), (8, 8));
    let mut worst = 0.0f64;
    for (obs, numpy) in observations.iter().zip(&expected) {
        let ours = policy.act(obs).unwrap();
        assert_eq!(ours.len(), 9);
        for (a, b) in ours.iter().zip(numpy) {
            worst = worst.max((a - b).abs());
        }
    }
    // Two f32 evaluations of the same network that sum in different orders.
    assert!(worst < 1e-5, "largest difference {worst:e}");
    assert!(expected.iter().flatten().any(|a| a.abs() > 0.1), "actions far from zero, so the comparison means something");
}
