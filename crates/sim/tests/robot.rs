//! The physics with the bundled URDF robot hands (LEAP, Allegro; skipped when
//! `../shared/data/robot-hands` is absent): a power grasp of a standing cylinder found
//! without any planner (the palm against it, each finger closed until it presses 2 mm
//! in) lifts it on revolute PD joints; the same hand 10 cm back does not; the squeeze
//! equals the forward kinematics of the joint angles it should reach; the motors track
//! a plan in free space.

use std::path::{Path, PathBuf};

use robot_hand::RobotHand;
use sim::{HandFrame, ObjectShape, Outcome, RobotRig, lift_test};
use tpgp_config::{HandDrive, SimConfig};

fn hand(file: &str) -> Option<RobotHand> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/robot-hands");
    if !d.is_dir() {
        eprintln!("skipped: {} not found", d.display());
        return None;
    }
    let p: PathBuf = d.join(file);
    Some(RobotHand::load(&p).unwrap())
}

const HANDS: [&str; 2] = [
    "leap_hand/leap_hand_right.urdf",
    "allegro_hand/allegro_hand_right.urdf",
];

/// One hand's test scene. Both hands' root frames have the fingers along +z, the
/// flexion axes along ±y and the palm facing +x (read from the files: closing the
/// fingers moves their tips toward +x).
struct Scene {
    rig: RobotRig,
    radius: f64,
    height: f64,
    /// The wrist pose's first 6 values with the palm against the cylinder.
    wrist: [f64; 6],
}

impl Scene {
    fn new(h: &RobotHand) -> Self {
        let rig = RobotRig::new(h).unwrap();
        let palm: Vec<[f64; 3]> = rig
            .rig
            .pieces()
            .iter()
            .filter(|(k, _)| *k == 0)
            .flat_map(|(_, p)| p.iter().copied())
            .collect();
        let top = |a: usize| palm.iter().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max);
        let bottom = |a: usize| palm.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min);
        // World: the palm faces −x toward a cylinder standing on the origin, the flexion
        // axes are vertical (the fingers wrap around it), the fingers point along +y.
        // Columns are the images of the root's x, y, z.
        let r = [[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]];
        let orient = mano::axis_angle(r);
        let (radius, height) = (0.035, 0.16);
        // The palm's face (its largest root x) 2 mm from the cylinder; the palm's lower
        // half-length (root z) against its axis; the fingers' span (root y) centred on
        // its height.
        let face = top(0);
        let along = 0.5 * (bottom(2) + top(2));
        let span = 0.5 * (bottom(1) + top(1));
        let wrist = [
            radius + 0.002 + face,
            -along,
            0.5 * height - span,
            orient[0],
            orient[1],
            orient[2],
        ];
        Self {
            rig,
            radius,
            height,
            wrist,
        }
    }

    fn sdf(&self, p: [f64; 3]) -> f64 {
        let rad = (p[0] * p[0] + p[1] * p[1]).sqrt() - self.radius;
        let ax = (p[2] - self.height / 2.0).abs() - self.height / 2.0;
        (rad.max(0.0).powi(2) + ax.max(0.0).powi(2)).sqrt() + rad.max(ax).min(0.0)
    }

    fn pose(&self, shift: [f64; 3], q: &[f64]) -> Vec<f64> {
        let mut p: Vec<f64> = self.wrist.to_vec();
        for k in 0..3 {
            p[k] += shift[k];
        }
        p.extend_from_slice(q);
        p
    }

    fn frame(&self, shift: [f64; 3], q: &[f64]) -> HandFrame {
        self.rig.frame(&self.pose(shift, q)).unwrap()
    }

    /// The rig links of each finger: the subtrees of the root's children.
    fn fingers(&self) -> Vec<Vec<usize>> {
        let links = &self.rig.rig.links;
        let mut root_child = vec![usize::MAX; links.len()];
        for (k, l) in links.iter().enumerate() {
            root_child[k] = match l.parent {
                None => usize::MAX,
                Some(0) => k,
                Some(p) => root_child[p],
            };
        }
        (0..links.len())
            .filter(|&k| links[k].parent == Some(0))
            .map(|c| (0..links.len()).filter(|&k| root_child[k] == c).collect())
            .collect()
    }

    /// Each finger closed until it presses 2 mm into the cylinder: its closing joints
    /// at a common fraction of 90 % of their upper limits (bisection on the fraction).
    fn grasp(&self, shift: [f64; 3]) -> Vec<f64> {
        let h = self.rig.hand();
        let dof_of_link: Vec<Option<usize>> = link_dofs(&self.rig);
        let mut q = vec![0.0; h.num_dofs()];
        for finger in self.fingers() {
            let dofs: Vec<usize> = finger
                .iter()
                .filter_map(|&k| dof_of_link[k])
                .filter(|&d| closing_sign(h, d) != 0.0)
                .collect();
            let depth = |s: f64| {
                let mut p = q.clone();
                for &d in &dofs {
                    p[d] = s * 0.9 * closing_end(h, d);
                }
                let f = self.frame(shift, &p);
                self.rig
                    .rig
                    .pieces()
                    .iter()
                    .filter(|(k, _)| finger.contains(k))
                    .flat_map(|(k, pts)| pts.iter().map(|x| apply(&f[*k], *x)))
                    .map(|x| -self.sdf(x))
                    .fold(f64::NEG_INFINITY, f64::max)
            };
            let (mut lo, mut hi) = (0.0, 1.0);
            if depth(hi) < 0.002 {
                lo = hi;
            } else {
                for _ in 0..30 {
                    let m = 0.5 * (lo + hi);
                    if depth(m) < 0.002 { lo = m } else { hi = m }
                }
            }
            for &d in &dofs {
                q[d] = lo * 0.9 * closing_end(h, d);
            }
        }
        q
    }

    /// The test's reach: 10 cm back along +x with the hand open, in to the grasp's wrist
    /// pose in 20 frames, then the fingers close in 10.
    fn episode(
        &self,
        shift: [f64; 3],
        q: &[f64],
        cfg: &SimConfig,
        record: bool,
    ) -> sim::LiftResult {
        let approach: Vec<HandFrame> = (0..=30)
            .map(|i| {
                let t = (f64::from(i) / 20.0).min(1.0);
                let c = ((f64::from(i) - 20.0) / 10.0).clamp(0.0, 1.0);
                let at = [shift[0] + 0.10 * (1.0 - t), shift[1], shift[2]];
                let qi: Vec<f64> = q.iter().map(|x| x * c).collect();
                self.frame(at, &qi)
            })
            .collect();
        let obj = ObjectShape::new(
            &mesh::primitives::cylinder(self.radius, self.height, 48),
            "cylinder",
            cfg.hull_vertices,
        )
        .unwrap();
        lift_test(&self.rig.rig, &approach, &obj, 30.0, cfg, record).unwrap()
    }
}

