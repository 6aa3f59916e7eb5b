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

/// One object's planned reaches: an episode per method and problem, and the plans.
#[derive(Debug, Clone)]
pub struct ObjectRun {
    pub episodes: Vec<RobotEpisode>,
    /// Per method (in the order run), per problem, the plan's poses frame by frame.
    pub plans: Vec<(String, Vec<Vec<Vec<f64>>>)>,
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
) -> Result<ObjectRun, EvalError> {
    check_methods(methods)?;
    let mut out = Vec::new();
    let mut plans = Vec::new();
    if problems.is_empty() {
        return Ok(ObjectRun {
            episodes: out,
            plans,
        });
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
        let mut these = Vec::new();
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
            these.push(poses);
        }
        plans.push((method.clone(), these));
    }
    Ok(ObjectRun {
        episodes: out,
        plans,
    })
}

/// What to draw and write of the first problems' plans (`tpgp hand plan --renders N
/// --gltf N --export-meshes N`): PNG panels (a panel per method: the start, two frames
/// on the way and the end, hand vertices inside the object red), an animated glTF (the
/// methods side by side, frames where any of the planner's hand points is inside the
/// object red), OBJ files of object and hand per frame.
#[derive(Debug, Clone, Copy, Default)]
pub struct Figures {
    pub renders: usize,
    pub gltf: usize,
    pub export_meshes: usize,
}

/// One method's plan of one problem, ready to draw: the hand mesh of every frame and
/// whether any of the planner's hand points is inside the object there.
struct Drawn {
    method: String,
    meshes: Vec<mesh::TriMesh>,
    marked: Vec<bool>,
}

impl Figures {
    /// Figures of `run`'s problems while fewer than asked are done (`done` so far, over
    /// all objects); returns the new count and the files and folders written.
    #[allow(clippy::too_many_arguments)]
    pub fn draw(
        &self,
        rig: &sim::RobotRig,
        ph: &robot_hand::PlanningHand,
        object: &benchmark::Object,
        problems: &[(usize, Vec<f64>, Vec<f64>)],
        run: &ObjectRun,
        done: usize,
        fps: f64,
        out: &std::path::Path,
    ) -> Result<(usize, Vec<std::path::PathBuf>), EvalError> {
        let mut written = Vec::new();
        let most = self.renders.max(self.gltf).max(self.export_meshes);
        if done >= most {
            return Ok((done, written));
        }
        let exact = sdf::ExactSdf::new(&object.mesh, &object.name)?;
        let inside = |pts: &[[f64; 3]]| -> Vec<bool> {
            exact
                .distance_many(pts)
                .into_iter()
                .map(|d| d < 0.0)
                .collect()
        };
        let mut n = done;
        for (i, (k, ..)) in problems.iter().enumerate() {
            if n >= most {
                break;
            }
            let label = format!("{}_{k:02}", object.name);
            let mut drawn = Vec::new();
            for (method, plans) in &run.plans {
                let poses = &plans[i];
                let meshes = poses
                    .iter()
                    .map(|q| Ok(rig.posed_mesh(&rig.frame(q)?)))
                    .collect::<Result<Vec<_>, EvalError>>()?;
                // The glTF's red frames (only it shows them): any planner point inside.
                let mut marked = Vec::new();
                if n < self.gltf {
                    let pts = mano::DiffHand::pose(
                        ph,
                        &Tensor::from_slice(&poses.concat())
                            .view([poses.len() as i64, -1])
                            .to_kind(Kind::Float),
                    )?
                    .vertices;
                    let v: Vec<f64> = Vec::try_from(pts.to_kind(Kind::Double).flatten(0, -1))?;
                    let p: Vec<[f64; 3]> = v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
                    let per = p.len() / poses.len();
                    marked = p.chunks(per).map(|f| inside(f).contains(&true)).collect();
                }
                drawn.push(Drawn {
                    method: method.clone(),
                    meshes,
                    marked,
                });
            }
            let made = |dir: std::path::PathBuf| -> Result<std::path::PathBuf, EvalError> {
                std::fs::create_dir_all(&dir).map_err(|e| EvalError::File {
                    path: dir.clone(),
                    message: format!("cannot create: {e}"),
                })?;
                Ok(dir)
            };
            // Panels and motions left to right in the methods' order.
            let folder = |ext: &str| made(out.with_extension(ext));
            if n < self.renders {
                let panels: Vec<crate::render::Panel<'_>> = drawn
                    .iter()
                    .map(|d| {
                        let last = d.meshes.len() - 1;
                        let hands: Vec<mesh::TriMesh> = [0, last / 3, 2 * last / 3, last]
                            .iter()
                            .map(|&f| d.meshes[f].clone())
                            .collect();
                        crate::render::Panel {
                            object: &object.mesh,
                            inside: hands.iter().map(|m| inside(&m.vertices)).collect(),
                            hands,
                        }
                    })
                    .collect();
                let file = folder("renders")?.join(format!("{label}.png"));
                crate::render::write_png(&file, &panels, crate::render::Style::default())?;
                written.push(file);
            }
            if n < self.gltf {
                let faces = drawn[0].meshes[0].faces.clone();
                let scene = motion_gltf::Scene {
                    object: &object.mesh,
                    hand_faces: &faces,
                    motions: drawn
                        .iter()
                        .map(|d| motion_gltf::Motion {
                            name: d.method.clone(),
                            frames: d.meshes.iter().map(|m| m.vertices.clone()).collect(),
                            marked: d.marked.clone(),
                        })
                        .collect(),
                    fps,
                };
                let file = folder("motions")?.join(format!("{label}.glb"));
                motion_gltf::write(&file, &scene)?;
                written.push(file);
            }
            if n < self.export_meshes {
                for d in &drawn {
                    let dir = made(folder("meshes")?.join(format!("{label}_{}", d.method)))?;
                    for (f, hand) in d.meshes.iter().enumerate() {
                        let mut scene = object.mesh.clone();
                        let off = scene.vertices.len() as u32;
                        scene.vertices.extend(&hand.vertices);
                        scene
                            .faces
                            .extend(hand.faces.iter().map(|t| t.map(|x| x + off)));
                        let file = dir.join(format!("frame_{f:04}.obj"));
                        mesh::write::obj(&scene, &file).map_err(|e| EvalError::File {
                            path: file.clone(),
                            message: e.to_string(),
                        })?;
                    }
                    written.push(dir);
                }
            }
            n += 1;
        }
        Ok((n, written))
    }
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
