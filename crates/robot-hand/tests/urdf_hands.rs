//! The bundled LEAP and Allegro hands (`../shared/data/robot-hands`, skipped when that
//! folder is missing) load with closed collision solids, and the tch forward kinematics
//! agrees with transforms chained by hand from the URDF with nalgebra (its own
//! roll-pitch-yaw and axis-angle rotations), and with finite differences.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use robot_hand::{RobotHand, RobotLayer, Shape};
use tch::{Device, Kind, Tensor};

fn hands_dir() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/robot-hands");
    if d.is_dir() {
        Some(d)
    } else {
        eprintln!("skipped: {} not found", d.display());
        None
    }
}

const HANDS: [(&str, &str); 2] = [
    ("leap", "leap_hand/leap_hand_right.urdf"),
    ("allegro", "allegro_hand/allegro_hand_right.urdf"),
];

/// SplitMix64 → uniform [0, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Joint angles uniform within the limits.
fn random_q(h: &RobotHand, rng: &mut Rng) -> Vec<f64> {
    h.dofs
        .iter()
        .map(|&j| {
            let (lo, hi) = (h.joints[j].lower, h.joints[j].upper);
            lo + (hi - lo) * rng.next()
        })
        .collect()
}

#[test]
fn both_bundled_hands_load_with_closed_collision_solids() {
    let Some(dir) = hands_dir() else { return };
    // (boxes, meshes) as the files hold them.
    for ((name, file), (boxes, meshes)) in HANDS.iter().zip([(67, 4), (19, 4)]) {
        let h = RobotHand::load(&dir.join(file)).unwrap();
        assert_eq!(h.num_dofs(), 16, "{name}");
        assert_eq!(h.joints.len(), 16, "{name}");
        let solids: Vec<_> = h.links.iter().flat_map(|l| &l.solids).collect();
        let count = |f: fn(&Shape) -> bool| solids.iter().filter(|s| f(&s.shape)).count();
        assert_eq!(count(|s| matches!(s, Shape::Box { .. })), boxes, "{name}");
        assert_eq!(count(|s| matches!(s, Shape::Mesh { .. })), meshes, "{name}");
        for s in &solids {
            let r = mesh::validate::check(
                &s.mesh,
                &mesh::validate::Options {
                    min_extent: 1e-3,
                    ..Default::default()
                },
            );
            assert!(r.is_valid(), "{name}: {:?}: {}", s.shape, r.error_summary());
            assert!(r.volume > 0.0);
        }
        // A box's volume is exact.
        for s in &solids {
            if let Shape::Box { size } = s.shape {
                let v = size.iter().product::<f64>();
                assert!((s.mesh.signed_volume() - v).abs() < 1e-15, "{name}");
            }
        }
        for j in &h.joints {
            assert!(j.lower < j.upper && j.effort > 0.0, "{name}: {j:?}");
        }
        let text = h.describe();
        assert!(text.contains("16 degrees of freedom") && text.contains("size at zero angles"));
    }
}

/// Every link's world transform, chained from the URDF by nalgebra.
fn chained(
    urdf: &urdf_rs::Robot,
    q_of: &dyn Fn(&str) -> f64,
    wrist: Isometry3<f64>,
) -> Vec<(String, Isometry3<f64>)> {
    let mut out: Vec<(String, Isometry3<f64>)> = Vec::new();
    let child_of = |l: &str| urdf.joints.iter().find(|j| j.child.link == l);
    let root = urdf
        .links
        .iter()
        .find(|l| child_of(&l.name).is_none())
        .unwrap();
    out.push((root.name.clone(), wrist));
    let mut k = 0;
    while k < out.len() {
        let (parent, pt) = out[k].clone();
        for j in urdf.joints.iter().filter(|j| j.parent.link == parent) {
            let [x, y, z] = j.origin.xyz.0;
            let [r, p, yaw] = j.origin.rpy.0;
            let origin = Isometry3::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(r, p, yaw)),
            );
            let turn = match j.joint_type {
                urdf_rs::JointType::Fixed => Isometry3::identity(),
                _ => {
                    let a = Vector3::from(j.axis.xyz.0).normalize();
                    Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_axis_angle(
                            &nalgebra::Unit::new_normalize(a),
                            q_of(&j.name),
                        ),
                    )
                }
            };
            out.push((j.child.link.clone(), pt * origin * turn));
        }
        k += 1;
    }
    out
}

