//! Robot-hand problems (`eval::robot::problem`) follow the human benchmark's rules
//! (skipped when `../shared/data/robot-hands` is absent): the start's palm at the drawn
//! distance out along the approach, its wrist turned within the drawn range, its fingers
//! open; the target within the joint limits and near the grasp.

use std::path::Path;

use mesh::vec3::{add, dist, dot, mat_vec, sub};
use robot_hand::RobotHand;
use tpgp_config::Config;

fn angle_between(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> f64 {
    let tr: f64 = (0..3)
        .map(|i| (0..3).map(|k| a[k][i] * b[k][i]).sum::<f64>())
        .sum();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// A bundled URDF hand (`None`, with a note, when `../shared/data/robot-hands` is absent).
fn bundled(file: &str) -> Option<RobotHand> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/robot-hands")
        .join(file);
    if !p.is_file() {
        eprintln!("skipped: {} not found", p.display());
        return None;
    }
    Some(RobotHand::load(&p).unwrap())
}

/// A grasp of a standing cylinder (radius `r`, height `height`): the palm facing its
/// side 5 mm off it, every closing joint 55 % of the way to its closing limit.
fn cylinder_grasp(h: &RobotHand, palm: &robot_hand::Palm, r: f64, height: f64) -> Vec<f64> {
    let rot = palm.facing([-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
    let face = mat_vec(&rot, palm.face);
    let mut grasp = vec![r + 0.005 - face[0], -face[1], 0.5 * height - face[2]];
    grasp.extend(mano::axis_angle(rot));
    for &j in &h.dofs {
        grasp.push(h.joints[j].closing_end().map_or(0.0, |e| 0.55 * e));
    }
    grasp
}

#[test]
fn robot_problems_start_out_along_the_approach_and_aim_near_the_grasp() {
    let Some(h) = bundled("allegro_hand/allegro_hand_right.urdf") else {
        return;
    };
    let palm = h.palm().unwrap();
    let cfg = Config::default();
    let mut grasp = vec![0.01, 0.02, 0.1, 0.4, -0.3, 1.2];
    grasp.extend(h.mid_pose());
    let dir = [0.6, 0.0, 0.8];
    let rot = mano::rotation_matrix([grasp[3], grasp[4], grasp[5]]);
    let centre = add(mat_vec(&rot, palm.centre), [grasp[0], grasp[1], grasp[2]]);
    let mut rng = util::SplitMix(3);
    for _ in 0..50 {
        let (s, t) = eval::robot::problem(&h, &palm, &grasp, dir, &cfg, &mut rng).unwrap();
        assert_eq!((s.len(), t.len()), (22, 22));
        let rs = mano::rotation_matrix([s[3], s[4], s[5]]);
        let cs = add(mat_vec(&rs, palm.centre), [s[0], s[1], s[2]]);
        let d = dist(cs, centre);
        let [lo, hi] = cfg.data.start_distance;
        assert!(d >= lo - 1e-9 && d <= hi + 1e-9, "start distance {d}");
        let along = dot(sub(cs, centre), [0.6, 0.0, 0.8]);
        assert!((along - d).abs() < 1e-9, "out along the approach");
        let a = angle_between(rs, rot);
        let [alo, ahi] = cfg.data.start_rotation_deg;
        assert!(a >= alo - 1e-6 && a <= ahi + 1e-6, "start turned {a}°");
        assert_eq!(&s[6..], h.open_pose().as_slice());
        let rt = mano::rotation_matrix([t[3], t[4], t[5]]);
        let ct = add(mat_vec(&rt, palm.centre), [t[0], t[1], t[2]]);
        assert!(dist(ct, centre) < 6.0 * cfg.data.noise_transl * 3f64.sqrt());
        for (k, &j) in h.dofs.iter().enumerate() {
            let jt = &h.joints[j];
            assert!(t[6 + k] >= jt.lower && t[6 + k] <= jt.upper);
        }
    }
}

/// CHOMP (± JTO) and CEM plan a robot hand's reach through the same costs and limits as
/// TPGP: every frame within the joint limits, the plan from the start to the (refined)
/// target; without JTO the way in is clear of a standing cylinder at least as well as the
/// straight line to the same end, with JTO the target is moved out of it.
#[test]
fn chomp_and_cem_plan_robot_reaches_within_the_joint_limits() {
    use mano::DiffHand;
    use tch::{Device, Kind, Tensor};
    use tpgp_opt::TrajectoryPlanner;
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/robot-hands");
    if !d.is_dir() {
        eprintln!("skipped: {} not found", d.display());
        return;
    }
    let (r, height) = (0.035, 0.16);
    let cyl = mesh::primitives::cylinder(r, height, 48);
    let mut cfg = Config::default();
    // Fewer iterations and a smaller population than the defaults keep the test short.
    cfg.chomp.iterations = 60;
    cfg.jto.iters = 30;
    // The paper's step on the wrist: in 30 iterations a tenth of it (the default) takes
    // Allegro's target only a third of the way out of the cylinder.
    cfg.jto.translation_step = 1.0;
    cfg.cem.population = 12;
    cfg.cem.iterations = 6;
    let grid = sdf::grid::planner_grid(&cyl, "cylinder", &cfg.grid, None).unwrap();
    let field = sdf::GridSdf::new(&[&grid], Device::Cpu, Kind::Float).unwrap();
    for file in [
        "leap_hand/leap_hand_right.urdf",
        "allegro_hand/allegro_hand_right.urdf",
    ] {
        let h = RobotHand::load(&d.join(file)).unwrap();
        let ph = robot_hand::PlanningHand::new(&h, Device::Cpu, Kind::Float).unwrap();
        let palm = h.palm().unwrap();
        // The problem drawn by the benchmark's rules around a grasp of the cylinder.
        let grasp = cylinder_grasp(&h, &palm, r, height);
        let mut rng = util::SplitMix(11);
        let (s, t) =
            eval::robot::problem(&h, &palm, &grasp, [1.0, 0.0, 0.0], &cfg, &mut rng).unwrap();
        let row = |v: &[f64]| Tensor::from_slice(v).view([1, -1]).to_kind(Kind::Float);
        let planner = || tpgp_opt::Planner {
            layer: &ph,
            config: &cfg.planner,
            jto: &cfg.jto,
            attraction: ph.attraction(),
            prior: None,
            preshape: None,
        };
        let chomp = |jto| baselines::Chomp {
            tpgp: planner(),
            cfg: &cfg.chomp,
            jto,
            covariant: true,
        };
        let cem = baselines::Cem {
            tpgp: planner(),
            cfg: &cfg.cem,
            seed: 5,
        };
        let p = ph.pose_dim() as usize;
        for (name, plan) in [
            (
                "chomp-jto",
                chomp(true).plan_batch(&field, &row(&s), &row(&t)),
            ),
            ("chomp", chomp(false).plan_batch(&field, &row(&s), &row(&t))),
            ("cem", cem.plan_batch(&field, &row(&s), &row(&t))),
        ] {
            let plan = plan.unwrap();
            assert!(
                !matches!(plan.status[0], tpgp_opt::Status::Failed(_)),
                "{file} {name}: {:?}",
                plan.status
            );
            let f: Vec<f64> =
                Vec::try_from(plan.frames.to_kind(Kind::Double).flatten(0, -1)).unwrap();
            let end: Vec<f64> =
                Vec::try_from(plan.target.to_kind(Kind::Double).flatten(0, -1)).unwrap();
            let n = f.len() / p;
            assert_eq!(n, cfg.planner.frames + 1, "{file} {name}");
            for k in 0..p {
                assert!((f[k] - s[k]).abs() < 1e-5, "{file} {name}: the start");
                assert!(
                    (f[(n - 1) * p + k] - end[k]).abs() < 1e-5,
                    "{file} {name}: ends at its target"
                );
                if name != "chomp-jto" {
                    assert!((end[k] - t[k]).abs() < 1e-5, "{file} {name}: the target");
                }
            }
            for fr in 0..n {
                for (k, &j) in h.dofs.iter().enumerate() {
                    let (x, jt) = (f[fr * p + 6 + k], &h.joints[j]);
                    assert!(
                        x >= jt.lower - 1e-5 && x <= jt.upper + 1e-5,
                        "{file} {name}: frame {fr} joint {k}: {x}"
                    );
                }
            }
            let pen = |pose: &Tensor| -> f64 {
                let v = planner().hand(pose).unwrap().vertices.view([1, -1, 3]);
                let d = field.lookup(&v).unwrap();
                f64::try_from((-d).clamp_min(0.0).sum(Kind::Double)).unwrap()
            };
            if name == "chomp-jto" {
                // JTO moved the target out of the cylinder. (The way in is not compared:
                // CHOMP's interior frames follow the moving target only through the
                // smoothness term and can cross the object where the line does not.)
                let (before, after) = (pen(&row(&t)), pen(&plan.target));
                println!("{file} {name}: target penetration {before:.4} -> {after:.4}");
                assert!(after < 0.5 * before, "{file}: JTO {before} -> {after}");
                continue;
            }
            let line = tpgp_opt::mapping::linear(&row(&s), &plan.target, cfg.planner.frames);
            let mine = planner()
                .approach_penetration(&field, &plan.frames)
                .unwrap()[0];
            let straight = planner().approach_penetration(&field, &line).unwrap()[0];
            println!("{file} {name}: approach penetration {mine:.5} vs the line's {straight:.5}");
            assert!(
                mine <= straight + 1e-6,
                "{file} {name}: {mine} vs {straight}"
            );
        }
    }
}

#[test]
fn robot_method_lists_are_checked() {
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    assert!(eval::robot::check_methods(&names(&eval::robot::DEFAULT_METHODS)).is_ok());
    assert!(eval::robot::check_methods(&names(&eval::robot::METHODS)).is_ok());
    for (bad, why) in [
        (
            &["tpgp-nohposer", "rrt"][..],
            "unknown robot-hand method `rrt`",
        ),
        // The learned baselines are trained for the human hand only.
        (&["goal", "linear"][..], "unknown robot-hand method `goal`"),
        (&["chomp", "linear", "linear"][..], "`linear` given twice"),
        (&[][..], "at least one"),
    ] {
        let e = eval::robot::check_methods(&names(bad))
            .unwrap_err()
            .to_string();
        assert!(e.contains(why), "{bad:?}: {e}");
    }
}

/// A robot hand's HPoser: cross-fitted by object (each fold's prior trains on the other
/// fold's objects' grasps only), its decoded poses within the joint limits, reloaded
/// from its checkpoint exactly; TPGP through it plans a reach from the start to its
/// refined target with every frame within the limits.
#[test]
fn a_robot_hposer_never_sees_its_objects_and_plans_within_the_limits() {
    use mano::DiffHand;
    use tch::{Device, Kind, Tensor};
    let Some(h) = bundled("allegro_hand/allegro_hand_right.urdf") else {
        return;
    };
    let ph = robot_hand::PlanningHand::new(&h, Device::Cpu, Kind::Float).unwrap();
    let mut cfg = Config::default();
    // A small network and few steps keep the test short.
    cfg.hposer.hidden = 64;
    cfg.hposer.min_steps = 40;
    cfg.jto.iters = 20;
    cfg.planner.max_iters = 20;
    // Six "objects", five grasps each: joint angles drawn within the middle of the
    // limits (the prior is only asked to exist and keep its outputs within them here).
    let mut rng = util::SplitMix(3);
    let names = ["obj-a", "obj-b", "obj-c", "obj-d", "obj-e", "obj-f"];
    let grasps: eval::robot::Grasps = names
        .iter()
        .map(|n| {
            let g = (0..5)
                .map(|_| {
                    let mut pose = vec![0.0; 6];
                    pose.extend(h.dofs.iter().map(|&j| {
                        let jt = &h.joints[j];
                        jt.lower + (jt.upper - jt.lower) * (0.25 + 0.5 * rng.uniform())
                    }));
                    (pose, [1.0, 0.0, 0.0])
                })
                .collect();
            (n.to_string(), g)
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let mut epochs = 0;
    let priors =
        eval::robot::RobotPriors::train(&h, &ph, &grasps, &cfg, dir.path(), &mut |_, _| {
            epochs += 1
        })
        .unwrap();
    assert!(epochs > 0);
    let folds: Vec<Vec<String>> = priors.folds.iter().map(|f| f.0.clone()).collect();
    assert_eq!(
        folds,
        [["obj-a", "obj-c", "obj-e"], ["obj-b", "obj-d", "obj-f"]]
    );
    for (objects, _, side) in &priors.folds {
        // Trained on the other three objects' 15 grasps, validated on its own 15.
        let (trained_on, validated_on) = side.data.split_once("validated on").unwrap();
        for o in objects {
            assert!(!trained_on.contains(o.as_str()) && validated_on.contains(o.as_str()));
        }
        assert!(trained_on.contains("(15 poses)"), "{}", side.data);
        assert_eq!(side.joints.as_ref().unwrap().names.len(), 16);
    }
    let fold0 = priors.for_object("obj-c").unwrap();
    assert!(std::ptr::eq(fold0, &priors.folds[0].1));
    assert!(priors.for_object("obj-z").is_none());
    // Decoded poses lie within the limits, wherever the code.
    let z = Tensor::randn([200, cfg.hposer.dim_z as i64], (Kind::Float, Device::Cpu)) * 4.0;
    let q: Vec<f64> =
        Vec::try_from(fold0.decode(&z, false).to_kind(Kind::Double).flatten(0, -1)).unwrap();
    for row in q.chunks(16) {
        for (k, &j) in h.dofs.iter().enumerate() {
            let jt = &h.joints[j];
            // (f32: a saturated sigmoid gives the limit as a float holds it)
            assert!(
                row[k] >= jt.lower - 1e-6 && row[k] <= jt.upper + 1e-6,
                "joint {k}: {}",
                row[k]
            );
        }
    }
    // The checkpoint reloads to the same network.
    let (again, _) = hposer::train::load(&dir.path().join("fold-0"), Device::Cpu).unwrap();
    assert!(again.decode(&z, false).equal(&fold0.decode(&z, false)));
    // TPGP + JTO through it on a standing cylinder: from the start to its refined
    // target, every frame within the limits.
    let (r, height) = (0.035, 0.16);
    let cyl = mesh::primitives::cylinder(r, height, 48);
    let grid = sdf::grid::planner_grid(&cyl, "cylinder", &cfg.grid, None).unwrap();
    let field = sdf::GridSdf::new(&[&grid], Device::Cpu, Kind::Float).unwrap();
    let palm = h.palm().unwrap();
    let grasp = cylinder_grasp(&h, &palm, r, height);
    let (s, t) = eval::robot::problem(&h, &palm, &grasp, [1.0, 0.0, 0.0], &cfg, &mut rng).unwrap();
    let row = |v: &[f64]| Tensor::from_slice(v).view([1, -1]).to_kind(Kind::Float);
    let planner = tpgp_opt::Planner {
        layer: &ph,
        config: &cfg.planner,
        jto: &cfg.jto,
        attraction: ph.attraction(),
        prior: Some(fold0),
        preshape: None,
    };
    let plan = planner.plan(&field, &row(&s), &row(&t)).unwrap();
    assert!(
        !matches!(plan.status[0], tpgp_opt::Status::Failed(_)),
        "{:?}",
        plan.status
    );
    let p = ph.pose_dim() as usize;
    let f: Vec<f64> = Vec::try_from(plan.frames.to_kind(Kind::Double).flatten(0, -1)).unwrap();
    let end: Vec<f64> = Vec::try_from(plan.target.to_kind(Kind::Double).flatten(0, -1)).unwrap();
    let n = f.len() / p;
    assert_eq!(n, cfg.planner.frames + 1);
    for k in 0..p {
        // The start exactly (`planner.exact_ends` adds the prior's round-trip error back).
        assert!(
            (f[k] - s[k]).abs() < 1e-4,
            "start value {k}: {} vs {}",
            f[k],
            s[k]
        );
        assert!(
            (f[(n - 1) * p + k] - end[k]).abs() < 1e-5,
            "ends at its target"
        );
    }
    for fr in 0..n {
        for (k, &j) in h.dofs.iter().enumerate() {
            let (x, jt) = (f[fr * p + 6 + k], &h.joints[j]);
            assert!(
                x >= jt.lower - 1e-5 && x <= jt.upper + 1e-5,
                "frame {fr} joint {k}: {x}"
            );
        }
    }
    // A prior of another size is refused by the planner.
    let mut wrong = hposer::Hposer::new(5, 16, 0.0, cfg.hposer.activation, Device::Cpu);
    wrong.vs.freeze();
    let e = tpgp_opt::Planner {
        prior: Some(&wrong),
        ..planner
    }
    .plan(&field, &row(&s), &row(&t))
    .unwrap_err()
    .to_string();
    assert!(e.contains("MANO's"), "{e}");
}
