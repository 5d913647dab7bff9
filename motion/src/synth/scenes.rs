//! The interaction scripts: for each class, the actor's action and the reactor's causally
//! delayed reaction as per-frame [`PoseSpec`]s, posed by the rig.
//!
//! Scene frame: the actor A stands at the origin facing +Z, the reactor B at `(0, 0, d)`
//! facing -Z; the caller turns and moves the whole scene afterwards. Times are seconds; `cue`
//! is when A's action starts (the first frame A departs from idle), `onset` when B's reaction
//! starts. Nothing B does before `onset` depends on the action.

use std::f32::consts::{PI, TAU};

use glam::{Quat, Vec2, Vec3};

use super::Hand;
use super::InteractionClass;
use super::contact::ContactRule;
use super::rig::{ArmPose, Body, FootPose, LEFT, PoseSpec, RIGHT, minjerk, pulse, ramp, side_sign};
use crate::motion::Frame;
use crate::rng::Rng;

pub(crate) const FPS: f32 = 30.0;
pub(crate) const MIN_FRAMES: usize = 90;
pub(crate) const MAX_FRAMES: usize = 240;
/// Arm reach used for targets that must be met exactly (fraction of the arm length).
const REACH: f32 = 0.93;

/// Small always-on motion so that no one stands frozen.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Idle {
    breath_hz: f32,
    breath_phase: f32,
    breath_amp: f32,
    sway_hz: f32,
    sway_phase: f32,
    sway_amp: f32,
    /// Fore-aft sway, slower and smaller than the lateral one.
    rock_hz: f32,
    rock_phase: f32,
    rock_amp: f32,
    look_hz: f32,
    look_phase: f32,
    look_amp: f32,
}

impl Idle {
    pub fn sample(rng: &mut Rng) -> Self {
        Self {
            breath_hz: rng.range(0.2, 0.33),
            breath_phase: rng.range(0.0, TAU),
            breath_amp: rng.range(0.012, 0.025),
            sway_hz: rng.range(0.08, 0.2),
            sway_phase: rng.range(0.0, TAU),
            sway_amp: rng.range(0.008, 0.02),
            rock_hz: rng.range(0.05, 0.12),
            rock_phase: rng.range(0.0, TAU),
            rock_amp: rng.range(0.005, 0.012),
            look_hz: rng.range(0.1, 0.25),
            look_phase: rng.range(0.0, TAU),
            look_amp: rng.range(0.02, 0.06),
        }
    }
}

/// Everything random about a clip's script, drawn before the script runs so that a retry at
/// a larger distance replays the same choices.
#[derive(Debug, Clone)]
pub(crate) struct Params {
    pub class: InteractionClass,
    pub cue: usize,
    pub delay: usize,
    /// Duration multiplier (> 1 is slower).
    pub speed: f32,
    /// Amplitude multiplier.
    pub amp: f32,
    pub hand: Hand,
    pub reactor_hand: Hand,
    pub side: Hand,
    /// Initial pelvis distance the script starts from (m).
    pub distance: f32,
    /// Added to the distance when a previous attempt interpenetrated.
    pub extra_gap: f32,
    /// Seconds of settling after the interaction.
    pub tail_s: f32,
    /// Seed of the script's own draws.
    pub script_seed: u64,
}

impl Params {
    pub fn sample(class: InteractionClass, rng: &mut Rng) -> Self {
        use InteractionClass as C;
        let hand = if rng.bool(0.7) {
            Hand::Right
        } else {
            Hand::Left
        };
        let other = |h: Hand| {
            if h == Hand::Right {
                Hand::Left
            } else {
                Hand::Right
            }
        };
        let (hand, reactor_hand, side) = match class {
            C::Handshake => (hand, hand, Hand::None),
            C::HighFive => (hand, other(hand), Hand::None),
            C::WaveBack => (
                hand,
                if rng.bool(0.7) {
                    Hand::Right
                } else {
                    Hand::Left
                },
                Hand::None,
            ),
            C::BowBack | C::Hug | C::ApproachStop => (Hand::None, Hand::None, Hand::None),
            C::PushStumble => (
                if rng.bool(0.4) { Hand::Both } else { hand },
                Hand::None,
                Hand::None,
            ),
            C::PunchDodge => (hand, Hand::None, Hand::None),
            C::HandOver => (
                hand,
                if rng.bool(0.7) { hand } else { other(hand) },
                Hand::None,
            ),
            C::PointLook => (hand, Hand::None, hand),
            C::FollowStep => (
                Hand::None,
                Hand::None,
                if rng.bool(0.5) {
                    Hand::Left
                } else {
                    Hand::Right
                },
            ),
            C::ClapTogether => (Hand::Both, Hand::Both, Hand::None),
        };
        let distance = match class {
            C::Handshake => rng.range(0.8, 1.0),
            C::HighFive => rng.range(0.8, 1.0),
            C::WaveBack => rng.range(1.6, 2.6),
            C::BowBack => rng.range(1.5, 2.2),
            C::Hug => rng.range(0.55, 0.75),
            C::PushStumble => rng.range(0.62, 0.78),
            C::PunchDodge => rng.range(0.72, 0.88),
            C::HandOver => rng.range(0.85, 1.1),
            C::PointLook => rng.range(1.0, 1.8),
            C::FollowStep => rng.range(1.0, 1.6),
            C::ClapTogether => rng.range(0.6, 0.78),
            C::ApproachStop => rng.range(0.95, 1.3),
        };
        Self {
            class,
            cue: 12 + rng.below(34),
            // 5..=12 frames at 30 fps: 167-400 ms.
            delay: 5 + rng.below(8),
            speed: rng.range(0.8, 1.25),
            amp: rng.range(0.8, 1.2),
            hand,
            reactor_hand,
            side,
            distance,
            extra_gap: 0.0,
            tail_s: rng.range(0.3, 1.3),
            script_seed: rng.next_u64(),
        }
    }
    fn t_cue(&self) -> f32 {
        self.cue as f32 / FPS
    }
    fn t_onset(&self) -> f32 {
        (self.cue + self.delay) as f32 / FPS
    }
}

/// A scripted clip in the scene frame.
#[derive(Debug, Clone)]
pub(crate) struct Scene {
    pub a: Vec<Frame>,
    pub b: Vec<Frame>,
    /// The interaction's moment: hands meet, punch extended, deepest bow, steps done.
    pub key_frame: usize,
    pub rule: ContactRule,
}

/// A channel of the locomotion plan.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Channel {
    Pelvis,
    Foot(usize),
}

#[derive(Debug, Clone, Copy)]
struct Move {
    t0: f32,
    dur: f32,
    channel: Channel,
    to: Vec3,
    to_yaw: f32,
    lift: f32,
}

/// Pelvis and feet placements over time: feet stay planted except during their own moves.
#[derive(Debug, Clone)]
struct Loco {
    pelvis: Vec3,
    yaw: f32,
    feet: [Vec3; 2],
    foot_yaw: [f32; 2],
    moves: Vec<Move>,
    /// End state of every channel after the moves so far: pelvis, left, right.
    end: [(Vec3, f32); 3],
}

