//! The online (causal) reaction: the robot's tokens generated hop by hop in a sliding window
//! while the partner is known only up to now — the daemon's reaction engine and
//! `symoflow eval --task online-reaction` run this one implementation, [`OnlineEngine`] (a
//! [`StreamingReaction`] whose hops are decoded, with the fixed-base rule [`RootPin`]): the
//! engine in `daemon/src/engine.rs`, the evaluation through
//! [`crate::eval::protocol::online_reaction_tokens`], which feeds it the partner's frames one
//! at a time, hops whenever it is ready and keeps each hop's committed steps, with the
//! daemon's window, hop, horizon, mode and robot mode (`eval --daemon-config`).
//! [`OnlineReaction`] is the stream fed a growing prefix, without horizon.
//!
//! Each hop: the window is the last `window` latent steps ending at `now + hop` (or the first
//! `window`); the robot's tokens already committed are clamped (`OwnToken::Executed`), the
//! rest of the window is infilled ([`SymoflowModel::infill_reaction`]), and the steps
//! `[committed, now + hop)` are committed. The partner's unknown future inside the window is
//! its last known token step repeated. The first decision (after one hop of partner motion)
//! also commits the first hop, which a robot spends standing still. Steps past the committed
//! ones are kept as estimates, where a warm start (`SamplerOptions::t_start > 0`) begins.
//!
//! Contact guidance ([`StreamingReaction::with_contact_guidance`]): on a caption asking for
//! touch, each hop infills its window K times and keeps the candidate whose new steps reach
//! the partner's newest known pose best ([`Reach::cost`]: the hands' shortfall beyond 6 cm of
//! the partner's contact points, plus body overlap); ties keep the first, the unguided draw.

use std::collections::VecDeque;

use symoflow_motion::features::{Canonicalisation, decode_motion, encode_in_frame};
use symoflow_motion::rng::Rng;
use symoflow_motion::{Frame, Motion};

use crate::config::VqVaeConfig;
use crate::error::ModelError;
use crate::eval::motion::{ContactKind, Reach, contact_kind};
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

/// The streaming online reaction the daemon's engine runs: partner frames are pushed as they
/// arrive into a bounded history (the model's window limit + 1 frames), the robot's tokens are
/// kept only as far back as the window reaches, so a hop costs the same after an hour as after
/// ten seconds and memory stays bounded.
///
/// `horizon` latent steps past the committed ones are generated as estimates each hop (the
/// partner's unknown future inside the window is its last known token step repeated): the plan
/// then reaches that far ahead of `now + hop`, so the robot has motion to play while the next
/// hop is computed.
#[derive(Debug)]
pub struct StreamingReaction<'m> {
    model: &'m SymoflowModel,
    /// Window, hop and horizon in latent steps.
    window: usize,
    hop: usize,
    horizon: usize,
    /// The partner's most recent frames; `partner_base` is the absolute index of the first.
    partner: VecDeque<Frame>,
    partner_base: usize,
    fps: f32,
    /// The robot's tokens from absolute step `own_base` on: committed up to `committed`,
    /// estimates after.
    own: VecDeque<u32>,
    estimate: VecDeque<Option<u32>>,
    own_base: usize,
    committed: usize,
    /// The last step a bounded run (a clip of known length) may reach.
    limit: Option<usize>,
    /// The partner's canonical frame, fixed at the first hop.
    frame: Option<Canonicalisation>,
    /// Decide from the newest partner frames when behind (the daemon); off: exactly one hop
    /// per call (the evaluation protocol).
    catch_up: bool,
    /// Generate the partner's unknown future inside the window too (instead of holding its
    /// last known step).
    anticipation: bool,
    /// Best-of-K infills towards the partner's touch (None: one infill a hop).
    contact: Option<ContactGuidance>,
}

/// A hop's contact guidance: the touch the caption asks for and how many infills to draw.
#[derive(Debug, Clone, PartialEq)]
struct ContactGuidance {
    kind: ContactKind,
    caption: String,
    candidates: usize,
}

