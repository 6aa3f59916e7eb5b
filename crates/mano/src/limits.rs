//! Anatomical ranges of motion of the 15 finger joints, in the rest frames of
//! [`HandModel::rest_frames`], so that "within range" means the same on any model.
//!
//! A joint's θp (an axis-angle) is read as three angles: its components along the
//! joint's flexion axis, abduction axis and bone (twist). For the single-axis rotations
//! a hand makes this is exact; for combined ones it is the usual small-angle reading.
//! Ranges follow the clinical figures (flexion of MCP ≈ 90°, PIP ≈ 110°, DIP ≈ 80°,
//! finger abduction ≈ ±20°, thumb CMC ≈ ±35° abduction), with a few degrees of
//! hyper-extension; the twist the hand cannot actively make is limited to ±12°.

use crate::{Finger, HAND_POSE_DIM, HandModel};
use mesh::vec3::dot;

/// The range of one joint, radians: `[lo, hi]` per (flexion, abduction, twist).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointRange {
    pub flexion: [f64; 2],
    pub abduction: [f64; 2],
    pub twist: [f64; 2],
}

const fn deg(lo: f64, hi: f64) -> [f64; 2] {
    [
        lo * std::f64::consts::PI / 180.0,
        hi * std::f64::consts::PI / 180.0,
    ]
}

const TWIST: [f64; 2] = deg(-12.0, 12.0);

/// The ranges per joint (index 0 = joint 1, MANO order).
pub fn joint_ranges() -> [JointRange; 15] {
    let finger = [
        JointRange {
            flexion: deg(-20.0, 90.0),
            abduction: deg(-20.0, 20.0),
            twist: TWIST,
        },
        JointRange {
            flexion: deg(-5.0, 110.0),
            abduction: deg(-6.0, 6.0),
            twist: TWIST,
        },
        JointRange {
            flexion: deg(-10.0, 80.0),
            abduction: deg(-6.0, 6.0),
            twist: TWIST,
        },
    ];
    let thumb = [
        JointRange {
            flexion: deg(-25.0, 55.0),
            abduction: deg(-35.0, 35.0),
            twist: deg(-20.0, 20.0),
        },
        JointRange {
            flexion: deg(-10.0, 60.0),
            abduction: deg(-12.0, 12.0),
            twist: TWIST,
        },
        JointRange {
            flexion: deg(-15.0, 80.0),
            abduction: deg(-6.0, 6.0),
            twist: TWIST,
        },
    ];
    let mut out = [finger[0]; 15];
    for f in Finger::ALL {
        let r = if f == Finger::Thumb { thumb } else { finger };
        for (k, j) in f.joints().into_iter().enumerate() {
            out[j - 1] = r[k];
        }
    }
    out
}

impl HandModel {
    /// (flexion, abduction, twist) of every finger joint of `hand_pose` (flat-hand θp),
    /// radians: the axis-angle's components along the joint's rest frame.
    pub fn anatomical_angles(&self, hand_pose: &[f64; HAND_POSE_DIM]) -> [[f64; 3]; 15] {
        let frames = self.rest_frames();
        std::array::from_fn(|j| {
            let aa = [hand_pose[3 * j], hand_pose[3 * j + 1], hand_pose[3 * j + 2]];
            let f = &frames[j];
            [
                dot(aa, f.flexion_axis),
                dot(aa, f.abduction_axis),
                dot(aa, f.bone),
            ]
        })
    }

    /// The joints (1-based, MANO order) of `hand_pose` outside [`joint_ranges`]; empty
    /// when the pose is within range everywhere.
    /// `hand_pose` with each joint's flexion, abduction and twist
    /// ([`Self::anatomical_angles`]) clamped into its range (a microradian inside, so that
    /// rounding, to f32 too, keeps it there): the nearest pose, in those components, that
    /// [`Self::out_of_range_joints`] accepts.
    pub fn clamped_to_ranges(&self, hand_pose: &[f64; HAND_POSE_DIM]) -> [f64; HAND_POSE_DIM] {
        let ranges = joint_ranges();
        let frames = self.rest_frames();
        let angles = self.anatomical_angles(hand_pose);
        let within = |x: f64, r: [f64; 2]| x.clamp(r[0] + 1e-6, r[1] - 1e-6);
        let mut out = [0.0; HAND_POSE_DIM];
        for (j, (a, r)) in angles.iter().zip(&ranges).enumerate() {
            let c = [
                within(a[0], r.flexion),
                within(a[1], r.abduction),
                within(a[2], r.twist),
            ];
            let f = &frames[j];
            for k in 0..3 {
                out[3 * j + k] =
                    c[0] * f.flexion_axis[k] + c[1] * f.abduction_axis[k] + c[2] * f.bone[k];
            }
        }
        out
    }

