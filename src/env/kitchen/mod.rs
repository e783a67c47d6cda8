//! FrankaKitchen-v1, as Gymnasium-Robotics 1.4.2 defines it (`kitchen_env.py`, `franka_env.py`).
//!
//! - Actions are 9 normalised joint velocities in [-1, 1]. Each becomes a position target
//!   `last observed (noisy) robot qpos + 2·a·dt`, clipped to the joint bounds, fed to the
//!   position servos for 40 MuJoCo steps (dt = 0.08 s).
//! - Observations carry uniform noise drawn from numpy's PCG64 stream, in the reference's order,
//!   so the same seed gives the same observation as the Python environment.
//! - Reward: the number of remaining tasks within [`BONUS_THRESH`] of their goal this step.
//!
//! Not here: learning, demonstrations, or any change to the reference's dynamics; the paper's
//! deviations (gravity, episode length) are options, gathered in [`Preset::Paper`].

mod config;
mod model;
mod task;

pub use config::{KitchenConfig, KitchenConfigError, ObservationLayout, Preset};
pub use model::{KitchenLoadError, KitchenModel, RobotSpec, ROBOT_DOFS};
pub use task::{Task, UnknownTask, BONUS_THRESH};

use std::sync::Arc;

use super::{check_action, EnvError, Environment, NumpyRng, Step};
use crate::sim::{Data, Image, Model, Renderer, Warning};

/// MuJoCo steps per environment step.
pub const FRAME_SKIP: usize = 40;

/// `init_qpos` of `kitchen_env.py`: the start state of every episode (never randomised).
pub const INIT_QPOS: [f64; 30] = [
    1.48388023e-01, -1.76848573e00, 1.84390296e00, -2.47685760e00, 2.60252026e-01, 7.12533105e-01,
    1.59515394e00, 4.79267505e-02, 3.71350919e-02, -2.66279850e-04, -5.18043486e-05, 3.12877220e-05,
    -4.51199853e-05, -3.90842156e-06, -4.22629655e-05, 6.28065475e-05, 4.04984708e-05, 4.62730939e-04,
    -2.26906415e-04, -4.65501369e-04, -6.44129196e-03, -1.77048263e-03, 1.08009684e-03, -2.69397440e-01,
    3.50383255e-01, 1.61944683e00, 1.00618764e00, 4.06395120e-03, -6.62095997e-03, -2.68278933e-04,
];

/// A state given from outside (a log, a test) must be finite before MuJoCo sees it.
fn check_state_finite(qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
    for (what, values) in [("qpos", qpos), ("qvel", qvel)] {
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(EnvError::StateNotFinite { what, index, value: values[index] });
        }
    }
    Ok(())
}

/// Task bookkeeping after a reset or step (the reference's `info` dict).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct KitchenInfo {
    /// Tasks not yet completed (all of them unless `remove_task_when_completed`).
    pub tasks_to_complete: Vec<Task>,
    /// Tasks within threshold this step.
    pub step_task_completions: Vec<Task>,
    /// Tasks completed at some step of this episode, in the order they were first completed.
    pub episode_task_completions: Vec<Task>,
}

