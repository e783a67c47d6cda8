//! Experiment files (TOML): what a sweep runs, validated once, here, and expanded into a grid
//! of fully resolved runs (task × method × seed).
//!
//! A file names a `preset` (environment options and the paper's SAC values), `tasks`, `seeds`,
//! and one table per method under `[methods]` (empty, or with `phases` replacing the method's
//! schedule and `seeds` replacing the top-level list for that method). `[env]`, `[sac]`, `[run]` and `[demos]` override the preset's values key by key;
//! `[methods.<m>.sac]` overrides SAC values for one method. Defaults, preset, file and
//! per-method overrides compose in that order, and the result of each run is written beside its
//! results (`config.json`).
//!
//! Every error names the file and the key's path (`methods.three-phase.phases[1].expert_ratio`).
//!
//! Not for: running anything (see `crate::sweep`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::agent::SacConfig;
use crate::buffer::Mixing;
use crate::demos::source::DemoSource;
use crate::env::kitchen::{KitchenConfig, Preset, Task};
use crate::method::Method;
use crate::run::RunConfig;
use crate::schedule::{Phase, Schedule};

/// An invalid experiment file: the file, the key's path, and what was expected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: `{key}`: {message}", file.display())]
pub struct ExperimentError {
    pub file: PathBuf,
    pub key: String,
    pub message: String,
}

/// The file as written (before defaults are applied).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExperimentFile {
    name: Option<String>,
    #[serde(default = "default_preset")]
    preset: Preset,
    tasks: Vec<Task>,
    seeds: Vec<u64>,
    methods: BTreeMap<String, toml::Table>,
    #[serde(default)]
    env: toml::Table,
    #[serde(default)]
    sac: toml::Table,
    #[serde(default)]
    run: toml::Table,
    demos: Option<toml::Table>,
}

fn default_preset() -> Preset {
    Preset::Paper
}

/// Per-method table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct MethodTable {
    phases: Option<Vec<Phase>>,
    /// This method's seeds instead of the top-level list (a grid that gives the baselines
    /// fewer seeds than the method under study).
    seeds: Option<Vec<u64>>,
    #[serde(default)]
    sac: toml::Table,
}

/// Options of a run that are neither SAC's nor the environment's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunOptions {
    pub mixing: Mixing,
    /// Save a checkpoint every this many episodes (0: never), so an interrupted run resumes.
    pub checkpoint_every: usize,
    pub random_steps: usize,
    pub evaluate_every: usize,
    pub evaluation_episodes: usize,
}

/// One fully resolved run of the grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    pub task: Task,
    pub method: Method,
    pub seed: u64,
    pub env: KitchenConfig,
    pub run: RunConfig,
    /// `None` for methods that use no demonstrations.
    pub demos: Option<DemoSource>,
    /// Episodes between checkpoints (0: none; absent in folders written before checkpoints).
    #[serde(default)]
    pub checkpoint_every: usize,
}

impl RunSpec {
    /// `<task>/<method>/seed-<k>`, relative to the sweep's folder.
    pub fn relative_dir(&self) -> PathBuf {
        PathBuf::from(self.task.slug()).join(self.method.name()).join(format!("seed-{}", self.seed))
    }

    pub fn label(&self) -> String {
        format!("{} / {} / seed {}", self.task, self.method.name(), self.seed)
    }
}

/// A validated experiment: its name and its grid, in a fixed order: the first seed of every
/// (task, method), then the second, and so on (within a seed: task, then method).
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    pub name: String,
    pub file: PathBuf,
    pub runs: Vec<RunSpec>,
}

impl Experiment {
    pub fn load(file: &Path) -> Result<Experiment, ExperimentError> {
        Experiment::load_with(file, &[])
    }