    pub fn out_of_range_joints(&self, hand_pose: &[f64; HAND_POSE_DIM]) -> Vec<usize> {
        let ranges = joint_ranges();
        let inside = |x: f64, r: [f64; 2]| x >= r[0] && x <= r[1];
        self.anatomical_angles(hand_pose)
            .iter()
            .zip(&ranges)
            .enumerate()
            .filter(|(_, (a, r))| {
                !(inside(a[0], r.flexion) && inside(a[1], r.abduction) && inside(a[2], r.twist))
            })
            .map(|(j, _)| j + 1)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use crate::open_hand;

    #[test]
    fn clamping_moves_only_the_joints_out_of_range_onto_their_limits() {
        let h = open_hand();
        let fist = crate::pose::fist(h);
        assert!(
            h.clamped_to_ranges(&fist)
                .iter()
                .zip(&fist)
                .all(|(a, b)| (a - b).abs() < 1e-12)
        );
        assert!(
            h.clamped_to_ranges(&[0.0; 45])
                .iter()
                .all(|a| a.abs() < 1e-12)
        );
        let mut flex = [0.3; 15];
        flex[1] = -40f64.to_radians();
        let mut abd = [0.0; 15];
        abd[4] = 0.5;
        let p = h.anatomical_pose(&flex, &abd);
        assert_eq!(h.out_of_range_joints(&p), vec![2, 5]);
        let c = h.clamped_to_ranges(&p);
        assert!(h.out_of_range_joints(&c).is_empty());
        let a = h.anatomical_angles(&c);
        assert!((a[1][0] - (-5f64).to_radians()).abs() < 2e-6, "{:?}", a[1]);
        assert!((a[4][1] - 6f64.to_radians()).abs() < 2e-6, "{:?}", a[4]);
        // Components in range stay as they were.
        let before = h.anatomical_angles(&p);
        assert!((a[4][0] - before[4][0]).abs() < 1e-12 && (a[0][0] - 0.3).abs() < 1e-12);
    }

    #[test]
    fn zero_pose_and_fist_are_in_range_and_a_backward_bend_is_not() {
        let h = open_hand();
        assert!(h.out_of_range_joints(&[0.0; 45]).is_empty());
        assert!(h.out_of_range_joints(&crate::pose::fist(h)).is_empty());
        // Flex the index PIP backwards by 40°.
        let mut flex = [0.0; 15];
        flex[1] = -40f64.to_radians();
        let p = h.anatomical_pose(&flex, &[0.0; 15]);
        assert_eq!(h.out_of_range_joints(&p), vec![2]);
        // The reading recovers pure flexion and pure abduction exactly.
        let mut abd = [0.0; 15];
        abd[3] = 0.2;
        flex[1] = 0.7;
        let a = h.anatomical_angles(&h.anatomical_pose(&flex, &abd));
        assert!((a[1][0] - 0.7).abs() < 1e-12 && a[1][1].abs() < 1e-12);
        assert!((a[3][1] - 0.2).abs() < 1e-12 && a[3][0].abs() < 1e-12);
        // A pure twist about the bone is read as twist.
        let mut tw = [0.0; 45];
        let b = h.rest_frames()[6].bone;
        for k in 0..3 {
            tw[18 + k] = 0.5 * b[k];
        }
        assert!((h.anatomical_angles(&tw)[6][2] - 0.5).abs() < 1e-12);
        assert_eq!(h.out_of_range_joints(&tw), vec![7]);
    }
}
