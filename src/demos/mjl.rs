//! Relay Policy Learning raw logs (`.mjl`): a header of 7 little-endian int32 (nq, nv, nu,
//! nmocap, nsensordata, nuserdata, name_len), the model name, then float32 records of
//! `1 + nq + nv + nu + 7·nmocap + nsensordata + nuserdata` values (time, qpos, qvel, ctrl,
//! mocap, sensors, user data) every 0.002 s.
//!
//! Conversion, as the Minari kitchen scripts do it: start from the first record's state, keep
//! every 40th record (one per environment step), and replay the action
//! `clip(((ctrl − noisy robot qpos) / 0.08) / 2, ±0.999)` through the environment, the robot
//! qpos being the environment's latest (noisy) observation. One log is one episode.
//!
//! Not for: writing logs.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;

use super::generate::{demo_config, episode_seed};
use super::replay::{completed_set, replay};
use super::set::{DemonstrationSet, Episode};
use super::DemoError;
use crate::env::kitchen::{KitchenConfig, KitchenModel, Task, FRAME_SKIP, ROBOT_DOFS};

/// The fields of a log's header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MjlHeader {
    pub nq: usize,
    pub nv: usize,
    pub nu: usize,
    pub nmocap: usize,
    pub nsensordata: usize,
    pub nuserdata: usize,
    pub name: String,
}

impl MjlHeader {
    /// Values per record.
    pub fn record_len(&self) -> usize {
        1 + self.nq + self.nv + self.nu + 7 * self.nmocap + self.nsensordata + self.nuserdata
    }
}

/// A parsed log: the header and its records, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct MjlLog {
    pub header: MjlHeader,
    pub records: Vec<f32>,
}

impl MjlLog {
    pub fn len(&self) -> usize {
        self.records.len() / self.header.record_len()
    }

    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    fn record(&self, i: usize) -> &[f32] {
        let n = self.header.record_len();
        &self.records[i * n..(i + 1) * n]
    }

    pub fn qpos(&self, i: usize) -> Vec<f64> {
        self.record(i)[1..1 + self.header.nq].iter().map(|&v| v as f64).collect()
    }

    pub fn qvel(&self, i: usize) -> Vec<f64> {
        let h = &self.header;
        self.record(i)[1 + h.nq..1 + h.nq + h.nv].iter().map(|&v| v as f64).collect()
    }

    pub fn ctrl(&self, i: usize) -> &[f32] {
        let h = &self.header;
        &self.record(i)[1 + h.nq + h.nv..1 + h.nq + h.nv + h.nu]
    }
}

/// Parses a log, with a clear error for a short header, a bad count or a truncated record.
pub fn parse(file: &Path, bytes: &[u8]) -> Result<MjlLog, DemoError> {
    const FIELDS: [&str; 7] = ["nq", "nv", "nu", "nmocap", "nsensordata", "nuserdata", "name_len"];
    if bytes.len() < 28 {
        return Err(DemoError::new(file, Some("header"), format!("truncated: the header needs 28 bytes, the file has {}", bytes.len())));
    }
    let mut counts = [0usize; 7];
    for (i, field) in FIELDS.iter().enumerate() {
        let value = i32::from_le_bytes(bytes[4 * i..4 * i + 4].try_into().expect("4 bytes"));
        counts[i] = usize::try_from(value).map_err(|_| DemoError::new(file, Some(field), format!("is {value}, expected a count ≥ 0")))?;
    }
    let name_len = counts[6];
    let body = 28 + name_len;
    if bytes.len() < body {
        return Err(DemoError::new(file, Some("name"), format!("truncated: name_len is {name_len}, but only {} bytes follow the header", bytes.len() - 28)));
    }
    let header = MjlHeader {
        nq: counts[0],
        nv: counts[1],
        nu: counts[2],
        nmocap: counts[3],
        nsensordata: counts[4],
        nuserdata: counts[5],
        name: String::from_utf8_lossy(&bytes[28..body]).trim_end_matches('\0').to_string(),
    };
    let record_bytes = 4 * header.record_len();
    let data = &bytes[body..];
    if data.len() % record_bytes != 0 {
        return Err(DemoError::new(
            file,
            Some("records"),
            format!(
                "truncated: {} bytes of records are not a whole number of {}-value records ({} complete, {} bytes left over)",
                data.len(),
                header.record_len(),
                data.len() / record_bytes,
                data.len() % record_bytes
            ),
        ));
    }
    let records: Vec<f32> = data.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
    if let Some(i) = records.iter().position(|v| !v.is_finite()) {
        return Err(DemoError::new(file, Some("records"), format!("record {} holds {}, expected finite numbers", i / header.record_len(), records[i])));
    }
    let log = MjlLog { header, records };
    if log.is_empty() {
        return Err(DemoError::new(file, Some("records"), "the log has no records"));
    }
    Ok(log)
}

