//! A trained SyMoFlow model as one value: the VQ-VAE with its normalisation statistics, the
//! Inter-M transformer and the name of the text encoder it was trained with, loaded from a
//! run folder (`vq.ckpt` + `flow.ckpt`); motion in and out in the project's types.
//!
//! Frames: a generated pair lives in person 1's canonical frame (InterHuman's relative
//! canonicalisation). For a reaction, person 1 is the given partner: its canonical frame is
//! computed from its first frame, and the reaction is decoded back into the partner's world
//! frame, so it stands where it should relative to the partner.

use std::path::Path;

use burn::tensor::{Device, Tensor, TensorData};
use symoflow_motion::Motion;
use symoflow_motion::features::{
    Canonicalisation, Feature262, JointFeatures, decode_motion, encode_in_frame, from_joint_layout,
    fuse_position_channels, to_joint_layout,
};
use symoflow_motion::rng::Rng;
use symoflow_motion::stats::NormStats;

use crate::config::{ModelConfig, VqVaeConfig};
use crate::error::ModelError;
use crate::fast::FastInterM;
use crate::flow::{SamplerOptions, warm_start};
use crate::net::{InterM, TokenGrid, TokenNet, generate_interaction, generate_reaction, infill};
use crate::train::{FLOW_CKPT, VQ_CKPT};
use crate::vqvae::{JointNorm, VqVae, layouts_to_tensor, tensor_to_layouts};

/// Which forward of the transformer the generation modes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Inference {
    /// [`crate::fast`]: the trained weights re-laid for the CPU, fused kernels (the default;
    /// it runs on the CPU whatever the burn backend).
    #[default]
    Fast,
    /// burn's own [`InterM::forward`] on the model's device (a GPU backend's choice).
    Burn,
}

impl Inference {
    pub const NAMES: [&'static str; 2] = ["fast", "burn"];

    pub fn name(self) -> &'static str {
        match self {
            Self::Fast => "fast",
            Self::Burn => "burn",
        }
    }

    /// The default for a burn backend: the fast path for the CPU backends, burn's forward
    /// for the others (the fast path would leave their GPU idle).
    pub fn default_for_backend(backend: &str) -> Self {
        if matches!(backend, "flex" | "ndarray") {
            Self::Fast
        } else {
            Self::Burn
        }
    }
}

impl std::str::FromStr for Inference {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self, ModelError> {
        match s {
            "fast" => Ok(Self::Fast),
            "burn" => Ok(Self::Burn),
            other => Err(ModelError::InvalidConfig {
                field: "inference",
                reason: format!("{other:?} is not one of {}", Self::NAMES.join(", ")),
            }),
        }
    }
}

impl std::fmt::Display for Inference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A loaded model on one device.
#[derive(Debug)]
pub struct SymoflowModel {
    pub config: ModelConfig,
    pub vq: VqVae,
    pub net: InterM,
    /// `net` laid out for the fast path when [`Inference::Fast`] is chosen
    /// ([`SymoflowModel::set_inference`]; [`SymoflowModel::load`] chooses it).
    pub fast: Option<FastInterM>,
    pub stats: NormStats,
    pub norm: JointNorm,
    /// The text encoder the transformer was trained with (`minilm-l6-v2`, `hash-32`, ...).
    pub text_encoder: String,
    pub device: Device,
    /// How decoded features become positions ([`SymoflowModel::decode_features`]): the weight
    /// of the velocity channels against the position channels (0 = positions as decoded).
    position_fusion: f32,
}

/// The position-fusion weight generation uses unless told otherwise
/// ([`SymoflowModel::set_position_fusion`], `--position-fusion`, the daemon's
/// `model.position_fusion`): model/README.md, "Smoothness and contact".
pub const DEFAULT_POSITION_FUSION: f32 = 32.0;

/// One generated two-person clip.
#[derive(Debug, Clone)]
pub struct GeneratedPair {
    /// Person 1 and person 2 (the reaction, for a reaction), world frame, model fps.
    pub persons: [Motion; 2],
    /// Their 262-d features in person 1's canonical frame (InterGen's evaluation contract).
    pub features: [Vec<Feature262>; 2],
    /// Their tokens, `steps x latent_joints` each, time-major.
    pub tokens: [Vec<u32>; 2],
}

/// Frames per second of the model's data (InterHuman: 30).
pub const MODEL_FPS: f32 = symoflow_motion::interhuman::INTERHUMAN_FPS;

