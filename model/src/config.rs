//! Model configurations: the VQ-VAE, the Inter-M transformer and discrete flow matching, with
//! the presets `paper` (exactly the paper's Table 4-6), `small` and `tiny` (CPU training and
//! tests), selected by name.

use burn::config::Config;

use crate::error::ModelError;

/// A config (a [`ModelConfig`] or any of its parts) from JSON, refusing keys it does not know.
/// burn's `Config` derive ignores unknown keys, so a misspelt one (`"widht": 512`) would
/// silently fall back to its default; here it is an error naming the key's path (`vq.widht`)
/// and the keys known at that place. Missing optional keys keep their defaults.
pub fn config_from_json<C>(value: &serde_json::Value) -> Result<C, ModelError>
where
    C: serde::Serialize + serde::de::DeserializeOwned,
{
    let config: C =
        serde_json::from_value(value.clone()).map_err(|e| ModelError::InvalidConfig {
            field: "config",
            reason: format!("does not parse: {e}"),
        })?;
    let known = serde_json::to_value(&config).map_err(|e| ModelError::InvalidConfig {
        field: "config",
        reason: format!("does not serialise back: {e}"),
    })?;
    if let Some((key, here)) = unknown_key(value, &known, "") {
        return Err(ModelError::InvalidConfig {
            field: "config",
            reason: format!(
                "has an unknown key `{key}` (known here: {})",
                if here.is_empty() {
                    "none".to_string()
                } else {
                    here.join(", ")
                }
            ),
        });
    }
    Ok(config)
}

/// The first key of `input` that `known` (the parsed config written back) lacks, with its
/// path and the keys known at that level.
fn unknown_key(
    input: &serde_json::Value,
    known: &serde_json::Value,
    path: &str,
) -> Option<(String, Vec<String>)> {
    let (serde_json::Value::Object(input), serde_json::Value::Object(known)) = (input, known)
    else {
        return None;
    };
    for (k, v) in input {
        let full = if path.is_empty() {
            k.clone()
        } else {
            format!("{path}.{k}")
        };
        match known.get(k) {
            None => return Some((full, known.keys().cloned().collect())),
            Some(kv) => {
                if let Some(found) = unknown_key(v, kv, &full) {
                    return Some(found);
                }
            }
        }
    }
    None
}

/// Preset names accepted by [`ModelConfig::preset`].
pub const PRESET_NAMES: &[&str] = &["tiny", "small", "paper", "paper-interx"];

/// Joints of the SMPL-22 skeleton (InterHuman).
pub const SMPL_JOINTS: usize = 22;
/// Spatial tokens a person per latent time step (the paper's j = 5, for InterHuman and Inter-X).
pub const LATENT_JOINTS: usize = 5;
/// Inter-X's skeleton (paper Table 4: j/J = 5/56).
pub const INTERX_JOINTS: usize = 56;

/// Output length of a `Conv2d(kernel 4, stride 2, padding 1)` along one axis:
/// `floor((n + 2 - 4) / 2) + 1`. For joints it gives 22 -> 11 -> 5 (11 + 2 - 4 = 9, and
/// `floor(9 / 2) + 1 = 5`: the last joint row is dropped by the floor, as in PyTorch).
pub const fn downsampled_len(n: usize) -> usize {
    if n < 2 { 0 } else { (n + 2 - 4) / 2 + 1 }
}

