//! [`Pooled`]: iceoryx2's single-threaded shared-ownership policy with its memory recycled
//! from a per-thread free list, so a publish in the steady state makes no heap allocation.
//!
//! iceoryx2 0.10 wraps every loaned sample's bookkeeping (`ChunkMutSharedState`: the
//! publisher's shared state, the chunk offset and length) in a new
//! `Service::ArcThreadSafetyPolicy<_>`. For `ipc::Service` that policy is `SingleThreaded`,
//! an `Rc`, so every `loan_uninit` (and therefore every publish) allocates once and frees
//! once when the sample is sent. [`Pooled`] is the same single-threaded reference count
//! (not `Send`, not `Sync`, like `Rc`) whose blocks are not returned to the allocator when
//! the last owner drops them but pushed on an intrusive free list of the thread, one list
//! per block layout; the next `new` of that layout pops one. After the first publish of a
//! topic, publishing allocates nothing.
//!
//! How much memory it keeps: per layout, as many blocks as were ever alive at once on the
//! thread (for samples, iceoryx2's `max_loaned_samples`, a handful). Up to
//! [`POOLED_LAYOUTS`] different layouts are pooled per thread; any further layout falls
//! back to plain allocation. A thread's free blocks go back to the allocator when the
//! thread ends.

use core::cell::Cell;
use core::fmt::{self, Debug};
use core::marker::PhantomData;
use core::ops::Deref;
use core::ptr::NonNull;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};
use std::alloc::{alloc, dealloc, Layout};

/// How many different block layouts one thread pools; blocks of further layouts are
/// allocated and freed as usual.
pub const POOLED_LAYOUTS: usize = 16;

/// The block behind a [`Pooled`]: the owner count and the value.
struct Slot<T> {
    owners: Cell<usize>,
    value: T,
}

/// One free list: the layout of its blocks and the first free block (each free block
/// holds the address of the next in its first word).
#[derive(Clone, Copy)]
struct FreeList {
    size: usize,
    align: usize,
    head: *mut u8,
}

const EMPTY: FreeList = FreeList {
    size: 0,
    align: 0,
    head: core::ptr::null_mut(),
};

/// A thread's free lists. Const-initialised: touching it never allocates.
struct Pool {
    lists: [Cell<FreeList>; POOLED_LAYOUTS],
}

impl Pool {
    const fn new() -> Self {
        Self {
            lists: [const { Cell::new(EMPTY) }; POOLED_LAYOUTS],
        }
    }

    /// A free block of `layout`, if the thread has one.
    fn take(&self, layout: Layout) -> Option<NonNull<u8>> {
        for cell in &self.lists {
            let mut list = cell.get();
            if list.size == layout.size() && list.align == layout.align() {
                let block = NonNull::new(list.head)?;
                // SAFETY: a free block starts with the address of the next free block
                // (written by `give`), and is at least one pointer in size and alignment.
                list.head = unsafe { block.as_ptr().cast::<*mut u8>().read() };
                cell.set(list);
                return Some(block);
            }
        }
        None
    }

    /// Keeps `block` (of `layout`) for the next `take`; `false` when every list is taken
    /// by other layouts (the caller frees it).
    fn give(&self, block: NonNull<u8>, layout: Layout) -> bool {
        let mut spare = None;
        for cell in &self.lists {
            let list = cell.get();
            if list.size == layout.size() && list.align == layout.align() {
                // SAFETY: the block is ours, unused, and large and aligned enough for one
                // pointer (see `Pooled::layout`).
                unsafe { block.as_ptr().cast::<*mut u8>().write(list.head) };
                cell.set(FreeList {
                    head: block.as_ptr(),
                    ..list
                });
                return true;
            }
            if list.size == 0 && spare.is_none() {
                spare = Some(cell);
            }
        }
        match spare {
            Some(cell) => {
                // SAFETY: as above; the list was empty.
                unsafe { block.as_ptr().cast::<*mut u8>().write(core::ptr::null_mut()) };
                cell.set(FreeList {
                    size: layout.size(),
                    align: layout.align(),
                    head: block.as_ptr(),
                });
                true
            }
            None => false,
        }
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        for cell in &self.lists {
            let list = cell.replace(EMPTY);
            if list.size == 0 {
                continue;
            }
            // SAFETY: size and align came from a valid `Layout` in `give`.
            let layout = unsafe { Layout::from_size_align_unchecked(list.size, list.align) };
            let mut block = list.head;
            while !block.is_null() {
                // SAFETY: every block of the list was allocated with `layout` and is free.
                let next = unsafe { block.cast::<*mut u8>().read() };
                unsafe { dealloc(block, layout) };
                block = next;
            }
        }
    }
}

