//! The iceoryx2 services of the swarm: iceoryx2's `ipc` (and `ipc_threadsafe`) service
//! with one change, events signalled through a futex in shared memory
//! ([`crate::futex_event`]: one system call to wake a sleeping listener, one to sleep)
//! instead of iceoryx2's default unix datagram socket (a socket buffer allocated per
//! wake-up, a `sendto`, and `fcntl` plus `recvfrom` calls per wait). Everything else is
//! iceoryx2's: shared memory, zero-copy connections, node monitoring and the clean-up of
//! dead nodes.
//!
//! Why: a synchronous round is a chain of wake-ups (each turn wakes one agent, then the
//! world-server again), so the event's cost is a large part of a turn's (BENCHMARKS.md,
//! "Events: a futex against iceoryx2's unix socket"). Every process of a run must open
//! the same service type (an event service of one kind cannot be opened as the other),
//! and the clean-up of a dead node must use it too, or the dead listener's event storage
//! would stay behind.

use core::fmt::Debug;
use iceoryx2::service::internal::ServiceInternal;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;

/// iceoryx2's `ipc` service definition with the given thread-safety policy and futex
/// events (the associated types of iceoryx2 0.10's `service/ipc.rs`, one changed).
macro_rules! futex_service {
    ($(#[$doc:meta])* $name:ident, $($policy:ident)::+) => {
        $(#[$doc])*
        #[derive(Debug, Clone)]
        pub struct $name {}

        impl iceoryx2::service::Service for $name {
            type StaticStorage = static_storage::recommended::Ipc;
            type ConfigSerializer = serialize::recommended::Recommended;
            type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
                dynamic_storage::recommended::PersistentIpc<T>;
            type Bag = bag::recommended::Recommended;
            type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
                dynamic_storage::recommended::Ipc<T>;
            type ServiceNameHasher = hash::recommended::Recommended;
            type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
            type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
            type Connection = zero_copy_connection::recommended::Ipc;
            type Event = crate::futex_event::FutexShmCountingBitSet;
            type Monitoring = monitoring::recommended::Ipc;
            type Reactor = reactor::recommended::Ipc;
            type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> =
                arc_sync_policy::$($policy)::+<T>;
            type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
                dynamic_storage::recommended::Ipc<KeyType>;
            type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
            type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
        }

        impl ServiceInternal<$name> for $name {}
    };
}

futex_service!(
    /// The swarm's iceoryx2 service (single-threaded ports, as iceoryx2's `ipc`).
    Ipc,
    single_threaded::SingleThreaded
);

futex_service!(
    /// Its thread-safe variant (mutex-protected ports, as iceoryx2's `ipc_threadsafe`):
    /// talks to the same services as [`Ipc`].
    IpcThreadsafe,
    mutex_protected::MutexProtected
);