/// The motion VQ-VAE (paper section 3.2.1 and appendix A; InterMask's 2D-conv design).
#[derive(Config, Debug, PartialEq)]
pub struct VqVaeConfig {
    /// Skeleton joints `J` of the input layout (22 for SMPL-22).
    #[config(default = 22)]
    pub joints: usize,
    /// Numbers per joint `d` (12: position 3, velocity 3, 6D rotation 6).
    #[config(default = 12)]
    pub joint_features: usize,
    /// Channels of every conv layer (paper/InterMask: 512).
    pub width: usize,
    /// Code vector size `d'` (paper: 512).
    pub code_dim: usize,
    /// Codebook entries `|C|` (paper: 1024).
    pub codebook_size: usize,
    /// Residual blocks per resolution (InterMask: 2).
    #[config(default = 2)]
    pub resnet_depth: usize,
    /// Dilation growth of the residual blocks: depth 2 gives dilations 3 then 1.
    #[config(default = 3)]
    pub dilation_growth: usize,
    #[config(default = 0.2)]
    pub dropout: f64,
    /// Commitment loss factor beta (paper Table 5: 0.02).
    #[config(default = 0.02)]
    pub commitment_beta: f32,
    /// EMA decay of the codebook statistics (0.99).
    #[config(default = 0.99)]
    pub ema_decay: f32,
    #[config(default = 1.0)]
    pub lambda_recon: f32,
    /// Velocity loss weight (paper Table 5, InterHuman: 100).
    #[config(default = 100.0)]
    pub lambda_vel: f32,
    /// Foot-contact loss weight (InterHuman: 500).
    #[config(default = 500.0)]
    pub lambda_fc: f32,
    /// Bone-length loss weight (InterHuman: 5).
    #[config(default = 5.0)]
    pub lambda_bl: f32,
    /// Weight of an extra joint-position term: mean L1 of the decoded joint positions in
    /// metres (not in the paper: 0 there). The z-scored reconstruction weighs every feature
    /// alike, while the position error in metres is what MPJPE measures; far-travelling roots
    /// (large position spread) are otherwise learnt last (model/README.md, "Configs").
    /// Optional so that configs written before it existed still load (`None` = 0).
    pub lambda_pos: Option<f32>,
    /// Weight of an acceleration term: mean L1 between the second frame differences of the
    /// ground-truth and decoded joint positions in metres (not in the paper: 0 there; issue 18,
    /// model/README.md "Smoothness"). The velocity term alone lets the decoder add
    /// frame-to-frame wobble whose first differences are small but whose second are not.
    /// Optional so that configs written before it existed still load (`None` = 0).
    pub lambda_acc: Option<f32>,
    /// Weight of a hand term: mean L1 of the two wrists' decoded positions in metres, on top
    /// of `lambda_pos`'s all-joint term (not in the paper; issue 18). The hands are where a
    /// reaction touches its partner, and a smoothing decoder shaves their peaks first.
    /// Optional so that configs written before it existed still load (`None` = 0).
    pub lambda_hand: Option<f32>,
}

impl VqVaeConfig {
    /// The joint-position weight (`lambda_pos`, 0 when unset).
    pub fn lambda_pos(&self) -> f32 {
        self.lambda_pos.unwrap_or(0.0)
    }

    /// The acceleration weight (`lambda_acc`, 0 when unset).
    pub fn lambda_acc(&self) -> f32 {
        self.lambda_acc.unwrap_or(0.0)
    }

    /// The hand weight (`lambda_hand`, 0 when unset).
    pub fn lambda_hand(&self) -> f32 {
        self.lambda_hand.unwrap_or(0.0)
    }

    /// The network this config builds, without what only training reads (loss weights,
    /// commitment factor, dropout, codebook EMA decay): two configs with the same architecture
    /// load each other's weights and give the same tokens and decodings.
    pub fn architecture(&self) -> Self {
        Self {
            dropout: 0.0,
            commitment_beta: 0.0,
            ema_decay: 0.0,
            lambda_recon: 0.0,
            lambda_vel: 0.0,
            lambda_fc: 0.0,
            lambda_bl: 0.0,
            lambda_pos: None,
            lambda_acc: None,
            lambda_hand: None,
            ..self.clone()
        }
    }

    /// Latent joints `j`: 5 for 22 joints (two stride-2 convs) and for 56 (a third,
    /// joint-only stage); skeletons whose two stride-2 stages already end at <= 5 keep that.
    pub fn latent_joints(&self) -> usize {
        self.joint_plan().last().copied().unwrap_or(0)
    }

