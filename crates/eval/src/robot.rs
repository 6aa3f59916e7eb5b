//! Planning on robot hands, judged as the human hand's plans are: for accepted grasps of
//! a URDF hand (`tpgp hand grasps`), a start pose and a noisy target are drawn; TPGP ±
//! JTO ("w/o HPoser", on the joint vector, the targets kept within the limits), CHOMP
//! (± JTO), CEM and the straight line plan from one to the other ([`METHODS`]); every
//! plan becomes the human hand's [`crate::Record`] through [`judge::RobotScorer`] (TPV
//! / GPV over the link solids, SE over the joint positions, CR, SD, the PD lift test on
//! the robot's revolute joints), and [`plan_run`] turns a run folder of them into
//! Tables I–III.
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

/// The methods a robot hand's reaches are planned with, by name — the human hand's
/// names where the method is the same: TPGP in the latent space of the hand's own HPoser
/// (trained on its grasps of the *other* objects, [`RobotPriors`]) with and without
/// JTO, TPGP on the joint vector ("w/o HPoser") with and without JTO, CHOMP with and
/// without JTO, CEM over TPGP's timing parameters and the straight line. Every method
/// keeps the frames and the refined target within the joint limits.
pub const METHODS: [&str; 8] = [
    "tpgp",
    "tpgp-nojto",
    "tpgp-nohposer",
    "tpgp-nojto-nohposer",
    "chomp-jto",
    "chomp",
    "cem",
    "linear",
];

/// The methods `tpgp hand plan` runs unless told otherwise: all of them (Tables I–III).
pub const DEFAULT_METHODS: [&str; 8] = METHODS;

/// Whether `method` plans through the hand's HPoser.
pub fn uses_prior(method: &str) -> bool {
    matches!(method, "tpgp" | "tpgp-nojto")
}

/// A robot hand's HPoser, cross-fitted by object: the objects with accepted grasps, in
/// name order, fall into two folds by position (even, odd); fold k's prior is trained on
/// every accepted grasp's joint angles of the *other* fold's objects (validated on fold
/// k's) and plans the reaches to fold k's objects, so that no reach is planned through a
/// prior that saw its object's grasps.
pub struct RobotPriors {
    /// Per fold: its objects and its prior.
    pub folds: Vec<(Vec<String>, hposer::Hposer, hposer::train::Sidecar)>,
}

