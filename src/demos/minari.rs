//! Minari datasets (HDF5 + `metadata.json`): the layout of `D4RL/kitchen/*-v2`, which we also
//! write, so a Python user can open our files with `minari` or `h5py`.
//!
//! A dataset folder holds `data/main_data.hdf5` and `data/metadata.json`. The HDF5 file has one
//! group `episode_{i}` per episode (attributes `id`, `total_steps`, `seed`) with
//! `observations/observation` (T+1, 59), `observations/achieved_goal/<task>` and
//! `observations/desired_goal/<task>` (T+1, k), `actions` (T, 9), `rewards` (T,), and
//! `terminations`, `truncations` (T,) as h5py's boolean enum. We also write the metadata as
//! root attributes (as older Minari did) and our [`Provenance`] as the root attribute
//! `kitchen_sac_provenance`, so a lone HDF5 file still says what it is.
//!
//! Not for: making the episodes (see `generate`) or choosing which file a run reads (`source`).

use std::path::{Path, PathBuf};
use std::str::FromStr;

use hdf5::types::{TypeDescriptor, VarLenUnicode};
use ndarray::ArrayView2;

use super::set::{DemonstrationSet, Episode, Provenance, BASE_OBSERVATION};
use super::DemoError;
use crate::atomic_file::{write_atomically, write_atomically_at};
use crate::env::kitchen::{Task, BONUS_THRESH, ROBOT_DOFS};

pub const DATA_FILE: &str = "main_data.hdf5";
pub const METADATA_FILE: &str = "metadata.json";
const PROVENANCE_ATTR: &str = "kitchen_sac_provenance";

/// Which episodes of a file a run takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// Every episode, as stored (our own files, whose episodes are already single-task).
    AsStored,
    /// Multi-task datasets (D4RL kitchen): each episode up to the first step where the task is
    /// within the completion threshold of its goal, rewarded 1 there and terminated; episodes
    /// that never complete the task are dropped.
    UntilTaskCompleted,
}

/// The HDF5 file of a dataset given as the dataset folder, its `data` folder or the file.
pub fn data_file(path: &Path) -> PathBuf {
    if path.is_dir() {
        let nested = path.join("data").join(DATA_FILE);
        if nested.exists() {
            return nested;
        }
        return path.join(DATA_FILE);
    }
    path.to_path_buf()
}

/// Writes `set` as a Minari dataset folder `dir` (`dir/data/main_data.hdf5` and
/// `dir/data/metadata.json`); `dataset_id` goes into the metadata. Each file is written to a
/// temporary name and renamed, so an interrupted write leaves no partial dataset.
pub fn write(set: &DemonstrationSet, dir: &Path, dataset_id: &str) -> Result<PathBuf, DemoError> {
    let data_dir = dir.join("data");
    std::fs::create_dir_all(&data_dir).map_err(|e| DemoError::io(&data_dir, e))?;
    let file = data_dir.join(DATA_FILE);
    let metadata = metadata(set, dataset_id);
    write_hdf5(set, &file, &metadata)?;
    let json_path = data_dir.join(METADATA_FILE);
    let text = serde_json::to_string_pretty(&metadata).expect("metadata serialises");
    write_atomically(&json_path, |w| std::io::Write::write_all(w, text.as_bytes())).map_err(|e| DemoError::io(&json_path, e))?;
    Ok(file)
}

/// Writes only the HDF5 file (metadata as root attributes), atomically.
pub fn write_hdf5(set: &DemonstrationSet, file: &Path, metadata: &serde_json::Value) -> Result<(), DemoError> {
    write_atomically_at(file, |temporary| fill_hdf5(set, temporary, metadata).map_err(|e| std::io::Error::other(format!("HDF5: {e}"))))
        .map_err(|e| DemoError::io(file, e))
}

