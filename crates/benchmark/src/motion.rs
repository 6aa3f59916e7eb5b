//! Start poses, ground-truth approach sequences and the noise model, on 51-value hand
//! poses `(translation 3, global orient 3, θp 45)` in object coordinates.
//!
//! A start is part of its sample, drawn once, the same for every noise seed (as GRAB's
//! recorded first frame is); the approach from it is the reach a person makes.

use mano::HandModel;
use mesh::vec3::{dot, mat_mul, mat_vec, norm, sub, transpose, unit};
use tpgp_config::DataConfig;
use util::SplitMix;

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

/// Angle between two wrist orientations (axis-angles), radians.
pub fn rotation_between(a: [f64; 3], b: [f64; 3]) -> f64 {
    let rel = mat_mul(
        &transpose(&mano::rotation_matrix(a)),
        &mano::rotation_matrix(b),
    );
    let aa = mano::axis_angle(rel);
    (aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2]).sqrt()
}

/// Start poses and ground-truth approaches for one hand model: what they need of its
/// rest pose (the palm centre and the wrist) and its anatomical frames.
pub struct Reach<'a> {
    model: &'a HandModel,
    palm: [f64; 3],
    wrist: [f64; 3],
    /// How far the reach opens each finger joint past the grasp, radians.
    open: f64,
}

impl<'a> Reach<'a> {
    /// The reach for `model` under `cfg` (its `preshape_open_deg`).
    pub fn new(model: &'a HandModel, cfg: &DataConfig) -> Self {
        let j = model.rest_joints();
        Self {
            model,
            palm: HandModel::palm_of(&j).0,
            wrist: j[0],
            open: cfg.preshape_open_deg.to_radians(),
        }
    }

    /// The palm centre of `pose`, world coordinates.
    pub fn palm_centre(&self, pose: &Pose51) -> [f64; 3] {
        palm_centre(pose, self.palm, self.wrist)
    }

    /// Unit direction from the object centre to the grasp's palm centre: the side the
    /// hand comes from (straight up when they coincide).
    pub fn outward(&self, grasp: &Pose51, object_centre: [f64; 3]) -> [f64; 3] {
        let d = sub(self.palm_centre(grasp), object_centre);
        if norm(d) < 1e-9 {
            [0.0, 0.0, 1.0]
        } else {
            unit(d)
        }
    }

    /// A start pose for `grasp`, as a person's reach begins: the wrist turned by an angle
    /// drawn from `data.start_rotation_deg` about a uniformly random axis, the palm
    /// centre `data.start_distance` from the grasp's on the object's outward side (the
    /// direction jittered, never below 11° above the horizon), the fingers relaxed (each
    /// joint flexed by a draw from `data.start_flexion_deg`, no abduction). Draws until
    /// `clear` accepts the pose (up to 32 times: the caller checks the table and the
    /// object); then falls back to the last rotation with the palm straight above the
    /// grasp's at the largest distance. The rotation always lies in its range.
    pub fn start(
        &self,
        grasp: &Pose51,
        object_centre: [f64; 3],
        cfg: &DataConfig,
        rng: &mut SplitMix,
        clear: impl Fn(&Pose51) -> bool,
    ) -> Pose51 {
        let pg = self.palm_centre(grasp);
        let out = self.outward(grasp, object_centre);
        let rg = mano::rotation_matrix([grasp[3], grasp[4], grasp[5]]);
        let within = |r: [f64; 2], u: f64| r[0] + (r[1] - r[0]) * u;
        let mut last = None;
        for _ in 0..32 {
            let angle = within(cfg.start_rotation_deg, rng.uniform()).to_radians();
            let axis = random_unit(rng);
            let rs = mat_mul(&mano::rotation_matrix(axis.map(|a| a * angle)), &rg);
            let d = within(cfg.start_distance, rng.uniform());
            let jitter = random_unit(rng);
            let mut dir = unit([0, 1, 2].map(|k| out[k] + 0.7 * jitter[k]));
            dir[2] = dir[2].max(0.2);
            let dir = unit(dir);
            let hand_pose = self.relaxed(cfg, rng);
            let pose = self.place(&rs, [0, 1, 2].map(|k| pg[k] + d * dir[k]), &hand_pose);
            if clear(&pose) {
                return pose;
            }
            last = Some((rs, hand_pose));
        }
        let (rs, hand_pose) = last.unwrap_or((rg, [0.0; 45]));
        let up = cfg.start_distance[1];
        self.place(&rs, [pg[0], pg[1], pg[2] + up], &hand_pose)
    }