/// What one hop of a [`StreamingReaction`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct HopResult {
    /// Latent steps committed by this hop (absolute).
    pub committed: std::ops::Range<usize>,
    /// The steps whose robot tokens `tokens` holds: the whole window (absolute).
    pub window: std::ops::Range<usize>,
    /// The robot's tokens over `window` (`window.len() x latent_joints`): committed ones and
    /// the estimates after them.
    pub tokens: Vec<u32>,
    /// The partner's newest step known to this hop (exclusive): `now`.
    pub now: usize,
    /// The partner's tokens over `window` as the hop used them: known up to `now`, then held
    /// (causal) or generated (anticipation).
    pub partner_tokens: Vec<u32>,
    /// Wall-clock ms of encoding the partner's known stretch (the rest of the hop is sampling).
    pub encode_ms: f64,
    /// Under contact guidance: infills drawn, and the kept one's reach of the partner's newest
    /// pose over the committed steps (None without guidance).
    pub candidates: usize,
    pub reach: Option<Reach>,
}

impl<'m> StreamingReaction<'m> {
    /// A reaction that starts now; `horizon_frames` (a multiple of 4) of estimates past each
    /// hop; `limit_frames`: stop at this many frames (a clip of known length), `None` for an
    /// open-ended run.
    pub fn new(
        model: &'m SymoflowModel,
        config: OnlineReactionConfig,
        horizon_frames: usize,
        limit_frames: Option<usize>,
    ) -> Result<Self, ModelError> {
        config.validate(model.max_frames())?;
        let d = VqVaeConfig::TIME_DOWNSAMPLE;
        if !horizon_frames.is_multiple_of(d)
            || horizon_frames + config.hop_frames > config.window_frames
        {
            return Err(ModelError::InvalidConfig {
                field: "horizon_frames",
                reason: format!(
                    "must be a multiple of {d} with hop + horizon within the {}-frame window, got {horizon_frames}",
                    config.window_frames
                ),
            });
        }
        Ok(Self {
            model,
            window: config.window_frames / d,
            hop: config.hop_frames / d,
            horizon: horizon_frames / d,
            partner: VecDeque::new(),
            partner_base: 0,
            fps: crate::pipeline::MODEL_FPS,
            own: VecDeque::new(),
            estimate: VecDeque::new(),
            own_base: 0,
            committed: 0,
            limit: limit_frames.map(|f| f / d),
            frame: None,
            catch_up: false,
            anticipation: false,
            contact: None,
        })
    }

    /// Contact guidance: where `caption` asks for touch ([`contact_kind`]) and `candidates` >
    /// 1, each hop draws that many infills and keeps the one whose committed steps come
    /// nearest the partner's newest pose; otherwise (or with 1) off. K times the hop's
    /// sampling and a window decode each.
    pub fn with_contact_guidance(mut self, caption: &str, candidates: usize) -> Self {
        self.set_contact_guidance(caption, candidates);
        self
    }

    /// [`Self::with_contact_guidance`] on a running reaction (a new prompt): from the next hop.
    pub fn set_contact_guidance(&mut self, caption: &str, candidates: usize) {
        self.contact = contact_kind(caption)
            .filter(|_| candidates > 1)
            .map(|kind| ContactGuidance {
                kind,
                caption: caption.to_owned(),
                candidates,
            });
    }

    /// Infills drawn per hop (1 without contact guidance).
    pub fn contact_candidates(&self) -> usize {
        self.contact.as_ref().map_or(1, |g| g.candidates)
    }

    /// When a hop runs late and more partner frames than it needs have arrived, decide from
    /// the newest of them (committing the missed steps at once) instead of one hop per call.
    pub fn with_catch_up(mut self, on: bool) -> Self {
        self.catch_up = on;
        self
    }

