//! Writes a run's checkpoints durably on a thread of its own, so that the run does not
//! wait for the disk: a durable write (the curve's new rows synced, then the checkpoint
//! written to a temporary file, synced, renamed over `checkpoint.bin` and the directory
//! synced) takes a few fsyncs, 10 to 40 ms on this machine's disk, where the engine plays
//! 100 episodes in 3 ms. The run hands over each checkpoint's bytes as it takes it
//! ([`Writer::submit`]); the writer writes the newest one it holds, at most one every
//! [`MIN_INTERVAL`] (by default; the fsyncs' own cost, and the disk's, then stay the same whatever the
//! run's speed), and a checkpoint that a newer one overtook before its turn is dropped (it
//! would be replaced at once). So `checkpoint.bin` is always a whole checkpoint, about
//! [`MIN_INTERVAL`] behind the run at most; [`Writer::wait`] writes the newest one handed
//! over at once and waits until it is on disk (a run's end, a stop, a failure, a
//! roll-back).

use std::fs::File;
use std::path::PathBuf;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The shortest time between the starts of two durable writes (but for [`Writer::wait`]),
/// by default.
pub const MIN_INTERVAL: Duration = Duration::from_secs(1);

/// One checkpoint to write: its bytes and how many episodes it holds.
struct Job {
    bytes: Vec<u8>,
    episodes: u32,
}

#[derive(Default)]
struct Slot {
    /// The newest checkpoint not yet taken up by the writer.
    next: Option<Job>,
    /// The writer is writing one.
    busy: bool,
    /// The episodes of the last checkpoint on disk.
    written: Option<u32>,
    /// Checkpoints handed over and dropped, overtaken by a newer one.
    dropped: u64,
    /// The first write that failed (the run stops with it).
    failed: Option<String>,
    /// Someone waits: write what is there now, whatever the interval.
    urgent: bool,
    quit: bool,
}

struct Shared {
    slot: Mutex<Slot>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Slot> {
        // A writer that panicked leaves the slot as it was; nothing in it is half-done.
        self.slot.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum WriterError {
    #[error("{0}")]
    Write(String),
    #[error("cannot start the checkpoint writer: {0}")]
    Spawn(std::io::Error),
}

/// The checkpoint writer of one run.
pub struct Writer {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Writer {
    /// A writer of checkpoints to `path`, which syncs `curve` (the run's `curve.csv`)
    /// before each so that the rows a checkpoint marks are on disk before it is;
    /// `written`: the episodes of the checkpoint already there (a resumed run's); at most
    /// one write every `interval`.
    pub fn new(
        path: PathBuf,
        curve: File,
        written: Option<u32>,
        interval: Duration,
    ) -> Result<Writer, WriterError> {
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                written,
                ..Slot::default()
            }),
            changed: Condvar::new(),
        });
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("checkpoints".into())
            .spawn(move || write_loop(&s, &path, &curve, interval))
            .map_err(WriterError::Spawn)?;
        Ok(Writer {
            shared,
            thread: Some(thread),
        })
    }

    /// Hands over the checkpoint `bytes` of the run after `episodes` episodes (the curve
    /// already flushed to the kernel up to its mark). Fails if an earlier write failed.
    pub fn submit(&self, bytes: Vec<u8>, episodes: u32) -> Result<(), WriterError> {
        let mut s = self.shared.lock();
        if let Some(e) = &s.failed {
            return Err(WriterError::Write(e.clone()));
        }
        if s.next.replace(Job { bytes, episodes }).is_some() {
            s.dropped += 1;
        }
        self.shared.changed.notify_all();
        Ok(())
    }

    /// Waits until every checkpoint handed over is written (or dropped for a newer one);
    /// the episodes of the one on disk.
    pub fn wait(&self) -> Result<Option<u32>, WriterError> {
        let mut s = self.shared.lock();
        s.urgent = true;
        self.shared.changed.notify_all();
        while (s.next.is_some() || s.busy) && s.failed.is_none() {
            s = self
                .shared
                .changed
                .wait(s)
                .unwrap_or_else(|e| e.into_inner());
        }
        s.urgent = false;
        match &s.failed {
            Some(e) => Err(WriterError::Write(e.clone())),
            None => Ok(s.written),
        }
    }

    /// The episodes of the checkpoint on disk now (nothing waited for).
    pub fn written(&self) -> Option<u32> {
        self.shared.lock().written
    }

    /// Checkpoints dropped so far, overtaken by a newer one before their turn.
    pub fn dropped(&self) -> u64 {
        self.shared.lock().dropped
    }
}