    /// The translation that puts the rest palm centre at `palm` under wrist rotation `r`.
    pub fn transl_for(&self, r: &mano::Mat3, palm: [f64; 3]) -> [f64; 3] {
        let rc = mat_vec(r, sub(self.palm, self.wrist));
        [0, 1, 2].map(|k| palm[k] - self.wrist[k] - rc[k])
    }

    /// The pose with wrist rotation `r`, palm centre at `palm` and finger pose `hand_pose`.
    fn place(&self, r: &mano::Mat3, palm: [f64; 3], hand_pose: &[f64; 45]) -> Pose51 {
        let mut pose = [0.0; DIM];
        pose[..3].copy_from_slice(&self.transl_for(r, palm));
        pose[3..6].copy_from_slice(&mano::axis_angle(*r));
        pose[6..].copy_from_slice(hand_pose);
        pose
    }

    /// The ground-truth approach: `frames + 1` poses from `start` to `grasp`, a smooth
    /// human-like reach. Timing is minimum-jerk; the wrist translation follows a quadratic
    /// Bézier curve whose control point lies half the reach's length outward of the grasp
    /// (`outward` of the object centre), so the hand arrives along the object's outward
    /// direction instead of cutting through it; the wrist rotation turns along the
    /// geodesic on SO(3), R(s) = R₀·exp(s·log(R₀ᵀR₁)); the fingers pre-shape over the
    /// second half: from the start's pose to the grasp opened by `data.preshape_open_deg`
    /// ([`Self::opened`]) between 50 and 80 % of the time, then close onto the grasp
    /// (minimum-jerk in each part, θp interpolated linearly). Opening first keeps the
    /// fingertips off the object on the way in, as a person's grip aperture peaks before
    /// contact.
    pub fn approach(
        &self,
        start: &Pose51,
        grasp: &Pose51,
        frames: usize,
        object_centre: [f64; 3],
    ) -> Vec<Pose51> {
        let out = self.outward(grasp, object_centre);
        let (t0, t1) = (
            [start[0], start[1], start[2]],
            [grasp[0], grasp[1], grasp[2]],
        );
        let reach = norm(sub(t1, t0));
        let via = [0, 1, 2].map(|k| t1[k] + 0.5 * reach * out[k]);
        let r0 = mano::rotation_matrix([start[3], start[4], start[5]]);
        let turn = mano::axis_angle(mat_mul(
            &transpose(&r0),
            &mano::rotation_matrix([grasp[3], grasp[4], grasp[5]]),
        ));
        let open = self.opened(grasp, self.open);
        (0..=frames)
            .map(|i| {
                let tau = i as f64 / frames as f64;
                let s = min_jerk(tau);
                let mut p = [0.0; DIM];
                for k in 0..3 {
                    p[k] = (1.0 - s) * (1.0 - s) * t0[k]
                        + 2.0 * (1.0 - s) * s * via[k]
                        + s * s * t1[k];
                }
                let r = mat_mul(&r0, &mano::rotation_matrix(turn.map(|a| a * s)));
                p[3..6].copy_from_slice(&mano::axis_angle(r));
                p[6..].copy_from_slice(&preshape(tau, start, &open, grasp));
                // The ends exactly (the rotation's round trip through matrices is not).
                if i == 0 {
                    *start
                } else if i == frames {
                    *grasp
                } else {
                    p
                }
            })
            .collect()
    }