fn channel_index(c: Channel) -> usize {
    match c {
        Channel::Pelvis => 0,
        Channel::Foot(k) => 1 + k,
    }
}

fn stance(body: &Body, pelvis: Vec3, yaw: f32) -> [Vec3; 2] {
    let r = Quat::from_rotation_y(yaw);
    [LEFT, RIGHT].map(|k| pelvis + r * Vec3::new(side_sign(k) * 0.085 * body.scale, 0.0, -0.02))
}

impl Loco {
    fn standing(body: &Body, pelvis: Vec3, yaw: f32) -> Self {
        let feet = stance(body, pelvis, yaw);
        Self {
            pelvis,
            yaw,
            feet,
            foot_yaw: [yaw; 2],
            moves: Vec::new(),
            end: [(pelvis, yaw), (feet[0], yaw), (feet[1], yaw)],
        }
    }

    fn push(&mut self, channel: Channel, t0: f32, dur: f32, to: Vec3, to_yaw: f32, lift: f32) {
        self.moves.push(Move {
            t0,
            dur,
            channel,
            to,
            to_yaw,
            lift,
        });
        self.end[channel_index(channel)] = (to, to_yaw);
    }

    /// Walk `delta` (world) in `steps` alternating steps starting with foot `first`; the last
    /// step brings the trailing foot beside the leading one.
    fn walk(
        &mut self,
        body: &Body,
        t0: f32,
        step_dur: f32,
        steps: usize,
        delta: Vec3,
        first: usize,
    ) {
        let steps = steps.max(2);
        let (p0, yaw) = self.end[0];
        let p1 = p0 + delta;
        self.push(Channel::Pelvis, t0, step_dur * steps as f32, p1, yaw, 0.0);
        let mut side = first;
        for i in 0..steps {
            let f = ((i + 1) as f32 / (steps - 1) as f32).min(1.0);
            let target = stance(body, p0 + delta * f, yaw)[side];
            let ts = t0 + i as f32 * step_dur + 0.05 * step_dur;
            self.push(
                Channel::Foot(side),
                ts,
                0.9 * step_dur,
                target,
                yaw,
                0.06 * body.scale,
            );
            side = 1 - side;
        }
    }

    /// Pelvis, heading and both feet (y = lift) at time `t`.
    fn at(&self, t: f32) -> (Vec3, f32, [FootPose; 2]) {
        let mut st = [
            (self.pelvis, self.yaw, 0.0f32),
            (self.feet[0], self.foot_yaw[0], 0.0),
            (self.feet[1], self.foot_yaw[1], 0.0),
        ];
        for m in &self.moves {
            if t <= m.t0 {
                continue;
            }
            let i = channel_index(m.channel);
            let u = ((t - m.t0) / m.dur).clamp(0.0, 1.0);
            let s = minjerk(u);
            let (p, y, _) = st[i];
            let lift = if u < 1.0 {
                m.lift * (PI * u).sin()
            } else {
                0.0
            };
            st[i] = (p.lerp(m.to, s), y + (m.to_yaw - y) * s, lift);
        }
        let feet = [1, 2].map(|i| FootPose {
            pos: Vec3::new(st[i].0.x, st[i].2, st[i].0.z),
            yaw: st[i].1,
        });
        (st[0].0, st[0].1, feet)
    }
}

/// One person of a scene.
#[derive(Debug, Clone)]
struct Person {
    body: Body,
    idle: Idle,
    loco: Loco,
}

impl Person {
    fn new(body: &Body, idle: &Idle, pelvis: Vec3, yaw: f32) -> Self {
        Self {
            body: body.clone(),
            idle: *idle,
            loco: Loco::standing(body, pelvis, yaw),
        }
    }

    /// Body-frame direction at the start heading, in the world.
    fn dir(&self, v: Vec3) -> Vec3 {
        Quat::from_rotation_y(self.loco.yaw) * v
    }

    /// Idle standing (or walking) pose at time `t`.
    fn base(&self, t: f32) -> PoseSpec {
        let (pelvis, yaw, feet) = self.loco.at(t);
        let i = &self.idle;
        let heading = Quat::from_rotation_y(yaw);
        let sway = i.sway_amp * (TAU * i.sway_hz * t + i.sway_phase).sin();
        let rock = i.rock_amp * (TAU * i.rock_hz * t + i.rock_phase).sin();
        let breath = i.breath_amp * (TAU * i.breath_hz * t + i.breath_phase).sin();
        let look = i.look_amp * (TAU * i.look_hz * t + i.look_phase).sin();
        let nod = 0.5 * i.look_amp * (TAU * 1.3 * i.look_hz * t + 2.0 * i.look_phase).sin();
        PoseSpec {
            pelvis: pelvis + heading * Vec3::new(sway, 0.0, rock) * self.body.scale,
            yaw,
            hip_tilt: Vec2::new(0.0, -0.5 * sway),
            spine: Vec3::new(breath, 0.0, 0.0),
            neck: Vec3::new(nod, look, 0.0),
            feet,
            arms: [ArmPose::RELAXED; 2],
        }
    }

    /// Shoulders of the pose at `t` after `tweak`.
    fn shoulders(&self, t: f32, tweak: impl Fn(&mut PoseSpec)) -> [Vec3; 2] {
        let mut s = self.base(t);
        tweak(&mut s);
        self.body.shoulders(&s)
    }

    fn render(&self, frames: usize, f: impl Fn(f32, &mut PoseSpec)) -> Vec<Frame> {
        (0..frames)
            .map(|i| {
                let t = i as f32 / FPS;
                let mut s = self.base(t);
                f(t, &mut s);
                self.body.pose(&s)
            })
            .collect()
    }
}

/// A keyframed wrist path; keys of weight 0 mean the relaxed arm.
#[derive(Debug, Clone, Default)]
struct ArmPath {
    keys: Vec<(f32, Vec3, f32, Vec3)>,
}

impl ArmPath {
    fn rest(mut self, t: f32) -> Self {
        self.keys.push((t, Vec3::ZERO, 0.0, Vec3::NEG_Y));
        self
    }
    fn to(mut self, t: f32, target: Vec3, pole: Vec3) -> Self {
        self.keys.push((t, target, 1.0, pole));
        self
    }
    /// Relaxed keys take the target of a neighbouring active key, so blends move in a
    /// straight line from the hanging hand.
    fn done(mut self) -> Self {
        let n = self.keys.len();
        for i in 0..n {
            if self.keys[i].2 == 0.0 {
                let next = (i + 1..n).find(|&j| self.keys[j].2 > 0.0);
                let prev = (0..i).rev().find(|&j| self.keys[j].2 > 0.0);
                if let Some(j) = next.or(prev) {
                    self.keys[i].1 = self.keys[j].1;
                    self.keys[i].3 = self.keys[j].3;
                }
            }
        }
        self
    }
    fn apply(&self, t: f32, arm: &mut ArmPose) {
        let Some(first) = self.keys.first() else {
            return;
        };
        let mut cur = (first.1, first.2, first.3);
        for w in self.keys.windows(2) {
            let (a, b) = (w[0], w[1]);
            if t >= b.0 {
                cur = (b.1, b.2, b.3);
            } else if t > a.0 {
                let s = minjerk((t - a.0) / (b.0 - a.0).max(1e-6));
                cur = (a.1.lerp(b.1, s), a.2 + (b.2 - a.2) * s, a.3.lerp(b.3, s));
                break;
            } else {
                break;
            }
        }
        arm.target = cur.0;
        arm.weight = cur.1;
        arm.pole = cur.2;
    }
}

