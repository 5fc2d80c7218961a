//! Protocol records as iceoryx2 carries them.

use iceoryx2::prelude::ZeroCopySend;
use protocol::Record;

/// A wire record in shared memory: the same bytes (`repr(transparent)`), named for iceoryx2 by
/// the record's [`Record::TYPE_NAME`], so services of different layouts refuse each other.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(transparent)]
pub struct Shm<T>(pub T);

// SAFETY: a `Record` is `bytemuck::Pod`: `#[repr(C)]`, no pointers or references, no padding,
// every bit pattern a value, so its bytes mean the same in every process that maps them;
// `Shm` is `repr(transparent)` and adds nothing to that layout.
unsafe impl<T: Record> ZeroCopySend for Shm<T> {
    unsafe fn type_name() -> &'static str {
        T::TYPE_NAME
    }
}
