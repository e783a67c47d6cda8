//! Demonstration readers against files in the exact Minari, D4RL, `.npz` and `.mjl` layouts
//! (written with h5py / numpy by `scripts/make-demo-fixtures.sh` from one scripted microwave
//! episode), the scripted-set cache, and the `demos` commands.
//!
//! The fixtures were recorded on the default backend (Debian's MuJoCo 2.2.2). The D4RL and
//! `.mjl` replays are checked on every backend against the same actions stepped directly on
//! this backend, and against the recorded episode only on the backend it was recorded on: after
//! contact, physics differ between MuJoCo releases.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use kitchen_sac::demos::minari::{self, Selection};
use kitchen_sac::demos::expert::ExpertVariety;
use kitchen_sac::demos::source::{Cache, CacheOutcome, DemoSource};
use kitchen_sac::demos::{d4rl, generate, mjl, npz, DemonstrationSet, Episode};
use kitchen_sac::env::kitchen::{KitchenConfig, KitchenEnv, KitchenModel, ObservationLayout, Preset, Task};
use kitchen_sac::env::Environment;

const BIN: &str = env!("CARGO_BIN_EXE_kitchen-sac");

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/demos").join(name)
}

/// The scripted episode the fixtures were made from (gymnasium preset, seed episode_seed(0, 0)).
fn expert_actions() -> Vec<f64> {
    std::fs::read_to_string(fixture("expert_actions.csv"))
        .unwrap()
        .lines()
        .flat_map(|line| line.split(',').map(|v| v.parse::<f64>().unwrap()).collect::<Vec<_>>())
        .collect()
}

/// The backend the fixtures were recorded on (`kitchen_sac::sim::backend()`).
const FIXTURE_BACKEND: &str = "MuJoCo 2.2.2 (Debian libmujoco-dev)";

/// Whether this build runs on the fixtures' backend; says so when it does not.
fn on_fixture_backend(test: &str) -> bool {
    let backend = kitchen_sac::sim::backend();
    let same = backend == FIXTURE_BACKEND;
    if !same {
        eprintln!("{test}: SKIPPED the comparison with the recorded episode: recorded on {FIXTURE_BACKEND}, this build runs on {backend}");
    }
    same
}

/// Steps `episode`'s actions through a fresh environment from reset (or from `start`) with the
/// episode's seed, on this build's backend; asserts that every observation is the episode's.
fn assert_replays_exactly(kitchen: &Arc<KitchenModel>, episode: &Episode, start: Option<(&[f64], &[f64])>) -> KitchenEnv {
    let config = generate::demo_config(&KitchenConfig::preset(Preset::Gymnasium, vec![Task::Microwave]), Task::Microwave);
    let mut env = KitchenEnv::with_model(kitchen.clone(), config).unwrap();
    let seed = episode.seed;
    let (first, _) = match start {
        Some((qpos, qvel)) => env.reset_to_state(seed, qpos, qvel).unwrap(),
        None => env.reset(seed),
    };
    let width = first.len();
    assert_eq!(&episode.observations[..width], first.as_slice(), "reset observation");
    for (t, action) in episode.actions.chunks(9).enumerate() {
        let step = env.step(action).unwrap();
        assert_eq!(&episode.observations[(t + 1) * width..(t + 2) * width], step.observation.as_slice(), "step {}", t + 1);
    }
    env
}

