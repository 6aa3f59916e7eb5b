//! The experiment runner (DESIGN.md §11): methods × samples of a benchmark, planned in
//! batches, judged by the paper's metrics and physics, each (method, sample) record
//! appended to a JSON-lines store as it finishes so a killed run resumes without redoing
//! or losing work; and the paper's tables rendered from the store.

pub mod bench;
pub mod figures;
pub mod inputs;
pub mod methods;
pub mod records;
pub mod render;
pub mod runner;
pub mod single;
pub mod tables;

pub use inputs::RunInputs;
pub use methods::Method;
pub use records::{Record, Store};
pub use runner::{RunSpec, run};

use std::path::PathBuf;

/// Errors of a run; each names the file, method or sample concerned.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{0}")]
    Input(String),
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error(transparent)]
    Data(#[from] datasets::DataError),
    #[error(transparent)]
    Plan(#[from] tpgp_opt::PlanError),
    #[error(transparent)]
    Hand(#[from] mano::ManoError),
    #[error(transparent)]
    Sdf(#[from] sdf::SdfError),
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    #[error(transparent)]
    Metrics(#[from] metrics::MetricsError),
    #[error(transparent)]
    Hposer(#[from] hposer::HposerError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}
