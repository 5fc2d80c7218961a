//! The compute threads of a process and how they treat subnormal floats.
//!
//! Training drives some values into the subnormal range (below `f32::MIN_POSITIVE`, about
//! 1.2e-38; see ARCHITECTURE.md for where they come from), and on x86 every multiply or FMA
//! with a subnormal operand or result takes a microcode assist about a hundred times slower than
//! the plain instruction. Measured here: ANF-SAC at HalfCheetah n_f 0.98 fell from 190 to 28
//! updates/s within 11k updates with IEEE subnormals, and held 135–194 for 30k with
//! flush-to-zero (FTZ: subnormal results become 0) and denormals-are-zero (DAZ: subnormal
//! operands read as 0). Values that small carry no information for learning, so every thread
//! that does float work runs with both flags, as PyTorch's `set_flush_denormal` and XLA's CPU
//! backend do.
//!
//! The flags live in each thread's MXCSR register, so they must be set in every thread: [`init`]
//! sets them in the calling thread and builds rayon's global pool with a start handler that sets
//! them in each pool thread, then reads them back from every thread. Every binary calls it
//! before any float work, so both sides of a bit-for-bit comparison run in the same mode.
//!
//! Rust documents a changed MXCSR as undefined behaviour because LLVM folds constant float
//! expressions at compile time under IEEE rules. The flags are therefore set once, at a thread's
//! start, and never changed back; the only possible difference is that a constant expression
//! with a subnormal result, folded by the compiler, keeps it where the CPU would flush it. No
//! result of ours depends on that.

use serde::Serialize;

/// How a thread's float arithmetic treats subnormal numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FloatMode {
    /// IEEE 754: subnormals are computed exactly, slowly (the CPU's default).
    Ieee,
    /// Flush-to-zero and denormals-are-zero: subnormal results and operands are 0 (the default of
    /// every anf process).
    Flush,
}

impl FloatMode {
    /// The mode's name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            FloatMode::Ieee => "ieee",
            FloatMode::Flush => "flush",
        }
    }
}

impl std::str::FromStr for FloatMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "ieee" => Ok(FloatMode::Ieee),
            "flush" => Ok(FloatMode::Flush),
            other => Err(format!("unknown float mode '{other}': use 'flush' (FTZ and DAZ) or 'ieee'")),
        }
    }
}

/// What one thread's float unit does, read inside that thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ThreadFloat {
    /// The flush-to-zero flag is set.
    pub ftz: bool,
    /// The denormals-are-zero flag is set.
    pub daz: bool,
    /// Measured, not read from flags: a product with a subnormal result came out 0, and a
    /// subnormal operand was read as 0.
    pub flushes: bool,
}

impl ThreadFloat {
    /// Whether the thread runs in `mode`, by flags and by measurement.
    pub fn is(&self, mode: FloatMode) -> bool {
        let flush = mode == FloatMode::Flush;
        self.ftz == flush && self.daz == flush && self.flushes == flush
    }
}

/// The compute threads of a process after [`init`]: the calling thread and rayon's pool.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ComputeThreads {
    /// The mode every thread was asked to run in.
    pub float_mode: FloatMode,
    /// The thread that called [`init`] (a process's main thread).
    pub main: ThreadFloat,
    /// Every thread of rayon's global pool, by index.
    pub pool: Vec<ThreadFloat>,
}

/// The compute threads could not be set up.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ComputeInitError {
    /// Something ran on rayon's global pool before [`init`], so its threads were started without
    /// the float mode.
    #[error("rayon's thread pool was started before the float mode was set: call nn::compute::init first")]
    PoolStarted,
    /// The pool could not be built.
    #[error("cannot start rayon's thread pool: {0}")]
    Pool(String),
    /// This CPU architecture has no supported way to set the mode.
    #[error("float mode {0} is not supported on this CPU architecture (x86_64 only)")]
    Unsupported(&'static str),
    /// A thread does not run in the requested mode after setting it.
    #[error("thread {thread} runs with {found:?} instead of float mode {mode}")]
    NotApplied {
        /// "main" or "pool N".
        thread: String,
        /// Its flags and behaviour.
        found: ThreadFloat,
        /// The mode asked for.
        mode: &'static str,
    },
}

/// How many threads rayon's pool gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoolThreads {
    /// `RAYON_NUM_THREADS` if set, else one per core (rayon's own default).
    FromEnvironment,
    /// Exactly this many (at least 1), whatever the environment says.
    Exactly(usize),
}