fn gymnasium_kitchen() -> (Arc<KitchenModel>, KitchenConfig) {
    let config = KitchenConfig::preset(Preset::Gymnasium, vec![Task::Microwave]);
    (Arc::new(KitchenModel::load_default(config.gravity).expect("model files (run scripts/setup.sh)")), config)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kitchen-sac-demos-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn minari_kitchen_layout_selects_the_task_and_cuts_at_completion() {
    let set = minari::read(&fixture("minari"), Task::Microwave, Selection::UntilTaskCompleted).unwrap();
    let expert = expert_actions();
    assert_eq!(set.episodes().len(), 1, "episode 1 never opens the microwave and is dropped");
    let episode = &set.episodes()[0];
    assert_eq!(episode.len() * 9, expert.len(), "cut at the completing step, before the 3 extra steps");
    assert_eq!(episode.actions, expert);
    assert_eq!(*episode.rewards.last().unwrap(), 1.0);
    assert_eq!(episode.rewards.iter().sum::<f64>(), 1.0);
    assert!(*episode.terminations.last().unwrap() && !episode.truncations.iter().any(|&t| t));
    assert_eq!(episode.seed, Some(100));
    assert_eq!(set.width(), 61);
    let provenance = set.provenance();
    assert_eq!((provenance.source.as_str(), provenance.synthetic), ("minari", false));
    assert_eq!(provenance.generator, "D4RL/kitchen/fixture-v2");
    assert!(provenance.notes[0].contains("1 of 2 episodes never complete microwave"), "{:?}", provenance.notes);

    // The desired goal columns are the microwave's goal.
    let t = &set.transitions(ObservationLayout::GoalConditioned).next().unwrap();
    assert_eq!(t.observation[60], -0.75);

    let err = minari::read(&fixture("minari"), Task::TopBurner, Selection::UntilTaskCompleted).unwrap_err().to_string();
    assert!(err.contains("minari/data/main_data.hdf5") && err.contains("`episode_0/observations/achieved_goal/top burner`"), "{err}");
    assert!(err.contains("kettle, light switch, microwave, slide cabinet"), "lists the tasks it has: {err}");
}

#[test]
fn d4rl_file_is_replayed_into_our_layout() {
    let (kitchen, config) = gymnasium_kitchen();
    let set = d4rl::read(&fixture("d4rl_kitchen.hdf5"), &kitchen, &config, Task::Microwave, 0).unwrap();
    assert_eq!(set.episodes().len(), 1, "the 4-step timed-out episode does not open the microwave");
    let episode = &set.episodes()[0];
    assert!(episode.is_success());
    let expert = expert_actions();
    // The file stores float32 actions; the replay feeds them back as stored.
    assert!(episode.actions.len() <= expert.len());
    for (replayed, original) in episode.actions.iter().zip(&expert) {
        assert!((replayed - original).abs() < 1e-6, "{replayed} vs {original}");
    }
    // The reader's episode is its actions stepped from reset with its seed, on this backend.
    assert_eq!(episode.seed, Some(generate::episode_seed(0, 0)));
    assert_replays_exactly(&kitchen, episode, None);
    // Replaying the expert's actions with its seed retraces its episode (to float32 precision).
    if on_fixture_backend("d4rl") {
        let original = minari::read(&fixture("minari"), Task::Microwave, Selection::UntilTaskCompleted).unwrap();
        let diff = episode
            .observations
            .iter()
            .zip(&original.episodes()[0].observations)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(diff < 1e-3, "largest observation difference {diff}");
    }
    assert!(set.provenance().notes[0].starts_with("1 of 2 episodes"));

    let err = d4rl::read(&fixture("d4rl_wrong_width.hdf5"), &kitchen, &config, Task::Microwave, 0).unwrap_err().to_string();
    assert!(err.contains("d4rl_wrong_width.hdf5: `observations`: has shape [") && err.contains(", 59], expected (rows, 60)"), "{err}");
}

#[test]
fn relay_log_controls_are_replayed() {
    let (kitchen, config) = gymnasium_kitchen();
    let set = mjl::read(&fixture("microwave.mjl"), &kitchen, &config, Task::Microwave, 0).unwrap();
    let episode = &set.episodes()[0];
    assert!(episode.is_success(), "the logged controls open the microwave");
    // On this backend: the converted actions, stepped from the log's first state, send the
    // logged controls (float32 as logged, within the position bounds of franka_config.xml the
    // environment clips its targets to), wherever the action is not clipped to ±0.999.
    const POSITION_BOUNDS: [(f64, f64); 9] =
        [(-2.9, 2.9), (-1.8, 1.8), (-2.9, 2.9), (-3.1, 0.0), (-2.9, 2.9), (0.0, 3.8), (-2.9, 2.9), (0.0, 0.04), (0.0, 0.04)];
    let log = mjl::parse(&fixture("microwave.mjl"), &std::fs::read(fixture("microwave.mjl")).unwrap()).unwrap();
    let (qpos, qvel) = (log.qpos(0), log.qvel(0));
    let mut env = assert_replays_exactly(&kitchen, episode, Some((&qpos, &qvel)));
    env.reset_to_state(episode.seed, &qpos, &qvel).unwrap();
    for (t, action) in episode.actions.chunks(9).enumerate() {
        env.step(action).unwrap();
        for j in (0..9).filter(|&j| action[j].abs() < 0.999) {
            let (sent, logged) = (env.data().ctrl()[j], (log.ctrl(40 * t)[j] as f64).clamp(POSITION_BOUNDS[j].0, POSITION_BOUNDS[j].1));
            assert!((sent - logged).abs() < 1e-6, "step {t}, control {j}: sent {sent}, logged {logged}");
        }
    }
    if on_fixture_backend("mjl") {
        let expert = expert_actions();
        for (replayed, original) in episode.actions.iter().zip(&expert) {
            // The converter clips to ±0.999; the log stores float32 controls.
            assert!((replayed - original.clamp(-0.999, 0.999)).abs() < 1e-4, "{replayed} vs {original}");
        }
    }
    let err = mjl::read(&fixture("truncated.mjl"), &kitchen, &config, Task::Microwave, 0).unwrap_err().to_string();
    assert!(err.contains("truncated.mjl: `records`: truncated") && err.contains("100 complete"), "{err}");
}

#[test]
fn paper_buffer_becomes_episodes() {
    let set = npz::read(&fixture("human_memory_microwave.npz"), Task::Microwave).unwrap();
    assert_eq!(set.episodes().len(), 2);
    let (first, second) = (&set.episodes()[0], &set.episodes()[1]);
    assert_eq!(first.actions, expert_actions());
    assert!(*first.terminations.last().unwrap());
    assert_eq!(second.len(), 3);
    assert!(*second.truncations.last().unwrap() && !second.terminations.iter().any(|&t| t));
    assert_eq!(set.stats().successes, 1);

    let err = npz::read(&fixture("human_memory_microwave.npz"), Task::HingeCabinet).unwrap_err().to_string();
    assert!(err.contains("human_memory_microwave.npz: `state`: has 61 columns, expected 63"), "{err}");
    let err = npz::read(&fixture("human_memory_nan.npz"), Task::Microwave).unwrap_err().to_string();
    assert!(err.contains("human_memory_nan.npz: `action`: row 2 holds NaN"), "{err}");
}

#[test]
fn missing_and_truncated_files_are_named() {
    let (kitchen, config) = gymnasium_kitchen();
    let missing = fixture("no-such-file.hdf5");
    let errors = [
        minari::read(&missing, Task::Microwave, Selection::AsStored).unwrap_err().to_string(),
        d4rl::read(&missing, &kitchen, &config, Task::Microwave, 0).unwrap_err().to_string(),
        mjl::read(&missing, &kitchen, &config, Task::Microwave, 0).unwrap_err().to_string(),
        npz::read(&missing, Task::Microwave).unwrap_err().to_string(),
    ];
    for err in errors {
        assert!(err.contains("no-such-file.hdf5"), "{err}");
    }
    let err = d4rl::read(&fixture("truncated.hdf5"), &kitchen, &config, Task::Microwave, 0).unwrap_err().to_string();
    assert!(err.contains("truncated.hdf5: HDF5:"), "{err}");
}

#[test]
fn scripted_sets_are_cached_by_content() {
    let (kitchen, config) = gymnasium_kitchen();
    let cache = Cache::at(scratch("cache"));
    let (first, outcome) = cache.scripted(&kitchen, &config, Task::LightSwitch, 3, 9, &ExpertVariety::default()).unwrap();
    assert_eq!(outcome, CacheOutcome::Generated);
    let (second, outcome) = cache.scripted(&kitchen, &config, Task::LightSwitch, 3, 9, &ExpertVariety::default()).unwrap();
    assert_eq!(outcome, CacheOutcome::Hit);
    assert_eq!(first, second);
    let direct = generate::generate(&kitchen, &config, Task::LightSwitch, 3, 9, &ExpertVariety::default()).unwrap();
    assert_eq!(direct.episodes(), first.episodes(), "the cache stores exactly what the generator makes");
    assert!(first.provenance().synthetic && first.stats().success_rate == 1.0);
    let other = Cache::scripted_key(&config, Task::LightSwitch, 3, 10, &ExpertVariety::default());
    assert_ne!(other, Cache::scripted_key(&config, Task::LightSwitch, 3, 9, &ExpertVariety::default()));

    let source: DemoSource = toml_like(r#"{"source": "scripted", "episodes": 3, "seed": 9}"#);
    let loaded = source.load(&kitchen, &config, Task::LightSwitch, &cache).unwrap();
    assert_eq!(loaded.content_hash(), first.content_hash());
    assert!(DemoSource::Scripted { episodes: 0, seed: 0, variety: ExpertVariety::default() }.validate("demos").unwrap_err().contains("`demos.episodes` = 0"));
    let missing = DemoSource::Minari { path: fixture("nowhere") };
    assert!(missing.validate("demos").unwrap_err().contains("`demos.path`"));
}

#[test]
fn a_wider_expert_variety_makes_a_wider_set_under_its_own_key() {
    let (kitchen, config) = gymnasium_kitchen();
    let task = Task::SlideCabinet;
    let wide = ExpertVariety { pregrasp_jitter: 0.03, start_actions: 12, start_action_scale: 0.6, action_noise: 0.15, ..ExpertVariety::default() };
    let narrow = generate::generate(&kitchen, &config, task, 6, 0, &ExpertVariety::default()).unwrap();
    let wider = generate::generate(&kitchen, &config, task, 6, 0, &wide).unwrap();
    assert_ne!(narrow.content_hash(), wider.content_hash());
    let (narrow_spread, wide_spread) = (narrow.stats().arm_spread, wider.stats().arm_spread);
    assert!(wide_spread > 1.5 * narrow_spread, "arm spread: default {narrow_spread}, wider {wide_spread}");
    assert!(wider.provenance().notes.iter().any(|n| n.starts_with("expert variety: pre-grasp jitter ±0.03 m")), "{:?}", wider.provenance().notes);
    assert!(!narrow.provenance().notes.iter().any(|n| n.starts_with("expert variety")));
    assert_ne!(Cache::scripted_key(&config, task, 6, 0, &wide), Cache::scripted_key(&config, task, 6, 0, &ExpertVariety::default()));

    // Configuration: keys left out keep their defaults, the default is left out of config.json,
    // and a bad bound is named.
    let source: DemoSource = toml_like(r#"{"source": "scripted", "episodes": 3, "variety": {"action_noise": 0.15}}"#);
    let DemoSource::Scripted { variety, .. } = &source else { panic!("{source:?}") };
    assert_eq!(*variety, ExpertVariety { action_noise: 0.15, ..ExpertVariety::default() });
    assert!(source.describe().contains("action noise σ = 0.15"), "{}", source.describe());
    let plain = DemoSource::Scripted { episodes: 3, seed: 0, variety: ExpertVariety::default() };
    assert_eq!(serde_json::to_string(&plain).unwrap(), r#"{"source":"scripted","episodes":3,"seed":0}"#);
    assert!(serde_json::from_str::<DemoSource>(r#"{"source": "scripted", "episodes": 3, "variety": {"noise": 0.1}}"#).is_err());
    let backwards = DemoSource::Scripted { episodes: 3, seed: 0, variety: ExpertVariety { lead: [0.05, 0.01], ..ExpertVariety::default() } };
    let err = backwards.validate("demos").unwrap_err();
    assert!(err.contains("`demos.variety.lead` = [0.05, 0.01]"), "{err}");
}

fn toml_like(json: &str) -> DemoSource {
    serde_json::from_str(json).unwrap()
}

#[test]
fn demos_generate_and_inspect_commands() {
    let dir = scratch("cli");
    let out = dir.join("slide");
    let status = Command::new(BIN)
        .args(["demos", "generate", "--task", "slide-cabinet", "--episodes", "2", "--seed", "4", "--preset", "gymnasium", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let inspect = Command::new(BIN).args(["demos", "inspect"]).arg(&out).output().unwrap();
    let text = String::from_utf8_lossy(&inspect.stdout);
    assert!(inspect.status.success(), "{}", String::from_utf8_lossy(&inspect.stderr));
    assert!(text.contains("task:          slide cabinet"), "{text}");
    assert!(text.contains("SYNTHETIC") && text.contains("episodes:      2") && text.contains("success rate:  100.0 % (2 of 2)"), "{text}");
    let set = minari::read(&out, Task::SlideCabinet, Selection::AsStored).unwrap();
    assert_eq!(set.width(), DemonstrationSet::observation_width(Task::SlideCabinet));

    let bad = Command::new(BIN).args(["demos", "inspect", "--format", "paper-npz"]).arg(fixture("human_memory_nan.npz")).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("give --task"), "{}", String::from_utf8_lossy(&bad.stderr));

    let backwards = Command::new(BIN)
        .args(["demos", "generate", "--task", "slide-cabinet", "--episodes", "2", "--variety", "max_step = [0.03, 0.02]", "--out"])
        .arg(dir.join("never"))
        .output()
        .unwrap();
    assert!(!backwards.status.success());
    let stderr = String::from_utf8_lossy(&backwards.stderr);
    assert!(stderr.contains("`--variety.max_step` = [0.03, 0.02]: expected [low, high]"), "{stderr}");
    assert!(!dir.join("never").exists());
}
