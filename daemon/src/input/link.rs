//! What a live motion-capture source knows about its link ([`SourceLinkStatus`]: connected,
//! frame rate, drops by reason, latency, reconnects), and the [`Timeline`] that keeps its
//! frames' times increasing when the server starts over.
//!
//! Latency: the source stamps frames on its own clock, the daemon on its own; a one-way clock
//! offset cannot be measured. [`LinkMonitor`] aligns the two by the fastest frame of the last
//! [`OFFSET_WINDOW`] (the smallest `receive - source`), so `latency_ms` is the delay of each
//! frame beyond that fastest one: jitter, queueing, stalls. The constant part of the transport
//! delay is not in it; NatNet's own capture-to-transmit latency is reported beside it.

use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

use serde::Serialize;

/// Receive times and latencies kept (a 1 kHz source fills one second).
const MAX_SAMPLES: usize = 1024;
/// The clock alignment uses the fastest frame within this window (so clock drift between
/// source and host cannot grow the latency without bound).
pub const OFFSET_WINDOW: Duration = Duration::from_secs(5);
/// A source time this far behind the last one means the server started over.
pub const RESTART_BACKSTEP_S: f64 = 0.5;
/// The window of the frame rate.
pub const RATE_WINDOW: Duration = Duration::from_secs(1);

/// Latency percentiles over the last frames, ms.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LatencyStats {
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    /// Frames measured.
    pub samples: usize,
}

/// The state of a live source's link, for the status topic.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct SourceLinkStatus {
    /// `natnet` or `mxtp`.
    pub protocol: String,
    /// Where it listens or which server it talks to.
    pub endpoint: String,
    /// A frame (NatNet: or a server reply) arrived within the source's link timeout.
    pub connected: bool,
    /// The server's NatNet version, once it answered a ping.
    pub server_version: Option<String>,
    /// Datagrams received.
    pub datagrams: u64,
    /// Frames delivered to the ingest.
    pub frames: u64,
    /// Frames delivered over the last second, per second.
    pub frame_rate_hz: f64,
    /// Datagrams or frames lost, by reason (decode errors by kind, `missed` for counter gaps,
    /// `no_model_definition`, `not_tracked`, `incomplete_sample`, ...).
    pub drops: BTreeMap<String, u64>,
    /// Times the link came back after it was lost.
    pub reconnects: u64,
    /// Times the server's timeline started over (a restarted server or recording).
    pub restarts: u64,
    /// Source timestamp to ingest, beyond the fastest frame (see the module documentation).
    pub latency_ms: Option<LatencyStats>,
    /// The server's own latency of the last frame, capture to transmit (NatNet 3+ with the
    /// server's clock rate known), ms.
    pub server_latency_ms: Option<f64>,
    /// Seconds since the last datagram.
    pub since_last_s: Option<f64>,
}

/// Counts and measures one link; the sources own one each.
#[derive(Debug, Default)]
pub struct LinkMonitor {
    status: SourceLinkStatus,
    frame_times: VecDeque<Duration>,
    latencies_ms: VecDeque<f64>,
    /// Minimum `receive - source` (s) of the current and the previous offset window.
    offset_now: Option<f64>,
    offset_prev: Option<f64>,
    offset_window_start: Option<Duration>,
    last_datagram: Option<Duration>,
}