    /// Anticipation: each hop first generates the partner's tokens past now inside the window
    /// (the interaction model with the roles swapped: the partner's known past clamped, the
    /// robot's tokens as the source), then the robot's tokens against that partner. Twice the
    /// sampling of causal mode, where the partner's last known step is held.
    pub fn with_anticipation(mut self, on: bool) -> Self {
        self.anticipation = on;
        self
    }

    /// The model this reaction runs.
    pub fn model(&self) -> &'m SymoflowModel {
        self.model
    }

    /// Latent steps of the robot committed so far.
    pub fn committed_steps(&self) -> usize {
        self.committed
    }

    /// Partner frames pushed so far (absolute count).
    pub fn partner_frames(&self) -> usize {
        self.partner_base + self.partner.len()
    }

    /// The first latent step whose robot tokens are still held (earlier ones are out of
    /// every future window's reach).
    pub fn held_from(&self) -> usize {
        self.own_base
    }

    /// The committed robot tokens still held, from step [`Self::held_from`] to
    /// [`Self::committed_steps`] (`steps x latent_joints`): what the next window clamps.
    pub fn held_committed_tokens(&self) -> Vec<u32> {
        let j = self.model.latent_joints();
        let n = self.committed.saturating_sub(self.own_base) * j;
        self.own.iter().take(n).copied().collect()
    }

    /// Partner frames held (at most the model's window limit + 1).
    pub fn partner_history_len(&self) -> usize {
        self.partner.len()
    }

    /// The partner's canonical frame, once the first hop fixed it.
    pub fn canonical_frame(&self) -> Option<Canonicalisation> {
        self.frame
    }

    /// Whether a bounded run has committed all its steps.
    pub fn finished(&self) -> bool {
        self.limit.is_some_and(|l| self.committed >= l)
    }

    /// The partner frames (absolute count) the next hop needs: its first decision waits for
    /// one hop of partner motion, each later one for one hop more (+1 frame for the
    /// velocities).
    pub fn next_partner_frames(&self) -> usize {
        let now = if self.committed == 0 {
            self.hop
        } else {
            self.committed
        };
        self.capped(now) * VqVaeConfig::TIME_DOWNSAMPLE + 1
    }

    /// Whether enough partner frames arrived for the next hop.
    pub fn ready(&self) -> bool {
        !self.finished() && self.partner_frames() >= self.next_partner_frames()
    }

    fn capped(&self, steps: usize) -> usize {
        self.limit.map_or(steps, |l| steps.min(l))
    }

    /// Appends the partner's next frame (model frame, 30 fps). Only the last
    /// `max_frames + 1` frames are kept.
    pub fn push_partner(&mut self, frame: Frame) {
        self.partner.push_back(frame);
        let keep = self.model.max_frames() + 1;
        while self.partner.len() > keep {
            self.partner.pop_front();
            self.partner_base += 1;
        }
    }

    /// The robot's token at absolute step `t`, spatial `k`, as the window knows it.
    fn own_token(&self, t: usize, k: usize) -> OwnToken {
        let j = self.model.latent_joints();
        let i = (t - self.own_base) * j + k;
        if t < self.committed {
            OwnToken::Executed(self.own[i])
        } else if let Some(e) = self.estimate[i] {
            OwnToken::Estimated(e)
        } else {
            OwnToken::Unknown
        }
    }

    /// Replaces committed tokens from absolute step `from` on (`tokens.len()` a multiple of
    /// the latent joints, ending at or before the committed steps) — the executed past as the
    /// robot really performed it, re-encoded by the caller.
    pub fn replace_committed(&mut self, from: usize, tokens: &[u32]) -> Result<(), ModelError> {
        let j = self.model.latent_joints();
        let steps = tokens.len() / j;
        if !tokens.len().is_multiple_of(j) || from < self.own_base || from + steps > self.committed
        {
            return Err(ModelError::InvalidConfig {
                field: "replace_committed",
                reason: format!(
                    "steps {from}..{} are not within the held committed steps {}..{}",
                    from + steps,
                    self.own_base,
                    self.committed
                ),
            });
        }
        let vocab = self.model.vq.codebook_size();
        if let Some((index, &token)) = tokens
            .iter()
            .enumerate()
            .find(|(_, t)| **t as usize >= vocab)
        {
            return Err(ModelError::TokenOutOfRange {
                what: "replaced robot token",
                index,
                token,
                vocab,
            });
        }
        let at = (from - self.own_base) * j;
        for (i, &t) in tokens.iter().enumerate() {
            self.own[at + i] = t;
        }
        Ok(())
    }

    /// The held partner frames from absolute index `start` to `end` as a motion.
    fn partner_motion(&self, start: usize, end: usize) -> Result<Motion, ModelError> {
        let frames: Vec<Frame> = self
            .partner
            .range(start - self.partner_base..end - self.partner_base)
            .copied()
            .collect();
        Ok(Motion::new(self.fps, frames)?)
    }

    /// One hop over the partner frames pushed so far (at least
    /// [`Self::next_partner_frames`]; later ones are not looked at: the hop is causal).
    pub fn hop(
        &mut self,
        text: &[f32],
        options: &SamplerOptions,
        rng: &mut Rng,
    ) -> Result<HopResult, ModelError> {
        if self.finished() {
            return Err(ModelError::InvalidConfig {
                field: "hop",
                reason: "the reaction has committed all its steps".into(),
            });
        }
        let d = VqVaeConfig::TIME_DOWNSAMPLE;
        let want = self.next_partner_frames();
        if self.partner_frames() < want {
            return Err(ModelError::InvalidConfig {
                field: "partner",
                reason: format!(
                    "the hop after step {} needs the partner's first {want} frames, got {}",
                    self.committed,
                    self.partner_frames()
                ),
            });
        }
        let mut now = (want - 1) / d;
        if self.catch_up && self.committed > 0 {
            // Behind the partner (a slow hop): decide from the newest frames, committing the
            // missed steps in this hop, as far as the window still reaches back to them.
            let newest = self.capped((self.partner_frames() - 1) / d);
            let reach = self.committed + self.window - self.hop - self.horizon;
            now = now.max(newest.min(reach));
        }
        let m = self.model;
        let j = m.latent_joints();
        let frame = match self.frame {
            Some(f) => f,
            None => {
                let f = Canonicalisation::of_person(&self.partner_motion(self.partner_base, want)?);
                self.frame = Some(f);
                f
            }
        };
        let target = self.capped(now + self.hop);
        let end = self.capped((target + self.horizon).max(self.window));
        let start = end.saturating_sub(self.window);
        // The partner's tokens the window uses are those of steps `start..now` (later steps hold
        // step `now - 1`). Each hop encodes only the frames those steps see: from the encoder's
        // reach before the window's first known step up to now. That stretch's tokens equal
        // those of an encoding of the whole history (`encoder_reach_frames`; tested in
        // `tests/online_reaction.rs`), and a hop costs the same after an hour as after ten
        // seconds.
        let first_used = start.min(now.saturating_sub(1));
        let margin = m.config.vq.encoder_reach_frames().div_ceil(d);
        let lo = first_used
            .saturating_sub(margin)
            .max(self.partner_base.div_ceil(d));
        let encode_started = std::time::Instant::now();
        let stretch = self.partner_motion(lo * d, now * d + 1)?;
        // `tokens_in_frame`, with the features kept: the contact guidance reads the newest.
        let stretch_features = encode_in_frame(&stretch, &frame)?;
        let known_partner = m.encode_tokens(&m.normalise(&stretch_features))?;
        let encode_ms = encode_started.elapsed().as_secs_f64() * 1e3;
        // Room for the window's steps, and nothing kept from before it.
        let held_end = self.own_base + self.own.len() / j.max(1);
        for _ in held_end..end {
            for _ in 0..j {
                self.own.push_back(0);
                self.estimate.push_back(None);
            }
        }
        let mut partner_win = Vec::with_capacity((end - start) * j);
        let mut own_win = Vec::with_capacity((end - start) * j);
        for t in start..end {
            let src = t.min(now - 1) - lo;
            partner_win.extend_from_slice(&known_partner[src * j..(src + 1) * j]);
            for k in 0..j {
                own_win.push(self.own_token(t, k));
            }
        }
        if self.anticipation && end > now {
            partner_win =
                self.anticipate(&partner_win, &own_win, start, now, text, options, rng)?;
        }
        let (filled, candidates, kept_reach) = match &self.contact {
            Some(g) if target > self.committed.max(start) => {
                // The partner's newest known pose, held over the steps this hop commits, in
                // the frame the window decodes in.
                let newest = stretch_features
                    .last()
                    .copied()
                    .ok_or(ModelError::ShapeMismatch {
                        what: "the partner's known frames",
                        expected: 1,
                        got: 0,
                    })?;
                let (f0, f1) = (
                    (self.committed.max(start) - start) * d,
                    (target - start) * d,
                );
                let held = vec![newest; f1 - f0];
                let mut best: Option<(Vec<u32>, Reach)> = None;
                for _ in 0..g.candidates {
                    let candidate =
                        m.infill_reaction(&partner_win, &own_win, text, options, rng)?;
                    let feats = m.decode_features(&candidate)?;
                    let new = feats.get(f0..f1).ok_or(ModelError::ShapeMismatch {
                        what: "a candidate window's decoded frames",
                        expected: f1,
                        got: feats.len(),
                    })?;
                    let r = crate::pipeline::reach_of(g.kind, &g.caption, &held, new)?;
                    if best.as_ref().is_none_or(|(_, b)| r.cost() < b.cost()) {
                        best = Some((candidate, r));
                    }
                }
                let (filled, r) = best.ok_or(ModelError::ShapeMismatch {
                    what: "contact candidates",
                    expected: g.candidates,
                    got: 0,
                })?;
                (filled, g.candidates, Some(r))
            }
            _ => (
                m.infill_reaction(&partner_win, &own_win, text, options, rng)?,
                1,
                None,
            ),
        };
        for t in start..end {
            let w = t - start;
            let row = (t - self.own_base) * j;
            for k in 0..j {
                let f = filled[w * j + k];
                if t >= self.committed && t < target {
                    self.own[row + k] = f;
                    self.estimate[row + k] = None;
                } else if t >= target {
                    self.estimate[row + k] = Some(f);
                }
            }
        }
        let mut tokens = Vec::with_capacity((end - start) * j);
        for t in start..end {
            let row = (t - self.own_base) * j;
            for k in 0..j {
                tokens.push(if t < target {
                    self.own[row + k]
                } else {
                    self.estimate[row + k].unwrap_or(filled[(t - start) * j + k])
                });
            }
        }
        let done = self.committed..target;
        self.committed = target;
        // Forget the steps the next window cannot reach.
        let next_start = (self
            .capped(self.committed + self.hop + self.horizon)
            .max(self.window))
        .saturating_sub(self.window);
        while self.own_base < next_start.min(self.committed) {
            for _ in 0..j {
                self.own.pop_front();
                self.estimate.pop_front();
            }
            self.own_base += 1;
        }
        Ok(HopResult {
            committed: done,
            window: start..end,
            tokens,
            now,
            partner_tokens: partner_win,
            encode_ms,
            candidates,
            reach: kept_reach,
        })
    }

    /// The partner's window with its steps from `now` on generated: its known steps clamped,
    /// the robot's window as the source (where the robot's tokens are not known yet, its last
    /// committed step held, or before any, the partner's own).
    #[allow(clippy::too_many_arguments)]
    fn anticipate(
        &self,
        partner_win: &[u32],
        own_win: &[OwnToken],
        start: usize,
        now: usize,
        text: &[f32],
        options: &SamplerOptions,
        rng: &mut Rng,
    ) -> Result<Vec<u32>, ModelError> {
        let j = self.model.latent_joints();
        let last_committed: Option<Vec<u32>> = (self.committed > self.own_base).then(|| {
            let row = (self.committed - 1 - self.own_base) * j;
            (0..j).map(|k| self.own[row + k]).collect()
        });
        let source: Vec<u32> = own_win
            .iter()
            .enumerate()
            .map(|(i, o)| match *o {
                OwnToken::Executed(t) | OwnToken::Estimated(t) => t,
                OwnToken::Unknown => last_committed
                    .as_ref()
                    .map_or(partner_win[i], |row| row[i % j]),
            })
            .collect();
        let partner_own: Vec<OwnToken> = partner_win
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                if start + i / j < now {
                    OwnToken::Executed(t)
                } else {
                    OwnToken::Unknown
                }
            })
            .collect();
        self.model
            .infill_reaction(&source, &partner_own, text, options, rng)
    }
}