fn frames_for(end_s: f32, p: &Params) -> usize {
    (((end_s + p.tail_s) * FPS).ceil() as usize).clamp(MIN_FRAMES, MAX_FRAMES)
}

fn frame_of(t: f32) -> usize {
    (t * FPS).ceil() as usize
}

/// The largest distance `<= d0` (down to `d_min`) at which every target of `targets(d, A's
/// shoulders, B's shoulders)` is within reach; targets are (person 0/1, side, point).
fn fit_reach(
    a: &Person,
    b_at_origin: &Person,
    lean: (f32, f32),
    d0: f32,
    d_min: f32,
    targets: impl Fn(f32, [Vec3; 2], [Vec3; 2]) -> Vec<(usize, usize, Vec3)>,
) -> f32 {
    let sa = a.shoulders(0.0, |s| s.spine.x += lean.0);
    let sb0 = b_at_origin.shoulders(0.0, |s| s.spine.x += lean.1);
    let arm = [a.body.arm_len, b_at_origin.body.arm_len];
    let mut d = d0;
    while d > d_min {
        let sb = sb0.map(|s| s + Vec3::new(0.0, 0.0, d));
        let ok = targets(d, sa, sb).iter().all(|&(who, side, t)| {
            let s = if who == 0 { sa[side] } else { sb[side] };
            (t - s).length() <= REACH * arm[who][side]
        });
        if ok {
            return d;
        }
        d -= 0.015;
    }
    d_min
}

/// Scene-x sign of a body side for A (facing +Z: left = +X) and B (facing -Z: left = -X).
fn scene_x(person: usize, side: usize) -> f32 {
    if person == 0 {
        side_sign(side)
    } else {
        -side_sign(side)
    }
}

fn side_of(h: Hand) -> usize {
    if h == Hand::Left { LEFT } else { RIGHT }
}

/// Build the scene of a class.
pub(crate) fn build(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2]) -> Scene {
    use InteractionClass as C;
    let mut rng = Rng::new(p.script_seed);
    match p.class {
        C::Handshake => meet_hands(p, bodies, idles, &mut rng, MeetKind::Shake),
        C::HandOver => meet_hands(p, bodies, idles, &mut rng, MeetKind::Give),
        C::HighFive => high_five(p, bodies, idles, &mut rng),
        C::WaveBack => wave_back(p, bodies, idles, &mut rng),
        C::BowBack => bow_back(p, bodies, idles, &mut rng),
        C::Hug => hug(p, bodies, idles, &mut rng),
        C::PushStumble => push(p, bodies, idles, &mut rng),
        C::PunchDodge => punch(p, bodies, idles, &mut rng),
        C::PointLook => point_look(p, bodies, idles, &mut rng),
        C::FollowStep => follow_step(p, bodies, idles, &mut rng),
        C::ClapTogether => clap(p, bodies, idles, &mut rng),
        C::ApproachStop => approach(p, bodies, idles, &mut rng),
    }
}

