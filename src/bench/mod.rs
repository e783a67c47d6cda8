//! Throughput benchmarks, run from the command line (`kitchen-sac bench ...`). Speed targets
//! are checked here, never by timed unit tests.

pub mod env;
pub mod expert;
pub mod pendulum;
pub mod train;
pub mod update;
