//! [`Service`]: the iceoryx2 service type of the stack, iceoryx2's `ipc::Service` with the
//! per-sample bookkeeping recycled ([`crate::pooled::Pooled`]) instead of allocated.
//!
//! Every other building block (shared memory, connections, events, monitoring, naming) is
//! the one `iceoryx2::service::ipc::Service` uses (shared memory and sockets in the
//! prefix's namespace); only the process-local reference counting differs.

use crate::pooled::Pooled;
use core::fmt::Debug;
use iceoryx2::service::internal::ServiceInternal;
use iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::{
    bag, dynamic_storage, event, hash, monitoring, reactor, resizable_shared_memory, serialize,
    shared_memory, static_storage, zero_copy_connection,
};

/// The iceoryx2 service type the stack uses: inter-process, single-threaded ports (create
/// a [`crate::Bus`] per thread), and no heap allocation per published sample.
#[derive(Debug, Clone)]
pub struct Service {}

impl iceoryx2::service::Service for Service {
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
    type Event = event::recommended::Ipc;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    /// The one difference from `ipc::Service` (whose policy is `SingleThreaded`, an `Rc`).
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = Pooled<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = UniqueSystemId;
}

impl ServiceInternal<Service> for Service {}

/// Compile-time proof that [`Service`] still has `ipc::Service`'s building blocks: if an
/// iceoryx2 upgrade changes any of them, this stops compiling (iceoryx2 is pinned exactly
/// in the workspace's `Cargo.toml`, so an upgrade is always a deliberate edit). Only
/// `ArcThreadSafetyPolicy` is ours ([`Pooled`]). Generic members are compared at `u64`.
#[allow(dead_code)]
fn same_building_blocks_as_ipc_service() {
    use iceoryx2::service::{ipc, Service as S};
    trait Same<T> {}
    impl<T> Same<T> for T {}
    fn same<A: Same<B>, B>() {}
    type Ipc = ipc::Service;
    same::<<Service as S>::StaticStorage, <Ipc as S>::StaticStorage>();
    same::<<Service as S>::ConfigSerializer, <Ipc as S>::ConfigSerializer>();
    same::<<Service as S>::PersistentDynamicStorage<u64>, <Ipc as S>::PersistentDynamicStorage<u64>>();
    same::<<Service as S>::Bag, <Ipc as S>::Bag>();
    same::<<Service as S>::DynamicStorage<u64>, <Ipc as S>::DynamicStorage<u64>>();
    same::<<Service as S>::ServiceNameHasher, <Ipc as S>::ServiceNameHasher>();
    same::<<Service as S>::SharedMemory, <Ipc as S>::SharedMemory>();
    same::<<Service as S>::ResizableSharedMemory, <Ipc as S>::ResizableSharedMemory>();
    same::<<Service as S>::Connection, <Ipc as S>::Connection>();
    same::<<Service as S>::Event, <Ipc as S>::Event>();
    same::<<Service as S>::Monitoring, <Ipc as S>::Monitoring>();
    same::<<Service as S>::Reactor, <Ipc as S>::Reactor>();
    same::<<Service as S>::BlackboardMgmt<u64>, <Ipc as S>::BlackboardMgmt<u64>>();
    same::<<Service as S>::BlackboardPayload, <Ipc as S>::BlackboardPayload>();
    same::<<Service as S>::UniqueId, <Ipc as S>::UniqueId>();
}
