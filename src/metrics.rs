//! Metrics files: a run's records as tables, written as CSV and Parquet through polars, and the
//! sweep summary (success rate per phase and over the last 100 episodes) computed from them.
//!
//! Every file is written to a temporary name and renamed, so a reader never sees half a table;
//! the exception is a [`LiveCsv`], a run's CSV table while the run goes on, which grows by whole
//! rows (a reader drops an unfinished last line: [`read_table`]).
//!
//! Not for: running (see `crate::sweep`) or plotting (`crate::figures`).

use std::path::{Path, PathBuf};

use polars::prelude::*;
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::atomic_file::write_atomically_at;

/// A metrics file could not be written or read; names the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", file.display())]
pub struct MetricsError {
    pub file: PathBuf,
    pub message: String,
}

impl MetricsError {
    fn new(file: &Path, message: impl ToString) -> MetricsError {
        MetricsError { file: file.to_path_buf(), message: message.to_string() }
    }
}

/// A table of `records` with the fields named in `columns`, in that order (serde's names),
/// typed from the values: booleans, integers, floats (nullable) or strings.
pub fn records_frame<T: Serialize>(records: &[T], columns: &[&str]) -> PolarsResult<DataFrame> {
    /// A column being filled, its type taken from the first record.
    enum Values {
        Bool(Vec<Option<bool>>),
        Int(Vec<Option<i64>>),
        Float(Vec<Option<f64>>),
        Text(Vec<Option<String>>),
    }
    // One record at a time: a run's update table has millions of rows, so no record is kept
    // as a JSON map longer than it takes to move its fields into the columns.
    let mut data: Vec<Values> = Vec::new();
    for (i, record) in records.iter().enumerate() {
        let serde_json::Value::Object(map) = serde_json::to_value(record).expect("records serialise") else {
            panic!("records serialise to objects");
        };
        if i == 0 {
            let mut fields: Vec<&str> = map.keys().map(String::as_str).collect();
            let mut named = columns.to_vec();
            fields.sort();
            named.sort();
            assert_eq!(fields, named, "the columns name every field of the record");
            data = columns
                .iter()
                .map(|c| match &map[*c] {
                    serde_json::Value::Bool(_) => Values::Bool(Vec::with_capacity(records.len())),
                    v if v.is_u64() || v.is_i64() => Values::Int(Vec::with_capacity(records.len())),
                    serde_json::Value::Number(_) | serde_json::Value::Null => Values::Float(Vec::with_capacity(records.len())),
                    _ => Values::Text(Vec::with_capacity(records.len())),
                })
                .collect();
        }
        for (column, name) in data.iter_mut().zip(columns) {
            let value = &map[*name];
            match column {
                Values::Bool(v) => v.push(value.as_bool()),
                Values::Int(v) => v.push(value.as_i64()),
                Values::Float(v) => v.push(value.as_f64()),
                Values::Text(v) => v.push(value.as_str().map(String::from).or_else(|| (!value.is_null()).then(|| value.to_string()))),
            }
        }
    }
    let series: Vec<Column> = if data.is_empty() {
        columns.iter().map(|c| Column::new((*c).into(), Vec::<f64>::new())).collect()
    } else {
        data.into_iter()
            .zip(columns)
            .map(|(values, name)| match values {
                Values::Bool(v) => Column::new((*name).into(), v),
                Values::Int(v) => Column::new((*name).into(), v),
                Values::Float(v) => Column::new((*name).into(), v),
                Values::Text(v) => Column::new((*name).into(), v),
            })
            .collect()
    };
    DataFrame::new(records.len(), series)
}

/// Writes `frame` as `dir/stem.csv` and `dir/stem.parquet`.
pub fn write_table(frame: &mut DataFrame, dir: &Path, stem: &str) -> Result<(), MetricsError> {
    let csv = dir.join(format!("{stem}.csv"));
    write_atomically_at(&csv, |temporary| {
        let mut file = std::fs::File::create(temporary)?;
        CsvWriter::new(&mut file).include_header(true).finish(frame).map_err(std::io::Error::other)
    })
    .map_err(|e| MetricsError::new(&csv, e))?;
    write_parquet(frame, &dir.join(format!("{stem}.parquet")))
}

/// Writes `frame` as the Parquet file `path`.
pub fn write_parquet(frame: &mut DataFrame, path: &Path) -> Result<(), MetricsError> {
    write_atomically_at(path, |temporary| {
        let file = std::fs::File::create(temporary)?;
        ParquetWriter::new(file).finish(frame).map(|_| ()).map_err(std::io::Error::other)
    })
    .map_err(|e| MetricsError::new(path, e))
}

