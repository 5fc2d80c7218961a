//! Sampling allocates nothing in steady state. The counting allocator counts
//! per thread, so tests running beside this one do not disturb it; sampling
//! runs in a one-thread rayon pool, so both sides of a batch (which sampling
//! hands to two cores where it can) run on the counted thread. Handing work
//! to another thread from outside a pool is rayon's business: its injector
//! queue allocates a block every few dozen hand-offs.

use crate::common::{gaussian, transition};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use replay::{Batch, Draws, NoiseReplay, PermutationReplay, ReplayBuffer, ReplayConfig, Storage};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: every call is forwarded unchanged to the system allocator; the
// counter is a const-initialised thread-local `Cell`, which never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|count| count.set(count.get() + 1));
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, which
        // `System.alloc` shares.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with `layout` (all
        // allocations go through `alloc` or `realloc` above).
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|count| count.set(count.get() + 1));
        // SAFETY: the caller upholds `GlobalAlloc::realloc`'s contract, which
        // `System.realloc` shares.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

#[test]
fn steady_state_sampling_does_not_allocate() {
    let stored = ReplayConfig {
        capacity: 100,
        noise_replay: NoiseReplay::Stored,
        permutation_replay: PermutationReplay::AsCollected,
        ..ReplayConfig::default()
    };
    let configs = [
        ReplayConfig { capacity: 100, ..ReplayConfig::default() },
        ReplayConfig { capacity: 100, storage: Storage::Full, ..ReplayConfig::default() },
        ReplayConfig { capacity: 100, noise_replay: NoiseReplay::FreshPerBatch, ..ReplayConfig::default() },
        stored,
        ReplayConfig { storage: Storage::Full, ..stored },
    ];
    let draws = Draws { obs: 3, next_obs: 2 };
    for config in configs {
        let mut replay = ReplayBuffer::new(config, gaussian(0.9, 17, Some(10)), 3).unwrap();
        for i in 0..150 {
            replay.push(transition(i, 17, 3, (i % 3) as u32).as_ref()).unwrap();
        }
        replay.set_current_permutation(1);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let mut batch = Batch::with_draws(100, replay.noisy_dim(), 3, draws);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let allocated = pool.install(|| {
            for _ in 0..3 {
                replay.sample(100, &mut rng, &mut batch, draws).unwrap();
            }
            let before = allocations();
            for _ in 0..20 {
                replay.sample(100, &mut rng, &mut batch, draws).unwrap();
            }
            allocations() - before
        });
        assert_eq!(allocated, 0, "{config:?}");
    }
}
