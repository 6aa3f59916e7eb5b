//! `tpgp hand …`: inspect, pose and export hand models.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use mano::{HandLayer, HandModel, HandParams, pose::Pose};
use tch::{Device, Kind, Tensor};

#[derive(Subcommand)]
pub enum HandCmd {
    /// Counts, closedness and dimensions of a hand model; for a URDF robot hand
    /// (`--model hand.urdf`), its joints, limits, links and collision solids.
    Info(ModelArg),
    /// Write posed hand meshes (closed at the wrist) as OBJ or PLY.
    Export {
        #[command(flatten)]
        model: ModelArg,
        /// `rest`, `fist`, or a pose JSON file (a list of {transl, global_orient, hand_pose, betas});
        /// for a URDF hand `zero` (= `rest`) or `mid` (halfway between each joint's limits).
        #[arg(long, default_value = "rest")]
        pose: String,
        /// Output .obj or .ply; with several poses, files are numbered (X_000.obj, …).
        #[arg(long)]
        out: PathBuf,
    },
    /// Vertices, joints and the 21 keypoints of every pose in a file, as JSON.
    Pose {
        #[command(flatten)]
        model: ModelArg,
        /// `rest`, `fist`, or a pose JSON file.
        #[arg(long)]
        pose: String,
        #[arg(long)]
        out: PathBuf,
    },
    /// Grasps for a URDF robot hand: candidates placed facing each object and closed to
    /// contact, kept when the exact checks and the PD lift test accept them; writes
    /// every accepted grasp (poses, approach, contacts, lift) and the rejections as JSON.
    Grasps {
        /// The robot hand's URDF file.
        #[arg(long)]
        model: PathBuf,
        /// `procedural` (the embedded set) or a folder of meshes (.obj/.ply/.stl, metres,
        /// z up), e.g. ../shared/data/ycb/lowpoly.
        #[arg(long, default_value = "procedural")]
        objects: String,
        /// Only these objects (comma-separated names).
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
        /// Experiment config ([synth], [sim], [data]); default: the paper's.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seed of every random draw (overrides the config's).
        #[arg(long)]
        seed: Option<u64>,
        /// Also draw the first N accepted grasps of each object (the reach's start, two
        /// frames on the way and the grasp) as PNGs into `<out>.renders/`.
        #[arg(long, default_value_t = 0)]
        renders: usize,
        #[arg(long)]
        out: PathBuf,
    },
    /// Plan reaches to a URDF hand's accepted grasps (a `tpgp hand grasps` file): from a
    /// start pose to a noisy target by TPGP ± JTO (through the hand's own HPoser, and on
    /// the joint vector), CHOMP ± JTO, CEM and the straight line (`--methods`), each judged as the human
    /// hand's plans are (TPV/GPV over the link solids, SE, CR, SD, the robot lift test);
    /// records, Tables I–III with cluster-bootstrap intervals and paired sign tests, and
    /// a report, in the `--out` folder (a killed run resumes there).
    Plan {
        /// The robot hand's URDF file (the one the grasps were made with).
        #[arg(long)]
        model: PathBuf,
        /// The `tpgp hand grasps` file.
        #[arg(long)]
        grasps: PathBuf,
        /// The objects the grasps were made on (`procedural` or a folder of meshes).
        #[arg(long, default_value = "procedural")]
        objects: String,
        /// Grasps planned per object (its first accepted ones).
        #[arg(long, default_value_t = 3)]
        per_object: usize,
        /// Methods, comma-separated: tpgp (TPGP + JTO through the hand's own HPoser,
        /// trained on the other objects' grasps into `<out>/hposer/`), tpgp-nojto,
        /// tpgp-nohposer (on the joint vector), tpgp-nojto-nohposer, chomp-jto, chomp,
        /// cem, linear.
        #[arg(long, value_delimiter = ',', default_values = eval::robot::DEFAULT_METHODS)]
        methods: Vec<String>,
        /// Draw the first N problems' plans (a panel per method: the start, two frames on
        /// the way and the end; hand vertices inside the object red) into
        /// `<out>/renders/OBJECT_K.png`.
        #[arg(long, default_value_t = 0)]
        renders: usize,
        /// Write the first N problems' plans as animated glTF (the methods side by side,
        /// frames with a hand point inside the object red) to `<out>/motions/OBJECT_K.glb`.
        #[arg(long, default_value_t = 0)]
        gltf: usize,
        /// Write the first N problems' plans as OBJ files, object and hand, one per frame:
        /// `<out>/meshes/OBJECT_K_METHOD/frame_XXXX.obj`.
        #[arg(long, default_value_t = 0)]
        export_meshes: usize,
        /// Experiment config ([planner], [jto], [chomp], [cem], [data], [sim], [grid]).
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        seed: Option<u64>,
        /// Grid-SDF cache folder.
        #[arg(long, default_value = "data/cache/sdf")]
        cache: PathBuf,
        /// The run's folder: records.jsonl, tables.md / .csv, report.html, problems.json,
        /// figures; a run killed part-way resumes from its records.
        #[arg(long)]
        out: PathBuf,
    },
    /// Write a hand model in the project's HDF5 schema (e.g. the open hand, for h5py).
    Save {
        #[command(flatten)]
        model: ModelArg,
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Args)]
pub struct ModelArg {
    /// `open` (the built-in open hand), a hand-model .h5 file, or (`hand info` and
    /// `hand export` only, for now) a URDF robot hand.
    #[arg(long, default_value = "open")]
    model: String,
    /// Add the model's hands_mean to θp (ContactPose fits); default: flat hand (GRAB, TOCH).
    #[arg(long)]
    mean_pose: bool,
}

