//! The engine's output: a time-stamped, human-shaped reaction (SMPL-22 frames in the model
//! frame at the model's 30 fps), sampled at any control tick, and the crossfade from one plan
//! into the next.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use symoflow_motion::{Frame, NUM_JOINTS};

/// One plan: frame `k` is to be performed at `start + k * period` on the daemon's clock.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Increasing number of the plan (1 = the first).
    pub id: u64,
    /// Daemon time of `frames[0]`.
    pub start: Duration,
    /// Time between frames (1/30 s).
    pub period: Duration,
    /// The reaction, model frame (Y up, robot-centred).
    pub frames: Vec<Frame>,
    /// Daemon time the plan was published.
    pub published: Duration,
    /// How many of the frames are committed (the rest are estimates past the hop).
    pub committed_frames: usize,
}

impl Plan {
    /// A plan of `frames` at 30 fps from `start`, all committed, published at `start` (a
    /// motion played as a plan: the bench's and the tests').
    pub fn whole(id: u64, start: Duration, frames: Vec<Frame>) -> Self {
        Self {
            id,
            start,
            period: Duration::from_secs_f64(1.0 / 30.0),
            committed_frames: frames.len(),
            frames,
            published: start,
        }
    }

    /// Daemon time just after the last frame.
    pub fn end(&self) -> Duration {
        self.start + self.period * (self.frames.len().saturating_sub(1) as u32)
    }

    /// The frame at daemon time `t`: between frames `i` and `i + 1` the positions follow the
    /// Catmull-Rom spline through frames `i - 1 ..= i + 2` (ends repeated), the rotations a
    /// slerp; the first frame before the start, the last after the end. `None` for an empty
    /// plan.
    ///
    /// Why a spline: linear interpolation keeps the velocity constant over a frame and turns
    /// it at the frame boundary in a single control tick, an acceleration that grows with the
    /// control rate (at 500 Hz the supervisor's acceleration limit clipped almost every tick).
    /// The spline's velocity is continuous, so the acceleration a joint sees does not depend
    /// on how often it is sampled.
    pub fn sample(&self, t: Duration) -> Option<Frame> {
        let first = self.frames.first()?;
        if t <= self.start {
            return Some(*first);
        }
        let x = (t - self.start).as_secs_f64() / self.period.as_secs_f64();
        let i = x.floor() as usize;
        let n = self.frames.len();
        if i + 1 >= n {
            return self.frames.last().copied();
        }
        let w = (x - i as f64) as f32;
        let (p0, p1, p2, p3) = (
            &self.frames[i.saturating_sub(1)],
            &self.frames[i],
            &self.frames[i + 1],
            &self.frames[(i + 2).min(n - 1)],
        );
        let mut out = blend(p1, p2, w);
        for j in 0..NUM_JOINTS {
            out.positions[j] = catmull_rom(
                p0.positions[j],
                p1.positions[j],
                p2.positions[j],
                p3.positions[j],
                w.clamp(0.0, 1.0),
            );
        }
        Some(out)
    }

    /// Whether `t` is past the plan's last frame.
    pub fn is_past(&self, t: Duration) -> bool {
        t > self.end()
    }
}

/// The uniform Catmull-Rom spline through `p1` (w = 0) and `p2` (w = 1) with neighbours `p0`,
/// `p3`: its velocity at `p1` is `(p2 - p0) / 2` per frame, continuous across frames.
fn catmull_rom(
    p0: glam::Vec3,
    p1: glam::Vec3,
    p2: glam::Vec3,
    p3: glam::Vec3,
    w: f32,
) -> glam::Vec3 {
    let (w2, w3) = (w * w, w * w * w);
    0.5 * (2.0 * p1
        + (p2 - p0) * w
        + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * w2
        + (3.0 * p1 - p0 - 3.0 * p2 + p3) * w3)
}

