//! `tpgp sim …`: physics evaluation of a hand trajectory or grasp on an object.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use mano::{HandLayer, HandModel, HandParams, pose::Pose};
use sim::{HandFrame, LinkPose};
use tch::{Device, Kind, Tensor};

#[derive(Subcommand)]
pub enum SimCmd {
    /// The lift test behind GSR: follow the trajectory, close past its last pose, lift, hold.
    Lift {
        #[command(flatten)]
        common: SimArgs,
        /// Frame rate of the trajectory.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Write the simulated scene (hand and object) as one OBJ per frame into this folder.
        #[arg(long)]
        states: Option<PathBuf>,
    },
    /// Simulation displacement (GraspTTA): the last pose of the file, hand fixed.
    Hold {
        #[command(flatten)]
        common: SimArgs,
    },
}

#[derive(Args)]
pub struct SimArgs {
    /// Object mesh, metres, z up, standing on the table plane z = 0.
    #[arg(long)]
    object: PathBuf,
    /// Pose JSON (a list of {transl, global_orient, hand_pose, betas}) in the object's
    /// frame, or an HDF5 trajectory from `tpgp plan` (dataset `frames` [F, 51]).
    #[arg(long)]
    trajectory: PathBuf,
    /// `open`, a hand-model .h5 file, or a URDF robot hand: its trajectory is then a
    /// `tpgp hand grasps` file with `--grasp`, or a JSON list of poses (6 + degrees of
    /// freedom values each: wrist translation, wrist axis-angle, joint angles).
    #[arg(long, default_value = "open")]
    model: String,
    /// With a URDF hand and a `tpgp hand grasps` file: replay `OBJECT/K`, the K-th
    /// accepted grasp of OBJECT (its reach; the object is placed as that command placed
    /// it: bounding box centred over the origin, lowest point on z = 0).
    #[arg(long)]
    grasp: Option<String>,
    /// Experiment config (the [sim] section is used); default: the paper's.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write the result as JSON here.
    #[arg(long)]
    report: Option<PathBuf>,
}

struct Loaded {
    model: HandModel,
    poses: Vec<Pose>,
    mesh: mesh::TriMesh,
    object: sim::ObjectShape,
    cfg: tpgp_config::Config,
}

fn load(a: &SimArgs) -> anyhow::Result<Loaded> {
    let cfg = match &a.config {
        Some(p) => tpgp_config::Config::from_file(p)?,
        None => tpgp_config::Config::default(),
    };
    let model =
        mano::load_model(&a.model).with_context(|| format!("loading hand model `{}`", a.model))?;
    let poses = if a.trajectory.extension().and_then(|e| e.to_str()) == Some("h5") {
        mano::pose::read_trajectory(&a.trajectory)?
    } else {
        mano::pose::load(&a.trajectory)?
    };
    let r = mesh::validate::load(&a.object, &Default::default())?;
    let object = standing(&r.mesh, &a.object, &cfg)?;
    Ok(Loaded {
        model,
        poses,
        mesh: r.mesh,
        object,
        cfg,
    })
}

/// The object's physics shape, refused unless it stands on the table plane z = 0.
fn standing(
    mesh: &mesh::TriMesh,
    path: &Path,
    cfg: &tpgp_config::Config,
) -> anyhow::Result<sim::ObjectShape> {
    let (lo, _) = mesh.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
    if lo[2].abs() > 0.002 {
        bail!(
            "{}: its lowest point is at z = {:.4} m; objects must stand on the table plane z = 0 (z up)",
            path.display(),
            lo[2]
        );
    }
    Ok(sim::ObjectShape::new(
        mesh,
        &path.display().to_string(),
        cfg.sim.hull_vertices,
    )?)
}