    /// Loads `file` with `overrides` applied (`--set key.path=value`, a TOML value on a key
    /// path, in order), validated as the file is: an error on an overridden key says so.
    pub fn load_with(file: &Path, overrides: &[String]) -> Result<Experiment, ExperimentError> {
        let text = std::fs::read_to_string(file).map_err(|e| ExperimentError { file: file.into(), key: "(file)".into(), message: e.to_string() })?;
        Experiment::parse_with(&text, file, overrides)
    }

    /// Parses and validates `text` (the content of `file`, which names errors).
    pub fn parse(text: &str, file: &Path) -> Result<Experiment, ExperimentError> {
        Experiment::parse_with(text, file, &[])
    }

    fn parse_with(text: &str, file: &Path, overrides: &[String]) -> Result<Experiment, ExperimentError> {
        let fail = |key: &str, message: String| ExperimentError { file: file.to_path_buf(), key: key.to_string(), message };
        let mut table: toml::Table = toml::from_str(text).map_err(|e: toml::de::Error| fail("(syntax)", e.message().to_string()))?;
        let mut set_keys = Vec::new();
        for item in overrides {
            let key = apply_override(&mut table, item).map_err(|message| fail(&format!("--set {item}"), message))?;
            set_keys.push((key, item.clone()));
        }
        Experiment::from_table(table, file).map_err(|mut e| {
            // The innermost override that covers the failing key, if any.
            if let Some((_, item)) = set_keys.iter().rev().find(|(key, _)| e.key == *key || e.key.starts_with(&format!("{key}.")) || e.key.starts_with(&format!("{key}["))) {
                e.message = format!("{} (from --set {item})", e.message);
            }
            e
        })
    }

    fn from_table(table: toml::Table, file: &Path) -> Result<Experiment, ExperimentError> {
        let fail = |key: &str, message: String| ExperimentError { file: file.to_path_buf(), key: key.to_string(), message };
        let raw: ExperimentFile = serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| fail(&path_of(e.path()), e.inner().to_string()))?;
        if raw.tasks.is_empty() {
            return Err(fail("tasks", "empty: expected at least one task".into()));
        }
        if raw.seeds.is_empty() {
            return Err(fail("seeds", "empty: expected at least one seed".into()));
        }
        if raw.methods.is_empty() {
            return Err(fail("methods", "empty: expected at least one `[methods.<name>]` table (sac, sac-demos, three-phase)".into()));
        }
        for (list, len, unique) in [("tasks", raw.tasks.len(), dedup_len(&raw.tasks)), ("seeds", raw.seeds.len(), dedup_len(&raw.seeds))] {
            if unique != len {
                return Err(fail(list, "lists the same value twice".into()));
            }
        }

        if raw.env.contains_key("tasks") {
            return Err(fail("env.tasks", "the grid's tasks are set at the top level (`tasks = [...]`); remove this key".into()));
        }
        // The tasks stay empty here; the grid sets one per run.
        let env: KitchenConfig = overlay(&KitchenConfig::preset(raw.preset, vec![]), &raw.env, "env").map_err(|(k, m)| fail(&k, m))?;
        let sac: SacConfig = overlay(&SacConfig::paper(), &raw.sac, "sac").map_err(|(k, m)| fail(&k, m))?;
        let run_defaults = RunOptions { mixing: Mixing::Split, checkpoint_every: 50, random_steps: 0, evaluate_every: 0, evaluation_episodes: 0 };
        let options: RunOptions = overlay(&run_defaults, &raw.run, "run").map_err(|(k, m)| fail(&k, m))?;
        let demos: Option<DemoSource> = match &raw.demos {
            None => None,
            Some(table) => {
                let source = serde_path_to_error::deserialize(toml::Value::Table(table.clone()))
                    .map_err(|e| fail(&join("demos", &path_of(e.path())), e.inner().to_string()))?;
                Some(source)
            }
        };
        if let Some(source) = &demos {
            source.validate("demos").map_err(|m| fail("demos", m))?;
        }