/// The online reaction to a partner whose motion is given as a growing prefix (the evaluation
/// protocol's view): a [`StreamingReaction`] without horizon that is fed the prefix's new
/// frames each hop, so the evaluation runs the daemon's streaming code.
#[derive(Debug)]
pub struct OnlineReaction<'m> {
    inner: StreamingReaction<'m>,
    /// Every committed token (the evaluation decodes the whole reaction at the end).
    all: Vec<u32>,
}

impl<'m> OnlineReaction<'m> {
    /// A reaction that starts now; `limit_frames`: stop at this many frames (a clip of known
    /// length), `None` for an open-ended run.
    pub fn new(
        model: &'m SymoflowModel,
        config: OnlineReactionConfig,
        limit_frames: Option<usize>,
    ) -> Result<Self, ModelError> {
        Ok(Self {
            inner: StreamingReaction::new(model, config, 0, limit_frames)?,
            all: Vec::new(),
        })
    }

    /// Latent steps of the robot committed so far.
    pub fn committed_steps(&self) -> usize {
        self.inner.committed_steps()
    }

    /// The robot's committed tokens (`committed_steps() x j`).
    pub fn committed_tokens(&self) -> &[u32] {
        &self.all
    }

    /// Whether a bounded run has committed all its steps.
    pub fn finished(&self) -> bool {
        self.inner.finished()
    }

