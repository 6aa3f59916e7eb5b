//! How natural the prior's poses are: the share of poses within the anatomical joint
//! ranges ([`mano::joint_ranges`]) for random latent codes, against random θp of the
//! same spread as the corpus.

use mano::HandModel;
use tch::{Kind, Tensor};

use crate::{Hposer, HposerError};

/// Shares (0–1) of poses within range.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Naturalness {
    /// z ~ N(0, I), decoded in eval mode.
    pub latent_samples: f64,
    /// θp drawn per value from N(mean, std²) of the corpus (independent values).
    pub random_theta: f64,
    /// The corpus itself.
    pub corpus: f64,
    /// decode(encode(θ)) of the corpus.
    pub reconstructed: f64,
    pub samples: usize,
}

/// The share of poses `[N, 45]` within range.
pub fn in_range_share(hand: &HandModel, poses: &Tensor) -> Result<f64, HposerError> {
    let v: Vec<f64> = Vec::try_from(poses.to_kind(Kind::Double).flatten(0, -1))?;
    let n = v.len() / 45;
    if n == 0 {
        return Ok(f64::NAN);
    }
    let inside = v
        .chunks(45)
        .filter(|p| {
            let a: [f64; 45] = std::array::from_fn(|k| p[k]);
            hand.out_of_range_joints(&a).is_empty()
        })
        .count();
    Ok(inside as f64 / n as f64)
}

/// Measures [`Naturalness`] with `n` random draws from a seed (libtorch's global RNG).
pub fn naturalness(
    prior: &Hposer,
    hand: &HandModel,
    corpus: &Tensor,
    n: usize,
    seed: u64,
) -> Result<Naturalness, HposerError> {
    let _g = tch::no_grad_guard();
    tch::manual_seed(seed as i64);
    let dev = prior.vs.device();
    let kind = prior.kind();
    let z = Tensor::randn([n as i64, prior.dim_z], (kind, dev));
    let latent = prior.decode(&z, false);
    let c = corpus.to_kind(kind).to_device(dev);
    let mean = c.mean_dim(&[0i64][..], true, kind);
    let std = c.std_dim(&[0i64][..], true, true);
    let random = Tensor::randn([n as i64, 45], (kind, dev)) * std + mean;
    Ok(Naturalness {
        latent_samples: in_range_share(hand, &latent)?,
        random_theta: in_range_share(hand, &random)?,
        corpus: in_range_share(hand, &c)?,
        reconstructed: in_range_share(hand, &prior.reconstruct(&c))?,
        samples: n,
    })
}