fn pair(bodies: &[Body; 2], idles: &[Idle; 2], d: f32) -> (Person, Person) {
    (
        Person::new(&bodies[0], &idles[0], Vec3::ZERO, 0.0),
        Person::new(&bodies[1], &idles[1], Vec3::new(0.0, 0.0, d), PI),
    )
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum MeetKind {
    Shake,
    Give,
}

/// Handshake and hand-over: A's hand goes to a meeting point, B's hand meets it.
fn meet_hands(
    p: &Params,
    bodies: &[Body; 2],
    idles: &[Idle; 2],
    rng: &mut Rng,
    kind: MeetKind,
) -> Scene {
    let k = p.speed;
    let (sa, sb) = (side_of(p.hand), side_of(p.reactor_hand));
    let lean = 0.1;
    let drop = if kind == MeetKind::Shake { 0.32 } else { 0.38 };
    let (a0, b0) = pair(bodies, idles, 0.0);
    let gap = if kind == MeetKind::Shake { 0.035 } else { 0.04 };
    let meet = move |d: f32, sa_: [Vec3; 2], sb_: [Vec3; 2]| -> (Vec3, Vec3, Vec3) {
        let s = 0.5 * (bodies[0].scale + bodies[1].scale);
        // Between the two shoulder heights, so that a tall and a short person both reach.
        let mut m = 0.5 * (sa_[sa] + sb_[sb]);
        m.y -= drop * s;
        let _ = d;
        let ta = m - Vec3::Z * gap + Vec3::X * scene_x(0, sa) * 0.015;
        let mut tb = m + Vec3::Z * gap + Vec3::X * scene_x(1, sb) * 0.015;
        if kind == MeetKind::Give {
            tb.y += 0.03;
        }
        (m, ta, tb)
    };
    let d = fit_reach(&a0, &b0, (lean, lean), p.distance, 0.55, |d, x, y| {
        let (_, ta, tb) = meet(d, x, y);
        vec![(0, sa, ta), (1, sb, tb)]
    }) + p.extra_gap;
    let (a, b) = pair(bodies, idles, d);
    let sh_a = a.shoulders(0.0, |s| s.spine.x += lean);
    let sh_b = b.shoulders(0.0, |s| s.spine.x += lean);
    let (_, ta, tb) = meet(d, sh_a, sh_b);
    let (tc, tr) = (p.t_cue(), p.t_onset());
    let dur_a = rng.range(0.6, 0.85) * k;
    // B arrives after A's hand is there (for a hand-over: A offers first).
    let dur_b = (rng.range(0.55, 0.8) * k).max(tc + dur_a - tr + 0.1);
    let t_meet = (tc + dur_a).max(tr + dur_b);
    // Poles point back and out: every target is in front, so the elbow plane never flips.
    let pole_a = a.dir(Vec3::new(side_sign(sa) * 0.6, -0.6, -0.7));
    let pole_b = b.dir(Vec3::new(side_sign(sb) * 0.6, -0.6, -0.7));

    match kind {
        MeetKind::Shake => {
            let pumps = 2.0 + rng.below(2) as f32;
            let hz = rng.range(2.0, 2.8) / k.sqrt();
            let pump_amp = rng.range(0.025, 0.045) * p.amp;
            let t_rel = t_meet + pumps / hz + 0.1;
            let fall = rng.range(0.55, 0.8) * k;
            let n = frames_for(t_rel + fall, p);
            let pump = move |t: f32| {
                let t_end = t_meet + pumps / hz;
                if t > t_meet && t < t_end {
                    // Enveloped, so the hands start and stop pumping without a jolt.
                    let env = ramp(t, t_meet, 0.15) * (1.0 - ramp(t, t_end - 0.15, 0.15));
                    Vec3::Y * pump_amp * env * (TAU * hz * (t - t_meet)).sin()
                } else {
                    Vec3::ZERO
                }
            };
            let shake = |t0: f32, dur: f32, side: usize, target: Vec3, pole: Vec3| {
                move |t: f32, s: &mut PoseSpec| {
                    let w = ramp(t, t0, dur) * (1.0 - ramp(t, t_rel, fall));
                    s.arms[side] = ArmPose {
                        target: target + pump(t),
                        weight: w,
                        pole,
                        swing: 0.0,
                    };
                    s.spine.x += lean * w;
                    s.neck.x += 0.15 * w;
                }
            };
            let fa = a.render(n, shake(tc, dur_a, sa, ta, pole_a));
            let fb = b.render(n, shake(tr, dur_b, sb, tb, pole_b));
            Scene {
                a: fa,
                b: fb,
                key_frame: frame_of(t_meet),
                rule: ContactRule::Hands,
            }
        }
        MeetKind::Give => {
            let t_rel = t_meet + rng.range(0.2, 0.4);
            let fall = rng.range(0.6, 0.8) * k;
            let bring = rng.range(0.7, 0.9) * k;
            let hold_b = rng.range(0.4, 1.0);
            // B brings the object in front of the own chest.
            let chest = b.shoulders(0.0, |_| {})[sb];
            let keep = chest + b.dir(Vec3::new(-side_sign(sb) * 0.1, -0.3, 0.3) * bodies[1].scale);
            let path_a = ArmPath::default()
                .rest(tc)
                .to(tc + dur_a, ta, pole_a)
                .to(t_rel, ta, pole_a)
                .rest(t_rel + fall)
                .done();
            let path_b = ArmPath::default()
                .rest(tr)
                .to(tr + dur_b, tb, pole_b)
                .to(t_rel, tb, pole_b)
                .to(t_rel + bring, keep, pole_b)
                .to(t_rel + bring + hold_b, keep, pole_b)
                .rest(t_rel + bring + hold_b + 0.7 * k)
                .done();
            let n = frames_for(t_rel + bring + hold_b + 0.7 * k, p);
            let fa = a.render(n, |t, s| {
                path_a.apply(t, &mut s.arms[sa]);
                let w = s.arms[sa].weight;
                s.spine.x += lean * w;
                s.neck.x += 0.2 * w;
            });
            let fb = b.render(n, |t, s| {
                path_b.apply(t, &mut s.arms[sb]);
                let w = s.arms[sb].weight;
                s.spine.x += lean * w;
                s.neck.x += 0.25 * w;
            });
            Scene {
                a: fa,
                b: fb,
                key_frame: frame_of(t_meet),
                rule: ContactRule::Hands,
            }
        }
    }
}

fn high_five(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2], rng: &mut Rng) -> Scene {
    let k = p.speed;
    let (sa, sb) = (side_of(p.hand), side_of(p.reactor_hand));
    let lean = 0.06;
    let (a0, b0) = pair(bodies, idles, 0.0);
    let s_avg = 0.5 * (bodies[0].scale + bodies[1].scale);
    let meet = move |sa_: [Vec3; 2], sb_: [Vec3; 2]| {
        let mut m = 0.5 * (sa_[sa] + sb_[sb]);
        m.y += 0.22 * s_avg * p.amp;
        (m - Vec3::Z * 0.06, m + Vec3::Z * 0.06)
    };
    let d = fit_reach(&a0, &b0, (lean, lean), p.distance, 0.55, |_, x, y| {
        let (ta, tb) = meet(x, y);
        vec![(0, sa, ta), (1, sb, tb)]
    }) + p.extra_gap;
    let (a, b) = pair(bodies, idles, d);
    let (ta, tb) = meet(
        a.shoulders(0.0, |s| s.spine.x += lean),
        b.shoulders(0.0, |s| s.spine.x += lean),
    );
    let (tc, tr) = (p.t_cue(), p.t_onset());
    let ready = |who: &Person, side: usize, scale: f32| {
        who.shoulders(0.0, |_| {})[side]
            + who.dir(Vec3::new(side_sign(side) * 0.12, 0.26, 0.14) * scale)
    };
    let (ra, rb) = (
        ready(&a, sa, bodies[0].scale),
        ready(&b, sb, bodies[1].scale),
    );
    let pole_a = a.dir(Vec3::new(side_sign(sa), -0.6, -0.8));
    let pole_b = b.dir(Vec3::new(side_sign(sb), -0.6, -0.8));
    let (up_a, up_b) = (rng.range(0.55, 0.75) * k, rng.range(0.5, 0.7) * k);
    let t_slap = (tc + up_a).max(tr + up_b) + rng.range(0.05, 0.2);
    let t_hit = t_slap + 0.2;
    let down = rng.range(0.6, 0.8) * k;
    let path = |t0: f32, up: f32, rdy: Vec3, hit: Vec3, pole: Vec3| {
        ArmPath::default()
            .rest(t0)
            .to(t0 + up, rdy, pole)
            .to(t_slap, rdy, pole)
            .to(t_hit, hit, pole)
            .to(t_hit + 0.1, hit, pole)
            .rest(t_hit + 0.1 + down)
            .done()
    };
    let (pa, pb) = (
        path(tc, up_a, ra, ta, pole_a),
        path(tr, up_b, rb, tb, pole_b),
    );
    let n = frames_for(t_hit + 0.1 + down, p);
    let fa = a.render(n, |t, s| {
        pa.apply(t, &mut s.arms[sa]);
        s.spine.x += lean * pulse(t, t_slap, 0.2, 0.1, 0.5);
    });
    let fb = b.render(n, |t, s| {
        pb.apply(t, &mut s.arms[sb]);
        s.spine.x += lean * pulse(t, t_slap, 0.2, 0.1, 0.5);
    });
    Scene {
        a: fa,
        b: fb,
        key_frame: frame_of(t_hit),
        rule: ContactRule::Hands,
    }
}

