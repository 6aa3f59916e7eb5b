//! Planning on robot hands, judged by the robot lift test: for accepted grasps of a
//! URDF hand (`tpgp hand grasps`), a start pose and a noisy target are drawn, TPGP + JTO
//! ("w/o HPoser", on the joint vector, the targets kept within the limits) and the
//! straight line plan from one to the other, and the PD lift test on the robot's
//! revolute joints decides; CHOMP (± JTO) and CEM on the same costs and limits are the
//! planned baselines ([`METHODS`]).
//!
//! The problems follow the human benchmark's rules where they apply (`[data]`): the
//! start's palm `start_distance` from the grasp's, out along the grasp's approach
//! direction, its wrist turned `start_rotation_deg` about a random axis through the palm
//! centre, its fingers open; the target the grasp with Gaussian noise on the wrist's
//! translation (`noise_transl`) and rotation (`noise_global_orient`, about a random
//! axis) and on every joint (`noise_hand_pose`), clamped to the limits. Every draw comes
//! from the run's seed, the object's name and the grasp's index.

use mesh::vec3::{add, mat_vec, normalize, scale, sub};
use robot_hand::{PlanningHand, RobotHand};
use sdf::GridSdf;
use serde::Serialize;
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;
use tpgp_opt::{Planner, TrajectoryPlanner};

use crate::EvalError;
use crate::stats::{Episode, Estimate, cluster_bootstrap, sign_test};

/// One planned problem's outcome per method.
#[derive(Debug, Clone, Serialize)]
pub struct RobotEpisode {
    pub object: String,
    pub grasp: usize,
    pub method: String,
    pub success: bool,
    pub outcome: String,
    /// The plan's C_ptr over the approach: the depths of all the hand's points inside the
    /// object (grid SDF) summed, averaged over the frames before the target, mm
    /// ([`tpgp_opt::Planner::approach_penetration`]); comparable between methods on one
    /// hand, not between hands (their point counts differ).
    pub approach_depth_mm: f64,
    pub seconds: f64,
}

/// A method's GSR over the episodes, with its cluster-bootstrap interval.
#[derive(Debug, Clone, Serialize)]
pub struct MethodSummary {
    pub method: String,
    pub gsr: f64,
    pub lo: f64,
    pub hi: f64,
    pub episodes: usize,
    pub objects: usize,
}

/// TPGP against another method on the same problems: the problems only one of the two
/// lifted, and the exact sign test on them.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub other: String,
    pub tpgp_only: usize,
    pub other_only: usize,
    pub p: f64,
}

/// The methods a robot hand's reaches are planned with, by name: TPGP + JTO ("w/o
/// HPoser", on the joint vector), CHOMP with and without JTO, CEM over TPGP's timing
/// parameters and the straight line. Every method keeps the frames and the refined
/// target within the joint limits.
pub const METHODS: [&str; 5] = ["tpgp", "chomp-jto", "chomp", "cem", "linear"];

/// The methods `tpgp hand plan` runs unless told otherwise (CEM costs about as much
/// again as the others together on LEAP).
pub const DEFAULT_METHODS: [&str; 3] = ["tpgp", "chomp-jto", "linear"];

/// Checks a method list: known names, each once, `tpgp` among them (the comparisons are
/// against it).
pub fn check_methods(methods: &[String]) -> Result<(), EvalError> {
    for (i, m) in methods.iter().enumerate() {
        if !METHODS.contains(&m.as_str()) {
            return Err(EvalError::Input(format!(
                "unknown robot-hand method `{m}` (known: {})",
                METHODS.join(", ")
            )));
        }
        if methods[..i].contains(m) {
            return Err(EvalError::Input(format!("method `{m}` given twice")));
        }
    }
    if !methods.iter().any(|m| m == "tpgp") {
        return Err(EvalError::Input(
            "the robot-hand methods must include `tpgp` (the comparisons are against it)".into(),
        ));
    }
    Ok(())
}