thread_local! {
    static POOL: Pool = const { Pool::new() };
}

/// A single-threaded shared owner of a `T` whose block is recycled through the thread's
/// free list (see the module docs). Plays the role of iceoryx2's `SingleThreaded` in
/// [`crate::Service`].
pub struct Pooled<T> {
    slot: NonNull<Slot<T>>,
    /// Owns a `Slot<T>`; not `Send` or `Sync` (a non-atomic count, a per-thread pool).
    _owns: PhantomData<(Slot<T>, *const ())>,
}

impl<T> Pooled<T> {
    /// The block layout: a `Slot<T>`, at least one pointer in size and alignment so that
    /// a free block can hold the free list's link.
    fn layout() -> Layout {
        let slot = Layout::new::<Slot<T>>();
        let link = Layout::new::<*mut u8>();
        // cannot fail: both are valid layouts and the maximum of two powers of two is one
        Layout::from_size_align(slot.size().max(link.size()), slot.align().max(link.align())).unwrap_or(slot)
    }

    /// Moves `value` into a block from the thread's pool (or a new one).
    pub fn new_pooled(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        let layout = Self::layout();
        let block = match POOL.try_with(|p| p.take(layout)).ok().flatten() {
            Some(b) => b,
            // SAFETY: `layout` has a non-zero size (it holds at least a pointer).
            None => NonNull::new(unsafe { alloc(layout) })
                .ok_or(ArcSyncPolicyCreationError::InsufficientResources)?,
        };
        let slot = block.cast::<Slot<T>>();
        // SAFETY: the block is unused, sized and aligned for a `Slot<T>`.
        unsafe {
            slot.as_ptr().write(Slot {
                owners: Cell::new(1),
                value,
            })
        };
        Ok(Self {
            slot,
            _owns: PhantomData,
        })
    }

    /// How many owners share the value.
    pub fn owners(&self) -> usize {
        self.slot_ref().owners.get()
    }

    /// Whether two handles share one value.
    pub fn ptr_eq(a: &Self, b: &Self) -> bool {
        a.slot == b.slot
    }

    fn slot_ref(&self) -> &Slot<T> {
        // SAFETY: the slot lives while any owner does, and `self` is one.
        unsafe { self.slot.as_ref() }
    }

    /// Returns the (already emptied) block to the thread's pool, or to the allocator.
    ///
    /// # Safety
    /// The value in the block is dropped or abandoned and no owner is left.
    unsafe fn release_block(slot: NonNull<Slot<T>>) {
        let layout = Self::layout();
        let block = slot.cast::<u8>();
        let kept = POOL.try_with(|p| p.give(block, layout)).unwrap_or(false);
        if !kept {
            // SAFETY: allocated with `layout` (by `new_pooled`, or by another thread's
            // pool, which uses the same global allocator).
            unsafe { dealloc(block.as_ptr(), layout) };
        }
    }
}

impl<T> Clone for Pooled<T> {
    fn clone(&self) -> Self {
        let owners = &self.slot_ref().owners;
        owners.set(owners.get() + 1);
        Self {
            slot: self.slot,
            _owns: PhantomData,
        }
    }
}