    /// The partner frames the next hop needs (see [`StreamingReaction::next_partner_frames`]).
    pub fn next_partner_frames(&self) -> usize {
        self.inner.next_partner_frames()
    }

    /// Generate the partner's unknown future inside each window too
    /// ([`StreamingReaction::with_anticipation`]).
    pub fn with_anticipation(mut self, on: bool) -> Self {
        self.inner = self.inner.with_anticipation(on);
        self
    }

    /// The streaming reaction underneath.
    pub fn streaming(&self) -> &StreamingReaction<'m> {
        &self.inner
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
        let want = self.next_partner_frames();
        if partner.frames().len() != want {
            return Err(ModelError::InvalidConfig {
                field: "partner",
                reason: format!(
                    "the hop after step {} needs the partner's first {want} frames, got {}",
                    self.committed_steps(),
                    partner.frames().len()
                ),
            });
        }
        for f in &partner.frames()[self.inner.partner_frames()..] {
            self.inner.push_partner(*f);
        }
        let r = self.inner.hop(text, options, rng)?;
        let j = self.inner.model().latent_joints();
        let w0 = r.window.start;
        for t in r.committed.clone() {
            let w = t - w0;
            self.all.extend_from_slice(&r.tokens[w * j..(w + 1) * j]);
        }
        Ok(r.committed)
    }
}

