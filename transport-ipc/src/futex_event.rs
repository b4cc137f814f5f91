//! An iceoryx2 event trigger on a Linux futex in shared memory: a notifier adds a token
//! and wakes the listener with one `futex(FUTEX_WAKE)` (none if nobody sleeps); a
//! listener sleeps in `futex(FUTEX_WAIT)` until a token comes or its timeout passes.
//!
//! iceoryx2's own events are a unix datagram socket (a socket buffer per wake-up, and
//! `sendto`, `fcntl` and `recvfrom` calls) or a POSIX semaphore whose timed wait, on
//! iceoryx2's monotonic clock, is a poll (spinning, then sleeps that grow): a listener
//! that waits long wakes late, and the poll burns the core the other processes need. A
//! synchronous swarm is a chain of wake-ups, so this is most of a turn's cost.
//!
//! The tokens are counted (`count`); a wait consumes all of them (iceoryx2 reads which
//! event ids fired from its own bit set, beside this). `waiters` says whether a listener
//! sleeps. Both are `SeqCst`: a notifier adds its token and then looks for a sleeper; a
//! listener announces itself and then looks for a token, so one of them sees the other;
//! and the kernel's wait sleeps only while `count` is still 0.

use core::fmt::Debug;
use core::marker::PhantomData;
use core::mem::MaybeUninit;
use core::ptr::NonNull;
use std::sync::atomic::{AtomicU32, Ordering::SeqCst};
use std::time::Duration;

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_bb_system_types::file_name::FileName;
use iceoryx2_bb_system_types::path::Path;
use iceoryx2_cal::dynamic_storage::DynamicStorage;
use iceoryx2_cal::event::common::EventImpl;
use iceoryx2_cal::event::event_state::EventState;
use iceoryx2_cal::event::trigger::{Configuration, HandlerInterface, State, WaiterInterface};
use iceoryx2_cal::event::{
    ListenerCreateError, ListenerWaitError, NotifierNotifyError, NotifierOpenError,
};
use iceoryx2_cal::named_concept::{NamedConceptPathHintRemoveError, NamedConceptRemoveError};
use rustix::io::Errno;
use rustix::thread::futex;

/// The futex word and its sleepers, in the event's shared memory.
#[derive(Debug)]
#[repr(C)]
pub struct FutexMgmt {
    count: AtomicU32,
    waiters: AtomicU32,
}

impl FutexMgmt {
    fn new() -> FutexMgmt {
        FutexMgmt {
            count: AtomicU32::new(0),
            waiters: AtomicU32::new(0),
        }
    }
}

// SAFETY: two `u32` atomics, no pointers: the same layout in every process.
unsafe impl ZeroCopySend for FutexMgmt {}

/// Adds a token and wakes the sleepers, if any.
fn notify(m: &FutexMgmt) {
    // A listener that never consumes (it died) only makes the count saturate.
    let _ = m
        .count
        .fetch_update(SeqCst, SeqCst, |c| Some(c.saturating_add(1)));
    if m.waiters.load(SeqCst) > 0 {
        // Shared between processes: no `futex::Flags::PRIVATE`.
        let _ = futex::wake(&m.count, futex::Flags::empty(), i32::MAX as u32);
    }
}