fn frames(layer: &HandLayer, poses: &[Pose]) -> anyhow::Result<Vec<(Vec<[f64; 3]>, HandFrame)>> {
    poses
        .iter()
        .map(|p| {
            let betas = (!p.betas.is_empty()).then(|| Tensor::from_slice(&p.betas));
            let o = layer.forward(&HandParams {
                transl: &Tensor::from_slice(&p.transl),
                global_orient: &Tensor::from_slice(&p.global_orient),
                hand_pose: &Tensor::from_slice(&p.hand_pose),
                betas: betas.as_ref(),
            })?;
            let v: Vec<f64> = Vec::try_from(o.vertices.flatten(0, -1))?;
            let r: Vec<f64> = Vec::try_from(o.joint_rotations.flatten(0, -1))?;
            let t: Vec<f64> = Vec::try_from(o.joint_translations.flatten(0, -1))?;
            let frame = sim::hand_frames(&r, &t, mano::NUM_JOINTS)?.remove(0);
            Ok((v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(), frame))
        })
        .collect()
}

fn apply(p: &LinkPose, x: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| (0..3).map(|k| p.rotation[i][k] * x[k]).sum::<f64>() + p.translation[i])
}

/// One OBJ per state: the object mesh where it is, and the hand mesh with every vertex
/// carried rigidly by the link that simulates it.
fn export_states(dir: &Path, l: &Loaded, states: &[sim::SimState]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let owner = l.model.dominant_joints();
    for (i, s) in states.iter().enumerate() {
        let mut poses = [None; mano::NUM_JOINTS];
        for (j, p) in &s.links {
            poses[*j] = Some(*p);
        }
        let mut scene = mesh::TriMesh::new(
            l.mesh
                .vertices
                .iter()
                .map(|v| apply(&s.object, *v))
                .collect(),
            l.mesh.faces.clone(),
        );
        let off = scene.vertices.len() as u32;
        scene.vertices.extend(
            l.model
                .v_template
                .iter()
                .zip(&owner)
                .map(|(v, j)| poses[*j].map_or(*v, |p| apply(&p, *v))),
        );
        scene
            .faces
            .extend(l.model.faces.iter().map(|f| f.map(|x| x + off)));
        mesh::write::obj(&scene, &dir.join(format!("frame_{i:04}.obj")))?;
    }
    eprintln!("wrote {} frames to {}", states.len(), dir.display());
    Ok(())
}

fn report(path: &Option<PathBuf>, value: &impl serde::Serialize) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    println!("{text}");
    if let Some(p) = path {
        write(p, &text)?;
    }
    Ok(())
}

fn write(p: &Path, text: &str) -> anyhow::Result<()> {
    Ok(util::atomic::write_bytes(p, text.as_bytes())?)
}

/// The robot hand's poses of `a`: a `tpgp hand grasps` file's reach (`--grasp`), or a
/// JSON list of pose vectors; and whether the object is to be placed as that command
/// places it.
fn robot_poses(a: &SimArgs, hand: &robot_hand::RobotHand) -> anyhow::Result<(Vec<Vec<f64>>, bool)> {
    let text = std::fs::read_to_string(&a.trajectory)
        .with_context(|| format!("reading {}", a.trajectory.display()))?;
    let doc: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not JSON", a.trajectory.display()))?;
    let (poses, placed) = match &a.grasp {
        Some(spec) => {
            let (name, k) = spec
                .rsplit_once('/')
                .and_then(|(n, k)| Some((n, k.parse::<usize>().ok()?)))
                .with_context(|| {
                    format!("--grasp {spec}: expected OBJECT/K, e.g. 005_tomato_soup_can/0")
                })?;
            if doc["hand"].as_str() != Some(hand.name.as_str()) {
                bail!(
                    "{}: grasps of hand `{}`, not of `{}`",
                    a.trajectory.display(),
                    doc["hand"].as_str().unwrap_or("?"),
                    hand.name
                );
            }
            let obj = doc["objects"]
                .as_array()
                .and_then(|o| o.iter().find(|o| o["object"].as_str() == Some(name)))
                .with_context(|| format!("{}: no object `{name}`", a.trajectory.display()))?;
            let g = obj["accepted"].get(k).with_context(|| {
                format!(
                    "{}: `{name}` has {} accepted grasps, no grasp {k}",
                    a.trajectory.display(),
                    obj["accepted"].as_array().map_or(0, Vec::len)
                )
            })?;
            (g["approach"].clone(), true)
        }
        None => (doc, false),
    };
    let poses: Vec<Vec<f64>> = serde_json::from_value(poses).with_context(|| {
        format!(
            "{}: expected a list of pose vectors (lists of numbers)",
            a.trajectory.display()
        )
    })?;
    if poses.is_empty() {
        bail!("{}: no poses", a.trajectory.display());
    }
    Ok((poses, placed))
}