impl SymoflowModel {
    /// Load `dir/vq.ckpt` and `dir/flow.ckpt`; their configs must agree. Generation runs on
    /// the fast path ([`Inference::Fast`]) until [`SymoflowModel::set_inference`] says
    /// otherwise.
    pub fn load(dir: &Path, device: &Device) -> Result<Self, ModelError> {
        Self::load_with(dir, device, Inference::Fast)
    }

    /// [`SymoflowModel::load`] with generation on `inference` (the fast path's weights are
    /// laid out only when it is chosen).
    pub fn load_with(
        dir: &Path,
        device: &Device,
        inference: Inference,
    ) -> Result<Self, ModelError> {
        let flow_path = dir.join(FLOW_CKPT);
        let (net, config) = InterM::load_checkpoint(&flow_path, device)?;
        let vq_path = dir.join(VQ_CKPT);
        let vq = VqVae::load_checkpoint_expecting(&vq_path, &config.vq, device)?;
        let stats = vq.stats.ok_or_else(|| ModelError::CheckpointFormat {
            path: vq_path.clone(),
            reason: "holds no normalisation statistics".into(),
        })?;
        let text_encoder = InterM::checkpoint_text_encoder(&flow_path)?.ok_or_else(|| {
            ModelError::CheckpointFormat {
                path: flow_path.clone(),
                reason: "does not record its text encoder".into(),
            }
        })?;
        Self::from_parts(
            config,
            vq.model,
            net,
            stats,
            text_encoder,
            device,
            inference,
        )
    }

    /// A model from its parts, generating on `inference` (the fast path's weights laid out only
    /// when it is chosen), with the default position fusion: what [`SymoflowModel::load_with`]
    /// builds after reading the files.
    pub fn from_parts(
        config: ModelConfig,
        vq: VqVae,
        net: InterM,
        stats: NormStats,
        text_encoder: String,
        device: &Device,
        inference: Inference,
    ) -> Result<Self, ModelError> {
        Ok(Self {
            norm: JointNorm::from_stats(&stats)?,
            config,
            vq,
            fast: match inference {
                Inference::Fast => Some(FastInterM::from_burn(&net)?),
                Inference::Burn => None,
            },
            net,
            stats,
            text_encoder,
            device: device.clone(),
            position_fusion: DEFAULT_POSITION_FUSION,
        })
    }

