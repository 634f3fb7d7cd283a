//! A vector of reals with a fixed capacity and a runtime length: what a
//! measurement, a command or a trace row carries without touching the heap.

use crate::capacity::{MAX_L, MAX_N};

/// Up to `CAP` reals, `len` of them in use. `Copy`, lives on the stack.
#[derive(Clone, Copy, PartialEq)]
pub struct Fixed<const CAP: usize> {
    len: usize,
    values: [f64; CAP],
}

/// Descriptor coordinates or velocities (at most `MAX_N`).
pub type Coordinates = Fixed<MAX_N>;
/// Inputs (at most `MAX_L`).
pub type Inputs = Fixed<MAX_L>;

impl<const CAP: usize> Fixed<CAP> {
    /// `len` zeros. Panics only on a programming error (len above the capacity,
    /// which sizes checked at load time never reach).
    pub fn zeros(len: usize) -> Self {
        assert!(len <= CAP, "length {len} exceeds the capacity {CAP}");
        Fixed {
            len,
            values: [0.0; CAP],
        }
    }

    /// `len` copies of `value`.
    pub fn repeat(len: usize, value: f64) -> Self {
        let mut v = Self::zeros(len);
        v.as_mut_slice().fill(value);
        v
    }

    /// A copy of `values`; None when there are more than `CAP` of them.
    pub fn from_slice(values: &[f64]) -> Option<Self> {
        (values.len() <= CAP).then(|| {
            let mut v = Self::zeros(values.len());
            v.values[..values.len()].copy_from_slice(values);
            v
        })
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn as_slice(&self) -> &[f64] {
        &self.values[..self.len]
    }

    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.values[..self.len]
    }

    /// The whole capacity, unused entries zero (what a sample carries).
    pub fn padded(&self) -> [f64; CAP] {
        let mut a = [0.0; CAP];
        a[..self.len].copy_from_slice(self.as_slice());
        a
    }
}

impl<const CAP: usize> std::ops::Deref for Fixed<CAP> {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        self.as_slice()
    }
}

impl<const CAP: usize> std::ops::DerefMut for Fixed<CAP> {
    fn deref_mut(&mut self) -> &mut [f64] {
        self.as_mut_slice()
    }
}

impl<const CAP: usize> std::fmt::Debug for Fixed<CAP> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.as_slice().fmt(f)
    }
}
