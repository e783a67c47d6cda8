//! Rendered episodes: a run's saved policy, or the scripted expert, acting in the kitchen, drawn
//! with MuJoCo's own renderer (headless, `crate::sim::Renderer`) into PNG frames and an
//! animated GIF, and the strips of frames of the paper's Figures 9–12 (one successful episode
//! per task, the step number under each frame).
//!
//! An episode is played once without drawing when only its outcome is wanted; playing it again
//! from the same seed gives the same states (the environment and both actors are deterministic),
//! so `figures` finds a successful seed first and draws only that one.
//!
//! Not for: training or evaluation statistics (see `crate::run` and `crate::evaluate`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, ImageEncoder, RgbImage, RgbaImage};

use crate::demos::expert::ScriptedExpert;
use crate::env::kitchen::{KitchenConfig, KitchenEnv, KitchenModel, Task};
use crate::env::Environment;
use crate::policy::Policy;
use crate::run::EvaluationEpisode;
use crate::sim::{Image, Renderer};

/// Who acts in a rendered episode.
pub enum Actor<'a> {
    /// A saved policy's deterministic action.
    Policy(&'a Policy),
    /// The scripted expert (the demonstrations' source).
    Expert(ScriptedExpert),
}

impl Actor<'_> {
    fn begin(&mut self, env: &KitchenEnv, seed: u64) {
        if let Actor::Expert(expert) = self {
            expert.begin_episode(env, seed);
        }
    }

    fn act(&mut self, env: &KitchenEnv, obs: &[f64]) -> anyhow::Result<Vec<f64>> {
        Ok(match self {
            Actor::Policy(policy) => policy.act(obs)?,
            Actor::Expert(expert) => expert.act(env, obs).to_vec(),
        })
    }
}

/// The frames of one episode and how it went.
pub struct Recording {
    /// The env step of each frame (0: the reset).
    pub steps: Vec<usize>,
    pub frames: Vec<Image>,
    pub episode: EvaluationEpisode,
}

/// Plays one episode from `env.reset(Some(seed))`; draws the reset, the steps `draw(step)`
/// picks and the last step (with `renderer`, looking at `task`'s object).
pub fn record(env: &mut KitchenEnv, mut renderer: Option<&mut Renderer>, task: Task, actor: &mut Actor<'_>, seed: u64, draw: &dyn Fn(usize) -> bool) -> anyhow::Result<Recording> {
    let (mut obs, _) = env.reset(Some(seed));
    actor.begin(env, seed);
    let (mut steps, mut frames) = (Vec::new(), Vec::new());
    let mut snap = |env: &mut KitchenEnv, step: usize, renderer: &mut Option<&mut Renderer>| -> anyhow::Result<()> {
        if let Some(renderer) = renderer.as_deref_mut() {
            frames.push(env.render(renderer, task)?);
            steps.push(step);
        }
        Ok(())
    };
    snap(env, 0, &mut renderer)?;
    let (mut episode_return, mut length) = (0.0, 0usize);
    loop {
        let action = actor.act(env, &obs)?;
        let step = env.step(&action)?;
        episode_return += step.reward;
        length += 1;
        obs = step.observation;
        let done = step.terminated || step.truncated;
        if done || draw(length) {
            snap(env, length, &mut renderer)?;
        }
        if done {
            let episode = EvaluationEpisode { seed, episode_return, success: env.is_success(&step.info), length };
            return Ok(Recording { steps, frames, episode });
        }
    }
}

fn rgb_image(image: &Image) -> RgbImage {
    RgbImage::from_raw(image.width as u32, image.height as u32, image.rgb.clone()).expect("width × height × 3 bytes")
}

/// Writes `image` as a PNG file (atomically).
pub fn write_png(path: &Path, image: &Image) -> anyhow::Result<()> {
    crate::atomic_file::write_atomically(path, |w| {
        image::codecs::png::PngEncoder::new(w)
            .write_image(&image.rgb, image.width as u32, image.height as u32, image::ColorType::Rgb8)
            .map_err(std::io::Error::other)
    })
    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}