        let mut methods = Vec::new();
        for (name, table) in &raw.methods {
            let key = format!("methods.{name}");
            let method: Method = serde::Deserialize::deserialize(toml::Value::String(name.clone()))
                .map_err(|e: toml::de::Error| fail(&key, format!("unknown method: {}", e.message())))?;
            let parsed: MethodTable = serde_path_to_error::deserialize(toml::Value::Table(table.clone()))
                .map_err(|e| fail(&join(&key, &path_of(e.path())), e.inner().to_string()))?;
            let schedule = match parsed.phases {
                Some(phases) => Schedule { phases },
                None => method.schedule(),
            };
            schedule.validate(&format!("{key}.phases")).map_err(|e| fail(&e.key, format!("{} {}", e.value, e.expected)))?;
            if method.uses_demonstrations() && !schedule.uses_demonstrations() {
                return Err(fail(&format!("{key}.phases"), format!("method {name} learns from demonstrations, but every phase has expert_ratio 0")));
            }
            if !method.uses_demonstrations() && schedule.uses_demonstrations() {
                return Err(fail(&format!("{key}.phases"), format!("method {name} uses no demonstrations; every expert_ratio must be 0")));
            }
            let method_sac: SacConfig = overlay(&sac, &parsed.sac, &format!("{key}.sac")).map_err(|(k, m)| fail(&k, m))?;
            method_sac.validate().map_err(|e| fail(&format!("{key}.sac.{}", e.key), format!("{} {}", e.value, e.expected)))?;
            let seeds = parsed.seeds.unwrap_or_else(|| raw.seeds.clone());
            if seeds.is_empty() {
                return Err(fail(&format!("{key}.seeds"), "empty: expected at least one seed (or no key: the top-level seeds)".into()));
            }
            if dedup_len(&seeds) != seeds.len() {
                return Err(fail(&format!("{key}.seeds"), "lists the same value twice".into()));
            }
            methods.push((method, schedule, method_sac, seeds));
        }
        if methods.iter().any(|(m, _, _, _)| m.uses_demonstrations()) && demos.is_none() {
            return Err(fail("demos", "missing: a method uses demonstrations; add e.g. `[demos]` with `source = \"scripted\"` and `episodes = 50`".into()));
        }

        let mut envs = Vec::new();
        for &task in &raw.tasks {
            let env = KitchenConfig { tasks: vec![task], ..env.clone() };
            env.validate().map_err(|e| fail(&format!("env.{}", e.key), format!("{} {}", e.value, e.expected)))?;
            envs.push((task, env));
        }
        // Seed by seed (the k-th seed of every method's list), then task, then method: a sweep
        // cut short holds whole first seeds rather than every seed of its first task.
        let ranks = methods.iter().map(|(_, _, _, seeds)| seeds.len()).max().unwrap_or(0);
        let mut runs = Vec::new();
        for rank in 0..ranks {
            for (task, env) in &envs {
                let task = *task;
                for (method, schedule, method_sac, seeds) in &methods {
                    let Some(&seed) = seeds.get(rank) else { continue };
                    let run = RunConfig {
                        sac: method_sac.clone(),
                        schedule: schedule.clone(),
                        mixing: options.mixing,
                        random_steps: options.random_steps,
                        evaluate_every: options.evaluate_every,
                        evaluation_episodes: options.evaluation_episodes,
                        seed,
                    };
                    let demos = method.uses_demonstrations().then(|| demos.clone()).flatten();
                    runs.push(RunSpec { task, method: *method, seed, env: env.clone(), run, demos, checkpoint_every: options.checkpoint_every });
                }
            }
        }
        let name = raw.name.unwrap_or_else(|| file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "sweep".into()));
        if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
            return Err(fail("name", format!("{name:?}: expected a folder name (no slashes)")));
        }
        Ok(Experiment { name, file: file.to_path_buf(), runs })
    }

    /// The runs of shard `index` of `count`: every `count`-th run of the grid from `index`.
    pub fn shard(&self, index: usize, count: usize) -> Vec<&RunSpec> {
        self.runs.iter().enumerate().filter(|(i, _)| i % count == index).map(|(_, r)| r).collect()
    }
}