fn fill_hdf5(set: &DemonstrationSet, path: &Path, metadata: &serde_json::Value) -> hdf5::Result<()> {
    let h5 = hdf5::File::create(path)?;
    let task = set.task().name();
    let width = set.width();
    let goal = task_goal_size(set.task());
    for key in ["total_episodes", "total_steps"] {
        h5.new_attr::<i64>().shape(()).create(key)?.write_scalar(&metadata[key].as_i64().unwrap_or(0))?;
    }
    for key in ["dataset_id", "data_format", "env_spec", "observation_space", "action_space", "description"] {
        if let Some(text) = metadata[key].as_str() {
            write_string_attr(&h5, key, text)?;
        }
    }
    write_string_attr(&h5, PROVENANCE_ATTR, &serde_json::to_string(set.provenance()).expect("provenance serialises"))?;
    for (i, episode) in set.episodes().iter().enumerate() {
        let group = h5.create_group(&format!("episode_{i}"))?;
        group.new_attr::<i64>().shape(()).create("id")?.write_scalar(&(i as i64))?;
        group.new_attr::<i64>().shape(()).create("total_steps")?.write_scalar(&(episode.len() as i64))?;
        if let Some(seed) = episode.seed {
            group.new_attr::<i64>().shape(()).create("seed")?.write_scalar(&(seed as i64))?;
        }
        let rows = episode.len() + 1;
        let all = ArrayView2::from_shape((rows, width), &episode.observations).expect("checked shape");
        let observations = group.create_group("observations")?;
        let columns = |from: usize, to: usize| all.slice(ndarray::s![.., from..to]).to_owned();
        observations.new_dataset_builder().with_data(&columns(0, BASE_OBSERVATION)).create("observation")?;
        let achieved = observations.create_group("achieved_goal")?;
        achieved.new_dataset_builder().with_data(&columns(BASE_OBSERVATION, BASE_OBSERVATION + goal)).create(task)?;
        let desired = observations.create_group("desired_goal")?;
        desired.new_dataset_builder().with_data(&columns(BASE_OBSERVATION + goal, width)).create(task)?;
        let actions = ArrayView2::from_shape((episode.len(), ROBOT_DOFS), &episode.actions).expect("checked shape");
        group.new_dataset_builder().with_data(&actions).create("actions")?;
        group.new_dataset_builder().with_data(&episode.rewards[..]).create("rewards")?;
        group.new_dataset_builder().with_data(&episode.terminations[..]).create("terminations")?;
        group.new_dataset_builder().with_data(&episode.truncations[..]).create("truncations")?;
    }
    h5.flush()
}

fn write_string_attr(location: &hdf5::Location, name: &str, text: &str) -> hdf5::Result<()> {
    let value = VarLenUnicode::from_str(text).map_err(|e| hdf5::Error::from(e.to_string().as_str()))?;
    location.new_attr::<VarLenUnicode>().shape(()).create(name)?.write_scalar(&value)
}

fn task_goal_size(task: Task) -> usize {
    task.goal().len()
}