/// `a` blended towards `b` by `w` in [0, 1].
pub fn blend(a: &Frame, b: &Frame, w: f32) -> Frame {
    let w = w.clamp(0.0, 1.0);
    let mut out = *a;
    for j in 0..NUM_JOINTS {
        out.positions[j] = a.positions[j].lerp(b.positions[j], w);
        out.rotations[j] = a.rotations[j].slerp(b.rotations[j], w).normalize();
    }
    out
}

/// Where the engine publishes and the control loop picks up the newest plan: the control loop
/// never waits for the engine (a `try_lock` that fails keeps the plan it has).
#[derive(Debug, Clone, Default)]
pub struct PlanSlot {
    inner: Arc<Mutex<Option<Arc<Plan>>>>,
}

impl PlanSlot {
    pub fn new() -> Self {
        Self::default()
    }

    /// Publishes a plan (replaces the previous one).
    pub fn publish(&self, plan: Plan) {
        let mut g = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        *g = Some(Arc::new(plan));
    }

    /// The newest plan, if any, without blocking (None also when the engine holds the lock).
    pub fn try_latest(&self) -> Option<Arc<Plan>> {
        self.inner.try_lock().ok().and_then(|g| g.clone())
    }
}

/// Follows the newest plan with a crossfade: when a new plan arrives at `t0`, the output
/// blends from the previous plan into the new one over `crossfade` (cosine in time), so
/// targets never jump at a plan change.
#[derive(Debug, Clone)]
pub struct PlanFollower {
    crossfade: Duration,
    current: Option<Arc<Plan>>,
    previous: Option<(Arc<Plan>, Duration)>,
    /// Plans taken over so far.
    pub plans_taken: u64,
}

impl PlanFollower {
    pub fn new(crossfade: Duration) -> Self {
        Self {
            crossfade,
            current: None,
            previous: None,
            plans_taken: 0,
        }
    }

    /// Takes `plan` if it is newer than the current one; `now` starts its crossfade.
    pub fn offer(&mut self, plan: &Arc<Plan>, now: Duration) {
        if self.current.as_ref().is_some_and(|c| c.id >= plan.id) {
            return;
        }
        if let Some(c) = self.current.take() {
            self.previous = Some((c, now));
        }
        self.current = Some(plan.clone());
        self.plans_taken += 1;
    }

    /// Whether any plan has arrived.
    pub fn has_plan(&self) -> bool {
        self.current.is_some()
    }

    /// Whether `t` is past the current plan's end (the robot holds its last frame).
    pub fn starved(&self, t: Duration) -> bool {
        self.current.as_ref().is_some_and(|c| c.is_past(t))
    }

    /// How long `t` is past the current plan's end (None: not past it, or no plan).
    pub fn starved_for(&self, t: Duration) -> Option<Duration> {
        let c = self.current.as_ref()?;
        c.is_past(t).then(|| t.saturating_sub(c.end()))
    }