fn wave_back(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2], rng: &mut Rng) -> Scene {
    let k = p.speed;
    let d = p.distance + p.extra_gap;
    let (a, b) = pair(bodies, idles, d);
    let (tc, tr) = (p.t_cue(), p.t_onset());
    struct Wave {
        t0: f32,
        up: f32,
        hz: f32,
        cycles: f32,
        amp: f32,
        down: f32,
    }
    let hz = rng.range(1.5, 2.5);
    let wa = Wave {
        t0: tc,
        up: rng.range(0.6, 0.8) * k,
        hz,
        cycles: 2.0 + rng.below(3) as f32,
        amp: rng.range(0.06, 0.1) * p.amp,
        down: rng.range(0.5, 0.7) * k,
    };
    let wb = Wave {
        t0: tr,
        up: rng.range(0.6, 0.8) * k,
        hz: hz * rng.range(0.85, 1.15),
        cycles: 2.0 + rng.below(3) as f32,
        amp: rng.range(0.06, 0.1) * p.amp,
        down: rng.range(0.5, 0.7) * k,
    };
    let end = |w: &Wave| w.t0 + w.up + w.cycles / w.hz + w.down;
    let n = frames_for(end(&wa).max(end(&wb)), p);
    let script = |who: &Person, w: Wave, side: usize| {
        let sc = who.body.scale;
        let rest = who.shoulders(0.0, |_| {})[side]
            + who.dir(Vec3::new(side_sign(side) * 0.2, 0.22, 0.1) * sc);
        let lateral = who.dir(Vec3::new(side_sign(side), 0.0, 0.0));
        let pole = who.dir(Vec3::new(side_sign(side), -0.8, -0.6));
        let t_wave = w.t0 + w.up;
        let t_end = t_wave + w.cycles / w.hz;
        move |t: f32, s: &mut PoseSpec| {
            let weight = ramp(t, w.t0, w.up) * (1.0 - ramp(t, t_end, w.down));
            let osc = if t > t_wave && t < t_end {
                let env = ramp(t, t_wave, 0.2) * (1.0 - ramp(t, t_end - 0.2, 0.2));
                env * (TAU * w.hz * (t - t_wave)).sin()
            } else {
                0.0
            };
            s.arms[side] = ArmPose {
                target: rest + lateral * w.amp * osc,
                weight,
                pole,
                swing: 0.0,
            };
            s.neck.z += -side_sign(side) * 0.05 * weight;
        }
    };
    let fa = a.render(n, script(&a, wa, side_of(p.hand)));
    let fb = b.render(n, script(&b, wb, side_of(p.reactor_hand)));
    Scene {
        a: fa,
        b: fb,
        key_frame: frame_of(tr),
        rule: ContactRule::None,
    }
}

fn bow_back(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2], rng: &mut Rng) -> Scene {
    let k = p.speed;
    let d = p.distance + p.extra_gap;
    let (a, b) = pair(bodies, idles, d);
    let (tc, tr) = (p.t_cue(), p.t_onset());
    let depth_a = rng.range(0.5, 0.8) * p.amp;
    let depth_b = depth_a * rng.range(0.7, 1.1);
    let shape = |rng: &mut Rng| {
        (
            rng.range(0.7, 1.0) * k,
            rng.range(0.3, 0.9),
            rng.range(0.8, 1.1) * k,
        )
    };
    let (ra, rb) = (shape(rng), shape(rng));
    let n = frames_for((tc + ra.0 + ra.1 + ra.2).max(tr + rb.0 + rb.1 + rb.2), p);
    let script = |who: &Person, t0: f32, sh: (f32, f32, f32), depth: f32| {
        let back = who.dir(Vec3::NEG_Z) * 0.12 * who.body.scale * depth.sin();
        move |t: f32, s: &mut PoseSpec| {
            let w = pulse(t, t0, sh.0, sh.1, sh.2);
            s.hip_tilt.x += 0.65 * depth * w;
            s.spine.x += 0.35 * depth * w;
            s.neck.x += 0.25 * w;
            s.pelvis += back * w;
        }
    };
    let fa = a.render(n, script(&a, tc, ra, depth_a));
    let fb = b.render(n, script(&b, tr, rb, depth_b));
    Scene {
        a: fa,
        b: fb,
        key_frame: frame_of(tc + ra.0),
        rule: ContactRule::None,
    }
}

fn hug(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2], rng: &mut Rng) -> Scene {
    let k = p.speed;
    let (sa_, sb_) = (bodies[0].scale, bodies[1].scale);
    // Chests just touch at the final distance.
    let d_final = 0.12 * (sa_ + sb_) + 0.03 + p.extra_gap;
    let step = (p.distance - d_final).max(0.25);
    let d0 = d_final + step;
    let (mut a, b) = pair(bodies, idles, d0);
    let (tc, tr) = (p.t_cue(), p.t_onset());
    let step_dur = rng.range(0.4, 0.5) * k;
    let t_walk = tc + 0.1;
    let first = if rng.bool(0.5) { LEFT } else { RIGHT };
    a.loco.walk(
        &bodies[0],
        t_walk,
        step_dur,
        2,
        Vec3::new(0.0, 0.0, step),
        first,
    );
    let t_arrive = t_walk + 2.0 * step_dur;
    let open_a = rng.range(0.5, 0.7) * k;
    let open_b = rng.range(0.45, 0.65) * k;
    let t_wrap = t_arrive.max(tr + open_b) + 0.05;
    let wrap = rng.range(0.5, 0.7) * k;
    let hold = rng.range(0.9, 1.8);
    let t_rel = t_wrap + wrap + hold;
    let unwrap = rng.range(0.4, 0.6) * k;
    let down = rng.range(0.4, 0.6) * k;
    let t_back = t_rel + unwrap;
    a.loco.walk(
        &bodies[0],
        t_back,
        step_dur,
        2,
        Vec3::new(0.0, 0.0, -step),
        1 - first,
    );
    let n = frames_for(t_back + 2.0 * step_dur + down, p);

    // Wrap targets behind the partner's back: A high on B's upper back, B lower on A's waist.
    let chest_b = b.base(0.0);
    let b_pose = b.body.pose(&chest_b);
    let a_final = Person::new(&bodies[0], &idles[0], Vec3::new(0.0, 0.0, step), 0.0);
    let a_pose = a_final.body.pose(&a_final.base(0.0));
    let behind_b = b_pose.positions[9] + Vec3::Z * (0.12 * sb_ + 0.06) + Vec3::Y * 0.03;
    let behind_a = a_pose.positions[6] - Vec3::Z * (0.115 * sa_ + 0.06);
    let open = |who: &Person, side: usize, sc: f32| {
        who.shoulders(0.0, |_| {})[side]
            + who.dir(Vec3::new(side_sign(side) * 0.38, -0.05, 0.3) * sc)
    };
    let mut paths_a = Vec::new();
    let mut paths_b = Vec::new();
    for side in [LEFT, RIGHT] {
        let pole_a = a.dir(Vec3::new(side_sign(side), 0.2, -0.3));
        let pole_b = b.dir(Vec3::new(side_sign(side), -0.1, -0.3));
        let wa = behind_b + Vec3::X * scene_x(0, side) * 0.1;
        let wb = behind_a + Vec3::X * scene_x(1, side) * 0.12;
        let oa = open(&a, side, sa_) + Vec3::Z * step;
        let ob = open(&b, side, sb_);
        paths_a.push(
            ArmPath::default()
                .rest(tc)
                .to(
                    tc + open_a,
                    open(&a, side, sa_) + Vec3::Z * 0.3 * step,
                    pole_a,
                )
                .to(t_wrap, oa, pole_a)
                .to(t_wrap + wrap, wa, pole_a)
                .to(t_rel, wa, pole_a)
                .to(t_rel + unwrap, oa, pole_a)
                .rest(t_rel + unwrap + down)
                .done(),
        );
        paths_b.push(
            ArmPath::default()
                .rest(tr)
                .to(tr + open_b, ob, pole_b)
                .to(t_wrap, ob, pole_b)
                .to(t_wrap + wrap, wb, pole_b)
                .to(t_rel, wb, pole_b)
                .to(t_rel + unwrap, ob, pole_b)
                .rest(t_rel + unwrap + down)
                .done(),
        );
    }
    let rock_hz = rng.range(0.4, 0.7);
    // Both lean to their own left while close (from A's first step in to A's step back) so
    // that the heads pass beside each other; B starts no earlier than the onset.
    let lean_from_a = t_walk + 0.5 * step_dur;
    let lean_from_b = lean_from_a.max(tr);
    let lean_off = t_back + 0.5 * step_dur;
    let script = |paths: Vec<ArmPath>, lean_from: f32| {
        move |t: f32, s: &mut PoseSpec| {
            for side in [LEFT, RIGHT] {
                paths[side].apply(t, &mut s.arms[side]);
            }
            let hugging = pulse(t, t_wrap, wrap, hold, unwrap);
            let close = ramp(t, lean_from, (t_arrive - lean_from).max(0.25))
                * (1.0 - ramp(t, lean_off, step_dur));
            s.spine.z += -0.12 * close + 0.03 * hugging * (TAU * rock_hz * (t - t_wrap)).sin();
            s.neck.z += -0.3 * close;
            s.neck.y += 0.25 * close;
        }
    };
    let fa = a.render(n, script(paths_a, lean_from_a));
    let fb = b.render(n, script(paths_b, lean_from_b));
    Scene {
        a: fa,
        b: fb,
        key_frame: frame_of(t_wrap + wrap),
        rule: ContactRule::Hug,
    }
}