/// Applies one `key.path=value` to `table`: the value is read as TOML (`[256, 256]`, `0.5`,
/// `"bf16"`), or as a string if it is not TOML (`bf16`); missing tables on the path are made.
/// Returns the key path.
fn apply_override(table: &mut toml::Table, item: &str) -> Result<String, String> {
    let (key, value) = item.split_once('=').ok_or_else(|| "expected key.path=value (e.g. sac.hidden=[256,256])".to_string())?;
    let key = key.trim();
    let parts: Vec<&str> = key.split('.').map(str::trim).collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("`{key}`: expected a key path such as sac.hidden or methods.three-phase.phases"));
    }
    let value = value.trim();
    let value = match toml::from_str::<toml::Table>(&format!("value = {value}")) {
        Ok(mut wrapped) => wrapped.remove("value").expect("the key just written"),
        Err(_) if !value.is_empty() && !value.contains(['[', ']', '{', '}', '"', '\'', '=']) => toml::Value::String(value.to_string()),
        Err(e) => return Err(format!("`{value}` is not a TOML value: {}", e.message())),
    };
    let (last, path) = parts.split_last().expect("at least one part");
    let mut here = table;
    for (i, part) in path.iter().enumerate() {
        let entry = here.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        here = entry.as_table_mut().ok_or_else(|| format!("`{}` is not a table, so it has no key `{}`", parts[..=i].join("."), parts[i + 1]))?;
    }
    here.insert(last.to_string(), value);
    Ok(key.to_string())
}

fn dedup_len<T: Ord + Clone>(values: &[T]) -> usize {
    let mut v = values.to_vec();
    v.sort();
    v.dedup();
    v.len()
}

fn join(prefix: &str, path: &str) -> String {
    if path.is_empty() || path == "." {
        prefix.to_string()
    } else if path.starts_with('[') {
        format!("{prefix}{path}")
    } else {
        format!("{prefix}.{path}")
    }
}

fn path_of(path: &serde_path_to_error::Path) -> String {
    let text = path.to_string();
    if text == "." {
        String::new()
    } else {
        text
    }
}

