//! The SET topology update (drop the smallest-magnitude connections, grow as many at random
//! absent positions) and the uniform sampler of absent positions it shares with initialisation.

use rand::{Rng, RngExt};

use crate::Float;
use crate::error::SetError;
use crate::sparse::{SparseLayer, TopologyId};
use crate::sparsity::floor_count;

/// Marker in [`TopologyUpdate`]'s source list for a grown connection.
const GROWN: u32 = u32::MAX;

/// Bitset of occupied positions `p = j * n_in + i` (output `j`, input `i`) of one layer:
/// `n_in * n_out` bits, 1.2 MB for a 37,600 x 256 layer.
pub(crate) struct Occupancy {
    bits: Vec<u64>,
    capacity: usize,
    count: usize,
}

impl Occupancy {
    pub(crate) fn empty(n_in: usize, n_out: usize) -> Self {
        let capacity = n_in * n_out;
        Occupancy { bits: vec![0; capacity.div_ceil(64)], capacity, count: 0 }
    }

    /// Marks `p` occupied; false if it already was.
    fn insert(&mut self, p: usize) -> bool {
        let (word, bit) = (p / 64, 1u64 << (p % 64));
        let fresh = self.bits[word] & bit == 0;
        self.bits[word] |= bit;
        self.count += usize::from(fresh);
        fresh
    }

    fn contains(&self, p: usize) -> bool {
        self.bits[p / 64] & (1u64 << (p % 64)) != 0
    }
}

/// Draws `n` distinct positions uniformly at random among the absent ones of `occ`, marks them
/// occupied and returns them sorted.
///
/// While the layer stays at most 90% dense this is rejection sampling (at most 10 draws per
/// position on average, no list of candidates); denser, it enumerates the absent positions and
/// picks `n` by a partial Fisher-Yates shuffle. Both give every `n`-subset of absent positions the
/// same probability.
pub(crate) fn grow_uniform<R: Rng + ?Sized>(occ: &mut Occupancy, n: usize, rng: &mut R) -> Vec<usize> {
    let absent = occ.capacity - occ.count;
    assert!(n <= absent, "cannot grow {n} connections into {absent} absent positions");
    let mut out = Vec::with_capacity(n);
    if (occ.count + n) as f64 <= 0.9 * occ.capacity as f64 {
        while out.len() < n {
            let p = rng.random_range(0..occ.capacity as u64) as usize;
            if occ.insert(p) {
                out.push(p);
            }
        }
    } else {
        let mut candidates: Vec<usize> = (0..occ.capacity).filter(|&p| !occ.contains(p)).collect();
        for k in 0..n {
            let pick = rng.random_range(k as u64..candidates.len() as u64) as usize;
            candidates.swap(k, pick);
            occ.insert(candidates[k]);
        }
        candidates.truncate(n);
        out = candidates;
    }
    out.sort_unstable();
    out
}

/// What a topology update did, slot by slot, so state stored parallel to the weights (Adam
/// moments) can follow.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopologyUpdate {
    before: TopologyId,
    after: TopologyId,
    /// For each slot of the new layout, the slot it came from, or [`GROWN`].
    source: Vec<u32>,
    changed: usize,
}

impl TopologyUpdate {
    /// The connection set before the update.
    pub fn before(&self) -> TopologyId {
        self.before
    }

    /// The connection set after the update.
    pub fn after(&self) -> TopologyId {
        self.after
    }

    /// Number of connections dropped (= number grown).
    pub fn changed(&self) -> usize {
        self.changed
    }

    /// Number of slots of the new layout (= connections of the layer).
    pub fn len(&self) -> usize {
        self.source.len()
    }

    /// True for a layer without connections.
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }

    /// The old slot new slot `slot` came from, `None` if it was grown.
    pub fn source(&self, slot: usize) -> Option<usize> {
        match self.source[slot] {
            GROWN => None,
            s => Some(s as usize),
        }
    }

    /// Rearranges `old` (one value per old slot) into the new layout; grown slots get `fill`.
    pub fn remap<T: Copy>(&self, old: &[T], fill: T) -> Vec<T> {
        assert_eq!(old.len(), self.source.len(), "remap: one value per old slot");
        self.source.iter().map(|&s| if s == GROWN { fill } else { old[s as usize] }).collect()
    }
}

