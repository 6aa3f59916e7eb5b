//! `tpgp plan`: one grasping trajectory for a user's own object and grasp.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;

#[derive(Args)]
pub struct PlanArgs {
    /// Object mesh (.obj/.ply/.stl, metres), in the frame the grasp is given in.
    #[arg(long)]
    object: PathBuf,
    /// The target grasp: pose JSON ({transl, global_orient, hand_pose}; the last pose of
    /// a list).
    #[arg(long)]
    grasp: PathBuf,
    /// The start pose (pose JSON); default: the benchmark's rule (relaxed fingers, the
    /// wrist turned 20–90° from the grasp's, the palm 12–25 cm out; `[data]`), seeded by
    /// the config's seed.
    #[arg(long)]
    start: Option<PathBuf>,
    /// Trajectory output: `.json` (a list of poses, what `tpgp sim lift` reads) or `.h5`.
    #[arg(long, default_value = "trajectory.json")]
    out: PathBuf,
    /// Also write the hand (and object) of every frame as OBJ into this folder.
    #[arg(long)]
    export_meshes: Option<PathBuf>,
    /// Also draw the straight line (left) and the plan (right) as a PNG figure: the
    /// object, six frames of each, hand triangles inside the object in red.
    #[arg(long)]
    render: Option<PathBuf>,
    /// Also write the straight line and the plan side by side as an animated glTF 2.0
    /// file (`.glb`: Blender, three.js, any glTF viewer), penetrating frames in red.
    #[arg(long)]
    gltf: Option<PathBuf>,
    /// HPoser checkpoint; `none` plans on θp directly ("w/o HPoser").
    #[arg(long, default_value = "data/hposer/dz5")]
    hposer: String,
    /// Leave the target as given (no joint target optimisation).
    #[arg(long)]
    no_jto: bool,
    /// `open` or a hand-model .h5 file.
    #[arg(long, default_value = "open")]
    model: String,
    /// Experiment config; default: the paper's.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Grid-SDF cache folder.
    #[arg(long, default_value = "data/cache/sdf")]
    cache: PathBuf,
}

fn pose51(p: &mano::pose::Pose) -> [f64; 51] {
    let mut v = [0.0; 51];
    v[..3].copy_from_slice(&p.transl);
    v[3..6].copy_from_slice(&p.global_orient);
    v[6..].copy_from_slice(&p.hand_pose);
    v
}

fn last_pose(path: &Path) -> anyhow::Result<mano::pose::Pose> {
    let poses = mano::pose::load(path)?;
    let p = poses.last().cloned().context("no pose")?;
    if !p.betas.is_empty() {
        bail!(
            "{}: shape coefficients (betas) are not supported by the planner yet; plan with the mean shape",
            path.display()
        );
    }
    Ok(p)
}

pub fn run(a: PlanArgs) -> anyhow::Result<()> {
    if !matches!(
        a.out.extension().and_then(|e| e.to_str()),
        Some("json" | "h5")
    ) {
        bail!("--out {}: use a .json or .h5 file", a.out.display());
    }
    let cfg = match &a.config {
        Some(p) => tpgp_config::Config::from_file(p)?,
        None => tpgp_config::Config::default(),
    };
    let device = tensors::parse_device(&cfg.device)?;
    let model =
        mano::load_model(&a.model).with_context(|| format!("loading hand model `{}`", a.model))?;
    let obj = mesh::validate::load(&a.object, &Default::default())?.mesh;
    let name = a.object.display().to_string();
    let target = pose51(&last_pose(&a.grasp)?);
    let start = match &a.start {
        Some(p) => pose51(&last_pose(p)?),
        None => benchmark::recorded::start_for(
            &target,
            &obj,
            &model,
            &cfg,
            &mut util::SplitMix(cfg.seed),
        ),
    };
    let prior = if a.hposer == "none" {
        None
    } else {
        let dir = Path::new(&a.hposer);
        let (p, side) = hposer::train::load(dir, device).with_context(|| {
            format!(
                "loading HPoser from {} (train one with `cargo xtask train-hposer`, or pass --hposer none)",
                dir.display()
            )
        })?;
        eprintln!("HPoser: dz {} from {}", side.dim_z, dir.display());
        Some(p)
    };
    let mut cfg = cfg;
    cfg.jto.enabled &= !a.no_jto;
    let plan = eval::single::plan_case(
        &model,
        &cfg,
        &obj,
        &name,
        &start,
        &target,
        prior.as_ref(),
        Some(&a.cache),
        device,
    )?;
    let poses: Vec<mano::pose::Pose> = plan
        .frames
        .iter()
        .map(mano::pose::Pose::from_flat)
        .collect();
    match a.out.extension().and_then(|e| e.to_str()) {
        Some("json") => {
            let text = serde_json::to_string_pretty(&poses)?;
            util::atomic::write_bytes(&a.out, text.as_bytes())?;
        }
        Some("h5") => mano::pose::write_trajectory(&a.out, &plan.frames, &start, &target)?,
        _ => bail!("--out {}: use a .json or .h5 file", a.out.display()),
    }
    if let Some(dir) = &a.export_meshes {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (i, v) in plan.vertices.iter().enumerate() {
            let mut scene = obj.clone();
            let mut hand = mesh::TriMesh::new(v.clone(), model.faces.clone());
            model.close_wrist(&mut hand);
            let off = scene.vertices.len() as u32;
            scene.vertices.extend(hand.vertices);
            scene
                .faces
                .extend(hand.faces.iter().map(|f| f.map(|x| x + off)));
            mesh::write::obj(&scene, &dir.join(format!("frame_{i:04}.obj")))?;
        }
        eprintln!("wrote {} frames to {}", plan.vertices.len(), dir.display());
    }
    if let Some(png) = &a.render {
        let exact = &plan.object.exact;
        let panels = [
            eval::render::panel(&model, &obj, exact, &plan.linear_vertices),
            eval::render::panel(&model, &obj, exact, &plan.vertices),
        ];
        eval::render::write_png(png, &panels, Default::default())?;
        eprintln!(
            "wrote {} (left: straight line, right: the plan)",
            png.display()
        );
    }
    if let Some(glb) = &a.gltf {
        let ctx = &plan.object;
        let motions = vec![
            eval::motion::motion(&model, ctx, &plan.linear_vertices, "straight line")?,
            eval::motion::motion(&model, ctx, &plan.vertices, "plan")?,
        ];
        eval::motion::write(glb, &model, &obj, motions, cfg.data.fps)?;
        eprintln!(
            "wrote {} (animated: the straight line and the plan side by side)",
            glb.display()
        );
    }
    println!(
        "{} frames to {} ({:?} after {} iterations, {:.2} s); TPV {:.2} cm³ (straight line: {:.2} cm³)",
        poses.len(),
        a.out.display(),
        plan.status,
        plan.iterations,
        plan.seconds,
        plan.tpv_cm3,
        plan.tpv_linear_cm3
    );
    Ok(())
}