/// `defaults` with the keys of `table` replaced, deserialised with unknown keys refused; an
/// error gives the key's path under `section`.
fn overlay<T: Serialize + serde::de::DeserializeOwned>(defaults: &T, table: &toml::Table, section: &str) -> Result<T, (String, String)> {
    let mut merged = toml::Table::try_from(defaults).expect("defaults serialise to a table");
    for (key, value) in table {
        if !merged.contains_key(key) {
            let mut known: Vec<&String> = merged.keys().collect();
            known.sort();
            return Err((join(section, key), format!("unknown key; expected one of {}", known.iter().map(|k| k.as_str()).collect::<Vec<_>>().join(", "))));
        }
        merged.insert(key.clone(), value.clone());
    }
    serde_path_to_error::deserialize(toml::Value::Table(merged)).map_err(|e| (join(section, &path_of(e.path())), e.inner().to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
        preset = "paper"
        tasks = ["microwave", "top burner"]
        seeds = [0, 1]
        [sac]
        hidden = [32, 32]
        [demos]
        source = "scripted"
        episodes = 5
        [methods.sac]
        [methods.three-phase]
        phases = [{ episodes = 2, expert_ratio = 0.5 }, { episodes = 1, expert_ratio = 0.0 }]
    "#;

    fn parse(text: &str) -> Result<Experiment, ExperimentError> {
        Experiment::parse(text, Path::new("experiments/test.toml"))
    }

    #[test]
    fn expands_the_grid_in_order_with_overrides() {
        let e = parse(GOOD).unwrap();
        assert_eq!(e.name, "test");
        assert_eq!(e.runs.len(), 2 * 2 * 2);
        let labels: Vec<String> = e.runs.iter().take(5).map(RunSpec::label).collect();
        assert_eq!(
            labels,
            ["microwave / sac / seed 0", "microwave / three-phase / seed 0", "top burner / sac / seed 0", "top burner / three-phase / seed 0", "microwave / sac / seed 1"],
            "seed by seed, then task, then method"
        );
        let three = &e.runs[1];
        assert_eq!(three.run.schedule.total_episodes(), 3);
        assert_eq!(three.run.sac.hidden, vec![32, 32]);
        assert_eq!(three.run.sac.batch_size, 64, "untouched keys keep the paper's values");
        assert_eq!(three.env.max_episode_steps, 500);
        assert!(three.demos.is_some() && e.runs[0].demos.is_none());
        assert_eq!(e.runs[0].run.schedule, Method::Sac.schedule());
        assert_eq!(three.relative_dir(), PathBuf::from("microwave/three-phase/seed-0"));
        let shards: Vec<usize> = (0..3).map(|i| e.shard(i, 3).len()).collect();
        assert_eq!(shards, vec![3, 3, 2]);
    }

    #[test]
    fn a_method_can_have_seeds_of_its_own() {
        let e = parse(&GOOD.replace("[methods.sac]", "[methods.sac]\nseeds = [0]").replace("seeds = [0, 1]", "seeds = [0, 1, 2]")).unwrap();
        let labels: Vec<String> = e.runs.iter().map(RunSpec::label).collect();
        assert_eq!(
            labels,
            [
                "microwave / sac / seed 0",
                "microwave / three-phase / seed 0",
                "top burner / sac / seed 0",
                "top burner / three-phase / seed 0",
                "microwave / three-phase / seed 1",
                "top burner / three-phase / seed 1",
                "microwave / three-phase / seed 2",
                "top burner / three-phase / seed 2",
            ]
        );
        let err = error_of(&GOOD.replace("[methods.sac]", "[methods.sac]\nseeds = []"));
        assert_eq!(err.key, "methods.sac.seeds", "{err}");
        let err = error_of(&GOOD.replace("[methods.sac]", "[methods.sac]\nseeds = [3, 3]"));
        assert_eq!(err.key, "methods.sac.seeds", "{err}");
        assert!(err.message.contains("twice"), "{err}");
    }

    #[test]
    fn overrides_set_values_on_key_paths_and_are_validated_as_the_file() {
        let with = |sets: &[&str]| Experiment::parse_with(GOOD, Path::new("experiments/test.toml"), &sets.iter().map(|s| s.to_string()).collect::<Vec<_>>());
        let e = with(&["sac.hidden=[256, 256]", "seeds=[5]", "sac.precision=bf16", "run.evaluate_every=7", "methods.sac.seeds=[9]"]).unwrap();
        assert!(e.runs.iter().all(|r| r.run.sac.hidden == [256, 256] && r.run.evaluate_every == 7));
        assert_eq!(e.runs[0].run.sac.precision, crate::agent::Precision::Bf16, "a bare word is a string");
        let seeds: Vec<(Method, u64)> = e.runs.iter().map(|r| (r.method, r.seed)).collect();
        assert_eq!(seeds, [(Method::Sac, 9), (Method::ThreePhase, 5), (Method::Sac, 9), (Method::ThreePhase, 5)]);
        // The later of two overrides of one key wins.
        assert_eq!(with(&["sac.batch_size=16", "sac.batch_size=32"]).unwrap().runs[0].run.sac.batch_size, 32);

        let err = with(&["sac.hiden=[1]"]).unwrap_err();
        assert_eq!(err.key, "sac.hiden");
        assert!(err.message.contains("unknown") && err.message.contains("(from --set sac.hiden=[1])"), "{err}");
        let err = with(&["methods.three-phase.phases[0]=1"]).unwrap_err();
        assert!(err.key.starts_with("methods.three-phase"), "{err}");
        let err = with(&["sac.batch_size=-3"]).unwrap_err();
        assert_eq!(err.key, "sac.batch_size", "{err}");
        assert!(err.message.contains("from --set sac.batch_size=-3"), "{err}");
        let err = with(&["sac.hidden"]).unwrap_err();
        assert_eq!(err.key, "--set sac.hidden");
        assert!(err.message.contains("key.path=value"), "{err}");
        let err = with(&["sac.hidden.x=1"]).unwrap_err();
        assert!(err.message.contains("`sac.hidden` is not a table"), "{err}");
        let err = with(&["sac.hidden=[1,"]).unwrap_err();
        assert!(err.message.contains("not a TOML value"), "{err}");
    }

    fn error_of(text: &str) -> ExperimentError {
        parse(text).unwrap_err()
    }

    #[test]
    fn errors_name_the_key_path() {
        let bad_ratio = GOOD.replace("{ episodes = 1, expert_ratio = 0.0 }", "{ episodes = 1, expert_ratio = 1.5 }");
        let err = error_of(&bad_ratio);
        assert_eq!(err.key, "methods.three-phase.phases[1].expert_ratio", "{err}");
        assert!(err.to_string().starts_with("experiments/test.toml: `methods.three-phase.phases[1].expert_ratio`: 1.5"), "{err}");

        let err = error_of(&GOOD.replace("hidden = [32, 32]", "hidden = [32, 32]\nbatch = 3"));
        assert_eq!(err.key, "sac.batch");
        assert!(err.message.contains("batch_size"), "{err}");

        let err = error_of(&GOOD.replace("\"top burner\"", "\"top burnr\""));
        assert!(err.key.starts_with("tasks"), "{err}");
        assert!(err.message.contains("top burnr") && err.message.contains("\"top burner\""), "{err}");

        let err = error_of(&GOOD.replace("[methods.sac]", "[methods.ppo]"));
        assert_eq!(err.key, "methods.ppo");

        let err = error_of(&GOOD.replace("phases = [{ episodes = 2, expert_ratio = 0.5 }, { episodes = 1, expert_ratio = 0.0 }]", "phases = []"));
        assert_eq!(err.key, "methods.three-phase.phases");
        assert!(err.message.contains("at least one phase"), "{err}");

        let err = error_of(&GOOD.replace("episodes = 5", "episodes = 5\npath = \"x\""));
        assert!(err.key.starts_with("demos"), "{err}");

        let err = error_of(&GOOD.replace("source = \"scripted\"\n        episodes = 5", "source = \"minari\"\n        path = \"/no/such/dataset\""));
        assert_eq!(err.key, "demos");
        assert!(err.message.contains("/no/such/dataset"), "{err}");

        let err = error_of(&GOOD.replace("seeds = [0, 1]", "seeds = [0, 1]\ncolour = 3"));
        assert_eq!(err.key, "colour");

        let err = error_of(&GOOD.replace("[sac]", "[env]\nmax_episode_steps = 0\n[sac]"));
        assert_eq!(err.key, "env.max_episode_steps");
    }

    /// The experiment files the README and the committed results name are a user's commands: each
    /// must load as it is (a key renamed in the code would otherwise break one unnoticed).
    #[test]
    fn every_committed_experiment_file_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|entry| entry.unwrap().path())
            .filter(|path| path.extension().is_some_and(|ext| ext == "toml"))
            .collect();
        files.sort();
        assert!(files.len() >= 10, "{} experiment files in {}", files.len(), dir.display());
        for file in &files {
            let experiment = Experiment::load(file).unwrap_or_else(|err| panic!("{err}"));
            assert!(!experiment.runs.is_empty(), "{}: no runs", file.display());
            assert_eq!(experiment.name, file.file_stem().unwrap().to_string_lossy(), "{}", file.display());
        }
    }
}
