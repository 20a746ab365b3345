//! The control input `u` of the loop (one entry per model input, at most six: eq. ham_dyn's
//! `u`), as the tracking law computes it and the actuation applies it.

/// A control input `u` (one entry per model input, at most six), as applied to the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Input {
    pub(crate) values: [f64; 6],
    pub(crate) len: usize,
}

impl Input {
    /// The input with entries `u` (at most six).
    pub(crate) fn from_slice(u: &[f64]) -> Self {
        let mut values = [0.0; 6];
        let len = u.len().min(6);
        values[..len].copy_from_slice(&u[..len]);
        Self { values, len }
    }

    /// The entries.
    pub(crate) fn as_slice(&self) -> &[f64] {
        &self.values[..self.len]
    }

    /// `|self - other|`.
    pub(crate) fn distance(&self, other: &Self) -> f64 {
        self.as_slice().iter().zip(other.as_slice()).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()
    }
}