    /// Read decoded positions together with the decoded velocities at `weight`
    /// ([`fuse_position_channels`]; 0 = the position channels as decoded). `InvalidConfig`
    /// naming `position_fusion` unless finite and >= 0.
    pub fn set_position_fusion(&mut self, weight: f32) -> Result<(), ModelError> {
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(ModelError::InvalidConfig {
                field: "position_fusion",
                reason: format!("must be finite and >= 0, got {weight}"),
            });
        }
        self.position_fusion = weight;
        Ok(())
    }

    pub fn position_fusion(&self) -> f32 {
        self.position_fusion
    }

    /// Raw 262-d features of `tokens` as generation delivers them: decoded, denormalised, and
    /// the positions read with the velocities ([`SymoflowModel::set_position_fusion`]; foot
    /// contacts recomputed from the result). Within the tokens given only: no frame past them.
    pub fn decode_features(&self, tokens: &[u32]) -> Result<Vec<Feature262>, ModelError> {
        let raw = self.denormalise(&self.decode_tokens(tokens)?);
        if self.position_fusion == 0.0 {
            return Ok(raw);
        }
        let fused = fuse_position_channels(&raw, self.position_fusion)?;
        Ok(from_joint_layout(&to_joint_layout(&fused)))
    }

    pub fn latent_joints(&self) -> usize {
        self.config.vq.latent_joints()
    }

    /// Run the generation modes on the fast path or on burn's forward.
    pub fn set_inference(&mut self, inference: Inference) -> Result<(), ModelError> {
        self.fast = match inference {
            Inference::Fast => match self.fast.take() {
                Some(f) => Some(f),
                None => Some(FastInterM::from_burn(&self.net)?),
            },
            Inference::Burn => None,
        };
        Ok(())
    }

    pub fn inference(&self) -> Inference {
        if self.fast.is_some() {
            Inference::Fast
        } else {
            Inference::Burn
        }
    }

    /// The network the generation modes sample from.
    pub fn token_net(&self) -> &dyn TokenNet {
        match &self.fast {
            Some(f) => f,
            None => &self.net,
        }
    }

    /// Longest clip the transformer takes, in frames.
    pub fn max_frames(&self) -> usize {
        self.config.transformer.max_latent_steps * VqVaeConfig::TIME_DOWNSAMPLE
    }

    fn check_frames(&self, frames: usize) -> Result<usize, ModelError> {
        let d = VqVaeConfig::TIME_DOWNSAMPLE;
        if frames == 0 || !frames.is_multiple_of(d) || frames > self.max_frames() {
            return Err(ModelError::InvalidConfig {
                field: "frames",
                reason: format!(
                    "must be a positive multiple of {d} up to {}, got {frames}",
                    self.max_frames()
                ),
            });
        }
        Ok(frames / d)
    }

    /// `(1, text_dim)` tensor of a sentence embedding.
    pub fn text_tensor(&self, embedding: &[f32]) -> Result<Tensor<2>, ModelError> {
        let dim = self.config.transformer.text_dim;
        if embedding.len() != dim {
            return Err(ModelError::ShapeMismatch {
                what: "text embedding",
                expected: dim,
                got: embedding.len(),
            });
        }
        if embedding.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::NonFiniteInput {
                what: "text embedding",
            });
        }
        Ok(Tensor::from_data(
            TensorData::new(embedding.to_vec(), [1, dim]),
            &self.device,
        ))
    }

    /// Raw 262-d features -> normalised joint layout.
    pub fn normalise(&self, features: &[Feature262]) -> Vec<JointFeatures> {
        let normed: Vec<Feature262> = features.iter().map(|f| self.stats.normalise(f)).collect();
        to_joint_layout(&normed)
    }

    /// Normalised joint layout -> raw 262-d features (contacts recomputed).
    pub fn denormalise(&self, layout: &[JointFeatures]) -> Vec<Feature262> {
        let raw: Vec<JointFeatures> = layout
            .iter()
            .map(|f| {
                let mut o = *f;
                for (j, row) in o.iter_mut().enumerate() {
                    for (k, v) in row.iter_mut().enumerate() {
                        *v = *v * self.norm.std[j][k] + self.norm.mean[j][k];
                    }
                }
                // The root has no local rotation in the layout.
                o[0][6..12].fill(0.0);
                o
            })
            .collect();
        from_joint_layout(&raw)
    }

    /// Tokens of a normalised layout whose length is a multiple of 4 frames.
    pub fn encode_tokens(&self, layout: &[JointFeatures]) -> Result<Vec<u32>, ModelError> {
        self.check_frames(layout.len())?;
        let x = layouts_to_tensor(&[layout], &self.device)?;
        let ids = self.vq.encode(x)?.into_data().convert::<i64>();
        let ids = ids.as_slice::<i64>().map_err(|e| ModelError::TensorShape {
            what: "token ids",
            expected: "i64".into(),
            got: format!("{e:?}"),
        })?;
        Ok(ids.iter().map(|&v| v as u32).collect())
    }

    /// Normalised layout of `tokens` (`steps x latent_joints`).
    pub fn decode_tokens(&self, tokens: &[u32]) -> Result<Vec<JointFeatures>, ModelError> {
        let j = self.latent_joints();
        if tokens.is_empty() || !tokens.len().is_multiple_of(j) {
            return Err(ModelError::ShapeMismatch {
                what: "tokens (a multiple of the latent joints)",
                expected: j,
                got: tokens.len(),
            });
        }
        let data: Vec<i64> = tokens.iter().map(|&t| i64::from(t)).collect();
        let t = burn::tensor::Tensor::<3, burn::tensor::Int>::from_data(
            TensorData::new(data, [1, tokens.len() / j, j]),
            &self.device,
        );
        let mut out = tensor_to_layouts(self.vq.decode_tokens(t)?)?;
        Ok(out.remove(0))
    }

    fn pair_from_tokens(
        &self,
        tokens: [Vec<u32>; 2],
        frame1: &Canonicalisation,
    ) -> Result<GeneratedPair, ModelError> {
        let f1 = self.decode_features(&tokens[0])?;
        let f2 = self.decode_features(&tokens[1])?;
        let persons = [
            decode_motion(&f1, frame1, MODEL_FPS)?,
            decode_motion(&f2, frame1, MODEL_FPS)?,
        ];
        Ok(GeneratedPair {
            persons,
            features: [f1, f2],
            tokens,
        })
    }

    /// `samples` interactions of `frames` frames for one text embedding (A then B: NFE x 2).
    pub fn generate_interaction(
        &self,
        text: &[f32],
        frames: usize,
        samples: usize,
        options: &SamplerOptions,
        seed: u64,
    ) -> Result<Vec<GeneratedPair>, ModelError> {
        let steps = self.check_frames(frames)?;
        let grid = TokenGrid {
            batch: 1,
            steps,
            latent_joints: self.latent_joints(),
        };
        let text = self.text_tensor(text)?;
        let origin = Canonicalisation {
            floor_y: 0.0,
            origin_x: 0.0,
            origin_z: 0.0,
            yaw_rad: 0.0,
        };
        (0..samples)
            .map(|k| {
                let mut rng = Rng::derive(seed, k as u64);
                let (a, b) =
                    generate_interaction(self.token_net(), grid, text.clone(), options, &mut rng)?;
                self.pair_from_tokens([a, b], &origin)
            })
            .collect()
    }

    /// The partner's tokens and canonical frame: its first `frames` frames (+1 for the
    /// velocities), in its own canonical frame.
    pub fn partner_tokens(
        &self,
        partner: &Motion,
        frames: usize,
    ) -> Result<(Vec<u32>, Canonicalisation), ModelError> {
        self.check_frames(frames)?;
        let have = partner.frames().len();
        if have < frames + 1 {
            return Err(ModelError::InvalidConfig {
                field: "partner",
                reason: format!(
                    "needs at least {} frames for {frames} generated, has {have}",
                    frames + 1
                ),
            });
        }
        let frame1 = Canonicalisation::of_person(partner);
        let head = partner.slice(0, frames + 1)?;
        Ok((self.tokens_in_frame(&head, &frame1)?, frame1))
    }

    /// The tokens of all of `motion` (`4 k + 1` frames: +1 for the velocities) in a given
    /// canonical `frame` — a stretch of a longer motion keeps the frame of its beginning.
    pub fn tokens_in_frame(
        &self,
        motion: &Motion,
        frame: &Canonicalisation,
    ) -> Result<Vec<u32>, ModelError> {
        let feats = encode_in_frame(motion, frame)?;
        self.encode_tokens(&self.normalise(&feats))
    }

    /// `samples` reactions to `partner` (its first `frames` frames), in the partner's world
    /// frame. Person 1 of each result is the partner as the VQ-VAE reconstructs it.
    pub fn generate_reaction(
        &self,
        partner: &Motion,
        text: &[f32],
        frames: usize,
        samples: usize,
        options: &SamplerOptions,
        seed: u64,
    ) -> Result<Vec<GeneratedPair>, ModelError> {
        let (partner_tokens, frame1) = self.partner_tokens(partner, frames)?;
        let grid = TokenGrid {
            batch: 1,
            steps: frames / VqVaeConfig::TIME_DOWNSAMPLE,
            latent_joints: self.latent_joints(),
        };
        let text = self.text_tensor(text)?;
        (0..samples)
            .map(|k| {
                let mut rng = Rng::derive(seed, k as u64);
                let b = generate_reaction(
                    self.token_net(),
                    grid,
                    &partner_tokens,
                    text.clone(),
                    options,
                    &mut rng,
                )?;
                self.pair_from_tokens([partner_tokens.clone(), b], &frame1)
            })
            .collect()
    }

    /// A reaction to `partner` that reaches it where `caption` asks for touch
    /// ([`crate::eval::motion::contact_kind`]: handshake, high five, clapping hands, hug):
    /// `candidates` reactions sampled (the first is [`SymoflowModel::generate_reaction`]'s
    /// with `seed`), the one of least [`Reach::cost`](crate::eval::motion::Reach::cost) kept:
    /// hands within 6 cm of the partner's contact points, bodies not overlapping (best-of-N
    /// guidance at sampling; ties keep the earlier candidate). Other captions, or
    /// `candidates <= 1`, sample one. Returns the reaction and, on a contact caption, its reach.
    #[allow(clippy::too_many_arguments)]
    pub fn generate_reaction_reaching(
        &self,
        partner: &Motion,
        text: &[f32],
        caption: &str,
        frames: usize,
        candidates: usize,
        options: &SamplerOptions,
        seed: u64,
    ) -> Result<(GeneratedPair, Option<crate::eval::motion::Reach>), ModelError> {
        use crate::eval::motion::{Reach, contact_kind};
        let kind = contact_kind(caption).filter(|_| candidates > 1);
        let n = if kind.is_some() { candidates } else { 1 };
        let pairs = self.generate_reaction(partner, text, frames, n, options, seed)?;
        let Some(kind) = kind else {
            return pairs
                .into_iter()
                .next()
                .map(|p| (p, None))
                .ok_or(ModelError::ShapeMismatch {
                    what: "reactions generated",
                    expected: 1,
                    got: 0,
                });
        };
        let frame1 = Canonicalisation::of_person(partner);
        let real = encode_in_frame(&partner.slice(0, frames + 1)?, &frame1)?;
        let mut best: Option<(GeneratedPair, Reach)> = None;
        for pair in pairs {
            let r = reach_of(kind, caption, &real, &pair.features[1])?;
            if best.as_ref().is_none_or(|(_, b)| r.cost() < b.cost()) {
                best = Some((pair, r));
            }
        }
        best.map(|(p, d)| (p, Some(d)))
            .ok_or(ModelError::ShapeMismatch {
                what: "reactions generated",
                expected: candidates,
                got: 0,
            })
    }

    /// Infill the robot's tokens of one window (the sliding window's primitive): `partner`
    /// and `own` are `steps x j` tokens. Executed tokens are clamped; the rest is generated
    /// from the partner's tokens (the follower's source). With `options.t_start > 0` the
    /// sampler starts at that time from the mixture path around the `Estimated` tokens (the
    /// previous window's guess of them), so the hop costs `options.nfe` forwards over
    /// `[t_start, 1)` instead of a whole path; `Unknown` tokens (new at the window's end) start
    /// from the partner's token either way.
    pub fn infill_reaction(
        &self,
        partner: &[u32],
        own: &[OwnToken],
        text: &[f32],
        options: &SamplerOptions,
        rng: &mut Rng,
    ) -> Result<Vec<u32>, ModelError> {
        let j = self.latent_joints();
        if partner.len() != own.len() || own.is_empty() || !own.len().is_multiple_of(j) {
            return Err(ModelError::ShapeMismatch {
                what: "window tokens (partner, own)",
                expected: partner.len(),
                got: own.len(),
            });
        }
        let vocab = self.vq.codebook_size();
        for (index, o) in own.iter().enumerate() {
            if let OwnToken::Executed(t) | OwnToken::Estimated(t) = *o
                && t as usize >= vocab
            {
                return Err(ModelError::TokenOutOfRange {
                    what: "robot window token",
                    index,
                    token: t,
                    vocab,
                });
            }
        }
        let grid = TokenGrid {
            batch: 1,
            steps: own.len() / j,
            latent_joints: j,
        };
        let (clamped, estimate): (Vec<Option<u32>>, Vec<Option<u32>>) = own
            .iter()
            .map(|o| match *o {
                OwnToken::Executed(t) => (Some(t), None),
                OwnToken::Estimated(t) => (None, Some(t)),
                OwnToken::Unknown => (None, None),
            })
            .unzip();
        let z0 = warm_start(
            partner,
            &estimate,
            &clamped,
            options.t_start,
            &options.scheduler,
            rng,
        )?;
        let known: Vec<bool> = clamped.iter().map(Option::is_some).collect();
        infill(
            self.token_net(),
            grid,
            z0,
            Some(&known),
            partner,
            self.text_tensor(text)?,
            options,
            rng,
        )
    }
}