fn push(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2], rng: &mut Rng) -> Scene {
    let k = p.speed;
    let lean = 0.15;
    let sides: Vec<usize> = match p.hand {
        Hand::Both => vec![LEFT, RIGHT],
        h => vec![side_of(h)],
    };
    let (tc, tr) = (p.t_cue(), p.t_onset());
    // B sees the push coming and braces at the onset; the hands land a little later and the
    // stumble starts at the contact.
    let tx = tc + (rng.range(0.35, 0.5) * k).max(tr - tc + 0.1);
    let sb = bodies[1].scale;
    let chest_reach = 0.12 * sb + 0.04 + 0.06;
    let hand_x = |side: usize| scene_x(0, side) * if sides.len() == 2 { 0.1 } else { 0.04 };
    let (a0, b0) = pair(bodies, idles, 0.0);
    let chest0 = b0.body.pose(&b0.base(tx)).positions[9];
    let d = fit_reach(&a0, &b0, (lean, 0.0), p.distance, 0.45, |d, _, _| {
        sides
            .iter()
            .map(|&s| (0, s, chest0 + Vec3::new(hand_x(s), -0.05, d - chest_reach)))
            .collect()
    }) + p.extra_gap;
    let (a, mut b) = pair(bodies, idles, d);

    // B: brace, recoil, arms out for balance, stumble back in three steps, recover.
    let back = rng.range(0.3, 0.55) * p.amp;
    let step_dur = rng.range(0.28, 0.36) * k;
    let first = if rng.bool(0.5) { LEFT } else { RIGHT };
    b.loco.walk(
        &bodies[1],
        tx + 0.06,
        step_dur,
        3,
        Vec3::new(0.0, 0.0, back),
        first,
    );
    let recoil = rng.range(0.18, 0.3) * p.amp;
    let b_start = b.loco.at(0.0).0;
    let recover = rng.range(0.8, 1.1) * k;
    let t_steady = tx + 0.06 + 3.0 * step_dur;
    let n = frames_for(t_steady + recover, p);
    let flail: Vec<ArmPath> = [LEFT, RIGHT]
        .iter()
        .map(|&side| {
            let t = b.shoulders(0.0, |_| {})[side]
                + b.dir(Vec3::new(side_sign(side) * 0.3, -0.2, 0.2) * sb);
            let pole = b.dir(Vec3::new(side_sign(side), -0.5, -0.5));
            ArmPath::default()
                .rest(tr)
                .to(tx + 0.3, t, pole)
                .rest(t_steady + 0.3)
                .done()
        })
        .collect();
    let fb = b.render(n, |t, s| {
        let w = pulse(t, tx, 0.25, 0.2, recover);
        s.spine.x -= recoil * w + 0.05 * (ramp(t, tr, 0.25) - ramp(t, tx, 0.15));
        s.hip_tilt.x -= 0.3 * recoil * w;
        s.neck.x -= 0.4 * recoil * w;
        // The balancing hands move with the stumbling body, staying in front of it.
        let shift = b.loco.at(t).0 - b_start;
        for side in [LEFT, RIGHT] {
            flail[side].apply(t, &mut s.arms[side]);
            s.arms[side].target += shift;
        }
    });

    // A: hands land on B's chest at B's onset, follow briefly, then withdraw.
    let chest: Vec<Vec3> = fb.iter().map(|f| f.positions[9]).collect();
    let follow = 0.15;
    let fall = rng.range(0.5, 0.7) * k;
    let fa = a.render(n, |t, s| {
        let i = ((t * FPS).round() as usize).min(n - 1);
        let w = ramp(t, tc, tx - tc) * (1.0 - ramp(t, tx + follow, fall));
        for &side in &sides {
            let target = chest[i] + Vec3::new(hand_x(side), -0.05, -chest_reach);
            s.arms[side] = ArmPose {
                target,
                weight: w,
                pole: Vec3::new(scene_x(0, side) * 0.6, -0.6, -0.8),
                swing: 0.0,
            };
        }
        s.spine.x += lean * w;
    });
    Scene {
        a: fa,
        b: fb,
        key_frame: frame_of(tx),
        rule: ContactRule::Push,
    }
}