/// Errors building a kitchen environment.
#[derive(Debug, thiserror::Error)]
pub enum KitchenError {
    #[error(transparent)]
    Config(#[from] KitchenConfigError),
    #[error(transparent)]
    Load(#[from] KitchenLoadError),
    #[error("the shared model has gravity {model:?}, but the configuration asks for {config:?}")]
    GravityMismatch { model: [f64; 3], config: [f64; 3] },
}

/// One FrankaKitchen-v1 environment. Cheap to create from a shared [`KitchenModel`].
pub struct KitchenEnv {
    kitchen: Arc<KitchenModel>,
    data: Data,
    config: KitchenConfig,
    rng: NumpyRng,
    /// The robot qpos as last observed, noise included: the reference integrates velocity
    /// actions from it, not from the true state.
    last_noisy_robot_qpos: [f64; ROBOT_DOFS],
    tasks_to_complete: Vec<Task>,
    episode_task_completions: Vec<Task>,
    elapsed_steps: usize,
    dt: f64,
}

impl KitchenEnv {
    /// Loads the model from the default folder and builds an environment.
    pub fn new(config: KitchenConfig) -> Result<KitchenEnv, KitchenError> {
        config.validate()?;
        let kitchen = Arc::new(KitchenModel::load_default(config.gravity)?);
        KitchenEnv::with_model(kitchen, config)
    }

    /// Builds an environment on a model shared with others (one per thread, say).
    pub fn with_model(kitchen: Arc<KitchenModel>, config: KitchenConfig) -> Result<KitchenEnv, KitchenError> {
        config.validate()?;
        let gravity = kitchen.model().gravity();
        if gravity != config.gravity {
            return Err(KitchenError::GravityMismatch { model: gravity, config: config.gravity });
        }
        let data = Data::new(kitchen.model().clone());
        // MujocoEnv.dt is `model.opt.timestep * frame_skip`; computed the same way, bit for bit.
        let dt = kitchen.model().timestep() * FRAME_SKIP as f64;
        // An environment that was never seeded draws as if seeded with 0 (deterministic by design).
        Ok(KitchenEnv {
            kitchen,
            data,
            rng: NumpyRng::from_seed(0),
            last_noisy_robot_qpos: [0.0; ROBOT_DOFS],
            tasks_to_complete: config.tasks.clone(),
            episode_task_completions: Vec::new(),
            elapsed_steps: 0,
            dt,
            config,
        })
    }

    pub fn config(&self) -> &KitchenConfig {
        &self.config
    }

    pub fn kitchen(&self) -> &Arc<KitchenModel> {
        &self.kitchen
    }

    /// The simulation state, read-only (for scripted controllers, traces and tests).
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// Seconds of simulation per environment step (0.08).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Environment steps since the last reset.
    pub fn elapsed_steps(&self) -> usize {
        self.elapsed_steps
    }

    /// Sets the simulation state (as `MujocoEnv.set_state`): qpos and qvel, then `mj_forward`.
    /// The last noisy robot observation, which the next action integrates from, is kept.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
        check_state_finite(qpos, qvel)?;
        Ok(self.data.set_state(qpos, qvel)?)
    }

    /// A reset that starts the episode from `qpos`, `qvel` instead of `INIT_QPOS`: for replaying
    /// a log recorded from another start. Random streams behave as in [`Environment::reset`].
    pub fn reset_to_state(&mut self, seed: Option<u64>, qpos: &[f64], qvel: &[f64]) -> Result<(Vec<f64>, KitchenInfo), EnvError> {
        check_state_finite(qpos, qvel)?;
        self.start_episode(seed, qpos, qvel)
    }

    fn start_episode(&mut self, seed: Option<u64>, qpos: &[f64], qvel: &[f64]) -> Result<(Vec<f64>, KitchenInfo), EnvError> {
        if let Some(seed) = seed {
            self.rng = NumpyRng::from_seed(seed);
        }
        self.data.reset();
        self.data.set_state(qpos, qvel)?;
        self.tasks_to_complete = self.config.tasks.clone();
        self.episode_task_completions.clear();
        self.elapsed_steps = 0;
        let observation = self.observe();
        Ok((observation, self.info(Vec::new())))
    }

    /// The noise-free `qpos` values a task watches.
    pub fn achieved_goal(&self, task: Task) -> Vec<f64> {
        let qpos = self.data.qpos();
        self.kitchen.task_qpos(task).iter().map(|&i| qpos[i]).collect()
    }

    fn task_distance(&self, task: Task) -> f64 {
        let qpos = self.data.qpos();
        let indices = self.kitchen.task_qpos(task);
        indices.iter().zip(task.goal()).map(|(&i, g)| (qpos[i] - g).powi(2)).sum::<f64>().sqrt()
    }

    /// Draws the noise and builds the observation, in the reference's order of draws:
    /// robot qpos (9), robot qvel (9), object qpos (21), object qvel (20).
    fn observe(&mut self) -> Vec<f64> {
        let spec = &self.kitchen.spec;
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let mut obs = Vec::with_capacity(self.observation_size());
        for i in 0..ROBOT_DOFS {
            let noisy = qpos[i] + self.config.robot_noise_ratio * spec.pos_noise_amp[i] * self.rng.uniform(-1.0, 1.0);
            self.last_noisy_robot_qpos[i] = noisy;
            obs.push(noisy);
        }
        for i in 0..ROBOT_DOFS {
            obs.push(qvel[i] + self.config.robot_noise_ratio * spec.vel_noise_amp[i] * self.rng.uniform(-1.0, 1.0));
        }
        // The reference's off-by-one, reproduced on purpose: object qpos j (qpos index 9 + j)
        // is scaled by pos_noise_amp[8 + j] (`robot_pos_noise_amp[8:]`), while object qvel j
        // uses vel_noise_amp[9 + j] (`robot_vel_noise_amp[9:]`).
        for (j, &q) in qpos[ROBOT_DOFS..].iter().enumerate() {
            obs.push(q + self.config.object_noise_ratio * spec.pos_noise_amp[ROBOT_DOFS - 1 + j] * self.rng.uniform(-1.0, 1.0));
        }
        for (j, &v) in qvel[ROBOT_DOFS..].iter().enumerate() {
            obs.push(v + self.config.object_noise_ratio * spec.vel_noise_amp[ROBOT_DOFS + j] * self.rng.uniform(-1.0, 1.0));
        }
        if self.config.observation == ObservationLayout::GoalConditioned {
            for &task in &self.config.tasks {
                obs.extend(self.kitchen.task_qpos(task).iter().map(|&i| qpos[i]));
            }
            for &task in &self.config.tasks {
                obs.extend_from_slice(task.goal());
            }
        }
        obs
    }

    fn info(&self, step_task_completions: Vec<Task>) -> KitchenInfo {
        KitchenInfo {
            tasks_to_complete: self.tasks_to_complete.clone(),
            step_task_completions,
            episode_task_completions: self.episode_task_completions.clone(),
        }
    }

    /// Draws the current state with `renderer` (made for this environment's model), the camera
    /// looking at `task`'s object: the anchor of its first joint, from the front of the kitchen.
    pub fn render(&mut self, renderer: &mut Renderer, task: Task) -> Result<Image, EnvError> {
        let joint = self.kitchen.model().joint(task.joint_names()[0]).map_err(EnvError::Sim)?;
        let (anchor, _) = self.data.joint_frame(joint.id);
        renderer.look_at(anchor, 2.2, 120.0, -30.0);
        renderer.render(&mut self.data).map_err(EnvError::Sim)
    }

    /// The MuJoCo model this environment steps (to make a [`Renderer`] for it).
    pub fn sim_model(&self) -> &Arc<Model> {
        self.kitchen.model()
    }

    /// What the observation vector holds, part by part, in order, with each part's length
    /// (written beside saved policies, so a reader can build observations without this code).
    pub fn observation_parts(&self) -> Vec<(String, usize)> {
        let plain = self.kitchen.model().nq() + self.kitchen.model().nv();
        let mut parts = vec![(format!("observation: robot joint positions and velocities, object positions and velocities (qpos {}, qvel {})", self.kitchen.model().nq(), self.kitchen.model().nv()), plain)];
        if self.config.observation == ObservationLayout::GoalConditioned {
            parts.extend(self.config.tasks.iter().map(|t| (format!("achieved goal: {} joint positions", t.name()), t.goal().len())));
            parts.extend(self.config.tasks.iter().map(|t| (format!("desired goal: {} joint positions", t.name()), t.goal().len())));
        }
        parts
    }
}

impl Environment for KitchenEnv {
    type Info = KitchenInfo;