/// What the sliding window knows of one of the robot's tokens ([`SymoflowModel::infill_reaction`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OwnToken {
    /// Already executed (or otherwise fixed): clamped.
    Executed(u32),
    /// The previous window's estimate: where a warm start begins.
    Estimated(u32),
    /// Nothing known yet.
    Unknown,
}

/// Name under which the MiniLM encoder is recorded in checkpoints.
pub const MINILM_NAME: &str = "minilm-l6-v2";

/// The text encoder a name stands for: `minilm-l6-v2` (the default; needs its files, see
/// [`crate::text::MiniLm::locate`]) or `hash-N` (the hashed bag of words of N numbers,
/// for tests and for training without the MiniLM files).
pub fn text_encoder_by_name(
    name: &str,
    device: &Device,
) -> Result<Box<dyn crate::text::TextEncoder>, ModelError> {
    if name == MINILM_NAME {
        return Ok(Box::new(crate::text::MiniLm::load_default(device)?));
    }
    if let Some(dim) = name
        .strip_prefix("hash-")
        .and_then(|d| d.parse::<usize>().ok())
    {
        return Ok(Box::new(crate::text::HashTextEncoder::new(dim, 0)?));
    }
    Err(ModelError::InvalidConfig {
        field: "text_encoder",
        reason: format!("unknown text encoder '{name}': expected {MINILM_NAME} or hash-N"),
    })
}

/// [`crate::eval::motion::reach`] for the contact guidance: a reaction that cannot be measured
/// (a non-finite feature) is an `InvalidConfig` naming the reaction.
pub(crate) fn reach_of(
    kind: crate::eval::motion::ContactKind,
    caption: &str,
    partner: &[Feature262],
    reaction: &[Feature262],
) -> Result<crate::eval::motion::Reach, ModelError> {
    crate::eval::motion::reach(kind, caption, partner, reaction).map_err(|e| {
        ModelError::InvalidConfig {
            field: "reaction",
            reason: e.to_string(),
        }
    })
}