#[test]
fn forward_kinematics_matches_transforms_chained_by_hand() {
    let Some(dir) = hands_dir() else { return };
    let mut rng = Rng(11);
    for (name, file) in HANDS {
        let path = dir.join(file);
        let h = RobotHand::load(&path).unwrap();
        let urdf = urdf_rs::read_file(&path).unwrap();
        let layer = RobotLayer::new(&h, Device::Cpu, Kind::Double);
        for trial in 0..5 {
            let q = random_q(&h, &mut rng);
            let transl = [
                0.3 * rng.next() - 0.15,
                0.3 * rng.next() - 0.15,
                0.2 * rng.next(),
            ];
            let orient = [
                2.0 * rng.next() - 1.0,
                2.0 * rng.next() - 1.0,
                2.0 * rng.next() - 1.0,
            ];
            let wrist = Isometry3::from_parts(
                Translation3::from(Vector3::from(transl)),
                UnitQuaternion::from_scaled_axis(Vector3::from(orient)),
            );
            let q_of = |jn: &str| {
                let j = h.joints.iter().position(|j| j.name == jn).unwrap();
                q[h.dofs.iter().position(|&d| d == j).unwrap()]
            };
            let truth = chained(&urdf, &q_of, wrist);
            let pose: Vec<f64> = transl.iter().chain(&orient).chain(&q).copied().collect();
            let out = layer
                .forward(&Tensor::from_slice(&pose).view([1, -1]))
                .unwrap();
            let rots: Vec<f64> = Vec::try_from(out.rotations.flatten(0, -1)).unwrap();
            let trans: Vec<f64> = Vec::try_from(out.translations.flatten(0, -1)).unwrap();
            let verts: Vec<f64> = Vec::try_from(out.vertices.flatten(0, -1)).unwrap();
            let mut worst = 0.0f64;
            let mut base = 0;
            for (li, l) in h.links.iter().enumerate() {
                let (_, t) = truth.iter().find(|(n, _)| *n == l.name).unwrap();
                let m = t.to_homogeneous();
                for i in 0..3 {
                    worst = worst.max((trans[li * 3 + i] - m[(i, 3)]).abs());
                    for k in 0..3 {
                        let e = (rots[li * 9 + i * 3 + k] - m[(i, k)]).abs();
                        // The wrist's axis-angle goes through smplx's Rodrigues, whose
                        // 1e-8 inside the norm moves the rotation by ~1e-9.
                        assert!(
                            e < 1e-7,
                            "{name} trial {trial} link {}: rotation off by {e}",
                            l.name
                        );
                    }
                }
                // Box corners, placed independently: the collision origin, then the link.
                let urdf_link = urdf.links.iter().find(|u| u.name == l.name).unwrap();
                for (s, c) in l.solids.iter().zip(&urdf_link.collision) {
                    let n = s.mesh.vertices.len();
                    if let urdf_rs::Geometry::Box { size } = &c.geometry {
                        let [x, y, z] = c.origin.xyz.0;
                        let [r, p, yaw] = c.origin.rpy.0;
                        let co = Isometry3::from_parts(
                            Translation3::new(x, y, z),
                            UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(
                                r, p, yaw,
                            )),
                        );
                        for v in base..base + n {
                            let got = Point3::new(verts[3 * v], verts[3 * v + 1], verts[3 * v + 2]);
                            let corner = (0..8)
                                .map(|b| {
                                    let h = size.0.map(|s| s / 2.0);
                                    let p = Point3::new(
                                        if b & 1 == 0 { -h[0] } else { h[0] },
                                        if b & 2 == 0 { -h[1] } else { h[1] },
                                        if b & 4 == 0 { -h[2] } else { h[2] },
                                    );
                                    (t * co * p - got).norm()
                                })
                                .fold(f64::INFINITY, f64::min);
                            worst = worst.max(corner);
                        }
                    }
                    base += n;
                }
            }
            println!("{name} trial {trial}: worst position error {worst:.2e} m");
            assert!(worst < 1e-6, "{name} trial {trial}: {worst} m");
            // The f64 reference the binary uses for one-off queries agrees too.
            let reference = h.vertices_at(&q);
            let off = reference
                .iter()
                .enumerate()
                .map(|(v, x)| {
                    let p = wrist * Point3::from(*x);
                    (0..3)
                        .map(|i| (p[i] - verts[3 * v + i]).abs())
                        .fold(0.0, f64::max)
                })
                .fold(0.0, f64::max);
            assert!(off < 1e-9, "{name}: vertices_at differs by {off} m");
        }
    }
}

