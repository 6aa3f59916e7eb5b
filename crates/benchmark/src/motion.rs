//! Start poses, ground-truth approach sequences and the noise model, on 51-value hand
//! poses `(translation 3, global orient 3, θp 45)` in object coordinates.

use tpgp_config::DataConfig;

/// Hand parameters per pose: translation, global orient (axis-angle), θp.
pub const DIM: usize = 51;
pub type Pose51 = [f64; DIM];

/// Minimum-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on [0, 1] (clamped outside).
pub fn min_jerk(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// World position of the palm centre of `pose`, from the model's rest palm centre `c`
/// and rest wrist `j0`: x = R(c − J0) + J0 + transl (independent of θp).
pub fn palm_centre(pose: &Pose51, c: [f64; 3], j0: [f64; 3]) -> [f64; 3] {
    let r = mano::rotation_matrix([pose[3], pose[4], pose[5]]);
    let d = [0, 1, 2].map(|k| c[k] - j0[k]);
    [0, 1, 2].map(|i| (0..3).map(|k| r[i][k] * d[k]).sum::<f64>() + j0[i] + pose[i])
}

/// The start pose: zero finger pose, the target's orientation, moved `offset` metres
/// back from the target palm along the object-centre → palm-centre direction.
pub fn start_pose(target: &Pose51, object_centre: [f64; 3], palm: [f64; 3], offset: f64) -> Pose51 {
    let d = [0, 1, 2].map(|k| palm[k] - object_centre[k]);
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-12);
    let mut s = *target;
    for k in 0..3 {
        s[k] += offset * d[k] / n;
    }
    for x in &mut s[6..] {
        *x = 0.0;
    }
    s
}

/// The ground-truth approach: `frames + 1` poses from `start` to `target` at the data's
/// frame rate. The wrist follows a minimum-jerk reach; the fingers pre-shape from the
/// start's finger pose to the target's by a minimum-jerk profile over the second half,
/// so they close as the palm arrives.
pub fn approach(start: &Pose51, target: &Pose51, frames: usize) -> Vec<Pose51> {
    (0..=frames)
        .map(|i| {
            let tau = i as f64 / frames as f64;
            let (s, f) = (min_jerk(tau), min_jerk((tau - 0.5) / 0.5));
            std::array::from_fn(|k| {
                let w = if k < 6 { s } else { f };
                start[k] + (target[k] - start[k]) * w
            })
        })
        .collect()
}

/// The input target: the ground-truth grasp with independent Gaussian noise, σ from the
/// config per group — global orient (added to the axis-angle), translation and each θp
/// value (TOCH's magnitudes: 0.05 rad, 1 cm, 0.1 rad).
pub fn noisy(gt: &Pose51, cfg: &DataConfig, rng: &mut util::SplitMix) -> Pose51 {
    std::array::from_fn(|k| {
        let s = match k {
            0..3 => cfg.noise_transl,
            3..6 => cfg.noise_global_orient,
            _ => cfg.noise_hand_pose,
        };
        gt[k] + s * rng.gaussian()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_has_zero_velocity_and_acceleration_at_both_ends() {
        let h = 1e-4;
        for t in [0.0, 1.0] {
            let v = (min_jerk(t + h) - min_jerk(t - h)) / (2.0 * h);
            let a = (min_jerk(t + h) - 2.0 * min_jerk(t) + min_jerk(t - h)) / (h * h);
            // One-sided at the ends because of the clamp; both are zero there anyway.
            assert!(v.abs() < 1e-3 && a.abs() < 1e-1, "t={t}: v={v} a={a}");
        }
        assert_eq!(min_jerk(0.0), 0.0);
        assert_eq!(min_jerk(1.0), 1.0);
        assert!((min_jerk(0.5) - 0.5).abs() < 1e-15);
        // Its third derivative at 0 is 60.
        let j = (min_jerk(3.0 * h) - 3.0 * min_jerk(2.0 * h) + 3.0 * min_jerk(h)) / h.powi(3);
        assert!((j - 60.0).abs() < 0.1, "{j}");
    }

    #[test]
    fn start_is_offset_along_centre_to_palm_with_open_fingers() {
        let mut t = [0.1; DIM];
        t[3..6].copy_from_slice(&[0.0, 0.0, 0.0]);
        let s = start_pose(&t, [0.0, 0.0, 0.0], [0.0, 0.3, 0.4], 0.1);
        assert!((s[0] - 0.1).abs() < 1e-15);
        assert!((s[1] - 0.16).abs() < 1e-15 && (s[2] - 0.18).abs() < 1e-15);
        assert!(s[6..].iter().all(|x| *x == 0.0));
        let a = approach(&s, &t, 30);
        assert_eq!(a.len(), 31);
        assert_eq!(a[0], s);
        assert_eq!(a[30], t);
        // The fingers do not move in the first half.
        assert!(a[15][6..].iter().all(|x| *x == 0.0));
    }

    #[test]
    fn noise_has_the_configured_spread() {
        let cfg = DataConfig::default();
        let mut rng = util::SplitMix(7);
        let gt = [0.0; DIM];
        let n = 4000;
        let mut ss = [0.0; 3];
        for _ in 0..n {
            let p = noisy(&gt, &cfg, &mut rng);
            ss[0] += p[..3].iter().map(|x| x * x).sum::<f64>() / 3.0;
            ss[1] += p[3..6].iter().map(|x| x * x).sum::<f64>() / 3.0;
            ss[2] += p[6..].iter().map(|x| x * x).sum::<f64>() / 45.0;
        }
        let sd = ss.map(|s| (s / n as f64).sqrt());
        for (got, want) in sd.iter().zip([
            cfg.noise_transl,
            cfg.noise_global_orient,
            cfg.noise_hand_pose,
        ]) {
            assert!((got / want - 1.0).abs() < 0.05, "{got} vs {want}");
        }
    }
}
