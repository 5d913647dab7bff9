//! The online (causal) reaction: the robot's tokens generated hop by hop in a sliding window
//! while the partner is known only up to now — the daemon's reaction engine and
//! `symoflow eval --task online-reaction` run this one implementation.
//!
//! Each hop: the window is the last `window` latent steps ending at `now + hop` (or the first
//! `window`); the robot's tokens already committed are clamped (`OwnToken::Executed`), the
//! rest of the window is infilled ([`SymoflowModel::infill_reaction`]), and the steps
//! `[committed, now + hop)` are committed. The partner's unknown future inside the window is
//! its last known token step repeated. The first decision (after one hop of partner motion)
//! also commits the first hop, which a robot spends standing still. Steps past the committed
//! ones are kept as estimates, where a warm start (`SamplerOptions::t_start > 0`) begins.

use symoflow_motion::Motion;
use symoflow_motion::features::Canonicalisation;
use symoflow_motion::rng::Rng;

use crate::config::VqVaeConfig;
use crate::error::ModelError;
use crate::flow::SamplerOptions;
use crate::pipeline::{OwnToken, SymoflowModel};

/// New frames a sliding-window hop generates (8 frames at 30 fps = 267 ms).
pub const HOP_FRAMES: usize = 8;
/// The sliding window's default length in frames (the paper's 64-frame training window).
pub const WINDOW_FRAMES: usize = 64;

/// Window and hop of the online reaction, in frames (multiples of 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OnlineReactionConfig {
    pub window_frames: usize,
    pub hop_frames: usize,
}

impl Default for OnlineReactionConfig {
    fn default() -> Self {
        Self {
            window_frames: WINDOW_FRAMES,
            hop_frames: HOP_FRAMES,
        }
    }
}

impl OnlineReactionConfig {
    /// Both whole latent steps; the hop at least one step and at most the window, the window at
    /// most `max_frames` (the model's limit).
    pub fn validate(&self, max_frames: usize) -> Result<(), ModelError> {
        let d = VqVaeConfig::TIME_DOWNSAMPLE;
        if self.hop_frames == 0 || !self.hop_frames.is_multiple_of(d) {
            return Err(ModelError::InvalidConfig {
                field: "hop_frames",
                reason: format!(
                    "must be a positive multiple of {d}, got {}",
                    self.hop_frames
                ),
            });
        }
        if !self.window_frames.is_multiple_of(d)
            || self.window_frames < self.hop_frames
            || self.window_frames > max_frames
        {
            return Err(ModelError::InvalidConfig {
                field: "window_frames",
                reason: format!(
                    "must be a multiple of {d} between the {}-frame hop and the model's limit \
                     of {max_frames} frames, got {}",
                    self.hop_frames, self.window_frames
                ),
            });
        }
        Ok(())
    }
}

/// The state of one online reaction: the robot's committed tokens and the last window's
/// estimates of the ones after them.
#[derive(Debug)]
pub struct OnlineReaction<'m> {
    model: &'m SymoflowModel,
    /// Window and hop in latent steps.
    window: usize,
    hop: usize,
    /// The robot's tokens, `steps x j`: committed up to `committed`, estimates after.
    own: Vec<u32>,
    estimate: Vec<Option<u32>>,
    committed: usize,
    /// The last step a bounded run (a clip of known length) may reach.
    limit: Option<usize>,
    /// The partner's canonical frame, fixed at the first hop.
    frame: Option<Canonicalisation>,
}

impl<'m> OnlineReaction<'m> {
    /// A reaction that starts now; `limit_frames`: stop at this many frames (a clip of known
    /// length), `None` for an open-ended run.
    pub fn new(
        model: &'m SymoflowModel,
        config: OnlineReactionConfig,
        limit_frames: Option<usize>,
    ) -> Result<Self, ModelError> {
        config.validate(model.max_frames())?;
        let d = VqVaeConfig::TIME_DOWNSAMPLE;
        Ok(Self {
            model,
            window: config.window_frames / d,
            hop: config.hop_frames / d,
            own: Vec::new(),
            estimate: Vec::new(),
            committed: 0,
            limit: limit_frames.map(|f| f / d),
            frame: None,
        })
    }

