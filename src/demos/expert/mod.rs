//! The scripted expert: Cartesian control ([`controller`]) and one small state machine per task.
//!
//! Every task runs the same four-stage machine — pre-grasp → approach → grasp → move → release —
//! and differs only in its [`Motion`]: where the gripper takes hold and how it moves the joint.
//!
//! - Handles (microwave, slide cabinet, hinge cabinet): fingers closed around the vertical handle
//!   bar, then carried along the hinge's arc or the slide's axis, closed-loop on the handle's
//!   current position, the gripper turning with the door.
//! - Knobs (top and bottom burner): fingers closed around the knob's bar, which lies on the
//!   knob's axis; then the wrist turns about that axis.
//! - Lever (light switch): closed fingers placed beside the lever's tip and pushed along its arc.
//! - Carry (kettle): the wrist rolled a quarter turn so the fingers close vertically around the
//!   horizontal handle bar; the kettle is lifted 4 cm and carried towards its goal burner.
//!
//! If the object slips out of the fingers while moving, the machine goes back to the approach
//! and takes hold again. Variety comes from the seed, within the bounds of an [`ExpertVariety`]:
//! a few random arm actions before the machine starts (the start pose), jitter of the pre-grasp
//! point (a waypoint), of the step cap and of the lead (how far ahead of the object the target
//! is set): the speeds; and, off by default, Gaussian noise on every action the expert executes
//! (DART-style: the controller, closed-loop, corrects what the noise pushes aside, so the
//! episodes pass through states a noiseless expert never visits; the demonstrations record the
//! action as executed, noise included, so every transition is one the environment really made).
//!
//! The expert acts only through the environment's action interface (normalised joint
//! velocities), so its transitions are exactly what an agent would see. It reads the simulation
//! state (privileged information) to decide; demonstrations record only observations.

pub mod controller;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use controller::{CartesianController, Pose};
use crate::env::kitchen::{KitchenEnv, Task, ROBOT_DOFS};
use crate::sim::SimError;

/// How the expert moves the task's joint once it has hold of it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// Carry the handle about the joint's vertical axis; `sign` is the direction of completion.
    Hinge { sign: f64 },
    /// Carry the handle along the joint's axis.
    Slide { sign: f64 },
    /// Turn the wrist about the knob's axis.
    Knob { sign: f64 },
    /// Push the lever's tip along its arc about the joint's vertical axis.
    Lever { sign: f64 },
    /// Lift the object (a free body) by its handle and carry it towards this position.
    Carry { goal: [f64; 3] },
}

/// Where and how the expert takes hold of a task's object, and when it lets go.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Strategy {
    site: &'static str,
    joint: &'static str,
    motion: Motion,
    /// Offset from the site to the point the end-effector goes to when taking hold.
    hold_offset: [f64; 3],
    /// Joint position past which the expert lets go (for `Carry`: distance to the goal, m).
    release_at: f64,
    /// Whether the fingers close when taking hold.
    close: bool,
    /// Share of a door's rotation the gripper follows. Following it fully keeps the pull along
    /// the approach axis, where only friction holds the handle; a heavy door slips out of the
    /// fingers that way, so its gripper keeps its orientation and the pull, turning with the
    /// door, comes to press on a finger's face.
    turn_with_joint: f64,
}

/// Roll of the wrist about the approach direction (world y) for a task: the kettle's handle
/// bar is horizontal, so the fingers must close vertically around it.
fn wrist_roll(motion: Motion) -> f64 {
    match motion {
        Motion::Carry { .. } => -std::f64::consts::FRAC_PI_2,
        _ => 0.0,
    }
}

