//! The three compared methods, as configurations of the same training loop: each is a schedule
//! of expert ratios, and whether it needs demonstrations follows from it.
//!
//! Not for: the hyper-parameters, which are the same for all three (see `crate::agent`).

use serde::{Deserialize, Serialize};

use crate::schedule::Schedule;

/// A compared method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Vanilla SAC without demonstrations: ratio 0, empty expert store.
    Sac,
    /// Vanilla SAC on demonstrations only: ratio 1.0 for the whole run.
    SacDemos,
    /// Three-phase SAC: 0.5 for 150 episodes, 0.25 for 250, 0.0 for 1000.
    ThreePhase,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::Sac, Method::SacDemos, Method::ThreePhase];

    pub fn name(self) -> &'static str {
        match self {
            Method::Sac => "sac",
            Method::SacDemos => "sac-demos",
            Method::ThreePhase => "three-phase",
        }
    }

    /// Whether the method learns from demonstrations (its schedule has a non-zero ratio).
    pub fn uses_demonstrations(self) -> bool {
        self != Method::Sac
    }

    /// The paper's schedule for this method (1400 episodes in all).
    pub fn schedule(self) -> Schedule {
        let episodes = Schedule::three_phase().total_episodes();
        match self {
            Method::Sac => Schedule::constant(0.0, episodes),
            Method::SacDemos => Schedule::constant(1.0, episodes),
            Method::ThreePhase => Schedule::three_phase(),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn methods_differ_only_in_their_schedule() {
        assert!(!Method::Sac.schedule().uses_demonstrations());
        assert_eq!(Method::SacDemos.schedule().expert_ratio(1399), 1.0);
        assert_eq!(Method::ThreePhase.schedule(), Schedule::three_phase());
        for m in Method::ALL {
            assert_eq!(m.schedule().total_episodes(), 1400, "{m}");
        }
    }
}