/// The `.mjl` files a path names: the file itself, or a folder's `*.mjl` files in name order.
pub fn log_files(path: &Path) -> Result<Vec<PathBuf>, DemoError> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let entries = std::fs::read_dir(path).map_err(|e| DemoError::io(path, e))?;
    let mut files: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "mjl")).collect();
    files.sort();
    if files.is_empty() {
        return Err(DemoError::new(path, None, "holds no .mjl files"));
    }
    Ok(files)
}

/// The action that makes the environment's position target equal the logged control.
pub fn action_for(ctrl: &[f32], noisy_robot_qpos: &[f64]) -> [f64; ROBOT_DOFS] {
    std::array::from_fn(|j| (((ctrl[j] as f64 - noisy_robot_qpos[j]) / 0.08) / 2.0).clamp(-0.999, 0.999))
}

/// Reads one log or a folder of logs and replays them for `task` under `base`'s options.
pub fn read(path: &Path, kitchen: &Arc<KitchenModel>, base: &KitchenConfig, task: Task, seed: u64) -> Result<DemonstrationSet, DemoError> {
    let files = log_files(path)?;
    let model = kitchen.model();
    let config = demo_config(base, task);
    let episodes: Vec<Episode> = files
        .par_iter()
        .enumerate()
        .map(|(index, file)| {
            let bytes = std::fs::read(file).map_err(|e| DemoError::io(file, e))?;
            let log = parse(file, &bytes)?;
            let h = &log.header;
            for (field, found, expected) in [("nq", h.nq, model.nq()), ("nv", h.nv, model.nv())] {
                if found != expected {
                    return Err(DemoError::new(file, Some(field), format!("is {found}, but the kitchen model has {expected}")));
                }
            }
            if h.nu < ROBOT_DOFS {
                return Err(DemoError::new(file, Some("nu"), format!("is {}, expected at least the robot's {ROBOT_DOFS} controls", h.nu)));
            }
            let kept: Vec<usize> = (0..log.len()).step_by(FRAME_SKIP).collect();
            let (qpos, qvel) = (log.qpos(0), log.qvel(0));
            replay(kitchen, &config, episode_seed(seed, index), Some((&qpos, &qvel)), kept.len(), |t, observation| {
                action_for(log.ctrl(kept[t]), &observation[..ROBOT_DOFS])
            })
            .map_err(|e| DemoError::new(file, None, format!("replaying it failed: {e}")))
        })
        .collect::<Result<_, _>>()?;
    completed_set(path, task, seed, episodes, "mjl", "Relay Policy Learning logs, controls replayed".into(), "logs")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log_bytes(records: usize, extra: usize) -> Vec<u8> {
        let mut bytes = Vec::new();
        for v in [2i32, 2, 1, 0, 0, 0, 4] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(b"test");
        for r in 0..records * 6 + extra {
            bytes.extend_from_slice(&(r as f32).to_le_bytes());
        }
        bytes
    }

    #[test]
    fn parses_header_and_records() {
        let log = parse(Path::new("a.mjl"), &log_bytes(3, 0)).unwrap();
        assert_eq!(log.header.name, "test");
        assert_eq!(log.header.record_len(), 6);
        assert_eq!(log.len(), 3);
        assert_eq!(log.qpos(1), vec![7.0, 8.0]);
        assert_eq!(log.qvel(1), vec![9.0, 10.0]);
        assert_eq!(log.ctrl(2), &[17.0]);
    }

    #[test]
    fn truncation_is_an_error_naming_the_file() {
        let err = parse(Path::new("cut.mjl"), &log_bytes(3, 2)).unwrap_err().to_string();
        assert!(err.starts_with("cut.mjl: `records`: truncated"), "{err}");
        let err = parse(Path::new("cut.mjl"), &log_bytes(0, 0)[..20]).unwrap_err().to_string();
        assert!(err.contains("`header`") && err.contains("28 bytes"), "{err}");
    }

    #[test]
    fn action_inverts_the_environment_target() {
        let a = action_for(&[0.1, 5.0, -5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[0.0; 9]);
        assert!((a[0] - 0.1 / 0.16).abs() < 1e-7);
        assert_eq!((a[1], a[2]), (0.999, -0.999));
    }
}