/// Writes `frames` as an animated GIF (atomically), each shown `frame_ms`, looping; at most
/// 256 colours per frame (the encoder's quantiser picks them).
pub fn write_gif(path: &Path, frames: &[Image], frame_ms: u32) -> anyhow::Result<()> {
    anyhow::ensure!(!frames.is_empty(), "{}: no frames to write", path.display());
    crate::atomic_file::write_atomically(path, |w| {
        let mut encoder = GifEncoder::new_with_speed(w, 10);
        encoder.set_repeat(Repeat::Infinite).map_err(std::io::Error::other)?;
        for image in frames {
            let rgba: RgbaImage = image::DynamicImage::ImageRgb8(rgb_image(image)).into_rgba8();
            encoder.encode_frame(Frame::from_parts(rgba, 0, 0, Delay::from_numer_denom_ms(frame_ms, 1))).map_err(std::io::Error::other)?;
        }
        Ok(())
    })
    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Options of `render`.
#[derive(Debug, Clone)]
pub struct RenderOptions {
    pub width: usize,
    pub height: usize,
    /// Draw every this many env steps (and the reset and the last step).
    pub every: usize,
    pub frame_ms: u32,
}

impl Default for RenderOptions {
    fn default() -> RenderOptions {
        RenderOptions { width: 320, height: 240, every: 5, frame_ms: 80 }
    }
}

/// Renders one episode into `out/`: `frame-<step>.png` for every drawn step and `episode.gif`.
/// Returns the recording and the files written.
pub fn render_episode(env: &mut KitchenEnv, task: Task, actor: &mut Actor<'_>, seed: u64, options: &RenderOptions, out: &Path) -> anyhow::Result<(Recording, Vec<PathBuf>)> {
    std::fs::create_dir_all(out).map_err(|e| anyhow::anyhow!("{}: cannot make the folder: {e}", out.display()))?;
    let mut renderer = Renderer::new(env.sim_model().clone(), options.width, options.height)?;
    let every = options.every.max(1);
    let recording = record(env, Some(&mut renderer), task, actor, seed, &|step| step % every == 0)?;
    let mut files = Vec::new();
    for (step, frame) in recording.steps.iter().zip(&recording.frames) {
        let path = out.join(format!("frame-{step:04}.png"));
        write_png(&path, frame)?;
        files.push(path);
    }
    let gif = out.join("episode.gif");
    write_gif(&gif, &recording.frames, options.frame_ms)?;
    files.push(gif);
    Ok((recording, files))
}

/// An environment for `config` on the shared model of its gravity.
pub fn environment(config: &KitchenConfig) -> anyhow::Result<KitchenEnv> {
    let model = Arc::new(KitchenModel::load_default(config.gravity)?);
    Ok(KitchenEnv::with_model(model, config.clone())?)
}

/// The frames of the paper's Figures 9–12 for one task: `count` frames of the first successful
/// episode among `seeds`, evenly spaced from the reset to the success. `None` when no seed
/// succeeds.
pub fn success_frames(env: &mut KitchenEnv, task: Task, policy: &Policy, seeds: &[u64], count: usize, options: &RenderOptions) -> anyhow::Result<Option<Recording>> {
    let mut found = None;
    for &seed in seeds {
        let outcome = record(env, None, task, &mut Actor::Policy(policy), seed, &|_| false)?.episode;
        if outcome.success {
            found = Some(outcome);
            break;
        }
    }
    let Some(outcome) = found else { return Ok(None) };
    // Knowing its length, the same episode again, drawn at evenly spaced steps.
    let length = outcome.length;
    let wanted: Vec<usize> = (0..count).map(|i| i * length / (count.max(2) - 1)).collect();
    let mut renderer = Renderer::new(env.sim_model().clone(), options.width, options.height)?;
    let mut recording = record(env, Some(&mut renderer), task, &mut Actor::Policy(policy), outcome.seed, &|step| wanted.contains(&step))?;
    anyhow::ensure!(recording.episode == outcome, "{task}: seed {} played twice gave two episodes: not deterministic", outcome.seed);
    let keep: Vec<bool> = recording.steps.iter().map(|s| wanted.contains(s)).collect();
    let mut keep_iter = keep.iter();
    recording.frames.retain(|_| *keep_iter.next().expect("one flag per frame"));
    recording.steps.retain(|s| wanted.contains(s));
    Ok(Some(recording))
}