    /// The finger poses θp of the reach from `start`'s fingers to `grasp`'s at
    /// `frames + 1` evenly spaced times from the second half's start (τ = 0.5, the
    /// start's fingers) to the grasp (τ = 1): the pre-shaping of
    /// [`Self::approach`] without its wrist.
    pub fn preshaping(&self, start: &[f64; 45], grasp: &Pose51, frames: usize) -> Vec<[f64; 45]> {
        let mut s = [0.0; DIM];
        s[6..].copy_from_slice(start);
        let open = self.opened(grasp, self.open);
        (0..=frames)
            .map(|i| {
                preshape(
                    0.5 + 0.5 * i as f64 / frames.max(1) as f64,
                    &s,
                    &open,
                    grasp,
                )
            })
            .collect()
    }

    /// Relaxed fingers as [`Self::start`] draws them: every joint flexed by a draw from
    /// `data.start_flexion_deg`, no abduction.
    pub fn relaxed(&self, cfg: &DataConfig, rng: &mut SplitMix) -> [f64; 45] {
        let within = |r: [f64; 2], u: f64| r[0] + (r[1] - r[0]) * u;
        let flex: [f64; 15] =
            std::array::from_fn(|_| within(cfg.start_flexion_deg, rng.uniform()).to_radians());
        self.model.anatomical_pose(&flex, &[0.0; 15])
    }

    /// `grasp` with every finger joint extended by `angle` about its rest flexion axis:
    /// the hand opened wider than the grasp, which the reach passes through before closing.
    pub fn opened(&self, grasp: &Pose51, angle: f64) -> Pose51 {
        let mut out = *grasp;
        let axes = self.model.rest_frames().map(|f| f.flexion_axis);
        out[6..].copy_from_slice(&mano::open_fingers(&grasp[6..], &axes, angle));
        out
    }
}

/// The fingers θp at normalised time `tau` of a reach: the start's until half-way, to
/// `open` between 50 and 80 % of the time, then onto the grasp (minimum-jerk in each
/// part, linear in θp).
fn preshape(tau: f64, start: &Pose51, open: &Pose51, grasp: &Pose51) -> [f64; 45] {
    std::array::from_fn(|j| {
        let k = 6 + j;
        if tau < 0.8 {
            let f = min_jerk((tau - 0.5) / 0.3);
            start[k] + (open[k] - start[k]) * f
        } else {
            let f = min_jerk((tau - 0.8) / 0.2);
            open[k] + (grasp[k] - open[k]) * f
        }
    })
}

/// A uniformly random unit vector (a normalised Gaussian draw).
fn random_unit(rng: &mut SplitMix) -> [f64; 3] {
    loop {
        let v = [rng.gaussian(), rng.gaussian(), rng.gaussian()];
        if norm(v) > 1e-6 {
            return unit(v);
        }
    }
}

/// Whether the linear interpolation of the wrist's axis-angle from `start` to `target`
/// turns the palm more than `max_angle` (radians) from the target's in some frame of
/// `frames + 1`, i.e. whether TPGP's C_dir is active on the straight line. The palm
/// normal is the rest normal `n` turned by the wrist rotation alone (the joints that
/// define it are children of the wrist).
pub fn linear_turns_palm(
    start: &Pose51,
    target: &Pose51,
    frames: usize,
    n: [f64; 3],
    max_angle: f64,
) -> bool {
    let rt = mano::rotation_matrix([target[3], target[4], target[5]]);
    let nt = mat_vec(&rt, n);
    (0..=frames).any(|i| {
        let x = i as f64 / frames as f64;
        let aa: [f64; 3] =
            std::array::from_fn(|k| start[3 + k] + (target[3 + k] - start[3 + k]) * x);
        let ni = mat_vec(&mano::rotation_matrix(aa), n);
        dot(ni, nt).clamp(-1.0, 1.0).acos() > max_angle
    })
}

/// The input target: the ground-truth grasp with independent Gaussian noise, σ from the
/// config per group — global orient (added to the axis-angle), translation and each θp
/// value (TOCH's magnitudes: 0.05 rad, 1 cm, 0.1 rad).
pub fn noisy(gt: &Pose51, cfg: &DataConfig, rng: &mut SplitMix) -> Pose51 {
    std::array::from_fn(|k| {
        let s = match k {
            0..3 => cfg.noise_transl,
            3..6 => cfg.noise_global_orient,
            _ => cfg.noise_hand_pose,
        };
        gt[k] + s * rng.gaussian()
    })
}

