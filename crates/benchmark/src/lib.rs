//! The problems every planner solves, as data: read, written and split here, made
//! elsewhere (the grasp synthesiser measures and fills them).
//!
//! - [`schema`]: [`Benchmark`] (objects, samples, the HPoser pose corpus), its HDF5
//!   file, the object-level [`Split`]s and the [`GraspType`] labels;
//! - [`objects`]: objects placed on the table (the procedural set or a mesh folder);
//! - [`motion`]: start poses, the ground-truth reaches from them, the noise model;
//! - [`grab`], [`contactpose`]: the real datasets (licensed to each user) read into
//!   [`recorded::Recorded`] problems with TOCH's and Contact2Grasp's protocols;
//!   [`recorded`] is what they share.
//!
//! **Invariant:** depends on no planner, physics or metrics crate — anyone can read a
//! benchmark without linking them. Every random draw comes from the seed given.

pub mod contactpose;
pub mod grab;
pub mod motion;
pub mod objects;
pub mod recorded;
pub mod schema;

pub use motion::{DIM, Pose51};
pub use objects::Object;
pub use schema::{BenchObject, Benchmark, GraspType, Sample, Split};

use std::path::PathBuf;

/// The highest frame rate a file may state (recordings run at 30–240 fps).
pub const MAX_FPS: f64 = 10_000.0;

/// Whether `fps` is a frame rate: finite, positive, at most [`MAX_FPS`].
pub(crate) fn is_frame_rate(fps: f64) -> bool {
    fps.is_finite() && fps > 0.0 && fps <= MAX_FPS
}

/// Errors of reading, writing or assembling a benchmark; each names the file or object.
#[derive(Debug, thiserror::Error)]
pub enum BenchmarkError {
    #[error("{0}")]
    Input(String),
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error(transparent)]
    Hand(#[from] mano::ManoError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

impl From<util::FileError> for BenchmarkError {
    fn from(e: util::FileError) -> Self {
        Self::File {
            path: e.path,
            message: e.message,
        }
    }
}

/// An error naming `path`.
pub(crate) fn err(path: &std::path::Path, message: impl Into<String>) -> BenchmarkError {
    BenchmarkError::File {
        path: path.to_owned(),
        message: message.into(),
    }
}