impl RobotPriors {
    /// Trains the two folds' priors into `dir/fold-K` (each resumes from, or simply
    /// loads, its checkpoint there; one trained on other grasps is refused), through the
    /// planners' hand (vertex terms on its points). `progress(fold, epoch)` per epoch.
    pub fn train(
        hand: &RobotHand,
        planning: &PlanningHand,
        grasps: &Grasps,
        cfg: &Config,
        dir: &std::path::Path,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Self, EvalError> {
        let mut names: Vec<&str> = grasps
            .iter()
            .filter(|(_, g)| !g.is_empty())
            .map(|(n, _)| n.as_str())
            .collect();
        names.sort();
        let fold_of = |name: &str| names.iter().position(|n| *n == name).map(|i| i % 2);
        let joints = hposer::train::JointSpace {
            hand: hand.name.clone(),
            names: hand
                .dofs
                .iter()
                .map(|&j| hand.joints[j].name.clone())
                .collect(),
            lower: hand.dofs.iter().map(|&j| hand.joints[j].lower).collect(),
            upper: hand.dofs.iter().map(|&j| hand.joints[j].upper).collect(),
        };
        let n = hand.num_dofs() as i64;
        let rows = |fold: usize, inside: bool| -> Tensor {
            let v: Vec<f64> = grasps
                .iter()
                .filter(|(name, _)| (fold_of(name) == Some(fold)) == inside)
                .flat_map(|(_, g)| g.iter().flat_map(|(pose, _)| pose[6..].to_vec()))
                .collect();
            Tensor::from_slice(&v).view([-1, n])
        };
        let mut folds = Vec::new();
        for k in 0..2 {
            let train = rows(k, false);
            let held = rows(k, true);
            let mine: Vec<String> = names
                .iter()
                .filter(|x| fold_of(x) == Some(k))
                .map(|x| x.to_string())
                .collect();
            if train.size()[0] < 10 || held.size()[0] < 1 {
                return Err(EvalError::Input(format!(
                    "{}: the HPoser of fold {k} (objects {}) would train on {} grasps of the \
                     other objects and validate on {}: it needs at least 10 and 1 (more objects \
                     with accepted grasps)",
                    hand.name,
                    mine.join(", "),
                    train.size()[0],
                    held.size()[0]
                )));
            }
            let others: Vec<&str> = names
                .iter()
                .copied()
                .filter(|x| fold_of(x) != Some(k))
                .collect();
            let spec = hposer::train::TrainSpec {
                cfg: &cfg.hposer,
                seed: cfg.seed,
                corpus: &train,
                held_out: Some(&held),
                data: format!(
                    "{}'s accepted grasps on {} ({} poses), validated on those of {}",
                    hand.name,
                    others.join(", "),
                    train.size()[0],
                    mine.join(", ")
                ),
                out_dir: dir.join(format!("fold-{k}")),
                stop_after: None,
                joints: Some(joints.clone()),
            };
            let (mut model, side) = hposer::train::train_in(
                &spec,
                hposer::train::Body::Joints(planning),
                |epoch, b, batches, _| {
                    if b + 1 == batches {
                        progress(k, epoch);
                    }
                },
            )?;
            model.vs.freeze();
            folds.push((mine, model, side));
        }
        Ok(Self { folds })
    }

    /// The prior that plans the reaches to `object` (none for an object without grasps).
    pub fn for_object(&self, object: &str) -> Option<&hposer::Hposer> {
        self.folds
            .iter()
            .find(|(objects, ..)| objects.iter().any(|o| o == object))
            .map(|(_, p, _)| p)
    }
}

/// Checks a method list: at least one, known names, each once.
pub fn check_methods(methods: &[String]) -> Result<(), EvalError> {
    if methods.is_empty() {
        return Err(EvalError::Input(
            "give at least one robot-hand method".into(),
        ));
    }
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

/// One reach to plan: the `grasp`-th accepted grasp of its object, the run's `sample`
/// number (unique over the run: records, pairings and the bootstrap use it).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Problem {
    pub sample: usize,
    pub object: String,
    pub grasp: usize,
    pub start: Vec<f64>,
    pub target: Vec<f64>,
}

/// A robot hand made ready to plan and judge: the physics rig, the planners' hand, the
/// scorer and the name of the part each rig link belongs to (`palm`, `thumb`,
/// `finger k`: the knock-over table's first touch).
pub struct RobotKit<'a> {
    pub hand: &'a RobotHand,
    pub rig: &'a sim::RobotRig,
    pub planning: &'a PlanningHand,
    pub scorer: judge::RobotScorer<'a>,
    pub parts: Vec<String>,
}

impl<'a> RobotKit<'a> {
    pub fn new(
        hand: &'a RobotHand,
        rig: &'a sim::RobotRig,
        planning: &'a PlanningHand,
        cfg: &'a Config,
    ) -> Result<Self, EvalError> {
        let fingers = hand.fingers()?;
        let parts = (0..rig.rig.links.len())
            .map(|k| {
                let link = rig.source_link(k).unwrap_or(0);
                fingers
                    .iter()
                    .find(|f| f.links.contains(&link))
                    .map_or_else(|| "palm".to_owned(), |f| f.name.clone())
            })
            .collect();
        Ok(Self {
            hand,
            rig,
            planning,
            scorer: judge::RobotScorer::new(rig, cfg),
            parts,
        })
    }
}

/// One object's planned reaches: a record per method and problem, and the plans of the
/// methods planned here (per method in the order run, per problem, the poses frame by
/// frame).
#[derive(Debug, Clone)]
pub struct ObjectRun {
    pub records: Vec<crate::Record>,
    pub plans: Vec<(String, Vec<Vec<Vec<f64>>>)>,
}

