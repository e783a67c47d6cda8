//! Saved policies: a run's trained actor and critics, in files that PyTorch, JAX or numpy read
//! without this code. This module owns the format; the sweep writes it into run folders and
//! `evaluate` / `render` read it back.
//!
//! A run folder's `policy/` holds (format "kitchen-sac policy 1"):
//! - `actor.safetensors`: the actor's tensors, f32, named `trunk.{i}.weight`, `trunk.{i}.bias`,
//!   `mean.weight`, `mean.bias`, `log_std.weight`, `log_std.bias`;
//! - `critic.safetensors`: the twin critics' tensors, `q1.{i}.*` and `q2.{i}.*`;
//! - `policy.json` ([`PolicyCard`]): the task, method and seed, when it was saved (episodes and
//!   env steps), the observation's parts in order, the action bounds, the networks' hidden
//!   sizes, the precision the products ran in while training, and the commit.
//!
//! Every weight is stored as PyTorch's `nn.Linear` stores it, `(out_features, in_features)`,
//! with `y = x Wᵀ + b`; ReLU between the trunk's layers and after its last; the deterministic
//! action is `tanh(mean)` (the log-std head is for sampling: `tanh(mean + exp(clamp(log_std)) ε)`).
//! Each safetensors file's metadata repeats `format` and `after_episode`, so a reader can check
//! that the three files come from the same save (each is replaced atomically, the card last).
//! `scripts/load_policy.py` reads the actor with numpy.
//!
//! Not for: checkpoints (optimiser state, buffer and random streams: see `crate::sweep`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use crate::agent::networks::{Actor, ActorTrace, Param};
use crate::agent::{Precision, Sac};
use crate::atomic_file::write_atomically;
use crate::env::kitchen::{ObservationLayout, Task};

pub const FORMAT: &str = "kitchen-sac policy 1";
/// The folder of a run's policy, relative to the run folder.
pub const FOLDER: &str = "policy";
pub const CARD: &str = "policy.json";
pub const ACTOR: &str = "actor.safetensors";
pub const CRITIC: &str = "critic.safetensors";