/// Where the robot's root goes: the rule that keeps the plan and the robot in agreement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RootPin {
    /// The reaction's root goes where the model sends it (a robot that walks).
    Free,
    /// A fixed base: every decoded frame is translated horizontally so its pelvis stays at
    /// `(x, z)` of the partner's world (the daemon: the robot's place, the origin of the robot
    /// frame; y is up).
    At { x: f32, z: f32 },
    /// A fixed base standing where the reaction's first decoded frame puts its pelvis (the
    /// evaluation, which has no robot place).
    AtFirst,
}

/// `f` translated horizontally so its pelvis is at `(x, z)`.
pub fn pin_root(f: &Frame, x: f32, z: f32) -> Frame {
    let mut out = *f;
    let (dx, dz) = (f.positions[0].x - x, f.positions[0].z - z);
    for p in &mut out.positions {
        p.x -= dx;
        p.z -= dz;
    }
    out
}

/// What one hop of an [`OnlineEngine`] produced.
#[derive(Debug, Clone)]
pub struct EngineHop {
    /// The stream's hop ([`StreamingReaction::hop`]).
    pub result: HopResult,
    /// Absolute frame of `frames[0]` (the window's first step, times 4).
    pub first_frame: usize,
    /// The window decoded to motion (pinned where the root is pinned).
    pub frames: Vec<Frame>,
    /// The tokens of the steps this hop committed as they are now held: re-encoded from the
    /// pinned frames where the root is pinned (what the robot executes, and what later
    /// windows clamp), the generated ones otherwise.
    pub committed_tokens: Vec<u32>,
    /// Wall-clock ms: the stream's hop (partner encode + sampling), decoding the window, and
    /// re-encoding the executed steps (pinned root only).
    pub infill_ms: f64,
    pub decode_ms: f64,
    pub reencode_ms: f64,
}