/// A CSV table that grows while a run goes on: rows are formatted into a pending chunk and
/// appended, whole, by [`LiveCsv::flush`]. The same columns and values as the table
/// [`write_table`] writes at the end (which replaces it), though numbers may be spelled
/// differently (`1.0` for `1`).
pub struct LiveCsv {
    path: PathBuf,
    file: std::fs::File,
    columns: &'static [&'static str],
    pending: String,
}

impl LiveCsv {
    /// Creates (or truncates) `path` and writes the header and `records`: a resumed run's file
    /// cut back to its checkpoint.
    pub fn create<T: Serialize>(path: &Path, columns: &'static [&'static str], records: &[T]) -> Result<LiveCsv, MetricsError> {
        let file = std::fs::File::create(path).map_err(|e| MetricsError::new(path, e))?;
        let mut table = LiveCsv { path: path.to_path_buf(), file, columns, pending: columns.join(",") + "\n" };
        for record in records {
            table.push(record);
        }
        table.flush()?;
        Ok(table)
    }

    /// Adds a row to the pending chunk.
    pub fn push<T: Serialize>(&mut self, record: &T) {
        let serde_json::Value::Object(map) = serde_json::to_value(record).expect("records serialise") else {
            panic!("records serialise to objects");
        };
        for (i, column) in self.columns.iter().enumerate() {
            if i > 0 {
                self.pending.push(',');
            }
            match &map[*column] {
                serde_json::Value::Null => {}
                serde_json::Value::String(text) if text.contains([',', '"', '\n']) => {
                    self.pending.push('"');
                    self.pending.push_str(&text.replace('"', "\"\""));
                    self.pending.push('"');
                }
                serde_json::Value::String(text) => self.pending.push_str(text),
                value => self.pending.push_str(&value.to_string()),
            }
        }
        self.pending.push('\n');
    }

    /// Appends the pending rows in one write.
    pub fn flush(&mut self) -> Result<(), MetricsError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        std::io::Write::write_all(&mut self.file, self.pending.as_bytes()).map_err(|e| MetricsError::new(&self.path, e))?;
        self.pending.clear();
        Ok(())
    }
}

/// Reads a table: `stem.parquet` in `dir` if it exists (a run that ended or was stopped), else
/// `stem.csv` as far as its last whole line (a run still writing it).
pub fn read_table(dir: &Path, stem: &str) -> Result<DataFrame, MetricsError> {
    let parquet = dir.join(format!("{stem}.parquet"));
    if parquet.exists() {
        return read_parquet(&parquet);
    }
    let csv = dir.join(format!("{stem}.csv"));
    let bytes = whole_lines(&csv)?;
    // Every row read for the types: a loss column may hold only whole numbers at first.
    CsvReadOptions::default()
        .with_has_header(true)
        .with_infer_schema_length(None)
        .into_reader_with_file_handle(std::io::Cursor::new(bytes))
        .finish()
        .map_err(|e| MetricsError::new(&csv, e))
}

/// The records of a CSV table as far as its last whole line (a live table's unfinished last
/// row dropped, as [`read_table`] does), each parsed into `T`'s fields: the values a run wrote,
/// so that [`records_frame`] makes of them the table the run would have written.
pub fn read_csv_records<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, MetricsError> {
    let bytes = whole_lines(path)?;
    csv::Reader::from_reader(bytes.as_slice())
        .deserialize()
        .collect::<Result<Vec<T>, _>>()
        .map_err(|e| MetricsError::new(path, e))
}

/// A CSV file's bytes as far as its last newline: a run appends whole rows, so anything after
/// the last newline is a row it was still writing.
fn whole_lines(path: &Path) -> Result<Vec<u8>, MetricsError> {
    let mut bytes = std::fs::read(path).map_err(|e| MetricsError::new(path, e))?;
    let whole = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    bytes.truncate(whole);
    Ok(bytes)
}

/// A column as `dtype` (a table read from CSV types a column by its values: a float column of
/// whole numbers reads as integers, an empty one as text).
pub fn column(frame: &DataFrame, name: &str, dtype: DataType) -> PolarsResult<Column> {
    frame.column(name)?.cast(&dtype)
}

/// Reads a Parquet table.
pub fn read_parquet(path: &Path) -> Result<DataFrame, MetricsError> {
    let file = std::fs::File::open(path).map_err(|e| MetricsError::new(path, e))?;
    ParquetReader::new(file).finish().map_err(|e| MetricsError::new(path, e))
}