/// Sets `mode` in the calling thread, starts rayon's global pool with every thread in `mode`,
/// and reads the mode back from every thread. Call it first in `main`, before anything uses
/// rayon or does float work; a process calls it once.
pub fn init(mode: FloatMode, threads: PoolThreads) -> Result<ComputeThreads, ComputeInitError> {
    set_thread_float_mode(mode)?;
    let mut builder = rayon::ThreadPoolBuilder::new().start_handler(move |_| {
        // Cannot fail here: the same call succeeded on the calling thread above.
        let _ = set_thread_float_mode(mode);
    });
    if let PoolThreads::Exactly(n) = threads {
        builder = builder.num_threads(n.max(1));
    }
    builder.build_global().map_err(|e| {
        // rayon reports an existing global pool only through its message.
        if e.to_string().contains("already") {
            ComputeInitError::PoolStarted
        } else {
            ComputeInitError::Pool(e.to_string())
        }
    })?;
    let report = ComputeThreads { float_mode: mode, main: thread_float(), pool: rayon::broadcast(|_| thread_float()) };
    let threads = std::iter::once(("main".to_owned(), report.main))
        .chain(report.pool.iter().enumerate().map(|(i, t)| (format!("pool {i}"), *t)));
    for (thread, found) in threads {
        if !found.is(mode) {
            return Err(ComputeInitError::NotApplied { thread, found, mode: mode.name() });
        }
    }
    Ok(report)
}

#[cfg(target_arch = "x86_64")]
mod mxcsr {
    /// MXCSR bit 6: denormals-are-zero.
    pub const DAZ: u32 = 1 << 6;
    /// MXCSR bit 15: flush-to-zero.
    pub const FTZ: u32 = 1 << 15;

    pub fn read() -> u32 {
        let mut value: u32 = 0;
        // SAFETY: `stmxcsr` stores the 4-byte MXCSR register to the given address, which points
        // to a live, writable, aligned u32; it changes no register and no flag. SSE is part of
        // x86_64's baseline.
        unsafe { core::arch::asm!("stmxcsr [{}]", in(reg) &mut value, options(nostack, preserves_flags)) };
        value
    }

    pub fn write(value: u32) {
        // SAFETY: `ldmxcsr` loads MXCSR from a live, aligned u32. The callers only toggle FTZ
        // and DAZ, valid bits on every x86_64 CPU with SSE2 (DAZ: every CPU since the Pentium
        // 4's later steppings; x86_64 requires it), leaving exception masks and rounding
        // as they were; see the module doc for what the changed flags mean to the compiler.
        unsafe { core::arch::asm!("ldmxcsr [{}]", in(reg) &value, options(nostack, readonly, preserves_flags)) };
    }
}

/// Threads in rayon's global pool.
pub fn pool_threads() -> usize {
    rayon::current_num_threads()
}

/// Sets `mode` in the calling thread only (see [`init`] for every compute thread).
pub fn set_thread_float_mode(mode: FloatMode) -> Result<(), ComputeInitError> {
    #[cfg(target_arch = "x86_64")]
    {
        let flags = mxcsr::FTZ | mxcsr::DAZ;
        let csr = mxcsr::read();
        mxcsr::write(match mode {
            FloatMode::Flush => csr | flags,
            FloatMode::Ieee => csr & !flags,
        });
        Ok(())
    }
    #[cfg(not(target_arch = "x86_64"))]
    match mode {
        FloatMode::Ieee => Ok(()),
        FloatMode::Flush => Err(ComputeInitError::Unsupported(mode.name())),
    }
}

/// The calling thread's flags, and whether it actually flushes subnormals.
pub fn thread_float() -> ThreadFloat {
    #[cfg(target_arch = "x86_64")]
    let (ftz, daz) = {
        let csr = mxcsr::read();
        (csr & mxcsr::FTZ != 0, csr & mxcsr::DAZ != 0)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let (ftz, daz) = (false, false);
    ThreadFloat { ftz, daz, flushes: flushes_subnormals() }
}

/// Runs a product whose exact result is subnormal and one with a subnormal operand, through
/// `black_box` so that the compiler cannot fold them: both give 0 only when the CPU flushes.
fn flushes_subnormals() -> bool {
    use std::hint::black_box;
    let tiny = black_box(f32::MIN_POSITIVE);
    // 2^-126 * 2^-3 = 2^-129: subnormal, exact under IEEE, 0 under FTZ.
    let result_flushed = black_box(tiny * black_box(0.125f32)) == 0.0;
    // 2^-130 is subnormal; times 2^10 it would be 2^-120, a normal number, unless DAZ reads it
    // as 0.
    let subnormal = black_box(f32::from_bits(1 << 19));
    let operand_flushed = black_box(subnormal * black_box(1024.0f32)) == 0.0;
    result_flushed && operand_flushed
}