impl<T: Float> SparseLayer<T> {
    /// SET update: drop the `floor(drop_fraction * connections)` existing connections with the
    /// smallest `|w|` over the whole layer (ties broken by storage order), then grow as many at
    /// positions drawn uniformly from those absent after the drop (so a just-dropped position may
    /// come back), with weight exactly 0. The count stays constant; biases are untouched.
    ///
    /// The authors' code drops every weight with `|w|` at or below the value at index
    /// `int(drop_fraction * N)` of the sorted magnitudes instead: `int(drop_fraction * N) + 1`
    /// connections plus every tie at that threshold (and grown weights are exactly 0, so ties
    /// are common). A fixed count keeps `drop_fraction` what it says and the rule independent
    /// of ties, so we keep it; for distinct magnitudes the two differ by one connection.
    ///
    /// The returned [`TopologyUpdate`] must be applied to the layer's Adam moments
    /// ([`crate::Adam::apply_topology`]); target layers follow with
    /// [`SparseLayer::adopt_topology`].
    pub fn set_update<R: Rng + ?Sized>(&mut self, drop_fraction: f64, rng: &mut R) -> Result<TopologyUpdate, SetError> {
        if !(drop_fraction.is_finite() && (0.0..=1.0).contains(&drop_fraction)) {
            return Err(SetError::InvalidDropFraction { value: drop_fraction });
        }
        let nnz = self.connections();
        let n_drop = floor_count(drop_fraction * nnz as f64).min(nnz);
        let before = self.topology;
        if n_drop == 0 {
            return Ok(TopologyUpdate { before, after: before, source: (0..nnz as u32).collect(), changed: 0 });
        }

        let magnitude = |s: u32| self.values[s as usize].as_f64().abs();
        let mut order: Vec<u32> = (0..nnz as u32).collect();
        order.select_nth_unstable_by(n_drop - 1, |&a, &b| magnitude(a).total_cmp(&magnitude(b)).then(a.cmp(&b)));
        let mut dropped = vec![false; nnz];
        for &s in &order[..n_drop] {
            dropped[s as usize] = true;
        }
        drop(order);

        let mut occ = Occupancy::empty(self.n_in, self.n_out);
        for j in 0..self.n_out {
            let e = self.row_ptr[j]..self.row_ptr[j + 1];
            for (&c, &gone) in self.cols[e.clone()].iter().zip(&dropped[e]) {
                if !gone {
                    occ.insert(j * self.n_in + c as usize);
                }
            }
        }
        let grown = grow_uniform(&mut occ, n_drop, rng);

        let mut row_ptr = Vec::with_capacity(self.n_out + 1);
        let mut cols = Vec::with_capacity(nnz);
        let mut values = Vec::with_capacity(nnz);
        let mut source = Vec::with_capacity(nnz);
        row_ptr.push(0);
        let mut g = 0;
        for j in 0..self.n_out {
            let row_end = (j + 1) * self.n_in;
            let mut e = self.row_ptr[j];
            let e_end = self.row_ptr[j + 1];
            loop {
                while e < e_end && dropped[e] {
                    e += 1;
                }
                let old = (e < e_end).then(|| j * self.n_in + self.cols[e] as usize);
                let new = (g < grown.len() && grown[g] < row_end).then(|| grown[g]);
                let take_old = match (old, new) {
                    (None, None) => break,
                    (Some(o), Some(n)) => o < n,
                    (Some(_), None) => true,
                    (None, Some(_)) => false,
                };
                if take_old {
                    cols.push(self.cols[e]);
                    values.push(self.values[e]);
                    source.push(e as u32);
                    e += 1;
                } else {
                    cols.push((grown[g] - j * self.n_in) as u32);
                    values.push(T::zero());
                    source.push(GROWN);
                    g += 1;
                }
            }
            row_ptr.push(cols.len());
        }
        debug_assert_eq!(cols.len(), nnz);

        self.set_topology(row_ptr, cols, values, TopologyId::fresh());
        Ok(TopologyUpdate { before, after: self.topology, source, changed: n_drop })
    }
}