    /// Latent steps of the robot committed so far.
    pub fn committed_steps(&self) -> usize {
        self.committed
    }

    /// The robot's committed tokens (`committed_steps() x j`).
    pub fn committed_tokens(&self) -> &[u32] {
        &self.own[..self.committed * self.model.latent_joints()]
    }

    /// Whether a bounded run has committed all its steps.
    pub fn finished(&self) -> bool {
        self.limit.is_some_and(|l| self.committed >= l)
    }

    /// The partner frames the next hop needs: its first decision waits for one hop of
    /// partner motion, each later one for one hop more (+1 frame for the velocities).
    pub fn next_partner_frames(&self) -> usize {
        let now = if self.committed == 0 {
            self.hop
        } else {
            self.committed
        };
        self.capped(now) * VqVaeConfig::TIME_DOWNSAMPLE + 1
    }

    fn capped(&self, steps: usize) -> usize {
        self.limit.map_or(steps, |l| steps.min(l))
    }

    /// One hop. `partner` holds the partner's motion up to now: exactly
    /// [`Self::next_partner_frames`] frames, from the same beginning every hop (the frames of
    /// the first hop fix the canonical frame). Returns the latent steps committed by this hop.
    pub fn hop(
        &mut self,
        partner: &Motion,
        text: &[f32],
        options: &SamplerOptions,
        rng: &mut Rng,
    ) -> Result<std::ops::Range<usize>, ModelError> {
        if self.finished() {
            return Err(ModelError::InvalidConfig {
                field: "hop",
                reason: "the reaction has committed all its steps".into(),
            });
        }
        let d = VqVaeConfig::TIME_DOWNSAMPLE;
        let want = self.next_partner_frames();
        if partner.frames().len() != want {
            return Err(ModelError::InvalidConfig {
                field: "partner",
                reason: format!(
                    "the hop after step {} needs the partner's first {want} frames, got {}",
                    self.committed,
                    partner.frames().len()
                ),
            });
        }
        let now = (want - 1) / d;
        let m = self.model;
        let j = m.latent_joints();
        // The partner's canonical frame is fixed by its frames at the first hop; each hop
        // re-encodes at most the model's window limit of its history (all of it up to then),
        // so a hop costs the same after an hour as after ten seconds. A window well below that
        // limit (the default 64 of 300 frames) lies beyond the encoder's receptive field from
        // the stretch's start, so its tokens equal a longer encoding's
        // (`tests/online_reaction.rs`); a window near the limit sees edge effects at its start.
        let frame = *self
            .frame
            .get_or_insert_with(|| Canonicalisation::of_person(partner));
        let lo = now.saturating_sub(m.max_frames() / d);
        let stretch = partner.slice(lo * d, now * d + 1)?;
        let known_partner = m.tokens_in_frame(&stretch, &frame)?;
        let target = self.capped(now + self.hop);
        let end = self.capped(target.max(self.window));
        let start = end.saturating_sub(self.window);
        if self.own.len() < end * j {
            self.own.resize(end * j, 0);
            self.estimate.resize(end * j, None);
        }
        let mut partner_win = Vec::with_capacity((end - start) * j);
        let mut own_win = Vec::with_capacity((end - start) * j);
        for t in start..end {
            let src = t.min(now - 1) - lo;
            partner_win.extend_from_slice(&known_partner[src * j..(src + 1) * j]);
            for k in t * j..(t + 1) * j {
                own_win.push(if t < self.committed {
                    OwnToken::Executed(self.own[k])
                } else if let Some(e) = self.estimate[k] {
                    OwnToken::Estimated(e)
                } else {
                    OwnToken::Unknown
                });
            }
        }
        let filled = m.infill_reaction(&partner_win, &own_win, text, options, rng)?;
        for t in start..end {
            let w = t - start;
            let (row, out) = (t * j..(t + 1) * j, w * j..(w + 1) * j);
            if t >= self.committed && t < target {
                self.own[row].copy_from_slice(&filled[out]);
            } else if t >= target {
                for (e, &f) in self.estimate[row].iter_mut().zip(&filled[out]) {
                    *e = Some(f);
                }
            }
        }
        let done = self.committed..target;
        self.committed = target;
        Ok(done)
    }
}