/// Mat3 from axis-angle, applied to `r` on the left.
fn turn(aa: [f64; 3], r: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    mesh::vec3::mat_mul(&mano::rotation_matrix(aa), r)
}

fn unit_draw(rng: &mut util::SplitMix) -> [f64; 3] {
    loop {
        let v = [rng.gaussian(), rng.gaussian(), rng.gaussian()];
        let n = mesh::vec3::norm(v);
        if n > 1e-6 {
            return scale(v, 1.0 / n);
        }
    }
}

/// The start and the noisy target of grasp `pose` (approached from `dir`); `palm` is
/// the hand's [`RobotHand::palm`], made once by the caller.
pub fn problem(
    hand: &RobotHand,
    palm: &robot_hand::Palm,
    pose: &[f64],
    dir: [f64; 3],
    cfg: &Config,
    rng: &mut util::SplitMix,
) -> Result<(Vec<f64>, Vec<f64>), EvalError> {
    let d = &cfg.data;
    let rot = mano::rotation_matrix([pose[3], pose[4], pose[5]]);
    let t = [pose[0], pose[1], pose[2]];
    let centre = add(mat_vec(&rot, palm.centre), t);
    let dist = d.start_distance[0] + (d.start_distance[1] - d.start_distance[0]) * rng.uniform();
    let angle = (d.start_rotation_deg[0]
        + (d.start_rotation_deg[1] - d.start_rotation_deg[0]) * rng.uniform())
    .to_radians();
    let axis = unit_draw(rng);
    let r_s = turn(scale(axis, angle), &rot);
    let c_s = add(centre, scale(normalize(dir), dist));
    let t_s = sub(c_s, mat_vec(&r_s, palm.centre));
    let aa_s = mano::axis_angle(r_s);
    let mut start = vec![t_s[0], t_s[1], t_s[2], aa_s[0], aa_s[1], aa_s[2]];
    start.extend(hand.open_pose());
    // The noisy target: the rotation about the palm centre, so that the noise on the
    // translation is the palm's.
    let aa_n = scale(unit_draw(rng), d.noise_global_orient * rng.gaussian());
    let r_n = turn(aa_n, &rot);
    let c_n = add(centre, [0, 1, 2].map(|_| d.noise_transl * rng.gaussian()));
    let t_n = sub(c_n, mat_vec(&r_n, palm.centre));
    let aa = mano::axis_angle(r_n);
    let mut target = vec![t_n[0], t_n[1], t_n[2], aa[0], aa[1], aa[2]];
    for (k, &j) in hand.dofs.iter().enumerate() {
        let jt = &hand.joints[j];
        target.push((pose[6 + k] + d.noise_hand_pose * rng.gaussian()).clamp(jt.lower, jt.upper));
    }
    Ok((start, target))
}