impl<T> Drop for Pooled<T> {
    fn drop(&mut self) {
        let owners = &self.slot_ref().owners;
        let left = owners.get() - 1;
        owners.set(left);
        if left == 0 {
            // SAFETY: the last owner: drop the value, then recycle the block.
            unsafe {
                core::ptr::drop_in_place(&raw mut (*self.slot.as_ptr()).value);
                Self::release_block(self.slot);
            }
        }
    }
}

impl<T> Deref for Pooled<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.slot_ref().value
    }
}

impl<T: Debug> Debug for Pooled<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Pooled")
            .field("owners", &self.owners())
            .field("value", &self.slot_ref().value)
            .finish()
    }
}

impl<T: Abandonable> Abandonable for Pooled<T> {
    /// As iceoryx2's `SingleThreaded`: the last owner abandons the value (its system
    /// resources are left behind, its process-local parts freed); any other owner only
    /// gives up its share.
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        // SAFETY: `this` points to a live handle that is not used afterwards.
        let slot = unsafe { this.as_ref() }.slot;
        let owners = unsafe { &slot.as_ref().owners };
        let left = owners.get() - 1;
        owners.set(left);
        if left == 0 {
            unsafe {
                T::abandon_in_place(NonNull::new_unchecked(&raw mut (*slot.as_ptr()).value));
                Self::release_block(slot);
            }
        }
    }
}

/// Access to a [`Pooled`] value: a plain borrow (no count change, unlike `SingleThreaded`'s
/// guard, which clones its `Rc`).
pub struct PooledGuard<'parent, T> {
    value: &'parent T,
}

impl<T> Deref for PooledGuard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.value
    }
}

impl<'parent, T: Send + Abandonable> LockGuard<'parent, T> for PooledGuard<'parent, T> {}