    /// Joint rows at the encoder's input and after each down-sampling stage: `[22, 11, 5]`,
    /// `[56, 28, 14, 5]` (the joint-only third stage whenever two stages leave more than
    /// [`LATENT_JOINTS`]).
    pub fn joint_plan(&self) -> Vec<usize> {
        let one = downsampled_len(self.joints);
        let two = downsampled_len(one);
        let mut plan = vec![self.joints, one, two];
        if two > LATENT_JOINTS {
            plan.push(LATENT_JOINTS);
        }
        plan
    }

    /// Temporal downsampling factor (`n / N = 1/4`).
    pub const TIME_DOWNSAMPLE: usize = 4;

    /// How far back in time, in input frames, the encoder's output at latent step `t` looks:
    /// it reads frames from `4 t - reach` on (and never earlier), so an encoding that starts
    /// `reach` frames or more before `4 t` gives step `t` exactly the tokens of a longer one.
    /// Summed over the encoder's time convs (padding times the input stride of each): the two
    /// `kernel 4, stride 2, padding 1` downsamplings, the joint-only stage's padding 1 (Inter-X),
    /// each residual block's dilated 3-tap conv (padding = dilation) and the 3-tap output conv.
    /// The paper's VQ-VAE (depth 2, dilations 3 and 1) reaches back 31 frames.
    pub fn encoder_reach_frames(&self) -> usize {
        let res: usize = (0..self.resnet_depth)
            .map(|level| self.dilation_growth.pow(level as u32))
            .sum();
        let stages = self.joint_plan().len() - 1;
        let mut stride = 1;
        let mut reach = 0;
        for stage in 0..stages {
            // Downsampling conv (padding 1 in time) at the stage's input stride.
            reach += stride;
            if stage < 2 {
                stride *= 2;
            }
            reach += res * stride;
        }
        // The output conv: 3 taps, padding 1.
        reach + stride
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field, reason: String| Err(ModelError::InvalidConfig { field, reason });
        if self.joints < 8 {
            return bad(
                "vq.joints",
                format!("needs at least 8 joints, got {}", self.joints),
            );
        }
        if self.joint_features == 0 || self.width == 0 || self.code_dim == 0 {
            return bad(
                "vq.width/code_dim/joint_features",
                "must be positive".into(),
            );
        }
        if self.codebook_size < 2 || self.codebook_size > u32::MAX as usize {
            return bad(
                "vq.codebook_size",
                format!("must be >= 2, got {}", self.codebook_size),
            );
        }
        if self.resnet_depth == 0 || self.dilation_growth == 0 {
            return bad("vq.resnet_depth/dilation_growth", "must be positive".into());
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(
                "vq.dropout",
                format!("must be in [0, 1), got {}", self.dropout),
            );
        }
        if !(0.0..1.0).contains(&self.ema_decay) {
            return bad(
                "vq.ema_decay",
                format!("must be in [0, 1), got {}", self.ema_decay),
            );
        }
        let weights = [
            self.commitment_beta,
            self.lambda_recon,
            self.lambda_vel,
            self.lambda_fc,
            self.lambda_bl,
            self.lambda_pos(),
            self.lambda_acc(),
            self.lambda_hand(),
        ];
        if weights.iter().any(|w| !w.is_finite() || *w < 0.0) {
            return bad("vq.loss weights", "must be finite and >= 0".into());
        }
        let geometric = self.lambda_vel > 0.0
            || self.lambda_fc > 0.0
            || self.lambda_bl > 0.0
            || self.lambda_pos() > 0.0
            || self.lambda_acc() > 0.0
            || self.lambda_hand() > 0.0;
        if geometric && (self.joints != SMPL_JOINTS || self.joint_features != 12) {
            return bad(
                "vq.lambda_vel/fc/bl/pos/acc/hand",
                "the geometric losses need the SMPL-22 12-per-joint layout; set them to 0 for others"
                    .into(),
            );
        }
        Ok(())
    }
}