fn punch(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2], rng: &mut Rng) -> Scene {
    let k = p.speed;
    let d = p.distance + p.extra_gap;
    let (a, b) = pair(bodies, idles, d);
    let sa = side_of(p.hand);
    let (tc, tr) = (p.t_cue(), p.t_onset());
    let sc = bodies[0].scale;
    let chamber = rng.range(0.3, 0.4) * k;
    let t_ext = (tr + rng.range(0.02, 0.08)).max(tc + chamber);
    let t_hit = t_ext + rng.range(0.25, 0.3);
    let hold = rng.range(0.1, 0.2);
    let retract = rng.range(0.3, 0.4) * k;
    let down = rng.range(0.4, 0.6) * k;
    let head_b = b.body.pose(&b.base(tc)).positions[15];
    let strike = head_b - Vec3::Z * 0.24;
    let sh = a.shoulders(0.0, |_| {})[sa];
    let guard = sh + a.dir(Vec3::new(-side_sign(sa) * 0.05, -0.04, 0.28) * sc);
    let pole = a.dir(Vec3::new(side_sign(sa) * 0.7, -0.6, -0.6));
    let path = ArmPath::default()
        .rest(tc)
        .to(tc + chamber, guard, pole)
        .to(t_ext, guard, pole)
        .to(t_hit, strike, pole)
        .to(t_hit + hold, strike, pole)
        .to(t_hit + hold + retract, guard, pole)
        .rest(t_hit + hold + retract + down)
        .done();
    let twist = -side_sign(sa) * 0.3 * p.amp;
    let dodge_side = if rng.bool(0.5) { 1.0 } else { -1.0 };
    let dodge = rng.range(0.22, 0.3);
    let dodge_hold = rng.range(0.3, 0.6);
    let dodge_back = rng.range(0.5, 0.8) * k;
    let lean_amt = rng.range(0.32, 0.45) * p.amp;
    // Hips back a little too (feet stay planted), so the head also retreats.
    let away_from_a = b.dir(Vec3::NEG_Z) * 0.06 * bodies[1].scale;
    let crouch = rng.range(0.05, 0.1) * bodies[1].scale;
    let n = frames_for(
        (t_hit + hold + retract + down).max(tr + dodge + dodge_hold + dodge_back),
        p,
    );
    let fa = a.render(n, |t, s| {
        path.apply(t, &mut s.arms[sa]);
        let w = pulse(t, t_ext, t_hit - t_ext, hold, retract);
        s.spine.y += twist * w;
        s.spine.x += 0.1 * w;
    });
    let fb = b.render(n, |t, s| {
        let w = pulse(t, tr, dodge, dodge_hold, dodge_back);
        s.spine.z += dodge_side * lean_amt * w;
        s.hip_tilt.y += dodge_side * 0.1 * w;
        s.spine.x -= 0.15 * w;
        s.pelvis += away_from_a * w;
        s.neck.z += dodge_side * 0.2 * w;
        s.pelvis.y -= crouch * w;
    });
    Scene {
        a: fa,
        b: fb,
        key_frame: frame_of(t_hit),
        rule: ContactRule::None,
    }
}

fn point_look(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2], rng: &mut Rng) -> Scene {
    let k = p.speed;
    let d = p.distance + p.extra_gap;
    let (a, b) = pair(bodies, idles, d);
    let sa = side_of(p.hand);
    let (tc, tr) = (p.t_cue(), p.t_onset());
    let az = rng.range(35f32.to_radians(), 100f32.to_radians());
    let el = rng.range(-5f32.to_radians(), 20f32.to_radians());
    let dir_body = Vec3::new(
        side_sign(sa) * az.sin() * el.cos(),
        el.sin(),
        az.cos() * el.cos(),
    );
    let sh = a.shoulders(0.0, |_| {})[sa];
    let aim = a.dir(dir_body);
    let target = sh + aim * 0.97 * bodies[0].arm_len[sa];
    let seen = sh + aim * 3.0;
    let pole = a.dir(Vec3::new(side_sign(sa) * 0.5, -0.5, -0.7));
    let (rise, hold, fall) = (
        rng.range(0.5, 0.7) * k,
        rng.range(1.2, 2.2),
        rng.range(0.6, 0.8) * k,
    );
    let head_b = b.body.pose(&b.base(0.0)).positions[15];
    let v = seen - head_b;
    // B's heading is -Z, so B's left is -X and forward -Z.
    let ang = (-v.x).atan2(-v.z).clamp(-2.6, 2.6);
    let pitch = -(v.y / v.length().max(1e-3)).asin();
    let turn = rng.range(0.5, 0.7) * k;
    let look_hold = hold - (tr - tc) + 0.3;
    let back = rng.range(0.7, 0.9) * k;
    let n = frames_for(
        (tc + rise + hold + fall).max(tr + turn + look_hold + back),
        p,
    );
    let fa = a.render(n, |t, s| {
        let w = pulse(t, tc, rise, hold, fall);
        s.arms[sa] = ArmPose {
            target,
            weight: w,
            pole,
            swing: 0.0,
        };
        s.neck.y += side_sign(sa) * az * 0.6 * w;
    });
    let pelvis_share = (0.2 * ang).clamp(-0.4, 0.4);
    let spine_share = (0.3 * ang).clamp(-0.6, 0.6);
    let neck_share = (ang - pelvis_share - spine_share).clamp(-1.3, 1.3);
    let fb = b.render(n, |t, s| {
        let w = pulse(t, tr, turn, look_hold.max(0.2), back);
        s.yaw += pelvis_share * w;
        s.spine.y += spine_share * w;
        s.neck.y += neck_share * w;
        s.neck.x += pitch * 0.8 * w;
    });
    Scene {
        a: fa,
        b: fb,
        key_frame: frame_of(tr + turn),
        rule: ContactRule::None,
    }
}

fn follow_step(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2], rng: &mut Rng) -> Scene {
    let k = p.speed;
    let d = p.distance + p.extra_gap;
    let (mut a, mut b) = pair(bodies, idles, d);
    let (tc, tr) = (p.t_cue(), p.t_onset());
    let side = side_of(p.side);
    // A's side in the scene; B steps the same way in the world (to B's other side).
    let dx = scene_x(0, side);
    let steps = 1 + rng.below(2);
    let len = rng.range(0.25, 0.42) * p.amp;
    let dur = rng.range(0.6, 0.8) * k;
    let dur_b = dur * rng.range(0.9, 1.1);
    let len_b = len * rng.range(0.9, 1.1);
    let side_b = 1 - side;
    let mut t_end = 0.0f32;
    for (who, body, t0, dur, len, lead) in [
        (&mut a, &bodies[0], tc, dur, len, side),
        (&mut b, &bodies[1], tr, dur_b, len_b, side_b),
    ] {
        for i in 0..steps {
            let ts = t0 + i as f32 * (dur + 0.1);
            who.loco
                .walk(body, ts, 0.5 * dur, 2, Vec3::new(dx * len, 0.0, 0.0), lead);
            t_end = t_end.max(ts + dur);
        }
    }
    let n = frames_for(t_end, p);
    let fa = a.render(n, |_, _| {});
    let fb = b.render(n, |_, _| {});
    Scene {
        a: fa,
        b: fb,
        key_frame: frame_of(tr + 0.5 * dur_b),
        rule: ContactRule::None,
    }
}

