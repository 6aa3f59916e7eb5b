//! The foundation every crate shares, so that no crate writes its own copy:
//!
//! - [`atomic`]: writes that never leave a half-written file under the final name;
//! - [`h5`]: HDF5 reads checked for presence, shape and finiteness, and typed writes —
//!   every failure names the file and the dataset;
//! - [`lock`]: exclusive locks that keep two processes from writing one output;
//! - [`mem`]: the process's resident memory and its peak, for the performance report;
//! - [`Fnv`]: 64-bit FNV-1a fingerprints (caches, run inputs, seeds mixed with names) and
//!   [`checksum`], the checksum checked files carry;
//! - [`SplitMix`]: the seeded generator behind every random draw of the project.
//!
//! **Invariant:** knows nothing of hands, objects, tensors or the paper.

pub mod atomic;
mod fnv;
pub mod h5;
pub mod lock;
pub mod mem;
mod rng;

pub use fnv::{Fnv, checksum, hash_str};
pub use rng::SplitMix;

use std::path::PathBuf;

/// A file operation that failed: the file and what went wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct FileError {
    pub path: PathBuf,
    pub message: String,
}

impl FileError {
    pub fn new(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            message: message.into(),
        }
    }
}
