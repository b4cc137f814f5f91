//! An observer of a run's state broadcast over Zenoh (`coordinator watch`).

use crate::keys;
use crate::session::{lock, open_err, open_session, ZenohOptions};
use shared::transport::{TransportError, STATE_BUFFER_SIZE};
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use zenoh::pubsub::Subscriber;
use zenoh::{Session, Wait};

/// An observer of a run's state broadcast over Zenoh: its own session, a subscriber that
/// keeps the newest [`STATE_BUFFER_SIZE`] states, and the world's newest state asked for
/// once at the start.
pub struct ZenohStateWatcher {
    ring: Arc<(Mutex<Ring>, Condvar)>,
    _sub: Subscriber<()>,
    session: Session,
}

#[derive(Default)]
struct Ring {
    states: VecDeque<Vec<u8>>,
    /// States received so far (kept or lost).
    received: u64,
}

impl ZenohStateWatcher {
    /// Watches run `run_id` through a session opened with `opts` (connecting to the
    /// coordinator); waits up to `opts.connect_grace` for the world to be seen, then asks
    /// it for its newest state.
    pub fn open(run_id: &str, opts: &ZenohOptions) -> Result<ZenohStateWatcher, TransportError> {
        let run = keys::run_chunk(run_id);
        let session = open_session(opts)?;
        let ring: Arc<(Mutex<Ring>, Condvar)> = Arc::default();
        let r = ring.clone();
        let sub = session
            .declare_subscriber(keys::state(&run))
            .callback(move |sample| {
                let mut g = lock(&r.0);
                if g.states.len() >= STATE_BUFFER_SIZE {
                    g.states.pop_front();
                }
                g.states.push_back(sample.payload().to_bytes().into_owned());
                g.received += 1;
                drop(g);
                r.1.notify_all();
            })
            .wait()
            .map_err(|e| open_err("the state subscriber", e))?;
        // The world's newest state, unless a newer one arrived meanwhile. Its queryable
        // answers (a state, or "no state yet") once the link to the world is up; until
        // then the question goes nowhere, so it is asked again.
        let deadline = Instant::now() + opts.connect_grace;
        while Instant::now() < deadline {
            let replies = session
                .get(keys::state_last(&run))
                .timeout(Duration::from_millis(200))
                .wait()
                .map_err(|e| open_err("the world's newest state", e))?;
            if let Ok(reply) = replies.recv() {
                if let Ok(sample) = reply.result() {
                    let mut g = lock(&ring.0);
                    if g.received == 0 {
                        g.states.push_back(sample.payload().to_bytes().into_owned());
                        g.received += 1;
                        drop(g);
                        ring.1.notify_all();
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(ZenohStateWatcher {
            ring,
            _sub: sub,
            session,
        })
    }

    /// States received so far (kept or lost).
    pub fn received(&self) -> u64 {
        lock(&self.ring.0).received
    }
}

impl shared::transport::StateObserver for ZenohStateWatcher {
    fn try_next(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        Ok(lock(&self.ring.0).states.pop_front())
    }

    fn next(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let deadline = Instant::now() + timeout;
        let mut g = lock(&self.ring.0);
        loop {
            if let Some(s) = g.states.pop_front() {
                return Ok(Some(s));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            g = self
                .ring
                .1
                .wait_timeout(g, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

impl Drop for ZenohStateWatcher {
    fn drop(&mut self) {
        if let Err(e) = self.session.close().wait() {
            tracing::debug!(error = %e, "zenoh session not closed cleanly");
        }
    }
}
