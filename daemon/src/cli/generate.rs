//! `symoflow generate`: text -> a two-person interaction, or text + a partner's motion -> the
//! reaction to it, written as InterHuman person files (.npy) or BVH.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use symoflow_model::flow::SamplerOptions;
use symoflow_model::pipeline::{GeneratedPair, Inference, SymoflowModel, text_encoder_by_name};
use symoflow_motion::{Motion, bvh, interhuman};

#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// What happens, e.g. "Two people shake hands."
    #[arg(long)]
    pub text: String,
    /// The partner's motion (.npy InterHuman person file, .bvh, DeepMimic .txt): generate the
    /// reaction to it instead of a whole interaction.
    #[arg(long)]
    pub partner: Option<PathBuf>,
    /// For a BVH partner: SMPL-22 joint = source joint, comma separated
    /// (e.g. `pelvis=Hips,left_wrist=LeftHand`); wins over the preset.
    #[arg(long, value_name = "SMPL=SOURCE,...", value_parser = super::retarget::parse_joint_map_arg)]
    pub joint_map: Option<std::collections::BTreeMap<symoflow_motion::skeleton::Joint, String>>,
    /// Output: FILE.npy or FILE.bvh; writes FILE.p1.EXT and FILE.p2.EXT (with .sK before them
    /// for more than one sample).
    #[arg(long)]
    pub out: PathBuf,
    /// Model folder (vq.ckpt + flow.ckpt) [default: $SYMOFLOW_MODEL_DIR, else model/default].
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    pub samples: usize,
    /// Euler steps per agent [default: the model's config].
    #[arg(long)]
    pub nfe: Option<usize>,
    /// Classifier-free guidance scale [default: the model's config].
    #[arg(long)]
    pub cfg: Option<f32>,
    /// Sampling temperature of the token draws (>= 0; below 1 sharpens them) [default: the
    /// model's config].
    #[arg(long)]
    pub temperature: Option<f32>,
    /// How decoded positions are read: the weight of the decoder's velocity channels against
    /// its position channels in a least-squares fusion (0: positions as decoded) [default: 32].
    #[arg(long, allow_negative_numbers = true)]
    pub position_fusion: Option<f32>,
    /// With --partner, on a --text that asks for touch (handshake, high five, clapping, hug):
    /// sample this many reactions for each sample and keep the one whose hands come within
    /// 6 cm of the partner's with the least body overlap (best-of-N contact guidance; 1 = off).
    #[arg(long, default_value_t = 1, requires = "partner")]
    pub contact_candidates: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Frames to generate (a multiple of 4) [default: 64; a reaction: the partner's length
    /// rounded down to a multiple of 4, at most the model's limit].
    #[arg(long)]
    pub frames: Option<usize>,
    #[arg(long, default_value = symoflow_model::backend::DEFAULT_BACKEND)]
    pub backend: String,
    /// The transformer's forward: fast (the fused CPU path) or burn (burn's own, on
    /// --backend) [default: fast on the CPU backends, burn on a GPU one].
    #[arg(long, value_parser = parse_inference)]
    pub inference: Option<Inference>,
}

/// `--inference fast|burn`.
pub fn parse_inference(s: &str) -> Result<Inference, String> {
    s.parse::<Inference>().map_err(|e| e.to_string())
}

/// Load the model in `dir` on `backend`, its forward chosen by `inference` (or the backend's
/// default).
pub fn load_model(
    dir: &Path,
    backend: &str,
    inference: Option<Inference>,
) -> Result<SymoflowModel> {
    let device = symoflow_model::backend::device_by_name(backend)?;
    let inference = inference.unwrap_or_else(|| Inference::default_for_backend(backend));
    SymoflowModel::load_with(dir, &device, inference)
        .with_context(|| format!("loading the model in {}", dir.display()))
}

#[derive(Debug, Serialize)]
struct Summary {
    mode: &'static str,
    text: String,
    frames: usize,
    samples: usize,
    nfe: usize,
    cfg_scale: f32,
    /// `fast` or `burn`.
    inference: &'static str,
    /// The position-fusion weight the motion was decoded with (0: positions as decoded).
    position_fusion: f32,
    /// Reaction candidates per sample on a caption asking for touch (1 = no guidance).
    contact_candidates: usize,
    /// Per sample, on a caption asking for touch: the closest distance (m) of the reaction's
    /// hands to the partner's contact points, and the mean body overlap (m).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    reach: Vec<symoflow_model::eval::Reach>,
    files: Vec<PathBuf>,
    seconds: f64,
}