/// The Inter-M transformer (paper section 3.2.3 and appendix C).
#[derive(Config, Debug, PartialEq)]
pub struct TransformerConfig {
    /// Model width `d~` (paper: 384).
    pub width: usize,
    /// Attention heads (paper: 6).
    pub heads: usize,
    /// Blocks `L` (paper: 6).
    pub blocks: usize,
    /// Hidden size of every feed-forward network (InterMask: 1024).
    pub ffn: usize,
    #[config(default = 0.2)]
    pub dropout: f64,
    /// Size of the code embedding before the projection to `width` (InterMask: 512).
    pub code_embed_dim: usize,
    /// Size of the sentence embedding that conditions AdaLN (MiniLM: 384).
    #[config(default = 384)]
    pub text_dim: usize,
    /// Longest token grid per person, in latent time steps (InterHuman clips: 300 frames / 4).
    #[config(default = 75)]
    pub max_latent_steps: usize,
}

impl TransformerConfig {
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field, reason: String| Err(ModelError::InvalidConfig { field, reason });
        if self.width == 0 || self.heads == 0 || !self.width.is_multiple_of(self.heads) {
            return bad(
                "transformer.width/heads",
                format!(
                    "width {} must be a positive multiple of heads {}",
                    self.width, self.heads
                ),
            );
        }
        if self.blocks == 0 || self.ffn == 0 || self.code_embed_dim == 0 || self.text_dim == 0 {
            return bad(
                "transformer.blocks/ffn/code_embed_dim/text_dim",
                "must be positive".into(),
            );
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(
                "transformer.dropout",
                format!("must be in [0, 1), got {}", self.dropout),
            );
        }
        if self.max_latent_steps == 0 {
            return bad("transformer.max_latent_steps", "must be positive".into());
        }
        Ok(())
    }
}

/// Discrete flow matching: path, training and sampling settings (paper sections 3.3-3.4,
/// Tables 5-6).
#[derive(Config, Debug, PartialEq)]
pub struct FlowConfig {
    /// Exponent `n` of the scheduler `k_t = t^n` (1: linear).
    #[config(default = 1.0)]
    pub scheduler_exponent: f32,
    /// Probability that a follower's `z_cond` is replaced by noise ("half of the sequences").
    #[config(default = 0.5)]
    pub cond_noise_prob: f32,
    /// Text (condition) dropout in training (0.1).
    #[config(default = 0.1)]
    pub text_drop_prob: f32,
    /// The interaction-symmetric path (either person may lead). `false` is the naive
    /// decomposition of the paper's ablation: person 1 always leads, person 2 follows.
    #[config(default = true)]
    pub symmetric: bool,
    /// Motion-consistency loss weights (InterHuman: 100 / 500 / 5).
    #[config(default = 100.0)]
    pub lambda_vel: f32,
    #[config(default = 500.0)]
    pub lambda_fc: f32,
    #[config(default = 5.0)]
    pub lambda_bl: f32,
    /// Euler steps per agent (Table 6: 20, "20 x 2" for an interaction).
    #[config(default = 20)]
    pub nfe: usize,
    #[config(default = 2.0)]
    pub cfg_scale: f32,
    #[config(default = 1.0)]
    pub temperature: f32,
}

impl FlowConfig {
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field, reason: String| Err(ModelError::InvalidConfig { field, reason });
        crate::flow::PolynomialScheduler::new(self.scheduler_exponent)?;
        for (field, p) in [
            ("flow.cond_noise_prob", self.cond_noise_prob),
            ("flow.text_drop_prob", self.text_drop_prob),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad(field, format!("must be a probability, got {p}"));
            }
        }
        if [self.lambda_vel, self.lambda_fc, self.lambda_bl]
            .iter()
            .any(|w| !w.is_finite() || *w < 0.0)
        {
            return bad("flow.lambda_vel/fc/bl", "must be finite and >= 0".into());
        }
        self.sampler_options()?.validate()
    }

    pub fn sampler_options(&self) -> Result<crate::flow::SamplerOptions, ModelError> {
        Ok(crate::flow::SamplerOptions {
            nfe: self.nfe,
            cfg_scale: self.cfg_scale,
            temperature: self.temperature,
            scheduler: crate::flow::PolynomialScheduler::new(self.scheduler_exponent)?,
            t_start: 0.0,
        })
    }
}