/// Minari's `metadata.json` for a set. Spaces are JSON strings in Minari's own serialisation,
/// unbounded boxes with `-Infinity` / `Infinity` (which Python's `json` reads) as Gymnasium has them.
pub fn metadata(set: &DemonstrationSet, dataset_id: &str) -> serde_json::Value {
    let provenance = set.provenance();
    let task = set.task().name();
    let goal = task_goal_size(set.task());
    let unbounded = |n: usize| {
        let fill = |v: &str| vec![v; n].join(", ");
        format!(r#"{{"type": "Box", "dtype": "float64", "shape": [{n}], "low": [{}], "high": [{}]}}"#, fill("-Infinity"), fill("Infinity"))
    };
    let goal_space = format!(r#"{{"type": "Dict", "subspaces": {{{}: {}}}}}"#, serde_json::Value::from(task), unbounded(goal));
    let observation_space = format!(
        r#"{{"type": "Dict", "subspaces": {{"achieved_goal": {goal_space}, "desired_goal": {goal_space}, "observation": {}}}}}"#,
        unbounded(BASE_OBSERVATION)
    );
    let action_space = serde_json::json!({"type": "Box", "dtype": "float64", "shape": [ROBOT_DOFS], "low": vec![-1.0; ROBOT_DOFS], "high": vec![1.0; ROBOT_DOFS]});
    let env_spec = serde_json::json!({
        "id": "FrankaKitchen-v1",
        "entry_point": "gymnasium_robotics.envs.franka_kitchen:KitchenEnv",
        "reward_threshold": null,
        "nondeterministic": false,
        "max_episode_steps": null,
        "disable_env_checker": false,
        "kwargs": {"tasks_to_complete": [task]},
        "additional_wrappers": [],
        "vector_entry_point": null,
    });
    let description = if provenance.synthetic {
        format!(
            "SYNTHETIC demonstrations of the FrankaKitchen-v1 task '{task}', made by {} (not human teleoperation; \
             do not compare with results on human demonstrations).",
            provenance.generator
        )
    } else {
        format!("Demonstrations of the FrankaKitchen-v1 task '{task}' from {}.", provenance.generator)
    };
    serde_json::json!({
        "dataset_id": dataset_id,
        "total_episodes": set.episodes().len(),
        "total_steps": set.total_steps(),
        "data_format": "hdf5",
        "observation_space": observation_space,
        "action_space": action_space.to_string(),
        "env_spec": env_spec.to_string(),
        "minari_version": "0.5.4",
        "author": ["kitchen-sac"],
        "description": description,
        "synthetic": provenance.synthetic,
        "kitchen_sac_provenance": provenance,
    })
}

/// The tasks a file holds: the achieved-goal entries of its first episode.
pub fn stored_tasks(file: &Path) -> Result<Vec<Task>, DemoError> {
    let h5 = hdf5::File::open(file).map_err(|e| DemoError::hdf5(file, None, e))?;
    let names = h5
        .group("episode_0/observations/achieved_goal")
        .and_then(|g| g.member_names())
        .map_err(|e| DemoError::hdf5(file, Some("episode_0/observations/achieved_goal"), e))?;
    names.iter().map(|n| n.parse::<Task>().map_err(|e| DemoError::new(file, Some("episode_0/observations/achieved_goal"), e.to_string()))).collect()
}

/// Reads the episodes of `task` from a Minari dataset (folder or HDF5 file).
pub fn read(path: &Path, task: Task, selection: Selection) -> Result<DemonstrationSet, DemoError> {
    let file = data_file(path);
    if !file.exists() {
        return Err(DemoError::new(&file, None, "no such file (expected a Minari dataset folder or its main_data.hdf5)"));
    }
    let h5 = hdf5::File::open(&file).map_err(|e| DemoError::hdf5(&file, None, e))?;
    let stored: Option<Provenance> = match h5.attr(PROVENANCE_ATTR) {
        Ok(attr) => {
            let text = attr.read_scalar::<VarLenUnicode>().map_err(|e| DemoError::hdf5(&file, Some(PROVENANCE_ATTR), e))?;
            Some(serde_json::from_str(text.as_str()).map_err(|e| DemoError::new(&file, Some(PROVENANCE_ATTR), e.to_string()))?)
        }
        Err(_) => None,
    };
    let mut names = h5.member_names().map_err(|e| DemoError::hdf5(&file, None, e))?;
    names.retain(|n| n.starts_with("episode_"));
    let index = |name: &str| name["episode_".len()..].parse::<u64>().unwrap_or(u64::MAX);
    names.sort_by_key(|n| index(n));
    if names.is_empty() {
        return Err(DemoError::new(&file, None, "holds no `episode_*` groups"));
    }
    let reader = Reader { file: &file, task };
    let mut episodes = Vec::new();
    let mut dropped = 0usize;
    for name in &names {
        let episode = reader.episode(&h5, name)?;
        match selection {
            Selection::AsStored => episodes.push(episode),
            Selection::UntilTaskCompleted => match cut_at_completion(episode, task) {
                Some(episode) => episodes.push(episode),
                None => dropped += 1,
            },
        }
    }
    if episodes.is_empty() {
        return Err(DemoError::new(&file, None, format!("none of its {} episodes completes the task {task}", names.len())));
    }
    let provenance = match stored {
        Some(p) if p.task == task => Provenance { origin: Some(file.display().to_string()), ..p },
        _ => Provenance {
            source: "minari".into(),
            synthetic: false,
            task,
            generator: read_dataset_id(&file, &h5).unwrap_or_else(|| "a Minari dataset".into()),
            seed: None,
            origin: Some(file.display().to_string()),
            notes: if dropped > 0 { vec![format!("{dropped} of {} episodes never complete {task} and were dropped", names.len())] } else { vec![] },
        },
    };
    DemonstrationSet::new(task, provenance, episodes).map_err(|e| DemoError::invalid(&file, e))
}

fn read_dataset_id(file: &Path, h5: &hdf5::File) -> Option<String> {
    let json = file.parent().map(|d| d.join(METADATA_FILE)).and_then(|p| std::fs::read_to_string(p).ok());
    if let Some(id) = json.and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok()).and_then(|v| v["dataset_id"].as_str().map(String::from)) {
        return Some(id);
    }
    h5.attr("dataset_id").ok().and_then(|a| a.read_scalar::<VarLenUnicode>().ok()).map(|s| s.as_str().to_string())
}

/// The episode up to the first step that completes `task`, with the single task's reward;
/// `None` if it never does.
fn cut_at_completion(episode: Episode, task: Task) -> Option<Episode> {
    let width = DemonstrationSet::observation_width(task);
    let goal = task.goal();
    let achieved = |row: usize| &episode.observations[row * width + BASE_OBSERVATION..row * width + BASE_OBSERVATION + goal.len()];
    let distance = |row: usize| achieved(row).iter().zip(goal).map(|(a, g)| (a - g).powi(2)).sum::<f64>().sqrt();
    let step = (0..episode.len()).find(|&t| distance(t + 1) < BONUS_THRESH)?;
    let len = step + 1;
    let mut rewards = vec![0.0; len];
    rewards[step] = 1.0;
    let mut terminations = vec![false; len];
    terminations[step] = true;
    Some(Episode {
        observations: episode.observations[..(len + 1) * width].to_vec(),
        actions: episode.actions[..len * ROBOT_DOFS].to_vec(),
        rewards,
        terminations,
        truncations: vec![false; len],
        seed: episode.seed,
    })
}

/// Reads datasets of one file, each error naming the file and the dataset's path.
pub(super) struct Reader<'a> {
    pub file: &'a Path,
    pub task: Task,
}