/// The daemon's reaction engine without its thread and clock: a [`StreamingReaction`] whose
/// every hop is decoded into motion, with the executed past kept in agreement with the
/// robot. Under a pinned root (a fixed base), the steps each hop commits are pinned, kept as
/// the executed past, **re-encoded from those pinned frames**, and put back in place of the
/// generated tokens, so the next window continues what the robot did rather than a walk it
/// could not make. `symoflow eval --task online-reaction` runs this same code.
#[derive(Debug)]
pub struct OnlineEngine<'m> {
    stream: StreamingReaction<'m>,
    pin: RootPin,
    anchor: Option<(f32, f32)>,
    /// Pinned frames of the committed steps, from absolute frame `executed_base` on.
    executed: VecDeque<Frame>,
    executed_base: usize,
}

impl<'m> OnlineEngine<'m> {
    /// The engine over `stream`.
    pub fn new(stream: StreamingReaction<'m>, pin: RootPin) -> Self {
        let anchor = match pin {
            RootPin::At { x, z } => Some((x, z)),
            RootPin::Free | RootPin::AtFirst => None,
        };
        Self {
            stream,
            pin,
            anchor,
            executed: VecDeque::new(),
            executed_base: 0,
        }
    }

    /// The streaming reaction underneath.
    pub fn stream(&self) -> &StreamingReaction<'m> {
        &self.stream
    }

    /// [`StreamingReaction::set_contact_guidance`] (a new prompt).
    pub fn set_contact_guidance(&mut self, caption: &str, candidates: usize) {
        self.stream.set_contact_guidance(caption, candidates);
    }

    /// Appends the partner's next frame.
    pub fn push_partner(&mut self, frame: Frame) {
        self.stream.push_partner(frame);
    }

    /// Whether the next hop can run.
    pub fn ready(&self) -> bool {
        self.stream.ready()
    }

    /// Whether a bounded run has committed all its steps.
    pub fn finished(&self) -> bool {
        self.stream.finished()
    }

    /// One hop, decoded.
    pub fn hop(
        &mut self,
        text: &[f32],
        options: &SamplerOptions,
        rng: &mut Rng,
    ) -> Result<EngineHop, ModelError> {
        let d = VqVaeConfig::TIME_DOWNSAMPLE;
        let t0 = std::time::Instant::now();
        let r = self.stream.hop(text, options, rng)?;
        let t1 = std::time::Instant::now();
        let m = self.stream.model();
        let frame = self
            .stream
            .canonical_frame()
            .ok_or(ModelError::InvalidConfig {
                field: "hop",
                reason: "no canonical frame after a hop".into(),
            })?;
        let feats = m.decode_features(&r.tokens)?;
        let decoded = decode_motion(&feats, &frame, self.stream.fps)?;
        let mut frames: Vec<Frame> = decoded.frames().to_vec();
        if self.pin != RootPin::Free {
            let (x, z) = *self.anchor.get_or_insert_with(|| {
                frames
                    .first()
                    .map_or((0.0, 0.0), |f| (f.positions[0].x, f.positions[0].z))
            });
            for f in &mut frames {
                *f = pin_root(f, x, z);
            }
        }
        let w0 = r.window.start * d;
        let (c0, c1) = (r.committed.start * d, r.committed.end * d);
        let mut reencode_s = 0.0;
        if self.pin != RootPin::Free && c1 > c0 {
            let te = std::time::Instant::now();
            if self.executed.is_empty() {
                self.executed_base = c0;
            }
            for k in c0.max(self.executed_base + self.executed.len())..c1 {
                if let Some(f) = frames.get(k - w0) {
                    self.executed.push_back(*f);
                }
            }
            let window_frames = self.stream.window * d;
            while self.executed.len() > window_frames + d {
                self.executed.pop_front();
                self.executed_base += 1;
            }
            // Whole steps ending at c1, + 1 frame for the velocities.
            let first = (c1 - self.executed.len().min(window_frames)).div_ceil(d) * d;
            let first = first.max(self.executed_base.div_ceil(d) * d);
            let mut stretch: Vec<Frame> = (first..c1)
                .filter_map(|k| self.executed.get(k - self.executed_base).copied())
                .collect();
            let next = frames.get(c1 - w0).copied().or(stretch.last().copied());
            if let Some(n) = next {
                stretch.push(n);
            }
            if stretch.len() > d {
                let tokens = m.tokens_in_frame(&Motion::new(self.stream.fps, stretch)?, &frame)?;
                let j = m.latent_joints();
                let from = r
                    .committed
                    .start
                    .max(first / d)
                    .max(self.stream.held_from());
                let skip = (from - first / d) * j;
                let upto = (r.committed.end - first / d) * j;
                if upto <= tokens.len() && skip < upto {
                    self.stream.replace_committed(from, &tokens[skip..upto])?;
                }
            }
            reencode_s = te.elapsed().as_secs_f64();
        }
        // The committed steps as now held (re-encoded where replaced), else as generated.
        let j = m.latent_joints();
        let held_from = self.stream.held_from();
        let held = self.stream.held_committed_tokens();
        let mut committed_tokens = Vec::with_capacity(r.committed.len() * j);
        for t in r.committed.clone() {
            let row = if t >= held_from {
                held.get((t - held_from) * j..(t - held_from + 1) * j)
            } else {
                None
            };
            let row = match row {
                Some(row) => row,
                None => r
                    .tokens
                    .get((t - r.window.start) * j..(t - r.window.start + 1) * j)
                    .ok_or(ModelError::ShapeMismatch {
                        what: "a hop's window tokens (covering its committed steps)",
                        expected: (t - r.window.start + 1) * j,
                        got: r.tokens.len(),
                    })?,
            };
            committed_tokens.extend_from_slice(row);
        }
        let t2 = std::time::Instant::now();
        Ok(EngineHop {
            first_frame: w0,
            frames,
            committed_tokens,
            infill_ms: (t1 - t0).as_secs_f64() * 1e3,
            decode_ms: ((t2 - t1).as_secs_f64() - reencode_s) * 1e3,
            reencode_ms: reencode_s * 1e3,
            result: r,
        })
    }
}