/// Everything that defines a SyMoFlow model.
#[derive(Config, Debug, PartialEq)]
pub struct ModelConfig {
    /// The preset this was built from, or a user's label.
    pub name: String,
    pub vq: VqVaeConfig,
    pub transformer: TransformerConfig,
    pub flow: FlowConfig,
}

impl ModelConfig {
    /// A preset by name: `tiny`, `small` or `paper`.
    pub fn preset(name: &str) -> Result<Self, ModelError> {
        match name {
            "paper" => Ok(Self::paper()),
            "small" => Ok(Self::small()),
            "tiny" => Ok(Self::tiny()),
            "paper-interx" => Ok(Self::paper_interx()),
            _ => Err(ModelError::UnknownPreset {
                name: name.to_string(),
                known: PRESET_NAMES,
            }),
        }
    }

    /// The paper's Table 4-6: VQ width 512, codebook 1024 x 512, n/N = 1/4, j/J = 5/22;
    /// transformer width 384, 6 heads, 6 blocks, FFN 1024, dropout 0.2.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            vq: VqVaeConfig::new(512, 512, 1024),
            transformer: TransformerConfig::new(384, 6, 6, 1024, 512),
            flow: FlowConfig::new(),
        }
    }

    /// The paper's Inter-X model: 56 joints -> 5 latent joints, otherwise `paper`. The
    /// geometric losses (VQ and motion consistency) are off: ours are written for the SMPL-22
    /// skeleton (the paper uses 100 / 100 / 5 on Inter-X; see model/README.md).
    pub fn paper_interx() -> Self {
        let paper = Self::paper();
        Self {
            name: "paper-interx".into(),
            vq: paper
                .vq
                .with_joints(INTERX_JOINTS)
                .with_lambda_vel(0.0)
                .with_lambda_fc(0.0)
                .with_lambda_bl(0.0),
            transformer: paper.transformer,
            flow: paper
                .flow
                .with_lambda_vel(0.0)
                .with_lambda_fc(0.0)
                .with_lambda_bl(0.0),
        }
    }

    /// What these 2 CPU cores train to useful quality on the synthetic data (the shipped
    /// default model): tiny's VQ-VAE widths with a 512-code codebook (64 codes cap the
    /// reconstruction: model/README.md), and a 2-block, 128-wide transformer fed by MiniLM
    /// (384-d). The VQ's geometric weights are tiny's (the paper's / 100), for the same reason,
    /// plus the joint-position term at 1 (`lambda_pos`, model/README.md).
    pub fn small() -> Self {
        Self {
            name: "small".into(),
            vq: VqVaeConfig::new(32, 32, 512)
                .with_dropout(0.0)
                .with_resnet_depth(1)
                .with_lambda_vel(1.0)
                .with_lambda_fc(5.0)
                .with_lambda_bl(0.05)
                .with_lambda_pos(Some(1.0)),
            transformer: TransformerConfig::new(128, 4, 2, 256, 128).with_dropout(0.1),
            flow: FlowConfig::new()
                .with_lambda_vel(1.0)
                .with_lambda_fc(5.0)
                .with_lambda_bl(0.05),
        }
    }

    /// For tests: trains in seconds on a CPU in a debug build.
    pub fn tiny() -> Self {
        Self {
            name: "tiny".into(),
            // The geometric weights are the paper's / 100: at full weight their L1 terms hold a
            // fresh model at a constant-in-time output for the first thousands of steps, and
            // tiny must show learning within a few hundred (see model/README.md).
            vq: VqVaeConfig::new(32, 32, 64)
                .with_dropout(0.0)
                .with_resnet_depth(1)
                .with_lambda_vel(1.0)
                .with_lambda_fc(5.0)
                .with_lambda_bl(0.05),
            transformer: TransformerConfig::new(32, 2, 1, 64, 32)
                .with_dropout(0.0)
                .with_text_dim(32)
                .with_max_latent_steps(32),
            flow: FlowConfig::new().with_nfe(4),
        }
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        self.vq.validate()?;
        self.transformer.validate()?;
        self.flow.validate()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn json_configs_refuse_unknown_keys_and_name_them() {
        let good = serde_json::to_value(ModelConfig::preset("tiny").unwrap()).unwrap();
        let back: ModelConfig = config_from_json(&good).unwrap();
        assert_eq!(back, ModelConfig::preset("tiny").unwrap());
        // A misspelt nested key: burn's derive alone would take the default silently.
        let mut bad = good.clone();
        bad["vq"]["widht"] = serde_json::json!(512);
        let lenient: ModelConfig = serde_json::from_value(bad.clone()).unwrap();
        assert_eq!(
            lenient.vq.width,
            ModelConfig::preset("tiny").unwrap().vq.width
        );
        let e = config_from_json::<ModelConfig>(&bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`vq.widht`") && e.contains("width"), "{e}");
        let mut top = good.clone();
        top["transfomer"] = serde_json::json!({});
        let e = config_from_json::<ModelConfig>(&top)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`transfomer`") && e.contains("transformer"),
            "{e}"
        );
        // A wrong type is a parse error.
        let mut typed = good;
        typed["vq"]["width"] = serde_json::json!("wide");
        let e = config_from_json::<ModelConfig>(&typed)
            .unwrap_err()
            .to_string();
        assert!(e.contains("does not parse"), "{e}");
    }

    #[test]
    fn paper_preset_is_table_4() {
        let c = ModelConfig::preset("paper").unwrap();
        c.validate().unwrap();
        assert_eq!((c.vq.codebook_size, c.vq.code_dim), (1024, 512));
        assert_eq!(c.vq.latent_joints(), 5);
        assert_eq!(VqVaeConfig::TIME_DOWNSAMPLE, 4);
        assert_eq!(c.vq.commitment_beta, 0.02);
        assert_eq!(
            (c.vq.lambda_vel, c.vq.lambda_fc, c.vq.lambda_bl),
            (100.0, 500.0, 5.0)
        );
        let t = &c.transformer;
        assert_eq!(
            (t.width, t.heads, t.blocks, t.ffn, t.dropout),
            (384, 6, 6, 1024, 0.2)
        );
        assert_eq!(
            (c.flow.nfe, c.flow.cfg_scale, c.flow.temperature),
            (20, 2.0, 1.0)
        );
        assert_eq!(c.flow.text_drop_prob, 0.1);
    }

    #[test]
    fn every_preset_validates_and_unknown_names_are_clear_errors() {
        for name in PRESET_NAMES {
            let c = ModelConfig::preset(name).unwrap();
            c.validate().unwrap();
            assert_eq!(&c.name, name);
        }
        let err = ModelConfig::preset("huge").unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("huge") && msg.contains("tiny, small, paper, paper-interx"),
            "{msg}"
        );
    }

    #[test]
    fn joint_downsampling_arithmetic() {
        assert_eq!(downsampled_len(22), 11);
        assert_eq!(downsampled_len(11), 5);
        assert_eq!(downsampled_len(64), 32);
        assert_eq!(downsampled_len(32), 16);
        let plan = |j| VqVaeConfig::new(8, 8, 8).with_joints(j).joint_plan();
        assert_eq!(plan(22), vec![22, 11, 5]);
        assert_eq!(plan(INTERX_JOINTS), vec![56, 28, 14, 5]);
        assert_eq!(plan(8), vec![8, 4, 2]);
        assert_eq!(ModelConfig::paper_interx().vq.latent_joints(), 5);
    }

    #[test]
    fn config_json_round_trip_and_validation_errors() {
        let c = ModelConfig::tiny();
        let json = serde_json::to_string(&c).unwrap();
        let back: ModelConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, c);
        let bad = TransformerConfig::new(30, 4, 1, 8, 8);
        assert!(bad.validate().is_err());
        let geo_on_other_skeleton = VqVaeConfig::new(8, 8, 8).with_joints(56);
        assert!(geo_on_other_skeleton.validate().is_err());
        assert!(
            geo_on_other_skeleton
                .with_lambda_vel(0.0)
                .with_lambda_fc(0.0)
                .with_lambda_bl(0.0)
                .validate()
                .is_ok()
        );
    }
}
