//! The one small trait every CAN transport implements, and a recording fake transport.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::frame::CanFrame;
use crate::error::TransportError;

/// Sends and receives classic CAN frames.
pub trait CanTransport: Send {
    /// Queues one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError>;
    /// The next received frame, or `None` when `timeout` passes without one.
    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError>;
}

/// What a [`FakeCanTransport`] answers to each sent frame.
pub type CanResponder = Box<dyn FnMut(&CanFrame) -> Vec<CanFrame> + Send>;

/// An in-memory transport: records every sent frame and answers through a responder
/// closure (a scripted peer), so motor-group logic is testable without a bus.
pub struct FakeCanTransport {
    sent: Arc<Mutex<Vec<CanFrame>>>,
    inbox: std::collections::VecDeque<CanFrame>,
    responder: CanResponder,
}

impl std::fmt::Debug for FakeCanTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FakeCanTransport")
            .field("inbox", &self.inbox.len())
            .finish_non_exhaustive()
    }
}

impl FakeCanTransport {
    /// A transport whose peer answers with `responder`.
    pub fn new(responder: CanResponder) -> Self {
        Self {
            sent: Arc::new(Mutex::new(Vec::new())),
            inbox: std::collections::VecDeque::new(),
            responder,
        }
    }

    /// A shared handle on the record of sent frames.
    pub fn sent_frames(&self) -> Arc<Mutex<Vec<CanFrame>>> {
        Arc::clone(&self.sent)
    }
}

impl CanTransport for FakeCanTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.sent
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(*frame);
        let replies = (self.responder)(frame);
        self.inbox.extend(replies);
        Ok(())
    }

    fn receive(&mut self, _timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        // No real time passes: an empty inbox is an immediate timeout.
        Ok(self.inbox.pop_front())
    }
}
