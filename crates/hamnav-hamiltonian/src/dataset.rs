//! Trajectory datasets `D = {t_0:N, q_0:N, zeta_0:N, u}` of section 2: windows of `N + 1`
//! samples recorded under one constant control, shifted to start at position 0 (section 3.1,
//! translation equivariance), with their validation, file metadata, and the reassembly of a
//! flight's contiguous windows into one trajectory (for multi-step rollouts).
//!
//! The on-disk format (MCAP with JSON messages) is documented in `docs/dataset-format.md`
//! and implemented in `dataset/mcap_io.rs`.

mod error;
mod mcap_io;
mod windows;

use std::path::Path;

pub use error::{DatasetError, RecordId};
pub use mcap_io::{
    DATASET_METADATA_NAME, FORMAT_VERSION, WINDOW_SCHEMA_JSON, WINDOW_SCHEMA_NAME, WINDOW_TOPIC,
};
pub use windows::{Dataset, DatasetMeta, FlightTrajectory, ReadOptions, Window};

/// The dataset's files (`mcap_io.rs`).
impl Dataset {
    /// Reads and validates a dataset file with the default checks.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, DatasetError> {
        Ok(mcap_io::read(path.as_ref(), &ReadOptions::default())?.0)
    }

    /// Reads and validates a dataset file, returning its metadata too.
    pub fn read_with(
        path: impl AsRef<Path>,
        options: &ReadOptions,
    ) -> Result<(Self, DatasetMeta), DatasetError> {
        mcap_io::read(path.as_ref(), options)
    }

    /// Validates the dataset and writes it atomically (a temporary file in the same folder,
    /// then a rename) with its metadata. The bytes depend only on the data and metadata.
    pub fn write(&self, path: impl AsRef<Path>, meta: &DatasetMeta) -> Result<(), DatasetError> {
        let path = path.as_ref();
        self.validate_as(path, &ReadOptions::default())?;
        mcap_io::write(path, self, meta)
    }
}