/// Plans `problems` (start, target) on one object with each of `methods` ([`METHODS`])
/// and runs the lift test on each plan. `grasp` indexes label the episodes.
#[allow(clippy::too_many_arguments)]
pub fn run_object(
    rig: &sim::RobotRig,
    hand: &PlanningHand,
    object: &str,
    field_data: &sdf::grid::GridData,
    shape: &sim::ObjectShape,
    problems: &[(usize, Vec<f64>, Vec<f64>)],
    methods: &[String],
    cfg: &Config,
) -> Result<Vec<RobotEpisode>, EvalError> {
    check_methods(methods)?;
    let mut out = Vec::new();
    if problems.is_empty() {
        return Ok(out);
    }
    let b = problems.len() as i64;
    let field = GridSdf::new(&vec![field_data; problems.len()], Device::Cpu, Kind::Float)?;
    let rows = |k: usize| -> Tensor {
        let flat: Vec<f64> = problems
            .iter()
            .flat_map(|p| if k == 0 { p.1.clone() } else { p.2.clone() })
            .collect();
        Tensor::from_slice(&flat).view([b, -1]).to_kind(Kind::Float)
    };
    let (start, target) = (rows(0), rows(1));
    let planner = || Planner {
        layer: hand,
        config: &cfg.planner,
        jto: &cfg.jto,
        attraction: hand.attraction(),
        prior: None,
        preshape: None,
    };
    let tpgp = planner();
    for method in methods {
        let clock = std::time::Instant::now();
        let chomp = |jto: bool| baselines::Chomp {
            tpgp: planner(),
            cfg: &cfg.chomp,
            jto,
            covariant: true,
        };
        let frames = match method.as_str() {
            "linear" => tpgp_opt::mapping::linear(&start, &target, cfg.planner.frames),
            "tpgp" => tpgp.plan(&field, &start, &target)?.frames,
            "chomp-jto" => chomp(true).plan_batch(&field, &start, &target)?.frames,
            "chomp" => chomp(false).plan_batch(&field, &start, &target)?.frames,
            _ => {
                baselines::Cem {
                    tpgp: planner(),
                    cfg: &cfg.cem,
                    seed: cfg.seed,
                }
                .plan_batch(&field, &start, &target)?
                .frames
            }
        };
        let seconds = clock.elapsed().as_secs_f64() / problems.len() as f64;
        let depth = tpgp.approach_penetration(&field, &frames)?;
        let all: Vec<f64> = Vec::try_from(frames.to_kind(Kind::Double).flatten(0, -1))?;
        let per = all.len() / problems.len();
        let p = hand_pose_dim(hand);
        for (i, (g, ..)) in problems.iter().enumerate() {
            let poses: Vec<Vec<f64>> = all[i * per..(i + 1) * per]
                .chunks(p)
                .map(<[f64]>::to_vec)
                .collect();
            let link_frames = poses
                .iter()
                .map(|q| rig.frame(q))
                .collect::<Result<Vec<_>, _>>()?;
            let r = sim::lift_test(&rig.rig, &link_frames, shape, cfg.data.fps, &cfg.sim, false)?;
            out.push(RobotEpisode {
                object: object.to_owned(),
                grasp: *g,
                method: method.clone(),
                success: r.success,
                outcome: format!("{:?}", r.outcome),
                approach_depth_mm: depth[i] * 1e3,
                seconds,
            });
        }
    }
    Ok(out)
}

fn hand_pose_dim(hand: &PlanningHand) -> usize {
    mano::DiffHand::pose_dim(hand) as usize
}

/// Per-method GSR with intervals (in `methods`' order), and TPGP against every other
/// method on the problems both planned.
pub fn summarise(
    episodes: &[RobotEpisode],
    methods: &[String],
) -> (Vec<MethodSummary>, Vec<Comparison>) {
    let mut sums = Vec::new();
    for m in methods {
        let eps: Vec<Episode<'_>> = episodes
            .iter()
            .filter(|e| &e.method == m)
            .map(|e| Episode {
                object: &e.object,
                sample: e.grasp,
                value: if e.success { 100.0 } else { 0.0 },
            })
            .collect();
        let est: Estimate =
            cluster_bootstrap(&eps, crate::stats::REPLICATES, crate::stats::BOOTSTRAP_SEED);
        sums.push(MethodSummary {
            method: m.clone(),
            gsr: est.mean,
            lo: est.lo,
            hi: est.hi,
            episodes: est.episodes,
            objects: est.objects,
        });
    }
    let mut cmps = Vec::new();
    for other in methods.iter().filter(|m| *m != "tpgp") {
        let (mut plus, mut minus) = (0, 0);
        for t in episodes.iter().filter(|e| e.method == "tpgp") {
            if let Some(l) = episodes
                .iter()
                .find(|e| &e.method == other && e.object == t.object && e.grasp == t.grasp)
            {
                match (t.success, l.success) {
                    (true, false) => plus += 1,
                    (false, true) => minus += 1,
                    _ => {}
                }
            }
        }
        cmps.push(Comparison {
            other: other.clone(),
            tpgp_only: plus,
            other_only: minus,
            p: sign_test(plus, minus),
        });
    }
    (sums, cmps)
}
