//! Grasp refiners for Table II, reimplemented and trained in this workspace, each a
//! [`tpgp_opt::GraspRefiner`] (the interface JTO also has): a refiner moves a noisy
//! target grasp against its object; a run judges it alone (then reached by the straight
//! line) or as the target TPGP plans to.
//!
//! - [`refinenet`]: GrabNet's RefineNet (Taheri et al. 2020) — the network;
//! - [`contactopt`]: ContactOpt (Grady et al. 2021) — DeepContact and the optimisation
//!   of a grasp towards the contact it predicts ([`contactopt::ContactOpt`]);
//! - [`grasptta`]: GraspTTA (Jiang et al. 2021) — ContactNet and the test-time
//!   adaptation of a grasp to the contact map it predicts ([`grasptta::Tta`]);
//! - [`train`]: the learned parts' training on a benchmark's train split (validated on other objects),
//!   checkpoints as safetensors + JSON sidecar, exact resume, and [`train::Refiner`],
//!   the trained network as a refiner.
//!
//! These are our reimplementations trained on our data, not the authors' models: label
//! their numbers so.

pub mod contactopt;
pub mod grasptta;
pub mod refinenet;
pub mod train;

use std::path::PathBuf;

pub use contactopt::DeepContact;
pub use grasptta::ContactNet;
pub use refinenet::RefineNet;
pub use train::Refiner;

#[derive(Debug, thiserror::Error)]
pub enum RefinerError {
    #[error("{0}")]
    Input(String),
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: PathBuf, message: String },
    #[error(transparent)]
    Tensor(#[from] tensors::TensorError),
    #[error(transparent)]
    Hand(#[from] mano::ManoError),
    #[error(transparent)]
    Sdf(#[from] sdf::SdfError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

impl From<RefinerError> for tpgp_opt::PlanError {
    fn from(e: RefinerError) -> Self {
        match e {
            RefinerError::Hand(e) => Self::Hand(e),
            RefinerError::Sdf(e) => Self::Sdf(e),
            RefinerError::Torch(e) => Self::Torch(e),
            e => Self::Input(e.to_string()),
        }
    }
}
