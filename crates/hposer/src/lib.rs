//! HPoser — the learned hand-pose prior TPGP interpolates in (paper Sec. III-A), a
//! VPoser-v2-style VAE over the 45 finger-pose values θp:
//!
//! - encoder: BN(45) → Linear(45, H) → LeakyReLU → BN(H) → Dropout → Linear(H, H) →
//!   Linear(H, H) → N(μ = Linear(H, dz), σ = softplus(Linear(H, dz)));
//! - decoder: Linear(dz, H) → LeakyReLU → Dropout → Linear(H, H) → LeakyReLU →
//!   Linear(H, 15·6) → 6-D rotation (Gram–Schmidt of the 3 × 2 columns b1, b2) →
//!   rotation matrix → axis-angle.
//!
//! [`train`] fits it with VPoser's loss (KL + L1 on hand vertices through the hand layer,
//! plus geodesic and joint terms in the early epochs) and writes a safetensors checkpoint
//! with a JSON sidecar every epoch; training resumes from the last one bit for bit.
//!
//! The same network serves a robot hand ([`model::Space::Joints`]): its joint angles
//! mapped to [−1, 1] across their limits on the way in, a sigmoid onto the limits on the
//! way out (every decoded pose within them), trained through the hand's
//! [`mano::DiffHand`] ([`train::train_in`], [`train::Body::Joints`]); the sidecar records
//! the hand, its joints and limits.

pub mod corpus;
pub mod model;
pub mod quality;
pub mod rotation;
pub mod train;

pub use model::Hposer;

/// Errors of this crate, naming the file at fault.
#[derive(Debug, thiserror::Error)]
pub enum HposerError {
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Tensor(#[from] tensors::TensorError),
    #[error(transparent)]
    Hand(#[from] mano::ManoError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        path: std::path::PathBuf,
        message: String,
    },
}