fn apply(l: &sim::LinkPose, x: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| (0..3).map(|k| l.rotation[i][k] * x[k]).sum::<f64>() + l.translation[i])
}

/// Independently of the rig: +1 where a joint's range leans to its upper side by more
/// than a tenth of its half-range, −1 to its lower side, else 0.
fn closing_sign(h: &RobotHand, dof: usize) -> f64 {
    let j = &h.joints[h.dofs[dof]];
    let (mid, half) = (0.5 * (j.lower + j.upper), 0.5 * (j.upper - j.lower));
    if mid > 0.1 * half {
        1.0
    } else if mid < -0.1 * half {
        -1.0
    } else {
        0.0
    }
}

fn closing_end(h: &RobotHand, dof: usize) -> f64 {
    let j = &h.joints[h.dofs[dof]];
    if closing_sign(h, dof) < 0.0 {
        j.lower
    } else {
        j.upper
    }
}

/// The degree of freedom of each rig link (by matching the hand's joint children, in
/// the rig's order: the root, then every jointed link in the file's link order).
fn link_dofs(rig: &RobotRig) -> Vec<Option<usize>> {
    let h = rig.hand();
    let mut out = vec![None];
    for l in &h.links {
        if let (Some(_), Some(j)) = (l.parent, l.joint) {
            out.push(h.dofs.iter().position(|&d| d == j));
        }
    }
    out
}

#[test]
fn a_robot_power_grasp_lifts_the_cylinder_and_the_hand_10_cm_back_does_not() {
    for file in HANDS {
        let Some(h) = hand(file) else { return };
        let s = Scene::new(&h);
        let cfg = SimConfig {
            hand: HandDrive::Pd,
            ..SimConfig::default()
        };
        let q = s.grasp([0.0; 3]);
        let good = s.episode([0.0; 3], &q, &cfg, false);
        println!(
            "{file}: grasp {:?}\n  good {good:?}",
            q.iter().map(|x| x.to_degrees().round()).collect::<Vec<_>>()
        );
        assert_eq!(good.outcome, Outcome::Success, "{file}: {good:?}");
        assert!(good.height_gain_cm >= 15.0, "{file}: {good:?}");
        assert_eq!(
            s.episode([0.0; 3], &q, &cfg, false),
            good,
            "{file}: deterministic"
        );
        let back = [0.10, 0.0, 0.0];
        let miss = s.episode(back, &s.grasp(back), &cfg, false);
        println!("  10 cm back: {miss:?}");
        assert!(
            !miss.success && miss.height_gain_cm < 2.0,
            "{file}: {miss:?}"
        );
    }
}