/// The description of a saved policy (`policy.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyCard {
    pub format: String,
    pub task: Task,
    pub method: String,
    pub seed: u64,
    /// Training episodes done when it was saved.
    pub after_episode: usize,
    pub env_steps: usize,
    /// Whether the run had ended (`false`: saved with a checkpoint).
    pub final_policy: bool,
    pub observation: ObservationSpec,
    pub action: ActionSpec,
    pub actor: NetworkSpec,
    pub critic: NetworkSpec,
    /// The precision of the products during training ("f32" or "bf16"); the weights are f32.
    pub precision: String,
    pub weight_layout: String,
    pub git_commit: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservationSpec {
    pub size: usize,
    pub layout: ObservationLayout,
    /// The observation's parts in order: what each holds and its length.
    pub parts: Vec<ObservationPart>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservationPart {
    pub name: String,
    pub size: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionSpec {
    pub size: usize,
    pub low: f64,
    pub high: f64,
    pub meaning: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetworkSpec {
    pub file: String,
    pub hidden: Vec<usize>,
    /// The actor's log-std clamp (absent for the critics).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_std_bounds: Option<[f64; 2]>,
    /// Every tensor, in the networks' order: name and shape.
    pub tensors: Vec<TensorSpec>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TensorSpec {
    pub name: String,
    pub shape: Vec<usize>,
}

/// Where and what a run is when it saves its policy (the parts the agent does not know).
#[derive(Debug, Clone)]
pub struct SaveContext {
    pub task: Task,
    pub method: String,
    pub seed: u64,
    pub layout: ObservationLayout,
    pub observation_parts: Vec<(String, usize)>,
    pub git_commit: String,
}

/// A policy file that cannot be read or does not fit: the file and what is wrong.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", file.display())]
pub struct PolicyError {
    pub file: PathBuf,
    pub message: String,
}

fn error(file: &Path, message: impl Into<String>) -> PolicyError {
    PolicyError { file: file.to_path_buf(), message: message.into() }
}

const WEIGHT_LAYOUT: &str = "(out_features, in_features), y = x W^T + b, as torch.nn.Linear";

/// A parameter as stored: a weight transposed to (out, in), a bias as it is.
fn stored(param: &Param) -> candle_core::Result<(Vec<usize>, Vec<f32>)> {
    let values = param.to_vec()?;
    Ok(match *param.dims() {
        [fan_in, fan_out] => {
            let mut out = vec![0.0; values.len()];
            for i in 0..fan_in {
                for o in 0..fan_out {
                    out[o * fan_in + i] = values[i * fan_out + o];
                }
            }
            (vec![fan_out, fan_in], out)
        }
        _ => (param.dims().to_vec(), values),
    })
}

/// The inverse of [`stored`] for a parameter of `dims` (fan_in, fan_out).
fn unstored(dims: &[usize], values: &[f32]) -> Vec<f32> {
    match *dims {
        [fan_in, fan_out] => {
            let mut out = vec![0.0; values.len()];
            for i in 0..fan_in {
                for o in 0..fan_out {
                    out[i * fan_out + o] = values[o * fan_in + i];
                }
            }
            out
        }
        _ => values.to_vec(),
    }
}

fn write_tensors(path: &Path, names: &[String], params: &[&Param], after_episode: usize) -> anyhow::Result<Vec<TensorSpec>> {
    let tensors: Vec<(String, Vec<usize>, Vec<u8>)> = names
        .iter()
        .zip(params)
        .map(|(name, param)| {
            let (shape, values) = stored(param)?;
            Ok((name.clone(), shape, values.iter().flat_map(|v| v.to_le_bytes()).collect()))
        })
        .collect::<candle_core::Result<_>>()?;
    let views = tensors.iter().map(|(name, shape, bytes)| Ok((name.clone(), TensorView::new(Dtype::F32, shape.clone(), bytes)?))).collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
    let metadata = HashMap::from([("format".to_string(), FORMAT.to_string()), ("after_episode".to_string(), after_episode.to_string())]);
    let bytes = safetensors::tensor::serialize(views, Some(metadata))?;
    write_atomically(path, |w| std::io::Write::write_all(w, &bytes)).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(tensors.into_iter().map(|(name, shape, _)| TensorSpec { name, shape }).collect())
}

/// Writes `agent`'s actor and critics and the card into `run_dir/policy/`.
pub fn save(run_dir: &Path, agent: &Sac, context: &SaveContext, after_episode: usize, env_steps: usize, final_policy: bool) -> anyhow::Result<()> {
    let dir = run_dir.join(FOLDER);
    std::fs::create_dir_all(&dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let config = agent.config();
    let actor_tensors = write_tensors(&dir.join(ACTOR), &agent.actor().param_names(), &agent.actor().params(), after_episode)?;
    let critic_tensors = write_tensors(&dir.join(CRITIC), &agent.critic().param_names(), &agent.critic().params(), after_episode)?;
    let card = PolicyCard {
        format: FORMAT.to_string(),
        task: context.task,
        method: context.method.clone(),
        seed: context.seed,
        after_episode,
        env_steps,
        final_policy,
        observation: ObservationSpec {
            size: context.observation_parts.iter().map(|(_, n)| n).sum(),
            layout: context.layout,
            parts: context.observation_parts.iter().map(|(name, size)| ObservationPart { name: name.clone(), size: *size }).collect(),
        },
        action: ActionSpec {
            size: agent.actor().mean.fan_out(),
            low: -1.0,
            high: 1.0,
            meaning: "joint velocity commands of the arm's 7 joints and 2 fingers, scaled to [-1, 1]".to_string(),
        },
        actor: NetworkSpec { file: ACTOR.to_string(), hidden: config.hidden.clone(), log_std_bounds: Some(config.log_std_bounds), tensors: actor_tensors },
        critic: NetworkSpec { file: CRITIC.to_string(), hidden: config.hidden.clone(), log_std_bounds: None, tensors: critic_tensors },
        precision: agent.precision().name().to_string(),
        weight_layout: WEIGHT_LAYOUT.to_string(),
        git_commit: context.git_commit.clone(),
    };
    let text = serde_json::to_string_pretty(&card).expect("serialises");
    let path = dir.join(CARD);
    write_atomically(&path, |w| std::io::Write::write_all(w, text.as_bytes())).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// A saved actor, loaded to act: the deterministic action `tanh(mean(obs))`, computed by the
/// same code (and in the same precision) as the run's own evaluations.
pub struct Policy {
    pub card: PolicyCard,
    actor: Actor,
    trace: ActorTrace,
}

impl Policy {
    /// Why this CPU cannot act as the policy acted while training, if it cannot: it was trained
    /// with bf16 products and this CPU has no AMX-BF16, so it acts in f32 here. Its episodes then
    /// need not match the run's own evaluations (nor a rendering made where they did).
    pub fn precision_differs_here(&self) -> Option<String> {
        match (self.card.precision.as_str(), crate::onednn::amx_unavailable()) {
            // The oneDNN detail (`amx_unavailable`'s reason) is in `sweep --dry-run`'s output.
            ("bf16", Some(_)) => Some("trained with bf16 products, which need AMX-BF16; this CPU has none and would act in f32".to_string()),
            _ => None,
        }
    }

    /// Reads `run_dir/policy/` (or a `policy/` folder itself).
    pub fn load(run_dir: &Path) -> Result<Policy, PolicyError> {
        let dir = if run_dir.join(CARD).exists() { run_dir.to_path_buf() } else { run_dir.join(FOLDER) };
        let card_path = dir.join(CARD);
        let text = std::fs::read_to_string(&card_path).map_err(|e| {
            error(&card_path, format!("{e}: expected the saved policy of a run (a run folder written by `sweep` or `run`, whose `{FOLDER}/` holds {CARD}, {ACTOR} and {CRITIC})"))
        })?;
        let card: PolicyCard = serde_json::from_str(&text).map_err(|e| error(&card_path, format!("not a policy card: {e}")))?;
        if card.format != FORMAT {
            return Err(error(&card_path, format!("format {:?}; expected {FORMAT:?}", card.format)));
        }
        let obs_size = card.observation.size;
        let act_size = card.action.size;
        let bounds = card.actor.log_std_bounds.ok_or_else(|| error(&card_path, "actor.log_std_bounds: missing"))?;
        let precision = match card.precision.as_str() {
            "bf16" => Precision::Bf16.effective(),
            _ => Precision::F32,
        };
        let device = Device::Cpu;
        // The values are replaced below; the seed only fills them first.
        let mut actor = Actor::new(obs_size, act_size, &card.actor.hidden, bounds, precision, &mut ChaCha8Rng::seed_from_u64(0), &device)
            .map_err(|e| error(&card_path, e.to_string()))?;
        let actor_path = dir.join(&card.actor.file);
        let bytes = std::fs::read(&actor_path).map_err(|e| error(&actor_path, e.to_string()))?;
        let (_, metadata) = SafeTensors::read_metadata(&bytes).map_err(|e| error(&actor_path, format!("not a safetensors file: {e}")))?;
        let saved_at = metadata.metadata().as_ref().and_then(|m| m.get("after_episode")).cloned();
        if saved_at != Some(card.after_episode.to_string()) {
            return Err(error(&actor_path, format!("saved after episode {}, but {CARD} says {}: the files come from different saves", saved_at.unwrap_or_else(|| "?".into()), card.after_episode)));
        }
        let tensors = SafeTensors::deserialize(&bytes).map_err(|e| error(&actor_path, format!("not a safetensors file: {e}")))?;
        let names = actor.param_names();
        for (name, param) in names.iter().zip(actor.params_mut()) {
            let view = tensors.tensor(name).map_err(|_| error(&actor_path, format!("no tensor `{name}`")))?;
            let dims = param.dims().to_vec();
            let expected: Vec<usize> = if dims.len() == 2 { vec![dims[1], dims[0]] } else { dims.clone() };
            if view.dtype() != Dtype::F32 || view.shape() != expected.as_slice() {
                return Err(error(
                    &actor_path,
                    format!("tensor `{name}` is {:?} {:?}; the card's sizes (observation {obs_size}, action {act_size}, hidden {:?}) need F32 {expected:?}", view.dtype(), view.shape(), card.actor.hidden),
                ));
            }
            let values: Vec<f32> = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            param.set_value(&unstored(&dims, &values)).map_err(|e| error(&actor_path, e.to_string()))?;
        }
        let trace = actor.trace(1, &device).map_err(|e| error(&actor_path, e.to_string()))?;
        Ok(Policy { card, actor, trace })
    }

    /// Checks that the policy fits an environment's observation and action sizes.
    pub fn check_sizes(&self, observation_size: usize, action_size: usize) -> Result<(), String> {
        let (o, a) = (self.card.observation.size, self.card.action.size);
        if (o, a) != (observation_size, action_size) {
            return Err(format!(
                "the policy takes observations of {o} values and gives actions of {a}; this environment has observations of {observation_size} and actions of {action_size}"
            ));
        }
        Ok(())
    }

    /// The deterministic action for `obs`.
    pub fn act(&self, obs: &[f64]) -> candle_core::Result<Vec<f64>> {
        self.actor.deterministic_action(&self.trace, obs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::SacConfig;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("kitchen-sac-policy-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn context() -> SaveContext {
        SaveContext {
            task: Task::Microwave,
            method: "three-phase".into(),
            seed: 3,
            layout: ObservationLayout::GoalConditioned,
            observation_parts: vec![("observation".into(), 59), ("achieved goal: microwave".into(), 1), ("desired goal: microwave".into(), 1)],
            git_commit: "test".into(),
        }
    }

    fn agent() -> Sac {
        let config = SacConfig { hidden: vec![16, 12], ..SacConfig::paper() };
        Sac::new(61, 9, config, 7).unwrap()
    }

    fn observation(k: usize) -> Vec<f64> {
        (0..61).map(|i| ((i * 31 + k * 17) % 23) as f64 / 7.0 - 1.5).collect()
    }

    #[test]
    fn a_saved_actor_acts_as_the_agent_did() {
        let dir = scratch("round-trip");
        let agent = agent();
        save(&dir, &agent, &context(), 40, 12_345, true).unwrap();
        let policy = Policy::load(&dir).unwrap();
        assert_eq!((policy.card.after_episode, policy.card.env_steps, policy.card.final_policy), (40, 12_345, true));
        assert_eq!(policy.card.observation.size, 61);
        assert_eq!(policy.card.actor.tensors[0], TensorSpec { name: "trunk.0.weight".into(), shape: vec![16, 61] }, "(out, in), as torch.nn.Linear");
        assert_eq!(policy.card.critic.tensors.len(), 2 * 3 * 2);
        for k in 0..5 {
            assert_eq!(policy.act(&observation(k)).unwrap(), agent.act_deterministic(&observation(k)).unwrap(), "observation {k}");
        }
        assert!(policy.check_sizes(61, 9).is_ok());
        let err = policy.check_sizes(59, 9).unwrap_err();
        assert!(err.contains("61") && err.contains("59"), "{err}");
        // `load` takes the policy folder itself too.
        assert!(Policy::load(&dir.join(FOLDER)).is_ok());
    }

    #[test]
    fn a_bf16_policy_says_when_this_cpu_would_act_in_f32() {
        let dir = scratch("precision");
        save(&dir, &agent(), &context(), 40, 12_345, true).unwrap();
        assert_eq!(Policy::load(&dir).unwrap().precision_differs_here(), None, "an f32 policy acts the same everywhere");
        let card_path = dir.join(FOLDER).join(CARD);
        let card = std::fs::read_to_string(&card_path).unwrap().replace("\"precision\": \"f32\"", "\"precision\": \"bf16\"");
        std::fs::write(&card_path, card).unwrap();
        let policy = Policy::load(&dir).unwrap();
        assert_eq!(policy.card.precision, "bf16");
        // Both kinds of CPU: with AMX-BF16 it acts as it trained, without it says why not.
        assert_eq!(policy.precision_differs_here().is_some(), crate::onednn::amx_unavailable().is_some(), "{:?}", policy.precision_differs_here());
    }

    #[test]
    fn bad_policy_files_name_the_file_and_the_fault() {
        let dir = scratch("bad");
        let err = Policy::load(&dir).err().unwrap();
        assert!(err.file.ends_with("policy/policy.json") && err.message.contains("saved policy"), "{err}");

        save(&dir, &agent(), &context(), 40, 100, false).unwrap();
        // A card from another save than the actor's.
        let card_path = dir.join(FOLDER).join(CARD);
        let card = std::fs::read_to_string(&card_path).unwrap();
        std::fs::write(&card_path, card.replace("\"after_episode\": 40", "\"after_episode\": 50")).unwrap();
        let err = Policy::load(&dir).err().unwrap();
        assert!(err.file.ends_with(ACTOR) && err.message.contains("different saves"), "{err}");

        // A card whose sizes do not match the tensors.
        std::fs::write(&card_path, card.replace("\"size\": 61", "\"size\": 63")).unwrap();
        let err = Policy::load(&dir).err().unwrap();
        assert!(err.message.contains("trunk.0.weight") && err.message.contains("observation 63"), "{err}");

        std::fs::write(&card_path, "{").unwrap();
        let err = Policy::load(&dir).err().unwrap();
        assert!(err.file.ends_with(CARD) && err.message.contains("not a policy card"), "{err}");
    }
}
