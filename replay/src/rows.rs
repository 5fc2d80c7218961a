//! One field of the buffer's struct-of-arrays storage: fixed-width rows, one
//! per transition, contiguous in one `Vec` that grows up to the capacity.

use serde::{Deserialize, Serialize};

/// Rows reserved on first use, so a small buffer does not reallocate often.
const FIRST_ROWS: usize = 1024;

/// `width` values per transition, row `i` at `data[i * width..(i + 1) * width]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Rows<T> {
    width: usize,
    data: Vec<T>,
}

impl<T: Copy> Rows<T> {
    /// No rows yet; nothing allocated.
    pub(crate) fn new(width: usize) -> Rows<T> {
        Rows { width, data: Vec::new() }
    }

    /// Row `index` (an existing row).
    pub(crate) fn row(&self, index: usize) -> &[T] {
        &self.data[index * self.width..(index + 1) * self.width]
    }

    /// Row `index` for writing: an existing row, or the next one, appended
    /// and filled with `fill`. The allocation doubles (from [`FIRST_ROWS`]) but
    /// never reserves more than `capacity` rows, so a full buffer holds no
    /// slack.
    pub(crate) fn slot(&mut self, index: usize, capacity: usize, fill: T) -> &mut [T] {
        let (start, end) = (index * self.width, (index + 1) * self.width);
        if end > self.data.len() {
            debug_assert_eq!(start, self.data.len(), "rows are appended in order");
            if end > self.data.capacity() {
                let rows = (2 * index).max(FIRST_ROWS).min(capacity).max(index + 1);
                self.data.reserve_exact(rows * self.width - self.data.len());
            }
            self.data.resize(end, fill);
        }
        &mut self.data[start..end]
    }

    /// Whether these are `rows` rows as wide as `other`'s.
    pub(crate) fn has_shape(&self, other: &Rows<T>, rows: usize) -> bool {
        self.width == other.width && self.data.len() == rows * self.width
    }

    /// Every value, row after row.
    pub(crate) fn values(&self) -> &[T] {
        &self.data
    }

    /// Forgets every row, keeping the allocation.
    pub(crate) fn clear(&mut self) {
        self.data.clear();
    }

    /// Bytes allocated.
    pub(crate) fn allocated_bytes(&self) -> usize {
        self.data.capacity() * size_of::<T>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grows_by_doubling_and_stops_at_capacity() {
        let mut rows = Rows::<f32>::new(3);
        rows.slot(0, 5000, 0.0).copy_from_slice(&[1.0, 2.0, 3.0]);
        assert_eq!(rows.allocated_bytes(), FIRST_ROWS * 3 * 4);
        for i in 1..5000 {
            rows.slot(i, 5000, i as f32);
        }
        assert_eq!(rows.allocated_bytes(), 5000 * 3 * 4, "no slack once full");
        assert_eq!(rows.row(0), &[1.0, 2.0, 3.0]);
        assert_eq!(rows.row(4999), &[4999.0; 3]);
        rows.slot(0, 5000, 0.0).copy_from_slice(&[7.0; 3]);
        assert_eq!(rows.row(0), &[7.0; 3], "existing rows are overwritten in place");
    }

    #[test]
    fn zero_width_rows_take_no_memory() {
        let mut rows = Rows::<u64>::new(0);
        for i in 0..10 {
            assert!(rows.slot(i, 10, 0).is_empty());
        }
        assert_eq!(rows.allocated_bytes(), 0);
    }
}