impl Drop for Writer {
    /// Writes what it holds, then ends the thread.
    fn drop(&mut self) {
        self.shared.lock().quit = true;
        self.shared.changed.notify_all();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn write_loop(shared: &Shared, path: &std::path::Path, curve: &File, interval: Duration) {
    let mut last: Option<Instant> = None;
    loop {
        let job = {
            let mut s = shared.lock();
            loop {
                let due = last.map_or(Instant::now(), |t| t + interval);
                let now = Instant::now();
                if s.next.is_some() && (now >= due || s.urgent || s.quit) {
                    s.busy = true;
                    break s.next.take();
                }
                if s.quit {
                    return;
                }
                s = match s.next {
                    // Not yet due: wait for the interval's end (or someone waiting).
                    Some(_) => {
                        shared
                            .changed
                            .wait_timeout(s, due - now)
                            .unwrap_or_else(|e| e.into_inner())
                            .0
                    }
                    None => shared.changed.wait(s).unwrap_or_else(|e| e.into_inner()),
                };
            }
        };
        let Some(job) = job else { continue };
        last = Some(Instant::now());
        let result = curve
            .sync_data()
            .map_err(|e| format!("syncing the curve before the checkpoint: {e}"))
            .and_then(|()| {
                shared::policy_file::write_durable(path, &job.bytes)
                    .map_err(|e| format!("{}: cannot write: {e}", path.display()))
            });
        let mut s = shared.lock();
        s.busy = false;
        match result {
            Ok(()) => s.written = Some(job.episodes),
            Err(e) => {
                tracing::error!("{e}");
                s.failed.get_or_insert(e);
            }
        }
        shared.changed.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("srmr-ckw-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch dir");
        d
    }

    /// Many checkpoints handed over quickly: the file ends as the last one, every one
    /// either written or dropped for a newer one, and `wait` reports the last.
    #[test]
    fn the_newest_checkpoint_is_written_and_none_is_half_written() {
        let d = scratch("newest");
        let curve = File::create(d.join("curve.csv")).expect("curve");
        let path = d.join("checkpoint.bin");
        let w = Writer::new(path.clone(), curve, None, MIN_INTERVAL).expect("writer");
        assert_eq!(w.wait().expect("nothing to wait for"), None);
        for k in 1..=200u32 {
            w.submit(vec![k as u8; 1000 + k as usize], k)
                .expect("submit");
            if k % 50 == 0 {
                let on_disk = std::fs::read(&path).unwrap_or_default();
                // Whatever is there is one whole checkpoint of an earlier submission.
                if let Some(&b) = on_disk.first() {
                    assert_eq!(on_disk.len(), 1000 + b as usize);
                    assert!(on_disk.iter().all(|&x| x == b));
                }
            }
        }
        assert_eq!(w.wait().expect("written"), Some(200));
        assert_eq!(std::fs::read(&path).expect("read"), vec![200u8; 1200]);
        assert!(w.dropped() < 200);
        drop(w);
        let leftovers: Vec<_> = std::fs::read_dir(&d)
            .expect("dir")
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp."))
            .collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
    }

    /// Two checkpoints handed over within [`MIN_INTERVAL`]: the second is not written
    /// before the interval is over, unless someone waits for it.
    #[test]
    fn writes_are_spaced_unless_waited_for() {
        let d = scratch("spaced");
        let curve = File::create(d.join("curve.csv")).expect("curve");
        let path = d.join("checkpoint.bin");
        let w = Writer::new(path.clone(), curve, None, MIN_INTERVAL).expect("writer");
        let t0 = Instant::now();
        w.submit(vec![1; 10], 1).expect("submit");
        w.submit(vec![2; 10], 2).ok();
        std::thread::sleep(Duration::from_millis(100));
        w.submit(vec![3; 10], 3).expect("submit");
        std::thread::sleep(Duration::from_millis(100));
        if t0.elapsed() < MIN_INTERVAL {
            // The first write began after t0: no second one can have begun yet.
            assert_ne!(w.written(), Some(3));
        }
        assert_eq!(w.wait().expect("written"), Some(3));
        assert_eq!(std::fs::read(&path).expect("read"), vec![3; 10]);
    }

    /// A write that fails is reported by `wait` and refuses further submissions.
    #[test]
    fn a_failed_write_is_reported() {
        let d = scratch("fail");
        let curve = File::create(d.join("curve.csv")).expect("curve");
        let w = Writer::new(
            d.join("no-such-dir/checkpoint.bin"),
            curve,
            Some(7),
            MIN_INTERVAL,
        )
        .expect("writer");
        assert_eq!(w.written(), Some(7));
        w.submit(vec![1; 10], 8).expect("handed over");
        let e = w.wait().expect_err("fails");
        assert!(e.to_string().contains("checkpoint.bin"), "{e}");
        assert!(w.submit(vec![1; 10], 9).is_err());
    }
}