/// Plans `problems` on one object with each of `methods` ([`METHODS`]) — skipping the
/// (method, sample) pairs in `done` — and judges every plan as the human hand's are
/// ([`judge::RobotScorer`]: TPV/GPV, SE, CR, SD, the lift test).
#[allow(clippy::too_many_arguments)]
pub fn run_object(
    kit: &RobotKit<'_>,
    object: &benchmark::Object,
    ctx: &judge::ObjectContext,
    field_data: &sdf::grid::GridData,
    problems: &[Problem],
    methods: &[String],
    prior: Option<&hposer::Hposer>,
    done: &std::collections::BTreeSet<(String, usize, u64)>,
    cfg: &Config,
) -> Result<ObjectRun, EvalError> {
    check_methods(methods)?;
    if prior.is_none()
        && let Some(m) = methods.iter().find(|m| uses_prior(m))
    {
        return Err(EvalError::Input(format!(
            "method `{m}` plans through the hand's HPoser: give run_object its prior for `{}`",
            object.name
        )));
    }
    let mut records = Vec::new();
    let mut plans = Vec::new();
    let hand = kit.planning;
    // TPGP without JTO is the same planner with JTO switched off (CHOMP's JTO is its own
    // flag; CEM has none).
    let jto_on = &cfg.jto;
    let jto_off = tpgp_config::JtoConfig {
        enabled: false,
        ..cfg.jto.clone()
    };
    let through = |jto, prior| Planner {
        layer: hand,
        config: &cfg.planner,
        jto,
        attraction: hand.attraction(),
        prior,
        preshape: None,
    };
    let with = |jto| through(jto, None);
    for method in methods {
        let todo: Vec<&Problem> = problems
            .iter()
            .filter(|p| !done.contains(&(method.clone(), p.sample, cfg.seed)))
            .collect();
        if todo.is_empty() {
            continue;
        }
        let b = todo.len() as i64;
        let field = GridSdf::new(&vec![field_data; todo.len()], Device::Cpu, Kind::Float)?;
        let rows = |get: fn(&Problem) -> &Vec<f64>| -> Tensor {
            let flat: Vec<f64> = todo.iter().flat_map(|p| get(p).clone()).collect();
            Tensor::from_slice(&flat).view([b, -1]).to_kind(Kind::Float)
        };
        let (start, target) = (rows(|p| &p.start), rows(|p| &p.target));
        let chomp = |jto: bool| baselines::Chomp {
            tpgp: with(jto_on),
            cfg: &cfg.chomp,
            jto,
            covariant: true,
        };
        let clock = std::time::Instant::now();
        let (frames, status) = match method.as_str() {
            "linear" => (
                tpgp_opt::mapping::linear(&start, &target, cfg.planner.frames),
                vec!["-".to_owned(); todo.len()],
            ),
            _ => {
                let plan = match method.as_str() {
                    "tpgp" => through(jto_on, prior).plan(&field, &start, &target)?,
                    "tpgp-nojto" => through(&jto_off, prior).plan(&field, &start, &target)?,
                    "tpgp-nohposer" => with(jto_on).plan(&field, &start, &target)?,
                    "tpgp-nojto-nohposer" => with(&jto_off).plan(&field, &start, &target)?,
                    "chomp-jto" => chomp(true).plan_batch(&field, &start, &target)?,
                    "chomp" => chomp(false).plan_batch(&field, &start, &target)?,
                    _ => baselines::Cem {
                        tpgp: with(jto_on),
                        cfg: &cfg.cem,
                        seed: cfg.seed,
                    }
                    .plan_batch(&field, &start, &target)?,
                };
                let st = plan.status.iter().map(crate::runner::status_name).collect();
                (plan.frames, st)
            }
        };
        let seconds = clock.elapsed().as_secs_f64() / todo.len() as f64;
        let all: Vec<f64> = Vec::try_from(frames.to_kind(Kind::Double).flatten(0, -1))?;
        let per = all.len() / todo.len();
        let p = mano::DiffHand::pose_dim(hand) as usize;
        let these: Vec<Vec<Vec<f64>>> = all
            .chunks(per)
            .map(|t| t.chunks(p).map(<[f64]>::to_vec).collect())
            .collect();
        let scores = kit.scorer.score_all(ctx, &these)?;
        for ((pr, sc), st) in todo.iter().zip(scores).zip(status) {
            let part = sc
                .first_touch
                .and_then(|t| kit.parts.get(t.1).cloned())
                .unwrap_or_default();
            let planned = crate::records::Planned {
                method: method.clone(),
                sample: pr.sample,
                seed: cfg.seed,
                object: object.name.clone(),
                family: object.family.clone(),
                grasp: String::new(),
                seconds,
                batch: todo.len(),
                status: st,
                target_moved_cm: None,
                from_gt_cm: None,
            };
            records.push(crate::Record::of(planned, &sc, part));
        }
        if todo.len() == problems.len() {
            plans.push((method.clone(), these));
        }
    }
    Ok(ObjectRun { records, plans })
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
        kit: &RobotKit<'_>,
        object: &benchmark::Object,
        problems: &[Problem],
        run: &ObjectRun,
        done: usize,
        fps: f64,
        out: &std::path::Path,
    ) -> Result<(usize, Vec<std::path::PathBuf>), EvalError> {
        let mut written = Vec::new();
        let most = self.renders.max(self.gltf).max(self.export_meshes);
        if done >= most || run.plans.is_empty() {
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
        let (rig, ph) = (kit.rig, kit.planning);
        for (i, pr) in problems.iter().enumerate() {
            if n >= most {
                break;
            }
            let label = format!("{}_{:02}", object.name, pr.grasp);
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
            let folder = |name: &str| made(out.join(name));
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

/// Everything `tpgp hand plan` needs.
pub struct PlanSpec<'a> {
    pub hand: &'a RobotHand,
    /// The `tpgp hand grasps` file.
    pub grasps: &'a std::path::Path,
    /// The objects the grasps were made on, and where they came from (`procedural` or a
    /// folder).
    pub objects: &'a [benchmark::Object],
    pub objects_source: &'a str,
    /// Grasps planned per object (its first accepted ones).
    pub per_object: usize,
    pub methods: &'a [String],
    pub figures: Figures,
    pub cfg: &'a Config,
    /// The grid-SDF cache folder.
    pub cache: Option<&'a std::path::Path>,
    /// The run's folder: `records.jsonl`, `inputs.json`, `problems.json`,
    /// `provenance.txt`, `tables.md`, `tables.csv`, `report.html`, figures.
    pub out: &'a std::path::Path,
}

/// What a robot run wrote.
pub struct PlanReport {
    pub tables: crate::tables::Tables,
    pub problems: usize,
    pub objects: usize,
    pub written: Vec<std::path::PathBuf>,
}

/// Per object (by name), its accepted grasps: pose and approach direction each.
pub type Grasps = Vec<(String, Vec<(Vec<f64>, [f64; 3])>)>;

/// Reads a `tpgp hand grasps` file of `hand`: per object, its accepted grasps' poses
/// and approach directions, in the file's order.
pub fn read_grasps(path: &std::path::Path, hand: &RobotHand) -> Result<Grasps, EvalError> {
    let ferr = |m: String| EvalError::File {
        path: path.to_owned(),
        message: m,
    };
    let text = std::fs::read_to_string(path).map_err(|e| ferr(format!("cannot read: {e}")))?;
    let doc: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| ferr(format!("not JSON: {e}")))?;
    if doc["hand"].as_str() != Some(hand.name.as_str()) {
        return Err(ferr(format!(
            "grasps of hand `{}`, not of `{}`",
            doc["hand"].as_str().unwrap_or("?"),
            hand.name
        )));
    }
    let objects = doc["objects"]
        .as_array()
        .ok_or_else(|| ferr("no `objects` list (not a `tpgp hand grasps` file?)".into()))?;
    let mut out = Vec::new();
    for entry in objects {
        let name = entry["object"]
            .as_str()
            .ok_or_else(|| ferr("an object without a name".into()))?;
        let mut grasps = Vec::new();
        for (k, g) in entry["accepted"]
            .as_array()
            .map_or(&[][..], Vec::as_slice)
            .iter()
            .enumerate()
        {
            let pose: Vec<f64> = serde_json::from_value(g["pose"].clone())
                .map_err(|e| ferr(format!("`{name}` grasp {k}: pose: {e}")))?;
            let dir: [f64; 3] = serde_json::from_value(g["approach_dir"].clone())
                .map_err(|e| ferr(format!("`{name}` grasp {k}: approach_dir: {e}")))?;
            if pose.len() != hand.pose_dim() {
                return Err(ferr(format!(
                    "`{name}` grasp {k} has {} values, the hand {}",
                    pose.len(),
                    hand.pose_dim()
                )));
            }
            if pose.iter().chain(&dir).any(|x| !x.is_finite()) {
                return Err(ferr(format!("`{name}` grasp {k} holds a non-finite value")));
            }
            grasps.push((pose, dir));
        }
        out.push((name.to_owned(), grasps));
    }
    Ok(out)
}

/// The problems of a run: each object's first `per_object` grasps, numbered in order.
pub fn problems(
    hand: &RobotHand,
    grasps: &Grasps,
    per_object: usize,
    cfg: &Config,
) -> Result<Vec<Problem>, EvalError> {
    let palm = hand.palm()?;
    let mut out = Vec::new();
    for (name, gs) in grasps {
        for (k, (pose, dir)) in gs.iter().take(per_object).enumerate() {
            let mut rng = util::SplitMix(
                cfg.seed ^ util::hash_str(name) ^ (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let (start, target) = problem(hand, &palm, pose, *dir, cfg, &mut rng)?;
            out.push(Problem {
                sample: out.len(),
                object: name.clone(),
                grasp: k,
                start,
                target,
            });
        }
    }
    Ok(out)
}

/// Plans and judges a robot hand's reaches to its accepted grasps, resuming from the
/// folder's records (a run killed part-way goes on where it stopped; a folder made with
/// other inputs is refused), and writes the records, the tables (Tables I–III as the
/// human hand's, [`crate::tables::tables`]) and the report. `progress` gets a line per
/// object.
pub fn plan_run(
    spec: &PlanSpec<'_>,
    progress: &mut dyn FnMut(&str),
) -> Result<PlanReport, EvalError> {
    check_methods(spec.methods)?;
    let cfg = spec.cfg;
    let hand = spec.hand;
    let grasps = read_grasps(spec.grasps, hand)?;
    for (name, _) in &grasps {
        if !spec.objects.iter().any(|o| &o.name == name) {
            return Err(EvalError::File {
                path: spec.grasps.to_owned(),
                message: format!("object `{name}` is not in {}", spec.objects_source),
            });
        }
    }
    let problems = problems(hand, &grasps, spec.per_object, cfg)?;
    // The inputs a resume must share: config, problems (and the objects' meshes), hand.
    let mut b = util::Fnv::new();
    for p in &problems {
        b.bytes(p.object.as_bytes());
        b.f64s(&p.start);
        b.f64s(&p.target);
    }
    for o in spec.objects {
        if problems.iter().any(|p| p.object == o.name) {
            b.bytes(o.name.as_bytes());
            b.f64s(o.mesh.vertices.as_flattened());
            b.u32s(o.mesh.faces.as_flattened());
        }
    }
    let mut h = util::Fnv::new();
    for l in &hand.links {
        h.bytes(l.name.as_bytes());
        for s in &l.solids {
            h.f64s(s.mesh.vertices.as_flattened());
        }
    }
    for j in &hand.joints {
        h.bytes(j.name.as_bytes());
        h.f64s(&[j.lower, j.upper, j.effort, j.axis[0], j.axis[1], j.axis[2]]);
    }
    let inputs = crate::inputs::RunInputs {
        config: serde_json::to_value(cfg)
            .map_err(|e| EvalError::Input(format!("cannot serialise the config: {e}")))?,
        benchmark: b.hex(),
        hand_model: format!("{} (URDF) {}", hand.name, h.hex()),
        hposer: Default::default(),
        refiners: Default::default(),
        device: "Cpu".into(),
    };
    let mut store = crate::Store::open(spec.out)?;
    inputs.check_or_write(spec.out, !store.records.is_empty())?;
    let file = |name: &str| spec.out.join(name);
    let write = |path: std::path::PathBuf, text: &str| -> Result<(), EvalError> {
        util::atomic::write_bytes(&path, text.as_bytes()).map_err(|e| EvalError::File {
            path: e.path,
            message: e.message,
        })
    };
    let doc = serde_json::json!({
        "hand": hand.name,
        "urdf": hand.path.display().to_string(),
        "dofs": hand.dofs.iter().map(|&j| hand.joints[j].name.clone()).collect::<Vec<_>>(),
        "pose_layout": "wrist translation (3), wrist axis-angle (3), joint angles in `dofs` order; object coordinates, metres and radians",
        "grasps": spec.grasps.display().to_string(),
        "seed": cfg.seed,
        "problems": problems,
    });
    let json = serde_json::to_string_pretty(&doc)
        .map_err(|e| EvalError::Input(format!("cannot serialise the problems: {e}")))?;
    write(file("problems.json"), &json)?;
    let objects = problems
        .iter()
        .map(|p| p.object.as_str())
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    let provenance = format!(
        "robot hand `{}` ({}); grasps {} (first {} per object), {} problems on {} objects \
             from {}, seed {}; TPV/GPV over the link solids' union, SE over the joint \
             positions, lift test and SD in rapier3d on the URDF's revolute joints; planning \
             on the CPU with {} threads",
        hand.name,
        hand.path.display(),
        spec.grasps.display(),
        spec.per_object,
        problems.len(),
        objects,
        spec.objects_source,
        cfg.seed,
        rayon::current_num_threads()
    );
    write(file("provenance.txt"), &provenance)?;
    let rig = sim::RobotRig::new(hand)?;
    let planning = PlanningHand::new(hand, Device::Cpu, Kind::Float)?;
    let kit = RobotKit::new(hand, &rig, &planning, cfg)?;
    let priors = if spec.methods.iter().any(|m| uses_prior(m)) {
        let dir = spec.out.join("hposer");
        let p = RobotPriors::train(hand, &planning, &grasps, cfg, &dir, &mut |k, e| {
            if e % 100 == 99 {
                progress(&format!("HPoser fold {k}: epoch {}", e + 1));
            }
        })?;
        let mut inputs = inputs.clone();
        for (k, (objects, model, side)) in p.folds.iter().enumerate() {
            let last = side.stats.last().map_or(f64::NAN, |s| s.val_vertex_mm);
            progress(&format!(
                "HPoser fold {k} ({}): {} epochs, held-out objects' grasps reconstructed to {last:.2} mm",
                objects.join(", "),
                side.epochs_done
            ));
            inputs.hposer.insert(
                format!("fold-{k}"),
                crate::inputs::weights_hash(model.named_tensors())?,
            );
        }
        inputs.check_or_write(spec.out, !store.records.is_empty())?;
        Some(p)
    } else {
        None
    };
    let mut drawn = 0;
    let mut written = Vec::new();
    for o in spec.objects {
        let mine: Vec<Problem> = problems
            .iter()
            .filter(|p| p.object == o.name)
            .cloned()
            .collect();
        if mine.is_empty() {
            continue;
        }
        let done = store.done();
        if spec.methods.iter().all(|m| {
            mine.iter()
                .all(|p| done.contains(&(m.clone(), p.sample, cfg.seed)))
        }) {
            progress(&format!("{}: done before (records kept)", o.name));
            continue;
        }
        let clock = std::time::Instant::now();
        let grid = sdf::grid::planner_grid(&o.mesh, &o.name, &cfg.grid, spec.cache)?;
        let ctx = judge::ObjectContext::new(&o.mesh, &o.name, cfg)?;
        let prior = priors.as_ref().and_then(|p| p.for_object(&o.name));
        let run = run_object(&kit, o, &ctx, &grid, &mine, spec.methods, prior, &done, cfg)?;
        store.append(&run.records)?;
        // Figures show every method side by side: only of objects whose methods were all
        // planned in this call (a resumed object keeps the figures it had).
        if run.plans.len() == spec.methods.len() {
            let (now, files) =
                spec.figures
                    .draw(&kit, o, &mine, &run, drawn, cfg.data.fps, spec.out)?;
            drawn = now;
            written.extend(files);
        }
        let lifted: Vec<String> = spec
            .methods
            .iter()
            .filter(|m| run.records.iter().any(|r| &r.method == *m))
            .map(|m| {
                let n = run
                    .records
                    .iter()
                    .filter(|r| &r.method == m && r.success)
                    .count();
                format!("{m} {n}")
            })
            .collect();
        progress(&format!(
            "{}: {} problems in {:.1} s; lifted (of the methods planned now): {}",
            o.name,
            mine.len(),
            clock.elapsed().as_secs_f64(),
            lifted.join(", ")
        ));
    }
    let records: Vec<crate::Record> = store
        .records
        .iter()
        .filter(|r| spec.methods.contains(&r.method))
        .cloned()
        .collect();
    let names: Vec<&str> = METHODS
        .iter()
        .copied()
        .filter(|m| records.iter().any(|r| r.method == *m))
        .collect();
    let tables = crate::tables::tables(&records, &names, &provenance);
    write(file("tables.md"), &tables.markdown)?;
    write(file("tables.csv"), &tables.csv)?;
    let page = crate::report::write(
        spec.out,
        &format!("tpgp robot hand {}: {}", hand.name, spec.out.display()),
        &tables.markdown,
    )?;
    written.push(page);
    Ok(PlanReport {
        tables,
        problems: problems.len(),
        objects,
        written,
    })
}