#[test]
fn gradients_match_finite_differences() {
    let Some(dir) = hands_dir() else { return };
    let mut rng = Rng(5);
    for (name, file) in HANDS {
        let h = RobotHand::load(&dir.join(file)).unwrap();
        let layer = RobotLayer::new(&h, Device::Cpu, Kind::Double);
        let q = random_q(&h, &mut rng);
        let pose: Vec<f64> = [0.01, -0.02, 0.1, 0.3, -0.2, 0.5]
            .iter()
            .chain(&q)
            .copied()
            .collect();
        let nv = h.vertices_at(&q).len();
        let w: Vec<f64> = (0..nv * 3).map(|_| rng.next() - 0.5).collect();
        let wt = Tensor::from_slice(&w).view([1, -1, 3]);
        let loss = |p: &Tensor| (layer.forward(p).unwrap().vertices * &wt).sum(Kind::Double);
        let x = Tensor::from_slice(&pose)
            .view([1, -1])
            .set_requires_grad(true);
        loss(&x).backward();
        let g: Vec<f64> = Vec::try_from(x.grad().flatten(0, -1)).unwrap();
        let eps = 1e-6;
        for i in 0..pose.len() {
            let at = |d: f64| {
                let mut p = pose.clone();
                p[i] += d;
                f64::try_from(loss(&Tensor::from_slice(&p).view([1, -1]))).unwrap()
            };
            let fd = (at(eps) - at(-eps)) / (2.0 * eps);
            assert!(
                (fd - g[i]).abs() <= 1e-6 * (1.0 + fd.abs()),
                "{name}: d/dpose[{i}]: autograd {} vs finite differences {fd}",
                g[i]
            );
        }
    }
}