/// Waits for tokens for up to `timeout` (`None`: forever) and consumes them; `Ok` on
/// timeout too (iceoryx2 then finds no event id set). A timed wait may end early, without
/// a token, when the sleep was woken for a token another look had already taken: its
/// caller (the transport's `recv`) looks at the clock and waits again. So a timed wait
/// reads no clock: one `FUTEX_WAIT` with the relative timeout.
fn wait(m: &FutexMgmt, timeout: Option<Duration>) -> Result<(), ListenerWaitError> {
    loop {
        if m.count.swap(0, SeqCst) > 0 {
            return Ok(());
        }
        if timeout.is_some_and(|t| t.is_zero()) {
            return Ok(());
        }
        m.waiters.fetch_add(1, SeqCst);
        let r = if m.count.load(SeqCst) == 0 {
            let ts = timeout.map(|t| futex::Timespec {
                tv_sec: t.as_secs().min(i64::MAX as u64) as i64,
                tv_nsec: i64::from(t.subsec_nanos()),
            });
            futex::wait(&m.count, futex::Flags::empty(), 0, ts.as_ref())
        } else {
            Ok(())
        };
        m.waiters.fetch_sub(1, SeqCst);
        match r {
            Ok(()) => {}
            // A token came before the kernel looked: take it.
            Err(Errno::AGAIN) => continue,
            // The time is up: take a token that came meanwhile, if any.
            Err(Errno::TIMEDOUT) => {
                m.count.swap(0, SeqCst);
                return Ok(());
            }
            Err(Errno::INTR) => return Err(ListenerWaitError::InterruptSignal),
            Err(_) => return Err(ListenerWaitError::InternalFailure),
        }
        if timeout.is_some() {
            // Woken: take the token, or end early without one (see above).
            m.count.swap(0, SeqCst);
            return Ok(());
        }
    }
}

/// The notifier's side: a pointer to the listener's futex word in the event's shared
/// memory (mapped for as long as the notifier lives: iceoryx2's `EventImpl` holds the
/// storage beside this handle).
#[derive(Debug)]
pub struct FutexHandle<E, S> {
    mgmt: NonNull<FutexMgmt>,
    _data: PhantomData<(E, S)>,
}

// SAFETY: the word is atomics only, shared by design.
unsafe impl<E, S> Send for FutexHandle<E, S> {}
unsafe impl<E, S> Sync for FutexHandle<E, S> {}

impl<E, S> Abandonable for FutexHandle<E, S> {
    unsafe fn abandon_in_place(_this: NonNull<Self>) {}
}

impl<E: EventState, S: DynamicStorage<State<E, FutexMgmt>>> HandlerInterface<E, FutexMgmt, S>
    for FutexHandle<E, S>
{
    fn open(
        _name: &FileName,
        _config: &Configuration,
        mgmt: &FutexMgmt,
    ) -> Result<Self, NotifierOpenError> {
        Ok(FutexHandle {
            mgmt: NonNull::from(mgmt),
            _data: PhantomData,
        })
    }

    fn notify(&self) -> Result<(), NotifierNotifyError> {
        // SAFETY: see the type's comment.
        notify(unsafe { self.mgmt.as_ref() });
        Ok(())
    }
}

/// The listener's side.
#[derive(Debug)]
pub struct FutexWaiter<E, S> {
    mgmt: NonNull<FutexMgmt>,
    _data: PhantomData<(E, S)>,
}

// SAFETY: as the handle's.
unsafe impl<E, S> Send for FutexWaiter<E, S> {}
unsafe impl<E, S> Sync for FutexWaiter<E, S> {}

impl<E, S> Abandonable for FutexWaiter<E, S> {
    unsafe fn abandon_in_place(_this: NonNull<Self>) {}
}

impl<E, S> FutexWaiter<E, S> {
    fn mgmt(&self) -> &FutexMgmt {
        // SAFETY: the word lives in the storage iceoryx2 keeps beside this waiter.
        unsafe { self.mgmt.as_ref() }
    }
}

impl<E: EventState, S: DynamicStorage<State<E, FutexMgmt>>> WaiterInterface<E, FutexMgmt, S>
    for FutexWaiter<E, S>
{
    const IS_FILE_DESCRIPTOR_BASED: bool = false;

    unsafe fn remove(
        _name: &FileName,
        _config: &Configuration,
    ) -> Result<bool, NamedConceptRemoveError> {
        // Nothing of its own outside the event's storage, which iceoryx2 removes.
        Ok(true)
    }

    fn remove_path_hint(_value: &Path) -> Result<(), NamedConceptPathHintRemoveError> {
        Ok(())
    }

    fn create(
        _name: &FileName,
        _config: &Configuration,
        mgmt: &mut MaybeUninit<FutexMgmt>,
    ) -> Result<Self, ListenerCreateError> {
        let m = mgmt.write(FutexMgmt::new());
        Ok(FutexWaiter {
            mgmt: NonNull::from(&*m),
            _data: PhantomData,
        })
    }

    fn try_wait(&self) -> Result<(), ListenerWaitError> {
        self.mgmt().count.swap(0, SeqCst);
        Ok(())
    }

    fn timed_wait(&self, timeout: Duration) -> Result<(), ListenerWaitError> {
        wait(self.mgmt(), Some(timeout))
    }

    fn blocking_wait(&self) -> Result<(), ListenerWaitError> {
        wait(self.mgmt(), None)
    }

    fn empty_buffer(&self) -> Result<(), ListenerWaitError> {
        self.try_wait()
    }
}