/// `tpgp sim lift|hold` with a URDF robot hand.
fn run_robot(cmd: &SimCmd, a: &SimArgs, urdf: &Path) -> anyhow::Result<()> {
    let cfg = match &a.config {
        Some(p) => tpgp_config::Config::from_file(p)?,
        None => tpgp_config::Config::default(),
    };
    let hand = robot_hand::RobotHand::load(urdf)?;
    let rig = sim::RobotRig::new(&hand)?;
    let (poses, placed) = robot_poses(a, &hand)?;
    let mesh = if placed {
        benchmark::objects::from_file(&a.object)?.mesh
    } else {
        mesh::validate::load(&a.object, &Default::default())?.mesh
    };
    let object = standing(&mesh, &a.object, &cfg)?;
    let frames: Vec<HandFrame> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            rig.frame(p)
                .with_context(|| format!("{}: pose {i}", a.trajectory.display()))
        })
        .collect::<anyhow::Result<_>>()?;
    match cmd {
        SimCmd::Lift { fps, states, .. } => {
            let mut r =
                sim::lift_test(&rig.rig, &frames, &object, *fps, &cfg.sim, states.is_some())?;
            if let Some(dir) = states {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
                for (i, st) in r.states.iter().enumerate() {
                    let mut scene = mesh::TriMesh::new(
                        mesh.vertices
                            .iter()
                            .map(|v| apply(&st.object, *v))
                            .collect(),
                        mesh.faces.clone(),
                    );
                    let pose: Vec<LinkPose> = st.links.iter().map(|(_, p)| *p).collect();
                    let h = rig.posed_mesh(&pose);
                    let off = scene.vertices.len() as u32;
                    scene.vertices.extend(h.vertices);
                    scene
                        .faces
                        .extend(h.faces.iter().map(|f| f.map(|x| x + off)));
                    mesh::write::obj(&scene, &dir.join(format!("frame_{i:04}.obj")))?;
                }
                eprintln!("wrote {} frames to {}", r.states.len(), dir.display());
                r.states.clear();
            }
            report(&a.report, &r)
        }
        SimCmd::Hold { .. } => {
            let last = frames.last().cloned().unwrap_or_default();
            let d = sim::simulation_displacement(&rig.posed_pieces(&last), &object, &cfg.sim)?;
            report(&a.report, &d)
        }
    }
}

pub fn run(cmd: SimCmd) -> anyhow::Result<()> {
    let common = match &cmd {
        SimCmd::Lift { common, .. } | SimCmd::Hold { common } => common,
    };
    let urdf = Path::new(&common.model);
    if urdf.extension().is_some_and(|e| e == "urdf") {
        return run_robot(&cmd, common, urdf);
    }
    if common.grasp.is_some() {
        bail!("--grasp replays a `tpgp hand grasps` file: give its URDF hand as --model");
    }
    match cmd {
        SimCmd::Lift {
            common,
            fps,
            states,
        } => {
            let l = load(&common)?;
            let layer = HandLayer::new(&l.model, Device::Cpu, Kind::Double, true)?;
            let approach: Vec<HandFrame> =
                frames(&layer, &l.poses)?.into_iter().map(|f| f.1).collect();
            let mut r = sim::lift_test(
                &sim::HandRig::new(&l.model),
                &approach,
                &l.object,
                fps,
                &l.cfg.sim,
                states.is_some(),
            )?;
            if let Some(dir) = &states {
                export_states(dir, &l, &r.states)?;
                r.states.clear();
            }
            report(&common.report, &r)?;
        }
        SimCmd::Hold { common } => {
            let l = load(&common)?;
            let layer = HandLayer::new(&l.model, Device::Cpu, Kind::Double, true)?;
            let last = l.poses.last().cloned().into_iter().collect::<Vec<_>>();
            let (v, _) = frames(&layer, &last)?.remove(0);
            let d = sim::simulation_displacement(
                &sim::hand_link_hulls(&l.model, &v),
                &l.object,
                &l.cfg.sim,
            )?;
            report(&common.report, &d)?;
        }
    }
    Ok(())
}
