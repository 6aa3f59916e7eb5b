//! How natural the prior's poses are, against the anatomical joint ranges
//! ([`mano::joint_ranges`]): for random latent codes, for random θp of the same spread as
//! the corpus, for the corpus and for its reconstruction.

use mano::HandModel;
use tch::{Kind, Tensor};

use crate::{Hposer, HposerError};

/// Range statistics of a set of poses.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RangeStats {
    /// Share (0–1) of poses with every joint within range — strict: one distal joint a
    /// few degrees off fails the pose.
    pub poses: f64,
    /// Share (0–1) of (pose, joint) pairs within range.
    pub joints: f64,
    /// Mean angle beyond the range per joint, degrees (0 within range; the sum over a
    /// joint's flexion, abduction and twist).
    pub excess_deg: f64,
}

/// [`RangeStats`] of the four populations.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Naturalness {
    /// z ~ N(0, I), decoded in eval mode.
    pub latent_samples: RangeStats,
    /// θp drawn per value from N(mean, std²) of the corpus (independent values).
    pub random_theta: RangeStats,
    /// The corpus itself.
    pub corpus: RangeStats,
    /// decode(encode(θ)) of the corpus.
    pub reconstructed: RangeStats,
    pub samples: usize,
}

/// Range statistics of poses `[N, 45]` (flat-hand θp of `hand`).
pub fn range_stats(hand: &HandModel, poses: &Tensor) -> Result<RangeStats, HposerError> {
    let v: Vec<f64> = Vec::try_from(poses.to_kind(Kind::Double).flatten(0, -1))?;
    let n = v.len() / 45;
    if n == 0 {
        return Ok(RangeStats {
            poses: f64::NAN,
            joints: f64::NAN,
            excess_deg: f64::NAN,
        });
    }
    let ranges = mano::limits::joint_ranges();
    let beyond = |x: f64, r: [f64; 2]| (r[0] - x).max(x - r[1]).max(0.0);
    let (mut whole, mut joints_in, mut excess) = (0usize, 0usize, 0.0f64);
    for p in v.chunks(45) {
        let a: [f64; 45] = std::array::from_fn(|k| p[k]);
        let mut all = true;
        for (ang, r) in hand.anatomical_angles(&a).iter().zip(&ranges) {
            let e =
                beyond(ang[0], r.flexion) + beyond(ang[1], r.abduction) + beyond(ang[2], r.twist);
            excess += e.to_degrees();
            if e == 0.0 {
                joints_in += 1;
            } else {
                all = false;
            }
        }
        whole += usize::from(all);
    }
    Ok(RangeStats {
        poses: whole as f64 / n as f64,
        joints: joints_in as f64 / (15 * n) as f64,
        excess_deg: excess / (15 * n) as f64,
    })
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
        latent_samples: range_stats(hand, &latent)?,
        random_theta: range_stats(hand, &random)?,
        corpus: range_stats(hand, &c)?,
        reconstructed: range_stats(hand, &prior.reconstruct(&c))?,
        samples: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_stats_count_whole_poses_joints_and_degrees_beyond() {
        let h = mano::open_hand();
        let f = h.rest_frames();
        // Pose 0: rest (in range). Pose 1: the index PIP (joint 2) flexed backwards by
        // 40°, 35° beyond its −5° limit; every other joint at rest.
        let mut bent = [0.0f64; 45];
        for k in 0..3 {
            bent[3 + k] = -40f64.to_radians() * f[1].flexion_axis[k];
        }
        let poses = Tensor::from_slice(&[[0.0; 45], bent].concat()).view([2, 45]);
        let s = range_stats(h, &poses).unwrap();
        assert_eq!(s.poses, 0.5);
        assert!((s.joints - 29.0 / 30.0).abs() < 1e-12, "{}", s.joints);
        assert!(
            (s.excess_deg - 35.0 / 30.0).abs() < 1e-9,
            "{}",
            s.excess_deg
        );
    }
}
