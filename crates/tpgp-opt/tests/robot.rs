//! TPGP on a URDF robot hand (LEAP, Allegro; skipped when `../shared/data/robot-hands`
//! is absent) through the same planner as the human hand: the "w/o HPoser" path on the
//! robot's joint vector, JTO's target kept within the joint limits, a reach around a
//! standing cylinder.

use std::path::Path;

use mano::DiffHand;
use robot_hand::{PlanningHand, RobotHand};
use sdf::GridSdf;
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;
use tpgp_opt::{Planner, Status};

fn hand(file: &str) -> Option<RobotHand> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/robot-hands");
    if !d.is_dir() {
        eprintln!("skipped: {} not found", d.display());
        return None;
    }
    Some(RobotHand::load(&d.join(file)).unwrap())
}

const HANDS: [&str; 2] = [
    "leap_hand/leap_hand_right.urdf",
    "allegro_hand/allegro_hand_right.urdf",
];

const R: f64 = 0.035;
const H: f64 = 0.16;

/// The wrist axis-angle with the palm facing −x and the fingers pointing along +y.
fn orientation(h: &RobotHand) -> [f64; 3] {
    let r = h.palm().unwrap().facing([-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
    mano::axis_angle(r)
}

#[test]
fn the_planning_hand_poses_its_points_and_palm_as_the_kinematics_do() {
    for file in HANDS {
        let Some(h) = hand(file) else { return };
        let ph = PlanningHand::new(&h, Device::Cpu, Kind::Double).unwrap();
        println!(
            "{file}: {} points, {} attraction",
            ph.num_points(),
            ph.attraction().size()[0]
        );
        assert!(ph.num_points() > 500 && ph.num_points() < 5_000);
        assert!(ph.attraction().size()[0] > 20);
        assert!(ph.attraction().size()[0] < ph.num_points() as i64 / 4);
        // A random in-limit pose: the points against the f64 kinematics (link frames
        // applied to the rest points' link-frame originals), the palm against
        // RobotHand::palm turned by the wrist.
        let mut pose = vec![0.01, -0.02, 0.03, 0.3, -0.2, 0.5];
        for (k, &j) in h.dofs.iter().enumerate() {
            let jt = &h.joints[j];
            pose.push(
                jt.lower + (jt.upper - jt.lower) * (0.2 + 0.6 * ((k * 7) % 10) as f64 / 10.0),
            );
        }
        let out = ph.pose(&Tensor::from_slice(&pose).view([1, -1])).unwrap();
        let v: Vec<f64> = Vec::try_from(out.vertices.flatten(0, -1)).unwrap();
        let rest = h.link_frames(&vec![0.0; h.num_dofs()]);
        let now = h.link_frames(&pose[6..]);
        let wrist = robot_hand::Transform {
            r: mano::rotation_matrix([pose[3], pose[4], pose[5]]),
            t: [pose[0], pose[1], pose[2]],
        };
        let mut worst: f64 = 0.0;
        for (k, (&i, p)) in ph.owners().iter().zip(ph.rest_points()).enumerate() {
            // rest point → link frame → posed
            let inv = rest[i];
            let local =
                mesh::vec3::mat_vec(&mesh::vec3::transpose(&inv.r), mesh::vec3::sub(*p, inv.t));
            let want = wrist.then(&now[i]).apply(local);
            for a in 0..3 {
                worst = worst.max((v[3 * k + a] - want[a]).abs());
            }
        }
        assert!(worst < 1e-9, "{file}: {worst}");
        let (c, n) = ph.palm(&out.joints);
        let palm = h.palm().unwrap();
        let want_c = wrist.apply(palm.centre);
        let want_n = mesh::vec3::mat_vec(&wrist.r, palm.normal);
        let c: Vec<f64> = Vec::try_from(c.flatten(0, -1)).unwrap();
        let n: Vec<f64> = Vec::try_from(n.flatten(0, -1)).unwrap();
        for a in 0..3 {
            assert!(
                (c[a] - want_c[a]).abs() < 1e-9 && (n[a] - want_n[a]).abs() < 1e-9,
                "{file}"
            );
        }
        let e = ph.vertex_normals(&out.vertices).unwrap_err().to_string();
        assert!(e.contains("jto.object_penetration"), "{e}");
    }
}

#[test]
fn tpgp_plans_a_robot_reach_within_the_joint_limits_and_clear_of_the_object() {
    for file in HANDS {
        let Some(h) = hand(file) else { return };
        let ph = PlanningHand::new(&h, Device::Cpu, Kind::Float).unwrap();
        let cyl = mesh::primitives::cylinder(R, H, 48);
        let mut cfg = Config::default();
        cfg.jto.enabled = true;
        // Fewer iterations than the paper's 200 keep the test short; the early stop
        // usually ends it first.
        cfg.planner.max_iters = 80;
        let grid = sdf::grid::planner_grid(&cyl, "cylinder", &cfg.grid, None).unwrap();
        let field = GridSdf::new(&[&grid], Device::Cpu, Kind::Float).unwrap();
        let planner = Planner {
            layer: &ph,
            config: &cfg.planner,
            jto: &cfg.jto,
            attraction: ph.attraction(),
            prior: None,
            preshape: None,
        };
        assert_eq!(planner.dim(), 22);
        // The target: the palm 5 mm off the cylinder's side, every closing joint 55 %
        // of the way to its closing limit (some fingers press into the cylinder: JTO's
        // business); the start 15 cm further out and open.
        let palm = h.palm().unwrap();
        let orient = orientation(&h);
        let rot = mano::rotation_matrix(orient);
        let face = mesh::vec3::mat_vec(&rot, palm.face);
        let transl = [R + 0.005 - face[0], -face[1], 0.5 * H - face[2]];
        let mut target = [transl.to_vec(), orient.to_vec()].concat();
        for &j in &h.dofs {
            target.push(h.joints[j].closing_end().map_or(0.0, |e| 0.55 * e));
        }
        let mut start = target.clone();
        start[0] += 0.15;
        start[6..].copy_from_slice(&h.open_pose());
        let row = |v: &[f64]| Tensor::from_slice(v).view([1, -1]).to_kind(Kind::Float);
        let plan = planner.plan(&field, &row(&start), &row(&target)).unwrap();
        assert!(
            !matches!(plan.status[0], Status::Failed(_)),
            "{:?}",
            plan.status
        );
        let frames: Vec<f64> =
            Vec::try_from(plan.frames.to_kind(Kind::Double).flatten(0, -1)).unwrap();
        let p = 22;
        let n = frames.len() / p;
        assert_eq!(n, cfg.planner.frames + 1);
        for f in 0..n {
            for (k, &j) in h.dofs.iter().enumerate() {
                let x = frames[f * p + 6 + k];
                let jt = &h.joints[j];
                assert!(
                    x >= jt.lower - 1e-5 && x <= jt.upper + 1e-5,
                    "{file}: frame {f} joint {k}: {x}"
                );
            }
        }
        for k in 0..p {
            assert!(
                (frames[k] - start[k]).abs() < 1e-5,
                "{file}: starts at the start"
            );
        }
        // JTO moved the target off the cylinder: less penetration at the end, and the
        // approach penetrates less than the straight line to the same refined target.
        let pen = |pose: &Tensor| -> f64 {
            let v = planner.hand(pose).unwrap().vertices.view([1, -1, 3]);
            let d = field.lookup(&v).unwrap();
            f64::try_from((-d).clamp_min(0.0).sum(Kind::Double)).unwrap()
        };
        let before = pen(&row(&target));
        let after = pen(&plan.target);
        println!("{file}: target penetration sum {before:.4} → {after:.4} m");
        assert!(after < 0.5 * before, "{file}: JTO {before} → {after}");
        let steps = cfg.planner.frames as i64;
        let x =
            Tensor::arange(steps + 1, (Kind::Float, Device::Cpu)).view([1, -1, 1]) / steps as f64;
        let s0 = row(&start).unsqueeze(1);
        let line = &s0 + (plan.target.unsqueeze(1) - &s0) * x;
        let tp = planner.approach_penetration(&field, &plan.frames).unwrap()[0];
        let lp = planner.approach_penetration(&field, &line).unwrap()[0];
        println!("{file}: approach penetration {tp:.5} (TPGP) vs {lp:.5} (line)");
        assert!(tp <= lp + 1e-6, "{file}: {tp} vs {lp}");
        let t: Vec<f64> = Vec::try_from(plan.target.to_kind(Kind::Double).flatten(0, -1)).unwrap();
        for (k, &j) in h.dofs.iter().enumerate() {
            let jt = &h.joints[j];
            assert!(
                t[6 + k] >= jt.lower - 1e-6 && t[6 + k] <= jt.upper + 1e-6,
                "{file}: target joint {k}"
            );
        }
    }
}