    /// The frame to perform at `t`.
    pub fn sample(&mut self, t: Duration) -> Option<Frame> {
        let new = self.current.as_ref()?.sample(t)?;
        let Some((old, since)) = &self.previous else {
            return Some(new);
        };
        let elapsed = t.saturating_sub(*since);
        if self.crossfade.is_zero() || elapsed >= self.crossfade {
            self.previous = None;
            return Some(new);
        }
        let s = elapsed.as_secs_f64() / self.crossfade.as_secs_f64();
        let w = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
        let old = old.sample(t)?;
        Some(blend(&old, &new, w as f32))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use glam::{Quat, Vec3};

    fn frame(x: f32) -> Frame {
        Frame {
            positions: [Vec3::new(x, 1.0, 0.0); NUM_JOINTS],
            rotations: [Quat::IDENTITY; NUM_JOINTS],
        }
    }

    fn plan(id: u64, start_ms: u64, xs: &[f32]) -> Arc<Plan> {
        Arc::new(Plan {
            id,
            start: Duration::from_millis(start_ms),
            period: Duration::from_millis(100),
            frames: xs.iter().map(|&x| frame(x)).collect(),
            published: Duration::from_millis(start_ms),
            committed_frames: xs.len(),
        })
    }

    #[test]
    fn sample_interpolates_and_holds_at_the_ends() {
        let p = plan(1, 1000, &[0.0, 1.0, 3.0]);
        assert_eq!(
            p.sample(Duration::from_millis(0)).unwrap().positions[0].x,
            0.0
        );
        // Half way from 1 to 3, on the spline through 0, 1, 3, 3 (the end repeated).
        let mid = p.sample(Duration::from_millis(1150)).unwrap().positions[0].x;
        assert!((mid - 2.0625).abs() < 1e-5, "{mid}");
        assert_eq!(
            p.sample(Duration::from_secs(5)).unwrap().positions[0].x,
            3.0
        );
        assert!(p.is_past(Duration::from_millis(1201)));
        assert!(!p.is_past(Duration::from_millis(1200)));
    }

    #[test]
    fn the_acceleration_of_a_sampled_plan_does_not_grow_with_the_control_rate() {
        // A ramp with corners: still, 1 per frame, still again (frames 100 ms apart).
        let p = plan(1, 0, &[0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 4.0, 4.0]);
        let x = |ms: f64| {
            p.sample(Duration::from_secs_f64(ms / 1e3))
                .unwrap()
                .positions[0]
                .x as f64
        };
        // Through every frame at its time.
        for (k, want) in [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 4.0, 4.0]
            .iter()
            .enumerate()
        {
            assert!((x(100.0 * k as f64) - want).abs() < 1e-5, "frame {k}");
        }
        let peak_acc = |dt_ms: f64| {
            let mut peak = 0.0f64;
            let mut t = dt_ms;
            while t < 800.0 - dt_ms {
                let a = (x(t + dt_ms) - 2.0 * x(t) + x(t - dt_ms)) / (dt_ms / 1e3).powi(2);
                peak = peak.max(a.abs());
                t += dt_ms;
            }
            peak
        };
        let (at_100hz, at_500hz) = (peak_acc(10.0), peak_acc(2.0));
        // Linear interpolation: a corner turns 10 m/s in one tick, 1000 m/s^2 at 100 Hz and
        // 5000 at 500 Hz. The spline: about 200 m/s^2 (10 m/s over half a frame) at any rate.
        assert!(
            at_500hz < 250.0 && at_100hz < 250.0,
            "{at_100hz} {at_500hz}"
        );
        assert!(at_500hz < at_100hz * 1.2, "{at_100hz} {at_500hz}");
    }

    #[test]
    fn crossfade_has_no_jump_at_a_plan_change() {
        let mut f = PlanFollower::new(Duration::from_millis(200));
        f.offer(&plan(1, 0, &[0.0; 30]), Duration::ZERO);
        let t0 = Duration::from_millis(500);
        let before = f.sample(t0).unwrap().positions[0].x;
        // The new plan is 1 m away from the old one.
        f.offer(&plan(2, 0, &[1.0; 30]), t0);
        let mut last = before;
        let mut max_step = 0.0f32;
        for ms in (500..=800).step_by(10) {
            let x = f.sample(Duration::from_millis(ms)).unwrap().positions[0].x;
            max_step = max_step.max((x - last).abs());
            last = x;
        }
        assert_eq!(last, 1.0);
        // 1 m over 200 ms in 10 ms ticks, cosine: at most pi/2 * 1 m * 10/200 per tick.
        assert!(max_step < 0.08, "{max_step}");
        // An older plan is ignored.
        f.offer(&plan(1, 0, &[5.0; 30]), Duration::from_millis(900));
        assert_eq!(
            f.sample(Duration::from_millis(900)).unwrap().positions[0].x,
            1.0
        );
    }
}