/// The success rates of one run, from its episode table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    pub episodes: usize,
    /// Success rate of each phase's episodes (`None` for a phase the run did not reach).
    pub phase_success: Vec<Option<f64>>,
    /// Success rate over the last 100 episodes (or all, if fewer).
    pub last_100_success: Option<f64>,
    pub env_steps: usize,
    pub mean_return: Option<f64>,
}

/// Summarises an episode table with columns `phase` and `success`, for a schedule of `phases`.
pub fn summarise_episodes(frame: &DataFrame, phases: usize) -> PolarsResult<RunSummary> {
    if frame.height() == 0 {
        // A run that failed before its first episode: its empty table has untyped columns.
        return Ok(RunSummary { episodes: 0, phase_success: vec![None; phases], last_100_success: None, env_steps: 0, mean_return: None });
    }
    let phase: Vec<i64> = column(frame, "phase", DataType::Int64)?.i64()?.into_no_null_iter().collect();
    let success: Vec<bool> = column(frame, "success", DataType::Boolean)?.bool()?.iter().map(|s| s.unwrap_or(false)).collect();
    let env_steps = match column(frame, "env_steps", DataType::Int64)?.i64()?.into_no_null_iter().last() {
        Some(steps) => steps as usize,
        None => 0,
    };
    let rate = |values: &[bool]| (!values.is_empty()).then(|| values.iter().filter(|&&s| s).count() as f64 / values.len() as f64);
    let phase_success = (0..phases)
        .map(|p| {
            let in_phase: Vec<bool> = phase.iter().zip(&success).filter(|(q, _)| **q == p as i64).map(|(_, s)| *s).collect();
            rate(&in_phase)
        })
        .collect();
    let last = &success[success.len().saturating_sub(100)..];
    let returns: Vec<f64> = column(frame, "episode_return", DataType::Float64)?.f64()?.into_no_null_iter().collect();
    let mean_return = (!returns.is_empty()).then(|| returns.iter().sum::<f64>() / returns.len() as f64);
    Ok(RunSummary { episodes: success.len(), phase_success, last_100_success: rate(last), env_steps, mean_return })
}

/// The last row's `critic_1_loss` and `actor_loss` of an update table, if it has rows.
pub fn last_losses(frame: &DataFrame) -> PolarsResult<Option<(f64, f64)>> {
    if frame.height() == 0 {
        return Ok(None);
    }
    let last = |name: &str| -> PolarsResult<f64> { Ok(column(frame, name, DataType::Float64)?.f64()?.get(frame.height() - 1).unwrap_or(f64::NAN)) };
    Ok(Some((last("critic_1_loss")?, last("actor_loss")?)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Row {
        episode: usize,
        phase: usize,
        success: bool,
        env_steps: usize,
        episode_return: f64,
    }

    #[test]
    fn tables_round_trip_and_summaries_count() {
        let rows: Vec<Row> = (0..150)
            .map(|i| Row { episode: i, phase: usize::from(i >= 20), success: i % 4 == 0 || i >= 140, env_steps: 10 * (i + 1), episode_return: i as f64 / 3.0 })
            .collect();
        let mut frame = records_frame(&rows, &["episode", "phase", "success", "env_steps", "episode_return"]).unwrap();
        let dir = std::env::temp_dir().join(format!("kitchen-sac-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_table(&mut frame, &dir, "episodes").unwrap();
        let back = read_parquet(&dir.join("episodes.parquet")).unwrap();
        assert!(back.equals(&frame));
        let csv = std::fs::read_to_string(dir.join("episodes.csv")).unwrap();
        assert!(csv.starts_with("episode,phase,success,env_steps,episode_return\n0,0,true,10,0.0\n"), "{}", &csv[..60]);

        let summary = summarise_episodes(&back, 3).unwrap();
        assert_eq!(summary.episodes, 150);
        assert_eq!(summary.phase_success[0], Some(5.0 / 20.0));
        // Phase 1: episodes 20..150; multiples of 4 in 20..140 (30 of them) plus 140..150 (10).
        assert_eq!(summary.phase_success[1], Some(40.0 / 130.0));
        assert_eq!(summary.phase_success[2], None);
        // Last 100 (50..150): multiples of 4 in 50..140 (52, …, 136: 22) plus 10.
        assert_eq!(summary.last_100_success, Some(32.0 / 100.0));
        assert_eq!(summary.env_steps, 1500);

        assert!((summary.mean_return.unwrap() - 149.0 / 6.0).abs() < 1e-12);
        let empty = records_frame::<Row>(&[], &["episode", "loss"]).unwrap();
        assert_eq!(empty.width(), 2);
    }
}
