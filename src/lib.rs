//! kitchen-sac: a benchmark harness for reinforcement learning from demonstrations on Franka
//! Kitchen, reproducing *three-phase Soft Actor-Critic with online behaviour cloning*.
//!
//! The modules follow the data flow, and nothing flows backwards:
//!
//! - [`sim`]: the MuJoCo wrapper (FFI);
//! - [`onednn`]: oneDNN's matrix multiply for the networks (FFI; with [`sim`], the only
//!   modules with `unsafe` code);
//! - [`assets`]: where the kitchen model files are;
//! - [`env`]: the environment interface and FrankaKitchen-v1;
//! - [`rollout`]: replaying a list of actions through an environment into a trace;
//! - [`demos`]: demonstration sets, the scripted expert, the file formats and the cache;
//! - [`buffer`]: the weighted replay buffer (demonstrations + the agent's own data);
//! - [`schedule`]: the phases and their expert ratios; [`method`]: the three compared methods;
//! - [`agent`]: Soft Actor-Critic on candle;
//! - [`run`]: one training run (method × environment × seed) and its records;
//! - [`policy`]: saved policies (safetensors and a card), written by runs, read to evaluate;
//! - [`experiment`]: experiment files (TOML), validated and expanded into a grid of runs;
//! - [`sweep`]: the grid's runs in parallel, their files, resume and shards;
//! - [`metrics`]: records as CSV and Parquet tables, and the sweep summary;
//! - [`evaluate`]: a run's saved policy on fresh seeds, with bootstrap intervals;
//! - [`verify`]: a run folder's first episodes rerun and compared with its records, bit for bit;
//! - [`probe`]: an unfinished run's checkpoint: its critics and policy on demonstrations and its own data;
//! - [`video`]: rendered episodes (saved policy or scripted expert) as PNG frames and GIFs;
//! - [`figures`]: a sweep's figures and `REPORT.md`;
//! - [`stats`]: smoothing, bootstrap intervals and the interquartile mean, for figures and reports;
//! - [`bench`]: throughput measurements.
#![forbid(unsafe_op_in_unsafe_fn)]

mod atomic_file;
pub mod assets;
pub mod agent;
pub mod bench;
pub mod buffer;
pub mod demos;
pub mod env;
pub mod evaluate;
pub mod experiment;
pub mod figures;
pub mod method;
pub mod metrics;
pub mod onednn;
pub mod policy;
pub mod probe;
pub mod rollout;
pub mod run;
pub mod schedule;
pub mod sim;
pub mod stats;
pub mod verify;
pub mod video;
pub mod sweep;