fn output_path(out: &Path, sample: Option<usize>, person: usize) -> Result<PathBuf> {
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    if ext != "npy" && ext != "bvh" {
        bail!("--out {}: expected a .npy or .bvh file name", out.display());
    }
    let stem = out.with_extension("");
    let mut name = stem.as_os_str().to_os_string();
    if let Some(k) = sample {
        name.push(format!(".s{k}"));
    }
    name.push(format!(".p{person}.{ext}"));
    Ok(PathBuf::from(name))
}

fn write_motion(path: &Path, motion: &Motion) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    match path.extension().and_then(|e| e.to_str()) {
        Some("bvh") => std::fs::write(path, bvh::bvh_string(motion))
            .with_context(|| format!("writing {}", path.display()))?,
        _ => interhuman::write_person(path, motion)?,
    }
    Ok(())
}

#[allow(clippy::print_stdout)] // the summary on stdout is this command's result
pub fn run(args: GenerateArgs) -> Result<()> {
    output_path(&args.out, None, 1)?;
    if args.samples == 0 {
        bail!("--samples must be at least 1");
    }
    if args.contact_candidates == 0 {
        bail!("--contact-candidates must be at least 1 (1: no contact guidance)");
    }
    let dir = args
        .model
        .clone()
        .unwrap_or_else(symoflow_daemon::paths::model_dir);
    let mut model = load_model(&dir, &args.backend, args.inference)?;
    if let Some(w) = args.position_fusion {
        model.set_position_fusion(w).context("--position-fusion")?;
    }
    let device = model.device.clone();
    let encoder = text_encoder_by_name(&model.text_encoder, &device).with_context(|| {
        format!(
            "the text encoder '{}' the model was trained with",
            model.text_encoder
        )
    })?;
    let text = encoder
        .embed(&[args.text.as_str()])?
        .pop()
        .context("the text encoder returned no embedding")?;
    let mut options: SamplerOptions = model.config.flow.sampler_options()?;
    options.nfe = args.nfe.unwrap_or(options.nfe);
    options.cfg_scale = args.cfg.unwrap_or(options.cfg_scale);
    options.temperature = args.temperature.unwrap_or(options.temperature);
    options.validate()?;
    let started = Instant::now();
    let mut reach = Vec::new();
    let (mode, frames, pairs): (&str, usize, Vec<GeneratedPair>) = match &args.partner {
        None => {
            let frames = args.frames.unwrap_or(64);
            let pairs =
                model.generate_interaction(&text, frames, args.samples, &options, args.seed)?;
            ("interaction", frames, pairs)
        }
        Some(path) => {
            let partner = super::retarget::read_motion(path, args.joint_map.as_ref())?;
            let partner = if (partner.fps() - symoflow_model::pipeline::MODEL_FPS).abs() > 1e-3 {
                bail!(
                    "--partner {}: {} fps; the model runs at {} fps (resample it first)",
                    path.display(),
                    partner.fps(),
                    symoflow_model::pipeline::MODEL_FPS
                );
            } else {
                partner
            };
            let have = partner.frames().len().saturating_sub(1) / 4 * 4;
            let frames = args.frames.unwrap_or(have.min(model.max_frames()));
            let pairs = if args.contact_candidates > 1 {
                let mut pairs = Vec::with_capacity(args.samples);
                for k in 0..args.samples {
                    // Sample k's candidates from their own seed (sample 0 keeps --seed).
                    let seed = args.seed.wrapping_add(k as u64 * 0x9e37_79b9);
                    let (pair, r) = model
                        .generate_reaction_reaching(
                            &partner,
                            &text,
                            &args.text,
                            frames,
                            args.contact_candidates,
                            &options,
                            seed,
                        )
                        .with_context(|| format!("reacting to {}", path.display()))?;
                    pairs.push(pair);
                    reach.extend(r);
                }
                pairs
            } else {
                model
                    .generate_reaction(&partner, &text, frames, args.samples, &options, args.seed)
                    .with_context(|| format!("reacting to {}", path.display()))?
            };
            ("reaction", frames, pairs)
        }
    };
    let mut files = Vec::new();
    for (k, pair) in pairs.iter().enumerate() {
        let sample = (args.samples > 1).then_some(k);
        for (p, motion) in pair.persons.iter().enumerate() {
            let path = output_path(&args.out, sample, p + 1)?;
            write_motion(&path, motion)?;
            files.push(path);
        }
    }
    let summary = Summary {
        mode,
        text: args.text,
        frames,
        samples: args.samples,
        nfe: options.nfe,
        cfg_scale: options.cfg_scale,
        inference: model.inference().name(),
        position_fusion: model.position_fusion(),
        contact_candidates: args.contact_candidates,
        reach,
        files,
        seconds: started.elapsed().as_secs_f64(),
    };
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