impl Reader<'_> {
    fn episode(&self, h5: &hdf5::File, name: &str) -> Result<Episode, DemoError> {
        let group = h5.group(name).map_err(|e| DemoError::hdf5(self.file, Some(name), e))?;
        let task = self.task.name();
        let goal = task_goal_size(self.task);
        let (observation, rows) = self.matrix(&group, name, "observations/observation", Some(BASE_OBSERVATION))?;
        let achieved_path = format!("observations/achieved_goal/{task}");
        if !group.link_exists(&achieved_path) {
            let available = group
                .group("observations/achieved_goal")
                .and_then(|g| g.member_names())
                .map(|names| names.join(", "))
                .unwrap_or_else(|_| "none".into());
            return Err(DemoError::new(
                self.file,
                Some(&format!("{name}/{achieved_path}")),
                format!("the file has no task {task:?}; its tasks: {available}"),
            ));
        }
        let (achieved, achieved_rows) = self.matrix(&group, name, &achieved_path, Some(goal))?;
        let (desired, desired_rows) = self.matrix(&group, name, &format!("observations/desired_goal/{task}"), Some(goal))?;
        let (actions, steps) = self.matrix(&group, name, "actions", Some(ROBOT_DOFS))?;
        for (field, found) in [("observations/achieved_goal", achieved_rows), ("observations/desired_goal", desired_rows), ("observations/observation", rows)] {
            if found != steps + 1 {
                return Err(DemoError::new(self.file, Some(&format!("{name}/{field}")), format!("{found} rows for {steps} actions; expected {}", steps + 1)));
            }
        }
        let width = BASE_OBSERVATION + 2 * goal;
        let mut observations = Vec::with_capacity(rows * width);
        for r in 0..rows {
            observations.extend_from_slice(&observation[r * BASE_OBSERVATION..(r + 1) * BASE_OBSERVATION]);
            observations.extend_from_slice(&achieved[r * goal..(r + 1) * goal]);
            observations.extend_from_slice(&desired[r * goal..(r + 1) * goal]);
        }
        let rewards = self.vector(&group, name, "rewards", steps)?;
        let terminations = self.flags(&group, name, "terminations", steps)?;
        let truncations = self.flags(&group, name, "truncations", steps)?;
        let seed = group.attr("seed").ok().and_then(|a| a.read_scalar::<i64>().ok()).map(|s| s as u64);
        Ok(Episode { observations, actions, rewards, terminations, truncations, seed })
    }

    /// A 2-D f64 dataset (any float or integer type converts); checks the column count.
    pub fn matrix(&self, group: &hdf5::Group, prefix: &str, path: &str, columns: Option<usize>) -> Result<(Vec<f64>, usize), DemoError> {
        let field = if prefix.is_empty() { path.to_string() } else { format!("{prefix}/{path}") };
        let dataset = group.dataset(path).map_err(|_| DemoError::new(self.file, Some(&field), "missing"))?;
        let shape = dataset.shape();
        if shape.len() != 2 || columns.is_some_and(|c| shape[1] != c) {
            let expected = columns.map(|c| format!("(rows, {c})")).unwrap_or_else(|| "(rows, columns)".into());
            return Err(DemoError::new(
                self.file,
                Some(&field),
                format!("has shape {shape:?}, expected {expected} for task {}", self.task),
            ));
        }
        let values = dataset.read_raw::<f64>().map_err(|e| DemoError::hdf5(self.file, Some(&field), e))?;
        Ok((values, shape[0]))
    }

    pub fn vector(&self, group: &hdf5::Group, prefix: &str, path: &str, len: usize) -> Result<Vec<f64>, DemoError> {
        let field = if prefix.is_empty() { path.to_string() } else { format!("{prefix}/{path}") };
        let dataset = group.dataset(path).map_err(|_| DemoError::new(self.file, Some(&field), "missing"))?;
        let values = dataset.read_raw::<f64>().map_err(|e| DemoError::hdf5(self.file, Some(&field), e))?;
        if values.len() != len {
            return Err(DemoError::new(self.file, Some(&field), format!("{} values, expected {len} (one per action)", values.len())));
        }
        Ok(values)
    }

    /// A flag per step, stored as h5py's boolean enum, an integer or a float.
    pub fn flags(&self, group: &hdf5::Group, prefix: &str, path: &str, len: usize) -> Result<Vec<bool>, DemoError> {
        let field = if prefix.is_empty() { path.to_string() } else { format!("{prefix}/{path}") };
        let dataset = group.dataset(path).map_err(|_| DemoError::new(self.file, Some(&field), "missing"))?;
        let descriptor = dataset.dtype().and_then(|d| d.to_descriptor()).map_err(|e| DemoError::hdf5(self.file, Some(&field), e))?;
        let values: Vec<bool> = match descriptor {
            TypeDescriptor::Boolean => dataset.read_raw::<bool>(),
            TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) | TypeDescriptor::Enum(_) => {
                dataset.read_raw::<i64>().map(|v| v.into_iter().map(|x| x != 0).collect())
            }
            TypeDescriptor::Float(_) => dataset.read_raw::<f64>().map(|v| v.into_iter().map(|x| x != 0.0).collect()),
            other => return Err(DemoError::new(self.file, Some(&field), format!("has type {other}, expected booleans"))),
        }
        .map_err(|e| DemoError::hdf5(self.file, Some(&field), e))?;
        if values.len() != len {
            return Err(DemoError::new(self.file, Some(&field), format!("{} values, expected {len} (one per action)", values.len())));
        }
        Ok(values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demos::set::tests::{episode, provenance};

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("kitchen-sac-minari-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn what_we_write_reads_back_identically() {
        let task = Task::HingeCabinet;
        let mut second = episode(task, 100.0);
        second.seed = None;
        let set = DemonstrationSet::new(task, provenance(task), vec![episode(task, 0.0), second]).unwrap();
        let dir = temp_dir("roundtrip");
        let file = write(&set, &dir, "test/hinge-v0").unwrap();
        assert!(dir.join("data").join(METADATA_FILE).exists());
        let back = read(&dir, task, Selection::AsStored).unwrap();
        assert_eq!(back.episodes(), set.episodes());
        assert_eq!(back.provenance().generator, set.provenance().generator);
        assert_eq!(back.provenance().origin.as_deref(), Some(file.display().to_string().as_str()));
        assert_eq!(back.content_hash(), set.content_hash());
        let metadata: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("data").join(METADATA_FILE)).unwrap()).unwrap();
        assert_eq!(metadata["total_steps"], 4);
        assert!(metadata["description"].as_str().unwrap().starts_with("SYNTHETIC"));

        let err = read(&dir, Task::Microwave, Selection::AsStored).unwrap_err().to_string();
        assert!(err.contains("episode_0/observations/achieved_goal/microwave") && err.contains("hinge cabinet"), "{err}");
    }

    #[test]
    fn a_missing_file_is_named() {
        let err = read(Path::new("/nonexistent/kitchen"), Task::Microwave, Selection::AsStored).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/kitchen") && err.contains("no such file"), "{err}");
    }
}