impl ModelArg {
    fn urdf(&self) -> Option<&Path> {
        let p = Path::new(&self.model);
        p.extension().is_some_and(|e| e == "urdf").then_some(p)
    }

    fn load(&self) -> anyhow::Result<HandModel> {
        if let Some(p) = self.urdf() {
            bail!(
                "{}: a URDF robot hand; `tpgp hand info` and `hand export` read it, the other commands need a MANO-family model (robot hands in the planner are not built yet)",
                p.display()
            );
        }
        mano::load_model(&self.model)
            .with_context(|| format!("loading hand model `{}`", self.model))
    }
}

fn poses(spec: &str, model: &HandModel) -> anyhow::Result<Vec<Pose>> {
    Ok(match spec {
        "rest" => vec![Pose::zero()],
        "fist" => vec![Pose {
            hand_pose: mano::pose::fist(model).to_vec(),
            ..Pose::zero()
        }],
        file => mano::pose::load(Path::new(file))?,
    })
}

struct Posed {
    vertices: Vec<[f64; 3]>,
    joints: Vec<[f64; 3]>,
    keypoints: Vec<[f64; 3]>,
}

fn rows(t: &Tensor) -> anyhow::Result<Vec<[f64; 3]>> {
    let v: Vec<f64> = Vec::try_from(t.to_kind(Kind::Double).flatten(0, -1))?;
    Ok(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn forward(model: &HandModel, arg: &ModelArg, poses: &[Pose]) -> anyhow::Result<Vec<Posed>> {
    let layer = HandLayer::new(model, Device::Cpu, Kind::Double, !arg.mean_pose)?;
    let mut out = Vec::with_capacity(poses.len());
    for (i, p) in poses.iter().enumerate() {
        if p.betas.len() > model.num_betas {
            bail!(
                "pose {i}: {} betas, but model `{}` has {}",
                p.betas.len(),
                model.name,
                model.num_betas
            );
        }
        let tr = Tensor::from_slice(&p.transl);
        let go = Tensor::from_slice(&p.global_orient);
        let hp = Tensor::from_slice(&p.hand_pose);
        let betas = (!p.betas.is_empty()).then(|| Tensor::from_slice(&p.betas));
        let o = layer.forward(&HandParams {
            transl: &tr,
            global_orient: &go,
            hand_pose: &hp,
            betas: betas.as_ref(),
        })?;
        out.push(Posed {
            vertices: rows(&o.vertices)?,
            joints: rows(&o.joints)?,
            keypoints: rows(&o.keypoints)?,
        });
    }
    Ok(out)
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

/// The config file's (or the paper's) settings, the seed overridden where given.
fn config_with_seed(
    config: Option<&Path>,
    seed: Option<u64>,
) -> anyhow::Result<tpgp_config::Config> {
    let mut cfg = match config {
        Some(p) => tpgp_config::Config::from_file(p)?,
        None => tpgp_config::Config::default(),
    };
    if let Some(s) = seed {
        cfg.seed = s;
    }
    Ok(cfg)
}

/// `tpgp hand grasps`: every object's candidates, a table on stdout, the JSON file.
pub(crate) fn robot_grasps(
    model: &Path,
    objects: &str,
    only: &[String],
    config: Option<&Path>,
    seed: Option<u64>,
    renders: usize,
    out: &Path,
) -> anyhow::Result<()> {
    let cfg = config_with_seed(config, seed)?;
    let hand = robot_hand::RobotHand::load(model)?;
    let synth = grasp_synth::robot::RobotSynth::new(&hand)?;
    let mut objs = eval::pipeline::objects(objects, cfg.seed, eval::pipeline::Size::Default)?;
    if !only.is_empty() {
        if let Some(o) = only.iter().find(|o| !objs.iter().any(|x| &x.name == *o)) {
            bail!("--only: no object `{o}` in {objects}");
        }
        objs.retain(|o| only.contains(&o.name));
    }
    let names: Vec<String> = synth.fingers().into_iter().map(|f| f.0).collect();
    eprintln!(
        "{}: {} degrees of freedom, fingers {}; {} objects, {} candidates each, seed {}",
        hand.name,
        hand.num_dofs(),
        names.join(", "),
        objs.len(),
        cfg.synth.candidates_per_object + cfg.synth.top_candidates,
        cfg.seed
    );
    let need = cfg.synth.min_grasps;
    println!(
        "| object | candidates | accepted | median SD (cm) | most common rejection | seconds |\n|---|---:|---:|---:|---|---:|"
    );
    let mut reports = Vec::new();
    for o in &objs {
        let ctx = judge::ObjectContext::new(&o.mesh, &o.name, &cfg)?;
        let r = synth
            .object(o, &ctx, &cfg)
            .with_context(|| format!("object `{}`", o.name))?;
        let top = r
            .rejected
            .iter()
            .max_by_key(|(_, n)| **n)
            .map_or("—".to_string(), |(why, n)| format!("{why} ({n})"));
        let mut sd: Vec<f64> = r.accepted.iter().map(|g| g.sd_cm).collect();
        sd.sort_by(f64::total_cmp);
        let median = sd
            .get(sd.len() / 2)
            .map_or("—".to_string(), |x| format!("{x:.2}"));
        println!(
            "| {} | {} | {} | {median} | {top} | {:.1} |",
            r.object,
            r.candidates,
            r.accepted.len(),
            r.seconds
        );
        for (i, g) in r.accepted.iter().take(renders).enumerate() {
            let dir = out.with_extension("renders");
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let n = g.approach.len() - 1;
            let hands = [0, n / 3, 2 * n / 3, n]
                .iter()
                .map(|&k| Ok(synth.rig().posed_mesh(&synth.rig().frame(&g.approach[k])?)))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let inside = hands
                .iter()
                .map(|m| {
                    ctx.exact
                        .distance_many(&m.vertices)
                        .into_iter()
                        .map(|d| d < 0.0)
                        .collect()
                })
                .collect();
            let panel = eval::render::Panel {
                object: &o.mesh,
                hands,
                inside,
            };
            let file = dir.join(format!("{}_{i:02}.png", o.name));
            eval::render::write_png(&file, &[panel], eval::render::Style::default())?;
        }
        reports.push(r);
    }
    let with = reports.iter().filter(|r| r.accepted.len() >= need).count();
    let (a, c): (usize, usize) = reports
        .iter()
        .fold((0, 0), |(a, c), r| (a + r.accepted.len(), c + r.candidates));
    println!(
        "\n{}: accepted {a}/{c} = {:.1} %; {with}/{} objects ({:.0} %) have >= {need} accepted grasps",
        hand.name,
        100.0 * a as f64 / c.max(1) as f64,
        reports.len(),
        100.0 * with as f64 / reports.len().max(1) as f64
    );
    let doc = serde_json::json!({
        "hand": hand.name,
        "urdf": hand.path.display().to_string(),
        "dofs": hand.dofs.iter().map(|&j| hand.joints[j].name.clone()).collect::<Vec<_>>(),
        "pose_layout": "wrist translation (3), wrist axis-angle (3), joint angles in `dofs` order; object coordinates, metres and radians",
        "seed": cfg.seed,
        "objects_source": objects,
        "min_grasps": need,
        "objects_with_min_grasps": with,
        "objects": reports,
    });
    util::atomic::write_bytes(out, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

/// `tpgp hand plan`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn robot_plan(
    model: &Path,
    grasps: &Path,
    objects: &str,
    per_object: usize,
    methods: &[String],
    figures: eval::robot::Figures,
    config: Option<&Path>,
    seed: Option<u64>,
    cache: &Path,
    out: &Path,
) -> anyhow::Result<()> {
    eval::robot::check_methods(methods)?;
    let cfg = config_with_seed(config, seed)?;
    let hand = robot_hand::RobotHand::load(model)?;
    let objs = eval::pipeline::objects(objects, cfg.seed, eval::pipeline::Size::Default)?;
    let spec = eval::robot::PlanSpec {
        hand: &hand,
        grasps,
        objects: &objs,
        objects_source: objects,
        per_object,
        methods,
        figures,
        cfg: &cfg,
        cache: Some(cache),
        out,
    };
    let report = eval::robot::plan_run(&spec, &mut |line| eprintln!("{line}"))?;
    println!("{}", report.tables.markdown);
    for f in &report.written {
        eprintln!("wrote {}", f.display());
    }
    eprintln!(
        "{}: {} problems on {} objects; records {}/{}, tables {}/tables.md",
        hand.name,
        report.problems,
        report.objects,
        out.display(),
        eval::Store::FILE,
        out.display()
    );
    Ok(())
}

pub fn run(cmd: HandCmd) -> anyhow::Result<()> {
    match cmd {
        HandCmd::Plan {
            model,
            grasps,
            objects,
            per_object,
            methods,
            renders,
            gltf,
            export_meshes,
            config,
            seed,
            cache,
            out,
        } => robot_plan(
            &model,
            &grasps,
            &objects,
            per_object,
            &methods,
            eval::robot::Figures {
                renders,
                gltf,
                export_meshes,
            },
            config.as_deref(),
            seed,
            &cache,
            &out,
        )?,
        HandCmd::Grasps {
            model,
            objects,
            only,
            config,
            seed,
            renders,
            out,
        } => robot_grasps(
            &model,
            &objects,
            &only,
            config.as_deref(),
            seed,
            renders,
            &out,
        )?,
        HandCmd::Info(arg) => {
            if let Some(p) = arg.urdf() {
                let h = robot_hand::RobotHand::load(p)?;
                print!("{}", h.describe());
                return Ok(());
            }
            let m = arg.load()?;
            let mesh = m.rest_mesh();
            let t = mesh.topology();
            let j = m.rest_joints();
            let tip = m.v_template[m.tip_ids[mano::Finger::Middle.tip_slot()] as usize];
            println!("model            {}", m.name);
            println!("vertices, faces  {}, {}", m.num_vertices(), m.faces.len());
            println!(
                "surface          {}{}",
                if t.is_closed_manifold() {
                    "closed, manifold, consistently oriented"
                } else {
                    "NOT a closed manifold"
                },
                if m.wrist_ring.is_empty() {
                    ""
                } else {
                    " (after closing the open wrist)"
                }
            );
            println!("                 {t:?}");
            println!("volume           {:.1} cm³", mesh.signed_volume() * 1e6);
            println!("wrist→middle tip {:.1} cm", dist(j[0], tip) * 100.0);
            println!(
                "palm width       {:.1} cm (across the knuckles)",
                m.palm_width() * 100.0
            );
            println!(
                "shape / pose     {} betas, posedirs {}, PCA components {}",
                m.num_betas,
                if m.posedirs.is_some() { "yes" } else { "no" },
                m.hands_components.as_ref().map_or(0, |c| c.len() / 45)
            );
            println!(
                "fingertip ids    {:?} (thumb, index, middle, ring, little)",
                m.tip_ids
            );
            let three = [
                mano::Finger::Thumb,
                mano::Finger::Index,
                mano::Finger::Middle,
            ];
            println!(
                "JTO attraction   vertices of thumb, index and middle: palmar {}, fingers {}, tips {}, pads {} (jto.attraction)",
                m.palmar_vertices(&three, false).len(),
                m.finger_vertices(&three).len(),
                m.fingertip_vertices(&three).len(),
                m.palmar_vertices(&three, true).len()
            );
        }
        HandCmd::Export { model, pose, out } => {
            if let Some(p) = model.urdf() {
                // A robot hand: its collision solids at zero angles or halfway between
                // every joint's limits, in the root link's frame.
                let h = robot_hand::RobotHand::load(p)?;
                let q = match pose.as_str() {
                    "rest" | "zero" => vec![0.0; h.num_dofs()],
                    "mid" => h.mid_pose(),
                    other => bail!(
                        "--pose {other}: a URDF hand takes `zero` (or `rest`) or `mid` (halfway between each joint's limits)"
                    ),
                };
                let mesh = h.mesh_at(&q);
                mesh::write::by_extension(&mesh, &out)?;
                println!(
                    "wrote {} ({} vertices, {} faces: every link's collision solids)",
                    out.display(),
                    mesh.vertices.len(),
                    mesh.faces.len()
                );
                return Ok(());
            }
            let m = model.load()?;
            let ps = poses(&pose, &m)?;
            let posed = forward(&m, &model, &ps)?;
            let many = posed.len() > 1;
            for (i, p) in posed.into_iter().enumerate() {
                let mut mesh = mesh::TriMesh::new(p.vertices, m.faces.clone());
                m.close_wrist(&mut mesh);
                let path = if many { numbered(&out, i) } else { out.clone() };
                mesh::write::by_extension(&mesh, &path)?;
                println!("wrote {}", path.display());
            }
        }
        HandCmd::Pose { model, pose, out } => {
            let m = model.load()?;
            let ps = poses(&pose, &m)?;
            let posed = forward(&m, &model, &ps)?;
            let json: Vec<serde_json::Value> = posed
                .iter()
                .map(|p| serde_json::json!({"vertices": p.vertices, "joints": p.joints, "keypoints": p.keypoints}))
                .collect();
            let text = serde_json::to_string(&json)?;
            util::atomic::write_bytes(&out, text.as_bytes())?;
            println!(
                "wrote {} poses ({} vertices, 21 keypoints each) to {}",
                posed.len(),
                m.num_vertices(),
                out.display()
            );
        }
        HandCmd::Save { model, out } => {
            let m = model.load()?;
            mano::file::save(&m, &out)?;
            println!("wrote {} ({})", out.display(), m.name);
        }
    }
    Ok(())
}

fn numbered(out: &Path, i: usize) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = out
        .extension()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    out.with_file_name(format!("{stem}_{i:03}.{ext}"))
}