    fn random_state(&self) -> NumpyRng {
        self.rng.clone()
    }

    fn set_random_state(&mut self, rng: NumpyRng) {
        self.rng = rng;
    }

    fn observation_size(&self) -> usize {
        let plain = self.kitchen.model().nq() + self.kitchen.model().nv();
        match self.config.observation {
            ObservationLayout::Plain => plain,
            ObservationLayout::GoalConditioned => {
                plain + 2 * self.config.tasks.iter().map(|t| t.goal().len()).sum::<usize>()
            }
        }
    }

    fn action_size(&self) -> usize {
        ROBOT_DOFS
    }

    fn max_episode_steps(&self) -> usize {
        self.config.max_episode_steps
    }

    fn reset(&mut self, seed: Option<u64>) -> (Vec<f64>, KitchenInfo) {
        let zero_qvel = vec![0.0; self.kitchen.model().nv()];
        self.start_episode(seed, &INIT_QPOS, &zero_qvel).expect("INIT_QPOS has nq entries: checked when the model was loaded")
    }

    fn step(&mut self, action: &[f64]) -> Result<Step<KitchenInfo>, EnvError> {
        check_action(action, ROBOT_DOFS)?;
        let spec = &self.kitchen.spec;
        let ctrl = self.data.ctrl_mut();
        for i in 0..ROBOT_DOFS {
            // franka_env.py: act_mid + a·act_rng with act_mid = 0, act_rng = 2.
            let velocity = (0.0 + action[i].clamp(-1.0, 1.0) * 2.0).clamp(spec.vel_bound[i][0], spec.vel_bound[i][1]);
            let target = self.last_noisy_robot_qpos[i] + velocity * self.dt;
            ctrl[i] = target.clamp(spec.pos_bound[i][0], spec.pos_bound[i][1]);
        }
        for _ in 0..FRAME_SKIP {
            self.data.step();
        }
        self.data.rne_post_constraint();
        if self.data.warning_count(Warning::BadQacc) > 0 {
            return Err(EnvError::Unstable { time: self.data.time() });
        }
        let observation = self.observe();
        self.elapsed_steps += 1;

        let completed: Vec<Task> =
            self.tasks_to_complete.iter().copied().filter(|&t| self.task_distance(t) < BONUS_THRESH).collect();
        let reward = completed.len() as f64;
        if self.config.remove_task_when_completed {
            self.tasks_to_complete.retain(|t| !completed.contains(t));
        }
        for &task in &completed {
            if !self.episode_task_completions.contains(&task) {
                self.episode_task_completions.push(task);
            }
        }
        let terminated = self.config.terminate_on_tasks_completed
            && self.episode_task_completions.len() == self.config.tasks.len();
        let truncated = self.elapsed_steps >= self.config.max_episode_steps;
        Ok(Step { observation, reward, terminated, truncated, info: self.info(completed) })
    }

    fn is_success(&self, info: &KitchenInfo) -> bool {
        info.episode_task_completions.len() == self.config.tasks.len()
    }
}