#[test]
fn without_motor_stiffness_the_robot_grasp_drops_the_cylinder() {
    // The grip comes from the revolute joints' motors: with no stiffness the fingers
    // yield and the cylinder is not lifted.
    for file in HANDS {
        let Some(h) = hand(file) else { return };
        let s = Scene::new(&h);
        let cfg = SimConfig {
            finger_stiffness: 0.0,
            ..SimConfig::default()
        };
        let r = s.episode([0.0; 3], &s.grasp([0.0; 3]), &cfg, false);
        println!("{file}: no stiffness {r:?}");
        assert!(!r.success && r.height_gain_cm < 5.0, "{file}: {r:?}");
    }
}

fn angle_deg(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> f64 {
    let tr: f64 = (0..3)
        .map(|i| (0..3).map(|k| a[i][k] * b[i][k]).sum::<f64>())
        .sum();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn the_squeeze_is_the_forward_kinematics_of_the_closing_joints_turned_further() {
    // Independent truth: the hand's own forward kinematics at q' = q + δ on every
    // closing joint (toward its closing end, never past it), abduction joints kept.
    for file in HANDS {
        let Some(h) = hand(file) else { return };
        let s = Scene::new(&h);
        let mut q = s.grasp([0.0; 3]);
        // One joint 5° short of its closing end: the squeeze stops there.
        let near = (0..h.num_dofs())
            .find(|&d| closing_sign(&h, d) != 0.0)
            .unwrap();
        q[near] = closing_end(&h, near) - closing_sign(&h, near) * 5f64.to_radians();
        let delta = 12f64.to_radians();
        let want_q: Vec<f64> = (0..h.num_dofs())
            .map(|d| {
                let j = &h.joints[h.dofs[d]];
                (q[d] + closing_sign(&h, d) * delta).clamp(j.lower, j.upper)
            })
            .collect();
        assert!((want_q[near] - closing_end(&h, near)).abs() < 1e-12);
        let target = s.frame([0.0; 3], &q);
        let got = sim::squeeze(&s.rig.rig, &target, delta);
        let want = s.frame([0.0; 3], &want_q);
        assert_eq!(got.len(), s.rig.rig.num_links());
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            for r in 0..3 {
                assert!(
                    (g.translation[r] - w.translation[r]).abs() < 1e-9,
                    "{file}: link {k}"
                );
                for c in 0..3 {
                    assert!(
                        (g.rotation[r][c] - w.rotation[r][c]).abs() < 1e-9,
                        "{file}: link {k}"
                    );
                }
            }
        }
        assert_eq!(got[0], target[0], "{file}: the root does not move");
    }
}

#[test]
fn revolute_motors_follow_the_plan_in_free_space_and_stop_on_the_object() {
    for file in HANDS {
        let Some(h) = hand(file) else { return };
        let s = Scene::new(&h);
        let cfg = SimConfig::default();
        let last = (cfg.settle_s * 30.0).round() as usize + 30;
        // Each joint's error: its parent-relative rotation against the plan's (what its
        // motor controls), at the last approach frame.
        let local = |p: &sim::LinkPose, c: &sim::LinkPose| {
            [0, 1, 2].map(|i| {
                [0, 1, 2].map(|k| (0..3).map(|m| p.rotation[m][i] * c.rotation[m][k]).sum())
            })
        };
        let worst = |shift: [f64; 3], q: &[f64]| {
            let r = s.episode(shift, q, &cfg, true);
            let target = s.frame(shift, q);
            let st = &r.states[last];
            assert_eq!(st.links.len(), s.rig.rig.num_links());
            let links = &s.rig.rig.links;
            (1..links.len())
                .map(|k| {
                    let p = links[k].parent.unwrap();
                    angle_deg(
                        local(&st.links[p].1, &st.links[k].1),
                        local(&target[p], &target[k]),
                    )
                })
                .fold(0.0, f64::max)
        };
        // Half a metre from the cylinder: every closing joint halfway to its end and
        // every abduction joint at 10°, each joint within 2° (from the open hand in a
        // third of a second).
        let q: Vec<f64> = (0..h.num_dofs())
            .map(|d| match closing_sign(&h, d) {
                0.0 => 10f64.to_radians(),
                _ => 0.5 * closing_end(&h, d),
            })
            .collect();
        let free = worst([0.5, 0.0, 0.0], &q);
        println!("{file}: free-space tracking error {free:.2}°");
        assert!(free < 2.0, "{file}: free-space tracking error {free:.1}°");
        // On the cylinder the plan presses 2 mm in: the fingers stop on its surface
        // instead (the deepest simulated piece vertex, in the cylinder's own frame at
        // that moment, against the plan's).
        let q = s.grasp([0.0; 3]);
        let r = s.episode([0.0; 3], &q, &cfg, true);
        let st = &r.states[last];
        let planned = s.frame([0.0; 3], &q);
        let depth = |poses: &dyn Fn(usize) -> sim::LinkPose| {
            s.rig
                .rig
                .pieces()
                .iter()
                .filter(|(k, _)| *k > 0)
                .flat_map(|(k, pts)| {
                    let l = poses(*k);
                    pts.iter().map(move |x| apply(&l, *x))
                })
                .map(|x| {
                    // Into the cylinder's frame: x_mesh = Rᵀ (x − t).
                    let o = &st.object;
                    let d = [0, 1, 2].map(|i| x[i] - o.translation[i]);
                    let m = [0, 1, 2].map(|i| (0..3).map(|k| o.rotation[k][i] * d[k]).sum());
                    -s.sdf(m)
                })
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let sim_depth = depth(&|k| st.links[k].1);
        let plan_depth = depth(&|k| planned[k]);
        println!(
            "{file}: deepest finger vertex {:.2} mm simulated, {:.2} mm planned",
            sim_depth * 1e3,
            plan_depth * 1e3
        );
        assert!(
            plan_depth > 0.0019,
            "{file}: the plan presses in ({plan_depth})"
        );
        assert!(
            sim_depth < 0.0015 && sim_depth < 0.6 * plan_depth,
            "{file}: fingers stop on the object ({sim_depth} vs {plan_depth})"
        );
    }
}

#[test]
fn bad_robot_poses_and_frames_are_errors() {
    let Some(h) = hand(HANDS[1]) else { return };
    let s = Scene::new(&h);
    let short = s.rig.frame(&[0.0; 7]).unwrap_err().to_string();
    assert!(
        short.contains("allegro_hand_right.urdf") && short.contains("22 values"),
        "{short}"
    );
    let mut p = s.pose([0.0; 3], &[0.0; 16]);
    p[9] = f64::NAN;
    let nan = s.rig.frame(&p).unwrap_err().to_string();
    assert!(nan.contains("pose value 9 is NaN"), "{nan}");
    // A MANO-sized frame for a 17-link rig.
    let mut f = s.frame([0.0; 3], &[0.0; 16]);
    f.truncate(16);
    let obj = ObjectShape::new(
        &mesh::primitives::cylinder(0.03, 0.1, 16),
        "c",
        SimConfig::default().hull_vertices,
    )
    .unwrap();
    let e = lift_test(&s.rig.rig, &[f], &obj, 30.0, &SimConfig::default(), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("16 link poses; the hand has 17 links"), "{e}");
}

#[test]
fn keypoints_and_posed_solids_are_the_forward_kinematics() {
    // At a random pose within the limits, the rig's keypoints are the jointed links'
    // (and the root's) origins and its posed solids the links' solids, both as
    // `RobotHand::link_frames` after the wrist puts them: an independent f64 chain.
    for file in HANDS {
        let Some(h) = hand(file) else { return };
        let rig = RobotRig::new(&h).unwrap();
        let mut rng = util::SplitMix(7);
        let mut pose = vec![0.02, -0.01, 0.3, 0.4, -0.9, 1.7];
        for &j in &h.dofs {
            let jt = &h.joints[j];
            pose.push(jt.lower + (jt.upper - jt.lower) * rng.uniform());
        }
        let wrist = robot_hand::Transform {
            r: mano::rotation_matrix([pose[3], pose[4], pose[5]]),
            t: [pose[0], pose[1], pose[2]],
        };
        let links = h.link_frames(&pose[6..]);
        let frame = rig.frame(&pose).unwrap();
        let keys = rig.keypoints(&frame);
        assert_eq!(keys.len(), rig.rig.links.len());
        for (k, p) in keys.iter().enumerate() {
            let want = wrist.then(&links[rig.source_link(k).unwrap()]).t;
            for c in 0..3 {
                assert!((p[c] - want[c]).abs() < 1e-12, "{file} keypoint {k}");
            }
        }
        let solids = rig.posed_solids(&frame);
        let want: Vec<[f64; 3]> = h
            .links
            .iter()
            .zip(&links)
            .flat_map(|(l, f)| {
                let w = wrist.then(f);
                l.solids
                    .iter()
                    .flat_map(move |s| s.mesh.vertices.iter().map(move |&v| w.apply(v)))
            })
            .collect();
        let got: Vec<[f64; 3]> = solids.iter().flat_map(|m| m.vertices.clone()).collect();
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            for c in 0..3 {
                assert!((g[c] - w[c]).abs() < 1e-12, "{file}");
            }
        }
        assert_eq!(solids.len(), rig.solids().len());
    }
}