/// iceoryx2's event on the futex trigger, its state in POSIX shared memory (as its
/// semaphore event's).
pub type FutexShmCountingBitSet = EventImpl<
    iceoryx2_bb_lock_free::mpmc::counting_bit_set::RelocatableCountingBitSet,
    FutexMgmt,
    iceoryx2_cal::dynamic_storage::posix_shared_memory::Storage<
        State<iceoryx2_bb_lock_free::mpmc::counting_bit_set::RelocatableCountingBitSet, FutexMgmt>,
    >,
    FutexHandle<
        iceoryx2_bb_lock_free::mpmc::counting_bit_set::RelocatableCountingBitSet,
        iceoryx2_cal::dynamic_storage::posix_shared_memory::Storage<
            State<
                iceoryx2_bb_lock_free::mpmc::counting_bit_set::RelocatableCountingBitSet,
                FutexMgmt,
            >,
        >,
    >,
    FutexWaiter<
        iceoryx2_bb_lock_free::mpmc::counting_bit_set::RelocatableCountingBitSet,
        iceoryx2_cal::dynamic_storage::posix_shared_memory::Storage<
            State<
                iceoryx2_bb_lock_free::mpmc::counting_bit_set::RelocatableCountingBitSet,
                FutexMgmt,
            >,
        >,
    >,
>;

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::time::Instant;

    fn soon(d: Duration) -> Option<Duration> {
        Some(d)
    }

    /// A token given before the wait is not lost: the wait returns at once and consumes
    /// every token given so far.
    #[test]
    fn a_token_before_the_wait_is_kept_and_tokens_coalesce() {
        let m = FutexMgmt::new();
        for _ in 0..3 {
            notify(&m);
        }
        let t0 = Instant::now();
        wait(&m, soon(Duration::from_secs(10))).expect("wait");
        assert!(t0.elapsed() < Duration::from_secs(5), "the token was lost");
        assert_eq!(m.count.load(SeqCst), 0, "the wait consumes every token");
        assert_eq!(m.waiters.load(SeqCst), 0);
    }

    /// Without a token the wait lasts its timeout, and says so with `Ok` (iceoryx2 then
    /// finds no event id).
    #[test]
    fn without_a_token_the_wait_lasts_its_timeout() {
        let m = FutexMgmt::new();
        let t0 = Instant::now();
        wait(&m, soon(Duration::from_millis(50))).expect("wait");
        assert!(t0.elapsed() >= Duration::from_millis(50));
    }

    /// A sleeping listener is woken by another thread's token long before its timeout,
    /// every time (a lost wake-up would sleep the whole 10 s).
    #[test]
    fn a_sleeper_is_woken_by_a_token() {
        let m = Arc::new(FutexMgmt::new());
        for _ in 0..50 {
            let sleeper = {
                let m = m.clone();
                std::thread::spawn(move || {
                    let t0 = Instant::now();
                    wait(&m, soon(Duration::from_secs(10))).expect("wait");
                    t0.elapsed()
                })
            };
            // Sometimes before the sleeper sleeps, sometimes after.
            std::thread::sleep(Duration::from_micros(200));
            notify(&m);
            let slept = sleeper.join().expect("the sleeper");
            assert!(
                slept < Duration::from_secs(5),
                "a wake-up was lost: {slept:?}"
            );
        }
    }
}