fn strategy(task: Task) -> Strategy {
    let handle = |site, joint, motion, release_at| Strategy { site, joint, motion, hold_offset: [0.0, -0.005, 0.0], release_at, close: true, turn_with_joint: 1.0 };
    match task {
        Task::Microwave => handle("microhandle_site", "microwave", Motion::Hinge { sign: -1.0 }, -0.9),
        Task::HingeCabinet => Strategy {
            turn_with_joint: 0.0,
            ..handle("hinge_site2", "right_hinge_cabinet", Motion::Hinge { sign: 1.0 }, 1.55)
        },
        Task::SlideCabinet => handle("slide_site", "slide_cabinet", Motion::Slide { sign: 1.0 }, 0.40),
        Task::TopBurner => handle("knob4_site", "knob_Joint_4", Motion::Knob { sign: -1.0 }, -1.05),
        Task::BottomBurner => handle("knob2_site", "knob_Joint_2", Motion::Knob { sign: -1.0 }, -1.05),
        Task::LightSwitch => Strategy {
            site: "light_site",
            joint: "light_switch",
            motion: Motion::Lever { sign: -1.0 },
            hold_offset: [0.035, -0.01, 0.0],
            release_at: -0.68,
            close: true,
            turn_with_joint: 0.0,
        },
        Task::Kettle => Strategy {
            site: "kettle_site",
            joint: "kettle",
            motion: Motion::Carry { goal: [-0.23, 0.75, 1.62] },
            hold_offset: [0.0, -0.005, 0.0],
            release_at: 0.05,
            close: true,
            turn_with_joint: 0.0,
        },
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    PreGrasp,
    Approach,
    Grasp { since: usize },
    Move,
    Release,
}

/// How much the expert's episodes differ from one another: each bound is what one episode's
/// seed draws within (uniformly). The default is the expert every committed result used; a set
/// made with another variety is cached under its own key.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExpertVariety {
    /// Half-width (m) of the uniform offset of the pre-grasp waypoint along each axis.
    pub pregrasp_jitter: f64,
    /// Range (m) of the lead: how far ahead of the object the target is set while moving it.
    pub lead: [f64; 2],
    /// Range (m) of the controller's cap on one step's Cartesian move: the speed.
    pub max_step: [f64; 2],
    /// Most random arm actions an episode starts with (each episode draws 0 to this many).
    pub start_actions: usize,
    /// Bound of each joint's value in those random start actions (normalised, ≤ 1).
    pub start_action_scale: f64,
    /// Standard deviation of the Gaussian noise added to every action the expert executes
    /// (normalised units; the sum is clipped to [−1, 1]). 0 = none.
    pub action_noise: f64,
}

impl Default for ExpertVariety {
    fn default() -> ExpertVariety {
        ExpertVariety { pregrasp_jitter: 0.01, lead: [0.035, 0.045], max_step: [0.025, 0.035], start_actions: 3, start_action_scale: 0.3, action_noise: 0.0 }
    }
}

impl ExpertVariety {
    pub fn is_default(&self) -> bool {
        *self == ExpertVariety::default()
    }

    /// Checks every bound; an error names the key under `key` (e.g. `demos.variety`) and what
    /// was expected.
    pub fn validate(&self, key: &str) -> Result<(), String> {
        let finite_at_least_zero = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("`{key}.{name}` = {v}: expected a finite value ≥ 0"))
            }
        };
        finite_at_least_zero("pregrasp_jitter", self.pregrasp_jitter)?;
        finite_at_least_zero("action_noise", self.action_noise)?;
        if self.start_actions > 500 {
            return Err(format!("`{key}.start_actions` = {}: expected at most 500 (a demonstration episode's length)", self.start_actions));
        }
        for (name, [low, high]) in [("lead", self.lead), ("max_step", self.max_step)] {
            if !(low.is_finite() && high.is_finite() && low > 0.0 && low <= high) {
                return Err(format!("`{key}.{name}` = [{low}, {high}]: expected [low, high] with 0 < low ≤ high (metres)"));
            }
        }
        if !(self.start_action_scale.is_finite() && (0.0..=1.0).contains(&self.start_action_scale)) {
            return Err(format!("`{key}.start_action_scale` = {}: expected a value in [0, 1] (actions are normalised)", self.start_action_scale));
        }
        Ok(())
    }

    /// A one-line description for reports; empty for the default.
    pub fn describe(&self) -> String {
        if self.is_default() {
            return String::new();
        }
        format!(
            "pre-grasp jitter ±{} m, lead {}–{} m, step cap {}–{} m, ≤ {} start actions within ±{}, action noise σ = {}",
            self.pregrasp_jitter, self.lead[0], self.lead[1], self.max_step[0], self.max_step[1], self.start_actions, self.start_action_scale, self.action_noise
        )
    }
}

/// A uniform draw in `[low, high)`, or `low` without a draw when the range is empty (so a zero
/// jitter is allowed and the default's draws stay those of the first expert).
fn draw(rng: &mut ChaCha8Rng, low: f64, high: f64) -> f64 {
    if high > low {
        rng.random_range(low..high)
    } else {
        low
    }
}

