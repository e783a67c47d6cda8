//! Demonstrations: where the expert data of `sac-demos` and `three-phase` comes from.
//!
//! - [`set`]: the demonstration-set type every source produces (episodes + provenance);
//! - [`expert`] and [`generate`]: the scripted expert and the sets it makes;
//! - [`minari`]: Minari datasets (read and write), [`d4rl`]: D4RL HDF5 files, [`mjl`]: Relay
//!   Policy Learning logs, [`npz`]: the paper's `human_memory_<task>.npz` buffers;
//! - [`source`]: what a run's configuration names (`scripted`, a file) and the cache of
//!   generated sets.
//!
//! Not for: storing or sampling transitions during training (see `crate::buffer`).

pub mod d4rl;
pub mod expert;
pub mod generate;
pub mod minari;
pub mod mjl;
pub mod npz;
mod replay;
pub mod set;
pub mod source;

pub use set::{DemonstrationSet, Episode, Provenance, SetError, SetStats};

use std::path::{Path, PathBuf};

/// A demonstration file could not be read or written. Names the file and, where there is one,
/// the field (dataset path, array name or header entry).
#[derive(Debug, thiserror::Error)]
#[error("{}{}: {message}", file.display(), field.as_ref().map(|f| format!(": `{f}`")).unwrap_or_default())]
pub struct DemoError {
    pub file: PathBuf,
    pub field: Option<String>,
    pub message: String,
}

impl DemoError {
    pub fn new(file: &Path, field: Option<&str>, message: impl Into<String>) -> DemoError {
        DemoError { file: file.to_path_buf(), field: field.map(String::from), message: message.into() }
    }

    pub fn io(file: &Path, error: std::io::Error) -> DemoError {
        DemoError::new(file, None, error.to_string())
    }

    pub fn hdf5(file: &Path, field: Option<&str>, error: hdf5::Error) -> DemoError {
        DemoError::new(file, field, format!("HDF5: {error}"))
    }

    pub fn invalid(file: &Path, error: SetError) -> DemoError {
        DemoError::new(file, None, error.to_string())
    }
}