impl LinkMonitor {
    /// A monitor for `protocol` at `endpoint`.
    pub fn new(protocol: &str, endpoint: String) -> Self {
        Self {
            status: SourceLinkStatus {
                protocol: protocol.to_string(),
                endpoint,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    /// A datagram arrived at `now`.
    pub fn datagram(&mut self, now: Duration) {
        self.status.datagrams += 1;
        self.last_datagram = Some(now);
    }

    /// One drop, by reason.
    pub fn drop(&mut self, reason: &str) {
        *self.status.drops.entry(reason.to_string()).or_insert(0) += 1;
    }

    /// `n` drops, by reason.
    pub fn drops(&mut self, reason: &str, n: u64) {
        if n > 0 {
            *self.status.drops.entry(reason.to_string()).or_insert(0) += n;
        }
    }

    /// The link's connected state; a change from lost to connected counts as a reconnect.
    pub fn set_connected(&mut self, connected: bool) {
        if connected && !self.status.connected && self.status.frames > 0 {
            self.status.reconnects += 1;
        }
        self.status.connected = connected;
    }

    /// Whether the link is up.
    pub fn connected(&self) -> bool {
        self.status.connected
    }

    /// The server's version.
    pub fn set_server_version(&mut self, v: Option<String>) {
        self.status.server_version = v;
    }

    /// The server's own latency of the last frame.
    pub fn set_server_latency_ms(&mut self, ms: Option<f64>) {
        self.status.server_latency_ms = ms;
    }

    /// The server's timeline started over: the clock alignment starts again too.
    pub fn restarted(&mut self) {
        self.status.restarts += 1;
        self.offset_now = None;
        self.offset_prev = None;
        self.offset_window_start = None;
    }

    /// A frame with source time `source` (stream timeline, s) was delivered at `now`.
    pub fn frame(&mut self, source: Duration, now: Duration) {
        self.status.frames += 1;
        if self.frame_times.len() >= MAX_SAMPLES {
            self.frame_times.pop_front();
        }
        self.frame_times.push_back(now);
        let offset = now.as_secs_f64() - source.as_secs_f64();
        let start = *self.offset_window_start.get_or_insert(now);
        if now.saturating_sub(start) >= OFFSET_WINDOW {
            self.offset_prev = self.offset_now.take();
            self.offset_window_start = Some(now);
        }
        self.offset_now = Some(self.offset_now.map_or(offset, |o| o.min(offset)));
        let best = match (self.offset_now, self.offset_prev) {
            (Some(a), Some(b)) => a.min(b),
            (Some(a), None) | (None, Some(a)) => a,
            (None, None) => offset,
        };
        if self.latencies_ms.len() >= MAX_SAMPLES {
            self.latencies_ms.pop_front();
        }
        self.latencies_ms
            .push_back(((offset - best) * 1e3).max(0.0));
    }

    /// The status at `now`.
    pub fn status(&self, now: Duration) -> SourceLinkStatus {
        let mut s = self.status.clone();
        let start = now.saturating_sub(RATE_WINDOW);
        let n = self
            .frame_times
            .iter()
            .filter(|t| **t > start && **t <= now)
            .count();
        s.frame_rate_hz = n as f64 / RATE_WINDOW.as_secs_f64();
        s.since_last_s = self
            .last_datagram
            .map(|t| now.saturating_sub(t).as_secs_f64());
        if !self.latencies_ms.is_empty() {
            let mut v: Vec<f64> = self.latencies_ms.iter().copied().collect();
            v.sort_by(f64::total_cmp);
            let pick = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
            s.latency_ms = Some(LatencyStats {
                p50_ms: pick(0.5),
                p99_ms: pick(0.99),
                max_ms: v[v.len() - 1],
                samples: v.len(),
            });
        }
        s
    }
}

/// Maps a server's timestamps (s on its clock) onto a stream timeline that keeps increasing
/// when the server starts over (its clock or counter back by more than
/// [`RESTART_BACKSTEP_S`], or the caller says so): the new epoch continues 1 ms after the
/// last placed time. Smaller steps back (reordered datagrams) are placed as they are, and the
/// ingest drops them as not increasing.
#[derive(Debug, Clone, Default)]
pub struct Timeline {
    last_raw_s: Option<f64>,
    last_placed_s: f64,
    offset_s: f64,
}

impl Timeline {
    /// The stream time of a frame stamped `raw_s`; `true` with it when a new epoch began.
    pub fn place(&mut self, raw_s: f64, restarted: bool) -> (Duration, bool) {
        let mut new_epoch = false;
        if let Some(last) = self.last_raw_s
            && (restarted || raw_s < last - RESTART_BACKSTEP_S)
        {
            self.offset_s = self.last_placed_s + 1e-3 - raw_s;
            new_epoch = true;
        }
        self.last_raw_s = Some(raw_s);
        let placed = (raw_s + self.offset_s).max(0.0);
        self.last_placed_s = self.last_placed_s.max(placed);
        (
            Duration::try_from_secs_f64(placed).unwrap_or(Duration::MAX),
            new_epoch,
        )
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn a_restarted_server_continues_the_timeline() {
        let mut t = Timeline::default();
        assert_eq!(t.place(10.0, false), (Duration::from_secs(10), false));
        assert_eq!(t.place(10.5, false).0, Duration::from_millis(10_500));
        // Restart: the server's clock is back at 0.
        let (p, new) = t.place(0.0, false);
        assert!(new);
        assert_eq!(p, Duration::from_millis(10_501));
        let (p, new) = t.place(0.25, false);
        assert!(!new);
        assert!((p.as_secs_f64() - 10.751).abs() < 1e-9);
        // A small step back is a reordered datagram, not a restart.
        let (p, new) = t.place(0.2, false);
        assert!(!new && p < Duration::from_millis(10_751));
    }

    #[test]
    fn latency_is_the_delay_beyond_the_fastest_frame() {
        let mut m = LinkMonitor::new("test", "here".into());
        // Source 100 s ahead of the host clock; frames arrive 2 ms late, one 12 ms late.
        for i in 0..100u64 {
            let source = Duration::from_millis(100_000 + 10 * i);
            let delay = if i == 50 { 12 } else { 2 };
            m.datagram(Duration::from_millis(10 * i + delay));
            m.frame(source, Duration::from_millis(10 * i + delay));
        }
        let s = m.status(Duration::from_millis(1000));
        let l = s.latency_ms.unwrap();
        assert_eq!(l.samples, 100);
        assert!(l.p50_ms.abs() < 1e-6, "{l:?}");
        assert!((l.max_ms - 10.0).abs() < 1e-6, "{l:?}");
        assert_eq!(s.frames, 100);
        assert!(
            (s.frame_rate_hz - 100.0).abs() <= 1.0,
            "{}",
            s.frame_rate_hz
        );
        m.drop("truncated");
        m.drop("truncated");
        assert_eq!(m.status(Duration::ZERO).drops["truncated"], 2);
    }

    #[test]
    fn a_link_that_comes_back_counts_a_reconnect() {
        let mut m = LinkMonitor::new("test", "here".into());
        m.set_connected(true);
        m.frame(Duration::ZERO, Duration::ZERO);
        m.set_connected(false);
        m.set_connected(true);
        assert_eq!(m.status(Duration::ZERO).reconnects, 1);
    }
}

/// "Nothing ever arrived" from a UDP stream: due once, when nothing was heard in three link
/// timeouts since the source opened (the user's firewall or streamer settings, named in the
/// caller's warning).
#[derive(Debug, Clone, Copy)]
pub struct SilenceWarning {
    opened: std::time::Instant,
    logged: bool,
}

impl SilenceWarning {
    pub fn new() -> Self {
        Self {
            opened: std::time::Instant::now(),
            logged: false,
        }
    }

    /// Whether to warn now (true at most once).
    pub fn due(
        &mut self,
        now: std::time::Instant,
        last_heard: Option<std::time::Instant>,
        link_timeout: Duration,
    ) -> bool {
        let due = last_heard.is_none()
            && !self.logged
            && now.duration_since(self.opened) > 3 * link_timeout;
        self.logged |= due;
        due
    }
}

impl Default for SilenceWarning {
    fn default() -> Self {
        Self::new()
    }
}
