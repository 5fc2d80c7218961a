//! `nn::compute::init` in a process of its own (rayon's global pool is per process, so this is
//! not a module of the `all` test binary, whose tests start the pool implicitly).

use nn::compute::{ComputeInitError, FloatMode, PoolThreads, set_thread_float_mode, thread_float};
use std::hint::black_box;

/// Subnormal arithmetic as the calling thread does it, worked out by hand: 2^-126 * 2^-3 is the
/// subnormal 2^-129 under IEEE and 0 when flushed.
fn subnormal_product() -> f32 {
    black_box(f32::MIN_POSITIVE) * black_box(0.125f32)
}

/// 2^-129 from its bits (2^20 times the smallest subnormal, 2^-149): `2f32.powi(-129)` is 0 in a
/// debug build, where 2^129 overflows before the division.
const SUBNORMAL: f32 = f32::from_bits(1 << 20);

#[test]
fn init_sets_the_float_mode_in_the_calling_thread_and_in_every_pool_thread() {
    // A new thread inherits its creator's float environment, so start from a known IEEE thread.
    std::thread::spawn(|| {
        set_thread_float_mode(FloatMode::Ieee).unwrap();
        assert_eq!(subnormal_product(), SUBNORMAL, "IEEE keeps the subnormal");
        assert!(thread_float().is(FloatMode::Ieee));

        let threads = nn::compute::init(FloatMode::Flush, PoolThreads::Exactly(3)).unwrap();
        assert_eq!(threads.float_mode, FloatMode::Flush);
        assert!(threads.main.ftz && threads.main.daz && threads.main.flushes, "{threads:?}");
        assert_eq!(threads.pool.len(), 3);
        assert!(threads.pool.iter().all(|t| t.is(FloatMode::Flush)), "{threads:?}");
        assert_eq!(subnormal_product(), 0.0, "the calling thread flushes");
        // Read again inside the pool, independently of the report.
        let products = rayon::broadcast(|_| subnormal_product().to_bits());
        assert_eq!(products, vec![0; 3], "every pool thread flushes");
        assert_eq!(nn::compute::pool_threads(), 3);

        // The pool exists now: a second init cannot set up its threads.
        assert_eq!(nn::compute::init(FloatMode::Flush, PoolThreads::Exactly(2)), Err(ComputeInitError::PoolStarted));

        // Back to IEEE in this thread only.
        set_thread_float_mode(FloatMode::Ieee).unwrap();
        assert_eq!(subnormal_product(), SUBNORMAL);
        assert!(thread_float().is(FloatMode::Ieee) && !thread_float().is(FloatMode::Flush));
    })
    .join()
    .unwrap();
}

#[test]
fn float_modes_parse_from_their_names_and_refuse_others() {
    assert_eq!("flush".parse::<FloatMode>(), Ok(FloatMode::Flush));
    assert_eq!("ieee".parse::<FloatMode>(), Ok(FloatMode::Ieee));
    let err = "ftz".parse::<FloatMode>().unwrap_err();
    assert!(err.contains("'ftz'") && err.contains("flush") && err.contains("ieee"), "{err}");
    assert_eq!(FloatMode::Flush.name(), "flush");
}