/// How a benchmark's starts relate to its grasps (what `data info --evaluate` prints).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartStats {
    pub samples: usize,
    /// Wrist rotation from the start to the ground-truth grasp, degrees: min, median, max.
    pub rotation_deg: [f64; 3],
    /// Palm-centre distance from the start to the grasp, metres: min, median, max.
    pub distance: [f64; 3],
    /// Samples whose straight line from the start to the stored input target turns the
    /// palm past `planner.palm_max_angle_deg` from the target's in some frame (C_dir
    /// active on the linear baseline).
    pub linear_turns_palm: usize,
}

fn spread(mut v: Vec<f64>) -> [f64; 3] {
    if v.is_empty() {
        return [f64::NAN; 3];
    }
    v.sort_by(f64::total_cmp);
    [v[0], v[v.len() / 2], v[v.len() - 1]]
}

/// [`StartStats`] of `samples` (indices) of a benchmark made with `model`.
pub fn start_stats(
    bench: &crate::Benchmark,
    samples: &[usize],
    model: &HandModel,
    cfg: &tpgp_config::Config,
) -> StartStats {
    let reach = Reach::new(model, &cfg.data);
    let n = HandModel::palm_of(&model.rest_joints()).1;
    let max = cfg.planner.palm_max_angle_deg.to_radians();
    let s: Vec<&crate::Sample> = samples.iter().map(|&i| &bench.samples[i]).collect();
    let aa = |p: &Pose51| [p[3], p[4], p[5]];
    StartStats {
        samples: s.len(),
        rotation_deg: spread(
            s.iter()
                .map(|x| rotation_between(aa(&x.start), aa(&x.gt)).to_degrees())
                .collect(),
        ),
        distance: spread(
            s.iter()
                .map(|x| norm(sub(reach.palm_centre(&x.start), reach.palm_centre(&x.gt))))
                .collect(),
        ),
        linear_turns_palm: s
            .iter()
            .filter(|x| linear_turns_palm(&x.start, &x.target, cfg.planner.frames, n, max))
            .count(),
    }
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
    fn starts_are_turned_away_and_reaches_end_on_the_grasp() {
        let model = mano::open_hand();
        let cfg = DataConfig::default();
        let reach = Reach::new(model, &cfg);
        let mut grasp = [0.0; DIM];
        grasp[3..6].copy_from_slice(&[0.3, -1.2, 0.4]);
        grasp[..3].copy_from_slice(&[0.02, -0.05, 0.08]);
        grasp[6..].copy_from_slice(&model.anatomical_pose(&[0.6; 15], &[0.0; 15]));
        let centre = [0.0, 0.0, 0.05];
        let mut rng = SplitMix(4);
        for _ in 0..200 {
            let s = reach.start(&grasp, centre, &cfg, &mut rng, |_| true);
            let angle = rotation_between([s[3], s[4], s[5]], [grasp[3], grasp[4], grasp[5]]);
            assert!(
                (20f64.to_radians() - 1e-9..=90f64.to_radians() + 1e-9).contains(&angle),
                "{angle}"
            );
            let d = norm(sub(reach.palm_centre(&s), reach.palm_centre(&grasp)));
            assert!((0.12 - 1e-9..=0.25 + 1e-9).contains(&d), "{d}");
            // Outward of the object and not below the horizon.
            let dir = sub(reach.palm_centre(&s), reach.palm_centre(&grasp));
            assert!(dot(dir, reach.outward(&grasp, centre)) > 0.0 && dir[2] > 0.0);
            let a = reach.approach(&s, &grasp, 30, centre);
            assert_eq!((a.len(), a[0], a[30]), (31, s, grasp));
            // The fingers keep the start's relaxed pose through the first half, are
            // opened past the grasp at 80 % and close onto it.
            assert!(a[15][6..] == s[6..]);
            let open = reach.opened(&grasp, cfg.preshape_open_deg.to_radians());
            assert!(
                a[24][6..]
                    .iter()
                    .zip(&open[6..])
                    .all(|(x, y)| (x - y).abs() < 1e-12)
            );
            // The wrist turns monotonically toward the grasp's orientation.
            let g = [grasp[3], grasp[4], grasp[5]];
            let left: Vec<f64> = a
                .iter()
                .map(|p| rotation_between([p[3], p[4], p[5]], g))
                .collect();
            assert!(left.windows(2).all(|w| w[1] <= w[0] + 1e-9), "{left:?}");
        }
        // Refused draws fall back above the grasp at the largest distance.
        let s = reach.start(&grasp, centre, &cfg, &mut rng, |_| false);
        let d = sub(reach.palm_centre(&s), reach.palm_centre(&grasp));
        assert!((d[2] - 0.25).abs() < 1e-9 && d[0].abs() < 1e-9 && d[1].abs() < 1e-9);
    }

    #[test]
    fn the_approach_arrives_from_outside_the_object() {
        // A grasp on the +x side of an object at the origin, the start behind it on −y:
        // the straight line would pass near the centre; the reach bends outward (+x).
        let model = mano::open_hand();
        let reach = Reach::new(model, &DataConfig::default());
        let mut grasp = [0.0; DIM];
        grasp[3..6].copy_from_slice(&[0.0, 0.0, 0.0]);
        let pg = reach.palm_centre(&grasp);
        let centre = [pg[0] - 0.05, pg[1], pg[2]];
        let mut start = grasp;
        start[1] -= 0.2;
        let a = reach.approach(&start, &grasp, 30, centre);
        for p in &a[1..30] {
            let x = reach.palm_centre(p)[0];
            assert!(x > pg[0] - 1e-9, "the palm went inward: {x} < {}", pg[0]);
        }
    }

    #[test]
    fn opening_extends_every_finger_joint_about_its_flexion_axis() {
        let model = mano::open_hand();
        let reach = Reach::new(model, &DataConfig::default());
        let beta = 0.3;
        // From the flat hand: exactly −β about each flexion axis.
        let flat = reach.opened(&[0.0; DIM], beta);
        for (j, f) in model.rest_frames().iter().enumerate() {
            for k in 0..3 {
                assert!((flat[6 + 3 * j + k] + beta * f.flexion_axis[k]).abs() < 1e-12);
            }
        }
        // From a bent grasp: R(θ)ᵀ·R(θ_open) turns −β about the flexion axis, and the
        // wrist is untouched.
        let mut grasp = [0.0; DIM];
        grasp[..6].copy_from_slice(&[0.01, 0.02, 0.03, 0.4, -0.2, 0.1]);
        grasp[6..].copy_from_slice(&model.anatomical_pose(&[0.7; 15], &[0.1; 15]));
        let open = reach.opened(&grasp, beta);
        assert_eq!(open[..6], grasp[..6]);
        for (j, f) in model.rest_frames().iter().enumerate() {
            let r = |p: &Pose51| {
                let k = 6 + 3 * j;
                mano::rotation_matrix([p[k], p[k + 1], p[k + 2]])
            };
            let rel = mano::axis_angle(mat_mul(&transpose(&r(&grasp)), &r(&open)));
            for k in 0..3 {
                assert!(
                    (rel[k] + beta * f.flexion_axis[k]).abs() < 1e-9,
                    "joint {j}"
                );
            }
        }
    }

    #[test]
    fn the_straight_line_turns_the_palm_when_the_start_is_turned() {
        let n = [0.0, -1.0, 0.0];
        let t = [0.0; DIM];
        let mut s = [0.0; DIM];
        s[5] = 60f64.to_radians();
        assert!(linear_turns_palm(&s, &t, 40, n, 30f64.to_radians()));
        s[5] = 20f64.to_radians();
        assert!(!linear_turns_palm(&s, &t, 40, n, 30f64.to_radians()));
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