impl<T: Send + Debug + Abandonable> ArcSyncPolicy<T> for Pooled<T> {
    type LockGuard<'parent>
        = PooledGuard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        Self::new_pooled(value)
    }

    fn lock(&self) -> Self::LockGuard<'_> {
        PooledGuard {
            value: &self.slot_ref().value,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::rc::Rc;

    /// Counts its drops and abandons in shared cells.
    #[derive(Debug)]
    struct Probe {
        drops: Rc<Cell<u32>>,
        abandons: Rc<Cell<u32>>,
        payload: [u64; 3],
    }
    // the trait needs `Send`; the probe stays on its thread in these tests
    unsafe impl Send for Probe {}

    impl Drop for Probe {
        fn drop(&mut self) {
            self.drops.set(self.drops.get() + 1);
        }
    }

    impl Abandonable for Probe {
        unsafe fn abandon_in_place(this: NonNull<Self>) {
            let this = unsafe { this.as_ref() };
            this.abandons.set(this.abandons.get() + 1);
        }
    }

    fn probe(drops: &Rc<Cell<u32>>, abandons: &Rc<Cell<u32>>, v: u64) -> Probe {
        Probe {
            drops: drops.clone(),
            abandons: abandons.clone(),
            payload: [v, v + 1, v + 2],
        }
    }

    #[test]
    fn given_shared_owners_when_the_last_drops_then_the_value_is_dropped_once() {
        // GIVEN a value with three owners
        let (drops, abandons) = (Rc::new(Cell::new(0)), Rc::new(Cell::new(0)));
        let a = <Pooled<Probe> as ArcSyncPolicy<Probe>>::new(probe(&drops, &abandons, 7)).unwrap();
        let b = a.clone();
        let c = b.clone();
        assert_eq!(a.owners(), 3);
        assert!(Pooled::ptr_eq(&a, &c));
        assert_eq!(a.lock().payload, [7, 8, 9]);
        // WHEN they drop one by one THEN the value lives until the last
        drop(a);
        drop(c);
        assert_eq!(drops.get(), 0);
        assert_eq!(b.owners(), 1);
        drop(b);
        assert_eq!((drops.get(), abandons.get()), (1, 0));
    }

    #[test]
    fn given_a_freed_block_when_a_value_of_the_same_layout_is_made_then_the_block_is_reused() {
        let (drops, abandons) = (Rc::new(Cell::new(0)), Rc::new(Cell::new(0)));
        // GIVEN two live values, then both freed
        let a = Pooled::new_pooled(probe(&drops, &abandons, 1)).unwrap();
        let b = Pooled::new_pooled(probe(&drops, &abandons, 2)).unwrap();
        let (pa, pb) = (a.slot.as_ptr() as usize, b.slot.as_ptr() as usize);
        assert_ne!(pa, pb);
        drop(a);
        drop(b);
        // WHEN two more are made THEN they take the freed blocks (last freed first)
        let c = Pooled::new_pooled(probe(&drops, &abandons, 3)).unwrap();
        let d = Pooled::new_pooled(probe(&drops, &abandons, 4)).unwrap();
        assert_eq!(c.slot.as_ptr() as usize, pb);
        assert_eq!(d.slot.as_ptr() as usize, pa);
        // AND the values are the new ones
        assert_eq!((c.payload[0], d.payload[0]), (3, 4));
        drop((c, d));
        assert_eq!(drops.get(), 4);
    }

    #[test]
    fn given_the_last_owner_when_abandoned_then_the_value_is_abandoned_not_dropped() {
        let (drops, abandons) = (Rc::new(Cell::new(0)), Rc::new(Cell::new(0)));
        let a = Pooled::new_pooled(probe(&drops, &abandons, 1)).unwrap();
        let b = a.clone();
        // WHEN one of two owners is abandoned THEN only its share goes
        b.abandon();
        assert_eq!((drops.get(), abandons.get(), a.owners()), (0, 0, 1));
        // WHEN the last is abandoned THEN the value is abandoned once and never dropped
        a.abandon();
        assert_eq!((drops.get(), abandons.get()), (0, 1));
        // AND its block is recycled
        let c = Pooled::new_pooled(probe(&drops, &abandons, 5)).unwrap();
        assert_eq!(c.payload[2], 7);
    }

    #[test]
    fn given_more_layouts_than_lists_when_freed_then_the_rest_go_back_to_the_allocator() {
        // GIVEN values of POOLED_LAYOUTS + 8 different sizes (this test's own thread, so
        // its pool starts empty)
        std::thread::spawn(|| {
            macro_rules! sizes {
                ($($n:literal),*) => {{
                    let mut kept = Vec::new();
                    $(
                        let p = Pooled::new_pooled([0u8; $n]).unwrap();
                        kept.push(p.slot.as_ptr() as usize);
                        drop(p);
                        // THEN a value of the same size made again takes its block back
                        // while there was a list for it
                        let q = Pooled::new_pooled([1u8; $n]).unwrap();
                        kept.push(q.slot.as_ptr() as usize);
                        assert_eq!(q[$n - 1], 1);
                        drop(q);
                    )*
                    kept
                }};
            }
            let addrs = sizes!(
                1, 9, 17, 25, 33, 41, 49, 57, 65, 73, 81, 89, 97, 105, 113, 121, 129, 137, 145, 153, 161,
                169, 177, 185
            );
            let reused = addrs.chunks(2).filter(|p| p[0] == p[1]).count();
            // all of the first POOLED_LAYOUTS were reused; the others may or may not get
            // the same address back from the allocator, so only a lower bound holds
            assert!(reused >= POOLED_LAYOUTS, "{reused} reused");
            POOL.with(|p| {
                let taken = p.lists.iter().filter(|l| l.get().size != 0).count();
                assert_eq!(taken, POOLED_LAYOUTS);
            });
        })
        .join()
        .unwrap();
    }
}