#[test]
fn broken_urdfs_are_errors_naming_the_file_and_the_link_or_joint() {
    let d = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = d.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let link = |name: &str, geometry: &str| {
        format!(
            r#"<link name="{name}"><collision><geometry>{geometry}</geometry></collision></link>"#
        )
    };
    let box_link = |name: &str| link(name, r#"<box size="0.02 0.02 0.04"/>"#);
    let joint = |name: &str, kind: &str, parent: &str, child: &str| {
        format!(
            r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
               <origin xyz="0 0 0.04"/><axis xyz="0 1 0"/>
               <limit lower="-0.5" upper="1.5" effort="0.9" velocity="3"/></joint>"#
        )
    };
    let robot = |body: String| format!(r#"<robot name="t">{body}</robot>"#);
    // A valid two-link finger, the baseline.
    let ok = write(
        "ok.urdf",
        &robot(box_link("palm") + &box_link("tip") + &joint("j0", "revolute", "palm", "tip")),
    );
    let h = RobotHand::load(&ok).unwrap();
    assert_eq!((h.links.len(), h.num_dofs()), (2, 1));

    // A mimic joint follows its joint: both turn about y, so the last link turns by
    // q + (0.5 q + 0.1); a sphere and a cylinder are closed solids of their volume.
    let mimic = write(
        "mimic.urdf",
        &robot(
            box_link("palm")
                + &link("mid", r#"<sphere radius="0.01"/>"#)
                + &link("tip", r#"<cylinder radius="0.008" length="0.03"/>"#)
                + &joint("j0", "revolute", "palm", "mid")
                + &joint("j1", "revolute", "mid", "tip").replace(
                    "</joint>",
                    r#"<mimic joint="j0" multiplier="0.5" offset="0.1"/></joint>"#,
                ),
        ),
    );
    let h = RobotHand::load(&mimic).unwrap();
    assert_eq!((h.joints.len(), h.num_dofs()), (2, 1));
    assert_eq!(h.joint_angles(&[0.4]), vec![0.4, 0.5 * 0.4 + 0.1]);
    let layer = RobotLayer::new(&h, Device::Cpu, Kind::Double);
    let pose = Tensor::from_slice(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.4]).view([1, -1]);
    let out = layer.forward(&pose).unwrap();
    let r: Vec<f64> = Vec::try_from(out.rotations.select(1, 2).flatten(0, -1)).unwrap();
    let a: f64 = 0.4 + 0.3;
    let ry = [a.cos(), 0.0, a.sin(), 0.0, 1.0, 0.0, -a.sin(), 0.0, a.cos()];
    for k in 0..9 {
        assert!((r[k] - ry[k]).abs() < 1e-12, "{r:?} vs {ry:?}");
    }
    let tip = &h.links[2].solids[0];
    let v = std::f64::consts::PI * 0.008f64.powi(2) * 0.03;
    assert!(
        (tip.mesh.signed_volume() / v - 1.0).abs() < 0.01,
        "cylinder volume"
    );
    let ball = &h.links[1].solids[0];
    let v = 4.0 / 3.0 * std::f64::consts::PI * 0.01f64.powi(3);
    assert!(
        (ball.mesh.signed_volume() / v - 1.0).abs() < 0.02,
        "sphere volume"
    );

    // An open triangle as a collision mesh.
    std::fs::write(
        d.path().join("open.obj"),
        "v 0 0 0\nv 0.02 0 0\nv 0 0.02 0\nf 1 2 3\n",
    )
    .unwrap();
    let cases: Vec<(PathBuf, Vec<&str>)> = vec![
        (
            write(
                "open.urdf",
                &robot(
                    box_link("palm")
                        + &link("tip", r#"<mesh filename="open.obj"/>"#)
                        + &joint("j0", "revolute", "palm", "tip"),
                ),
            ),
            vec!["open.urdf", "link `tip`", "open.obj", "not a closed solid"],
        ),
        (
            write(
                "missing.urdf",
                &robot(
                    box_link("palm")
                        + &link("tip", r#"<mesh filename="meshes/none.obj"/>"#)
                        + &joint("j0", "revolute", "palm", "tip"),
                ),
            ),
            vec!["missing.urdf", "link `tip`", "none.obj"],
        ),
        (
            write(
                "prismatic.urdf",
                &robot(
                    box_link("palm")
                        + &box_link("tip")
                        + &joint("slide", "prismatic", "palm", "tip"),
                ),
            ),
            vec!["prismatic.urdf", "joint `slide`", "not supported"],
        ),
        (
            write(
                "dangling.urdf",
                &robot(box_link("palm") + &joint("j0", "revolute", "palm", "nowhere")),
            ),
            vec!["dangling.urdf", "joint `j0`", "nowhere"],
        ),
        (
            write(
                "two_roots.urdf",
                &robot(box_link("palm") + &box_link("tip")),
            ),
            vec!["two_roots.urdf", "one root link, found 2"],
        ),
        (
            write(
                "bad_box.urdf",
                &robot(link("palm", r#"<box size="0.02 -1 0.04"/>"#)),
            ),
            vec!["bad_box.urdf", "link `palm`", "box size -1"],
        ),
        (
            write("junk.urdf", "not xml <<"),
            vec!["junk.urdf", "not a URDF"],
        ),
        (
            d.path().join("absent.urdf"),
            vec!["absent.urdf", "no such file"],
        ),
    ];
    for (path, expect) in cases {
        let e = RobotHand::load(&path).unwrap_err().to_string();
        for x in expect {
            assert!(e.contains(x), "{}: `{x}` not in: {e}", path.display());
        }
    }
}

#[test]
fn closing_joints_fingers_and_thumb_are_what_the_files_describe() {
    // Known from the files: LEAP's joints 0, 4, 8 (the MCP side joints, ±60°) and
    // Allegro's joint_0.0, 4.0, 8.0 (±26.9°) abduct; every other joint flexes (closes
    // toward its upper limit). The thumb is LEAP's chain to `thumb_fingertip`,
    // Allegro's to `link_15.0_tip`.
    let Some(d) = hands_dir() else { return };
    for (name, file, abduct, thumb_tip) in [
        ("leap", HANDS[0].1, ["0", "4", "8"], "thumb_fingertip"),
        (
            "allegro",
            HANDS[1].1,
            ["joint_0.0", "joint_4.0", "joint_8.0"],
            "link_15.0_tip",
        ),
    ] {
        let h = RobotHand::load(&d.join(file)).unwrap();
        for j in &h.joints {
            let want = if abduct.contains(&j.name.as_str()) {
                0.0
            } else {
                1.0
            };
            assert_eq!(j.closing_sign(), want, "{name}: joint {}", j.name);
        }
        let fingers = h.fingers().unwrap();
        assert_eq!(fingers.len(), 4, "{name}");
        assert_eq!(fingers[0].name, "thumb");
        let tips: Vec<&str> = fingers[0]
            .links
            .iter()
            .map(|&i| h.links[i].name.as_str())
            .collect();
        assert!(tips.contains(&thumb_tip), "{name}: thumb {tips:?}");
        // Every degree of freedom but the abduction ones closes, each in one finger.
        let closing: usize = fingers.iter().map(|f| f.closing.len()).sum();
        assert_eq!(closing, 13, "{name}");
        let palm = h.palm().unwrap();
        assert!(
            palm.normal[0] > 0.85 && palm.finger_dir[2] > 0.85,
            "{name}: {palm:?}"
        );
        // The palm's face lies on its farthest vertex along the normal.
        let out = mesh::vec3::dot(mesh::vec3::sub(palm.face, palm.centre), palm.normal);
        assert!(out > 0.0 && out < 0.05, "{name}: {out}");
    }
    // A continuous joint never closes.
    let j = robot_hand::RobotHand::load(&d.join(HANDS[1].1))
        .unwrap()
        .joints[1]
        .clone();
    let free = robot_hand::Joint {
        lower: f64::NEG_INFINITY,
        upper: f64::INFINITY,
        ..j
    };
    assert_eq!(free.closing_sign(), 0.0);
    assert_eq!(free.closing_end(), None);
}