/// Errors building an expert.
#[derive(Debug, thiserror::Error)]
pub enum ExpertError {
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// The scripted expert for one task, for one episode at a time.
pub struct ScriptedExpert {
    controller: CartesianController,
    strategy: Strategy,
    site: usize,
    joint: usize,
    qpos_index: usize,
    stage: Stage,
    steps: usize,
    start_rotation: [f64; 9],
    start_joint: f64,
    start_hold_height: f64,
    jitter: [f64; 3],
    lead: f64,
    /// Random actions the episode starts with.
    wander: Vec<[f64; ROBOT_DOFS]>,
    variety: ExpertVariety,
    /// The episode's stream of action noise (drawn only when `variety.action_noise` > 0).
    noise: ChaCha8Rng,
}

const OPEN: f64 = 0.04;
const CLOSED: f64 = 0.0;

/// `R(axis, angle) · m` for a row-major rotation matrix `m` and a unit `axis` (Rodrigues).
fn rotate(axis: &[f64; 3], angle: f64, m: &[f64; 9]) -> [f64; 9] {
    let (s, c) = angle.sin_cos();
    let [x, y, z] = *axis;
    let t = 1.0 - c;
    let r = [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ];
    std::array::from_fn(|i| {
        let (row, col) = (i / 3, i % 3);
        (0..3).map(|k| r[row][k] * m[3 * k + col]).sum()
    })
}

fn add(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn scale(a: &[f64; 3], k: f64) -> [f64; 3] {
    [a[0] * k, a[1] * k, a[2] * k]
}

fn unit(a: &[f64; 3]) -> [f64; 3] {
    scale(a, 1.0 / controller::norm(a).max(1e-9))
}

impl ScriptedExpert {
    /// The expert with the default variety.
    pub fn new(env: &KitchenEnv, task: Task) -> Result<ScriptedExpert, ExpertError> {
        Self::with_variety(env, task, ExpertVariety::default())
    }

    /// The expert whose episodes vary within `variety` (checked by [`ExpertVariety::validate`]
    /// where a configuration is read; an empty range draws its low end).
    pub fn with_variety(env: &KitchenEnv, task: Task, variety: ExpertVariety) -> Result<ScriptedExpert, ExpertError> {
        let strategy = strategy(task);
        let model = env.kitchen().model();
        let joint = model.joint(strategy.joint)?;
        Ok(ScriptedExpert {
            controller: CartesianController::new(env)?,
            site: model.site(strategy.site)?,
            qpos_index: joint.qpos_address,
            joint: joint.id,
            strategy,
            stage: Stage::PreGrasp,
            steps: 0,
            start_rotation: [0.0; 9],
            start_joint: 0.0,
            start_hold_height: 0.0,
            jitter: [0.0; 3],
            lead: 0.04,
            wander: Vec::new(),
            variety,
            noise: ChaCha8Rng::seed_from_u64(0),
        })
    }

    /// Call after `env.reset`: starts a new episode, with the seed's variety.
    pub fn begin_episode(&mut self, env: &KitchenEnv, seed: u64) {
        let v = &self.variety;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.jitter = std::array::from_fn(|_| draw(&mut rng, -v.pregrasp_jitter, v.pregrasp_jitter));
        self.lead = draw(&mut rng, v.lead[0], v.lead[1]);
        self.controller.max_step = draw(&mut rng, v.max_step[0], v.max_step[1]);
        // An i32 draw, as the first expert's (its type decides how many random bits are used).
        let wander_steps = rng.random_range(0..v.start_actions as i32 + 1);
        self.wander = (0..wander_steps).map(|_| std::array::from_fn(|_| draw(&mut rng, -v.start_action_scale, v.start_action_scale))).collect();
        // Its own stream (stream 1 of the episode's seed): the noise does not shift the draws
        // above, so a noisy set's episodes keep the start poses and speeds of the noiseless one.
        self.noise = ChaCha8Rng::seed_from_u64(seed);
        self.noise.set_stream(1);
        self.stage = Stage::PreGrasp;
        self.steps = 0;
        self.start_rotation = rotate(&[0.0, 1.0, 0.0], wrist_roll(self.strategy.motion), &self.controller.pose(env).rotation);
        self.start_hold_height = env.data().site_xpos(self.site)[2] + self.strategy.hold_offset[2];
        self.start_joint = env.data().qpos()[self.qpos_index];
    }

    /// The stage the machine is in, for diagnostics.
    pub fn stage(&self) -> &'static str {
        match self.stage {
            Stage::PreGrasp => "pre-grasp",
            Stage::Approach => "approach",
            Stage::Grasp { .. } => "grasp",
            Stage::Move => "move",
            Stage::Release => "release",
        }
    }

    /// The next action to execute, given the environment and its latest observation: the
    /// machine's action plus the variety's action noise, if any.
    pub fn act(&mut self, env: &KitchenEnv, observation: &[f64]) -> [f64; ROBOT_DOFS] {
        let mut action = self.planned_action(env, observation);
        if self.variety.action_noise > 0.0 {
            for a in &mut action {
                let z: f64 = StandardNormal.sample(&mut self.noise);
                *a = (*a + self.variety.action_noise * z).clamp(-1.0, 1.0);
            }
        }
        action
    }

    /// The machine's own action, without noise.
    fn planned_action(&mut self, env: &KitchenEnv, observation: &[f64]) -> [f64; ROBOT_DOFS] {
        // A few random arm actions first, so episodes start from different poses.
        if self.steps < self.wander.len() {
            let mut action = self.wander[self.steps];
            action[7] = 0.0;
            action[8] = 0.0;
            self.steps += 1;
            return action;
        }
        let data = env.data();
        let site = data.site_xpos(self.site);
        let joint = data.qpos()[self.qpos_index];
        let (anchor, axis) = data.joint_frame(self.joint);
        let hold = add(&site, &self.strategy.hold_offset);
        let turned = joint - self.start_joint;
        let rotation = match self.strategy.motion {
            Motion::Hinge { .. } => rotate(&axis, self.strategy.turn_with_joint * turned, &self.start_rotation),
            Motion::Knob { sign } if self.stage == Stage::Move => rotate(&axis, turned + sign * 0.3, &self.start_rotation),
            Motion::Knob { .. } => rotate(&axis, turned, &self.start_rotation),
            _ => self.start_rotation,
        };
        let finger_hold = if self.strategy.close { CLOSED } else { OPEN };
        // A lever is pushed with closed fingers from the start: open ones would straddle it.
        let finger_reach = match self.strategy.motion {
            Motion::Lever { .. } => finger_hold,
            _ => OPEN,
        };
        let (position, finger) = match self.stage {
            Stage::PreGrasp => (add(&add(&hold, &[0.0, -0.10, 0.0]), &self.jitter), finger_reach),
            Stage::Approach => (hold, finger_reach),
            Stage::Grasp { .. } => (hold, finger_hold),
            Stage::Move => {
                let direction = match self.strategy.motion {
                    Motion::Hinge { sign } | Motion::Lever { sign } => {
                        // Tangent of the arc: sign · â × r, r the site's offset from the axis.
                        let r = controller::sub(&site, &anchor);
                        unit(&scale(&cross(&axis, &r), sign))
                    }
                    Motion::Slide { sign } => scale(&axis, sign),
                    Motion::Knob { .. } => [0.0; 3],
                    Motion::Carry { goal } => {
                        let to_goal = controller::sub(&goal, &[data.qpos()[self.qpos_index], data.qpos()[self.qpos_index + 1], goal[2]]);
                        unit(&[to_goal[0], to_goal[1], 0.0])
                    }
                };
                let mut target = add(&hold, &scale(&direction, self.lead));
                if let Motion::Carry { .. } = self.strategy.motion {
                    // Lift clear of the burner rims while carrying.
                    target[2] = self.start_hold_height + 0.04;
                }
                (target, finger_hold)
            }
            Stage::Release => (add(&hold, &[0.0, -0.05, 0.0]), OPEN),
        };
        let (action, distance) = self.controller.action(env, observation, &Pose { position, rotation }, finger);
        self.steps += 1;
        let done = match self.strategy.motion {
            Motion::Hinge { sign } | Motion::Slide { sign } | Motion::Knob { sign } | Motion::Lever { sign } => {
                sign * (joint - self.strategy.release_at) > 0.0
            }
            Motion::Carry { goal } => {
                let q = data.qpos();
                let dx = q[self.qpos_index] - goal[0];
                let dy = q[self.qpos_index + 1] - goal[1];
                (dx * dx + dy * dy).sqrt() < self.strategy.release_at
            }
        };
        // The object slipped out of the fingers: open them and take hold again.
        let slipped = controller::norm(&controller::sub(&self.controller.pose(env).position, &hold)) > 0.035;
        self.stage = match self.stage {
            Stage::Move if slipped && !done => Stage::Approach,
            Stage::PreGrasp if distance < 0.015 => Stage::Approach,
            Stage::Approach if distance < 0.008 => Stage::Grasp { since: self.steps },
            Stage::Grasp { since } if self.steps - since > 4 => Stage::Move,
            Stage::Move if done => Stage::Release,
            stage => stage,
        };
        action
    }
}

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_about_z_by_a_quarter_turn_maps_x_to_y() {
        let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let r = rotate(&[0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2, &identity);
        // Column 0 (the image of x̂) is (0, 1, 0).
        assert!((r[0]).abs() < 1e-12 && (r[3] - 1.0).abs() < 1e-12 && r[6].abs() < 1e-12);
    }
}