fn clap(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2], rng: &mut Rng) -> Scene {
    let k = p.speed;
    let lean = 0.05;
    let (a0, b0) = pair(bodies, idles, 0.0);
    let s_avg = 0.5 * (bodies[0].scale + bodies[1].scale);
    // A's side k meets B's opposite side (the same side of the scene).
    let meet = move |sa_: [Vec3; 2], sb_: [Vec3; 2]| -> [(Vec3, Vec3); 2] {
        [LEFT, RIGHT].map(|side| {
            let (s1, s2) = (sa_[side], sb_[1 - side]);
            let m = Vec3::new(
                scene_x(0, side) * 0.14 * s_avg,
                0.5 * (s1.y + s2.y) - 0.14 * s_avg,
                0.5 * (s1.z + s2.z),
            );
            (m - Vec3::Z * 0.06, m + Vec3::Z * 0.06)
        })
    };
    let d = fit_reach(&a0, &b0, (lean, lean), p.distance, 0.45, |_, x, y| {
        let m = meet(x, y);
        vec![
            (0, 0, m[0].0),
            (0, 1, m[1].0),
            (1, 1, m[0].1),
            (1, 0, m[1].1),
        ]
    }) + p.extra_gap;
    let (a, b) = pair(bodies, idles, d);
    let m = meet(
        a.shoulders(0.0, |s| s.spine.x += lean),
        b.shoulders(0.0, |s| s.spine.x += lean),
    );
    let (tc, tr) = (p.t_cue(), p.t_onset());
    let (up_a, up_b) = (rng.range(0.45, 0.6) * k, rng.range(0.4, 0.55) * k);
    let t0 = (tc + up_a).max(tr + up_b) + 0.05;
    let claps = 1 + rng.below(3);
    let period = rng.range(0.45, 0.6) * k;
    let down = rng.range(0.5, 0.7) * k;
    let t_end = t0 + claps as f32 * period;
    let n = frames_for(t_end + down, p);
    let build_paths = |who: &Person, person: usize, t_start: f32, up: f32| -> Vec<ArmPath> {
        let sh = who.shoulders(0.0, |_| {});
        [LEFT, RIGHT]
            .iter()
            .map(|&side| {
                let ready = sh[side] + who.dir(Vec3::new(-side_sign(side) * 0.04, -0.1, 0.22));
                let hit = if person == 0 {
                    m[side].0
                } else {
                    m[1 - side].1
                };
                let pole = who.dir(Vec3::new(side_sign(side) * 0.8, -0.5, -0.7));
                let mut path = ArmPath::default()
                    .rest(t_start)
                    .to(t_start + up, ready, pole)
                    .to(t0, ready, pole);
                for c in 0..claps {
                    let tc0 = t0 + c as f32 * period;
                    path = path
                        .to(tc0 + 0.4 * period, hit, pole)
                        .to(tc0 + 0.5 * period, hit, pole)
                        .to(tc0 + period, ready, pole);
                }
                path.rest(t_end + down).done()
            })
            .collect()
    };
    let pa = build_paths(&a, 0, tc, up_a);
    let pb = build_paths(&b, 1, tr, up_b);
    let script = |paths: Vec<ArmPath>| {
        move |t: f32, s: &mut PoseSpec| {
            for side in [LEFT, RIGHT] {
                paths[side].apply(t, &mut s.arms[side]);
            }
            s.spine.x += lean * pulse(t, t0 - 0.2, 0.2, t_end - t0, 0.4);
        }
    };
    let fa = a.render(n, script(pa));
    let fb = b.render(n, script(pb));
    Scene {
        a: fa,
        b: fb,
        key_frame: frame_of(t0 + 0.45 * period),
        rule: ContactRule::Hands,
    }
}

fn approach(p: &Params, bodies: &[Body; 2], idles: &[Idle; 2], rng: &mut Rng) -> Scene {
    let k = p.speed;
    let d_final = p.distance + p.extra_gap;
    let walk_len = rng.range(1.2, 2.0);
    let steps = ((walk_len / 0.5).round() as usize + 1).max(3);
    let step_dur = rng.range(0.45, 0.55) * k;
    let (mut a, b) = pair(bodies, idles, d_final);
    a.loco = Loco::standing(&bodies[0], Vec3::new(0.0, 0.0, -walk_len), 0.0);
    let (tc, tr) = (p.t_cue(), p.t_onset());
    let first = if rng.bool(0.5) { LEFT } else { RIGHT };
    a.loco.walk(
        &bodies[0],
        tc,
        step_dur,
        steps,
        Vec3::new(0.0, 0.0, walk_len),
        first,
    );
    let t_stop = tc + steps as f32 * step_dur;
    let swing_amp = 0.12 * bodies[0].scale;
    let fa_n = frames_for(t_stop + 1.2, p);
    let fa = a.render(fa_n, |t, s| {
        if t > tc && t < t_stop {
            let env = pulse(t, tc, 0.3, t_stop - tc - 0.6, 0.3);
            let ph = (PI * (t - tc) / step_dur).sin();
            for side in [LEFT, RIGHT] {
                let sign = if side == first { -1.0 } else { 1.0 };
                s.arms[side].swing = sign * swing_amp * ph * env;
            }
        }
    });
    // B first stands turned away to one side, looking aside and down; after the onset B
    // turns the body to A with two pivot steps and looks up, then nods (or leans back when A
    // stops close).
    let away = if rng.bool(0.5) { 1.0 } else { -1.0 } * rng.range(0.3, 0.55);
    let turn = rng.range(0.6, 0.8) * k;
    let close = d_final < 1.1;
    let mut b = b;
    let b_pelvis = Vec3::new(0.0, 0.0, d_final);
    b.loco = Loco::standing(&bodies[1], b_pelvis, PI + away);
    let facing = stance(&bodies[1], b_pelvis, PI);
    b.loco.push(Channel::Pelvis, tr, turn, b_pelvis, PI, 0.0);
    let lead = if away > 0.0 { RIGHT } else { LEFT };
    let lift = 0.03 * bodies[1].scale;
    b.loco.push(
        Channel::Foot(lead),
        tr + 0.1 * turn,
        0.5 * turn,
        facing[lead],
        PI,
        lift,
    );
    b.loco.push(
        Channel::Foot(1 - lead),
        tr + 0.5 * turn,
        0.5 * turn,
        facing[1 - lead],
        PI,
        lift,
    );
    let fb = b.render(fa_n, |t, s| {
        let w = 1.0 - ramp(t, tr, turn);
        s.neck.y += 0.8 * away * w;
        s.neck.x += 0.25 * w;
        let r = pulse(t, t_stop + 0.2, 0.3, 0.3, 0.4);
        if close {
            s.spine.x -= 0.08 * r;
            s.neck.x -= 0.05 * r;
        } else {
            s.neck.x += 0.2 * r;
        }
    });
    Scene {
        a: fa,
        b: fb,
        key_frame: frame_of(t_stop).min(fa_n - 1),
        rule: ContactRule::None,
    }
}
