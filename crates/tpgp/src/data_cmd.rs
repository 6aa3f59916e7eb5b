//! `tpgp data …`: the synthetic benchmark (grasp synthesis), recorded datasets, and
//! benchmark files — argument handling and progress bars around `eval::pipeline`,
//! `grasp_synth` and `benchmark`.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Subcommand)]
pub enum DataCmd {
    /// Synthesise physically valid grasps and write the benchmark (HDF5).
    Synth {
        /// `procedural` (the embedded set) or a folder of meshes (.obj/.ply/.stl, metres,
        /// z up), e.g. ../shared/data/ycb/lowpoly.
        #[arg(long, default_value = "procedural")]
        objects: String,
        /// `default` (3 objects per procedural family, 24 samples per object; what the
        /// main command makes) or `full` (9 per family, 32 per object).
        #[arg(long, default_value = "default")]
        size: String,
        /// Only these procedural families (comma-separated, e.g. `plate,marker`).
        #[arg(long, value_delimiter = ',')]
        families: Vec<String>,
        /// Samples kept per object (diverse approach directions and grasp types); default:
        /// the size's.
        #[arg(long)]
        grasps_per_object: Option<usize>,
        /// Seed of every random draw (overrides the config's).
        #[arg(long)]
        seed: Option<u64>,
        /// `open` or a hand-model .h5 file.
        #[arg(long, default_value = "open")]
        model: String,
        /// A URDF robot hand instead: its grasps on the objects (what `tpgp hand grasps`
        /// makes, `--out` a .json file), the problems `tpgp hand plan` and `tpgp eval
        /// --hand` plan.
        #[arg(long, conflicts_with_all = ["families", "grasps_per_object", "jobs"])]
        hand: Option<PathBuf>,
        /// Experiment config ([synth], [data], [sim], [metrics]); default: the paper's.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Where object grid SDFs are cached between runs.
        #[arg(long, default_value = "data/cache/sdf")]
        cache: PathBuf,
        /// Objects synthesised at once; default: the number of CPU cores. The benchmark
        /// is the same for any number.
        #[arg(long)]
        jobs: Option<usize>,
        /// Finished objects are kept in `<out>` with the extension `.parts` (a folder:
        /// `data/synthetic.parts/`) until the file is written, so a
        /// killed run resumes where it stopped.
        #[arg(long, default_value = "data/synthetic.h5")]
        out: PathBuf,
    },
    /// GRAB → benchmark (TOCH's protocol) from the plain-array file scripts/grab_npz.py
    /// writes; `cargo xtask prepare-grab` runs both steps.
    Grab {
        /// The file `scripts/grab_npz.py read` made.
        #[arg(long)]
        raw: PathBuf,
        /// GRAB's folder (object meshes and subject templates are read from its tools/).
        #[arg(long)]
        grab_dir: PathBuf,
        /// The imported MANO model (.h5).
        #[arg(long)]
        model: String,
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long, default_value = "data/cache/sdf")]
        cache: PathBuf,
        #[arg(long, default_value = "data/grab.h5")]
        out: PathBuf,
    },
    /// ContactPose → benchmark (Contact2Grasp's split).
    Contactpose {
        /// ContactPose's contactpose_data folder.
        #[arg(long)]
        dir: PathBuf,
        /// The object models ({object}.ply).
        #[arg(long)]
        objects: PathBuf,
        /// The imported MANO model (.h5).
        #[arg(long)]
        model: String,
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long, default_value = "data/cache/sdf")]
        cache: PathBuf,
        #[arg(long, default_value = "data/contactpose.h5")]
        out: PathBuf,
    },
    /// Summarise a benchmark file.
    Info {
        file: PathBuf,
        /// Also measure GPV, contact and the lift test of the ground-truth grasps and of
        /// the noisy input targets.
        #[arg(long)]
        evaluate: bool,
        /// `open` or a hand-model .h5 file (must be the one the benchmark was made with).
        #[arg(long, default_value = "open")]
        model: String,
        /// With --evaluate: judge with this config instead of the one the benchmark
        /// records (e.g. another `sim.hull_vertices`).
        #[arg(long, requires = "evaluate")]
        config: Option<PathBuf>,
    },
}

/// `synth.min_grasps` of the config a benchmark file records (the default where the
/// file's config does not parse, e.g. one written before the key existed).
fn min_grasps(b: &benchmark::Benchmark, path: &Path) -> usize {
    tpgp_config::Config::from_toml_str(&b.config, path)
        .map(|c| c.synth.min_grasps)
        .unwrap_or_else(|_| tpgp_config::Config::default().synth.min_grasps)
}

/// SE (mean, median over samples) of the benchmark's ground-truth approaches as stored
/// (`synth.approach_frames`), of the same reach in `planner.frames` (a planner's
/// duration), and of the straight line from each start to the same grasp in
/// `planner.frames`: how smooth the reference reach is next to the linear baseline's
/// kind of motion.
fn approach_smoothness(
    b: &benchmark::Benchmark,
    hand: &mano::HandModel,
    cfg: &tpgp_config::Config,
) -> anyhow::Result<[[f64; 2]; 3]> {
    let judge = judge::Judge::new(hand, cfg)?;
    let reach = benchmark::motion::Reach::new(hand, &cfg.data);
    let frames = cfg.planner.frames;
    let mut se = [Vec::new(), Vec::new(), Vec::new()];
    for s in &b.samples {
        let centre = benchmark::objects::bbox_centre(&b.objects[s.object].mesh);
        let straight: Vec<benchmark::motion::Pose51> = (0..=frames)
            .map(|i| {
                let x = i as f64 / frames as f64;
                std::array::from_fn(|k| s.start[k] + (s.gt[k] - s.start[k]) * x)
            })
            .collect();
        for (v, poses) in se.iter_mut().zip([
            s.approach.clone(),
            reach.approach(&s.start, &s.gt, frames, centre),
            straight,
        ]) {
            v.push(judge.smooth_error(&judge.pose_one(&poses)?)?);
        }
    }
    Ok(se.map(|mut v| {
        v.sort_by(f64::total_cmp);
        [
            v.iter().sum::<f64>() / v.len().max(1) as f64,
            eval::stats::quantile(&v, 0.5),
        ]
    }))
}

fn summary(b: &benchmark::Benchmark, path: &Path) {
    let need = min_grasps(b, path);
    let enough = format!(">= {need} grasps");
    println!(
        "{}: {} objects, {} samples, corpus of {} poses; hand `{}`, seed {}, {} fps",
        path.display(),
        b.objects.len(),
        b.samples.len(),
        b.corpus.len(),
        b.hand_model,
        b.seed,
        b.fps
    );
    println!(
        "{:<24} {:<12} {:>5} {:>10} {:>8} {:>7}  power/precision/lateral",
        "object", "family", "split", "candidates", "accepted", "samples"
    );
    for (i, o) in b.objects.iter().enumerate() {
        let mine: Vec<_> = b.samples.iter().filter(|s| s.object == i).collect();
        let count = |k: benchmark::GraspType| mine.iter().filter(|s| s.kind == Some(k)).count();
        println!(
            "{:<24} {:<12} {:>5} {:>10} {:>8} {:>7}  {}/{}/{}",
            o.name,
            if o.family.is_empty() { "-" } else { &o.family },
            o.split.name(),
            o.candidates,
            o.accepted,
            mine.len(),
            count(benchmark::GraspType::Power),
            count(benchmark::GraspType::Precision),
            count(benchmark::GraspType::Lateral)
        );
    }
    let mut families: Vec<&str> = b.objects.iter().map(|o| o.family.as_str()).collect();
    families.dedup();
    if families.len() > 1 {
        println!(
            "{:<12} {:>7} {:>10} {:>8} {:>12} {:>13}",
            "family", "objects", "candidates", "accepted", "acceptance %", enough
        );
        for f in &families {
            let of: Vec<_> = b.objects.iter().filter(|o| o.family == *f).collect();
            let (c, a) = of
                .iter()
                .fold((0, 0), |(c, a), o| (c + o.candidates, a + o.accepted));
            println!(
                "{:<12} {:>7} {:>10} {:>8} {:>12.1} {:>13}",
                f,
                of.len(),
                c,
                a,
                100.0 * a as f64 / c.max(1) as f64,
                format!(
                    "{}/{}",
                    of.iter().filter(|o| o.accepted >= need).count(),
                    of.len()
                )
            );
        }
    }
    for split in [
        benchmark::Split::Train,
        benchmark::Split::Val,
        benchmark::Split::Test,
    ] {
        let s = b.samples_in(split);
        let objs = b.objects.iter().filter(|o| o.split == split).count();
        println!("{}: {} samples on {objs} objects", split.name(), s.len());
    }
    let with = b.objects.iter().filter(|o| o.accepted >= need).count();
    let (c, a): (usize, usize) = b
        .objects
        .iter()
        .fold((0, 0), |(c, a), o| (c + o.candidates, a + o.accepted));
    println!(
        "acceptance {a}/{c} = {:.1} %; {with}/{} objects have >= {need} accepted grasps",
        100.0 * a as f64 / c.max(1) as f64,
        b.objects.len()
    );
}

fn load_config(path: Option<&Path>) -> anyhow::Result<tpgp_config::Config> {
    Ok(match path {
        Some(p) => tpgp_config::Config::from_file(p)?,
        None => tpgp_config::Config::default(),
    })
}

fn config_and_hand(
    config: Option<&Path>,
    model: &str,
) -> anyhow::Result<(tpgp_config::Config, mano::HandModel)> {
    let cfg = load_config(config)?;
    let hand = mano::load_model(model).with_context(|| format!("loading hand model `{model}`"))?;
    Ok((cfg, hand))
}

/// Measures recorded problems as the benchmark does (ground-truth GPV, depth, lift test),
/// saves the benchmark, and prints the loader's report and a summary.
fn finish_recorded(
    hand: &mano::HandModel,
    cfg: &tpgp_config::Config,
    cache: &Path,
    recorded: benchmark::recorded::Recorded,
    report: &impl serde::Serialize,
    out: &Path,
) -> anyhow::Result<()> {
    let syn = grasp_synth::Synthesiser::new(hand, cfg, Some(cache))?;
    let bench = grasp_synth::assemble_recorded(&syn, cfg, recorded)?;
    save(&bench, out)?;
    println!("{}", serde_json::to_string_pretty(report)?);
    summary(&bench, out);
    Ok(())
}

fn save(bench: &benchmark::Benchmark, out: &Path) -> anyhow::Result<()> {
    eval::pipeline::save_benchmark(bench, out)?;
    Ok(())
}

/// A sample's ground-truth and noisy-target quality.
type Pair = (judge::GraspQuality, judge::GraspQuality);

/// Mean GPV (cm³), CR (%), GSR (%) and depth (mm) over `q`, of the grasp `get` picks.
fn means(q: &[&Pair], get: fn(&Pair) -> &judge::GraspQuality) -> [f64; 4] {
    let n = q.len().max(1) as f64;
    let share = |f: &dyn Fn(&judge::GraspQuality) -> bool| {
        q.iter().filter(|x| f(get(x))).count() as f64 / n * 100.0
    };
    [
        q.iter().map(|x| get(x).gpv_cm3).sum::<f64>() / n,
        share(&|g| g.in_contact),
        share(&|g| g.lift == judge::Outcome::Success),
        q.iter().map(|x| get(x).max_depth_mm).sum::<f64>() / n,
    ]
}

/// What an object is grouped under in per-family lines: its family, or its name for a
/// mesh from a file.
fn group(o: &benchmark::BenchObject) -> &str {
    if o.family.is_empty() {
        &o.name
    } else {
        &o.family
    }
}

/// Why candidates were rejected, per family (per object for meshes from files): the
/// three most common reasons with their counts.
fn rejections(b: &benchmark::Benchmark, reports: &[grasp_synth::ObjectReport]) {
    let mut by: std::collections::BTreeMap<String, std::collections::BTreeMap<String, usize>> =
        Default::default();
    for (o, r) in b.objects.iter().zip(reports) {
        let m = by.entry(group(o).to_owned()).or_default();
        for (why, n) in &r.rejected {
            *m.entry(why.clone()).or_default() += n;
        }
    }
    println!("most common rejections:");
    for (group, m) in by {
        let mut v: Vec<(String, usize)> = m.into_iter().collect();
        v.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let top: Vec<String> = v.iter().take(3).map(|(w, n)| format!("{w} {n}")).collect();
        println!("  {group:<12} {}", top.join("; "));
    }
}

/// The default number of objects synthesised at once: the CPU cores.
pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Synthesises a benchmark on `objects`, `jobs` objects at once, with a progress bar (a
/// line per object when stderr is not a terminal), and writes it to `out`. Finished
/// objects are kept in `<out>.parts/` until then, so a killed run resumes.
#[allow(clippy::too_many_arguments)]
pub fn synth(
    objects: &str,
    size: eval::pipeline::Size,
    families: &[String],
    grasps_per_object: usize,
    hand: &mano::HandModel,
    cfg: &tpgp_config::Config,
    cache: &Path,
    jobs: usize,
    out: &Path,
) -> anyhow::Result<()> {
    if !families.is_empty() {
        let known: Vec<&str> = sdf::objects::families().iter().map(|f| f.name).collect();
        if objects != "procedural" {
            bail!("--families picks procedural families; {objects} is a folder of meshes");
        }
        if let Some(f) = families.iter().find(|f| !known.contains(&f.as_str())) {
            bail!("--families: no family `{f}` (known: {})", known.join(", "));
        }
    }
    let mut objs = eval::pipeline::objects(objects, cfg.seed, size)?;
    if !families.is_empty() {
        objs.retain(|o| families.contains(&o.family));
    }
    let n = objs.len();
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    // One writer of the benchmark and its parts at a time.
    let _lock = util::lock::Lock::acquire(out)?;
    let parts = out.with_extension("parts");
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template("[{bar:30}] {pos}/{len} objects, {msg} ({eta} left)")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!("{jobs} at a time"));
    let lines = bar.is_hidden();
    if parts.is_dir() {
        eprintln!(
            "resuming: objects already done are read from {}",
            parts.display()
        );
    }
    let workers = grasp_synth::Workers {
        jobs,
        parts: Some(parts.clone()),
        sdf_cache: Some(cache.to_owned()),
    };
    let clock = std::time::Instant::now();
    let (bench, reports) = eval::pipeline::synthesise_benchmark(
        hand,
        cfg,
        objs,
        grasps_per_object,
        &workers,
        |done, r| {
            bar.set_position(done as u64);
            let line = format!(
                "{}: {}/{} accepted in {:.1} s",
                r.object,
                r.accepted.len(),
                r.candidates,
                r.seconds
            );
            if lines {
                eprintln!(
                    "[{done}/{n}, {:.0} s] {line}",
                    clock.elapsed().as_secs_f64()
                );
            }
            bar.set_message(line);
        },
    )?;
    bar.finish_and_clear();
    save(&bench, out)?;
    // The file holds everything now; the parts only served a resume.
    if parts.exists() {
        std::fs::remove_dir_all(&parts).with_context(|| {
            format!(
                "removing {} after writing {}",
                parts.display(),
                out.display()
            )
        })?;
    }
    summary(&bench, out);
    rejections(&bench, &reports);
    let mut phases = [0.0; 5];
    for r in &reports {
        for (t, x) in phases.iter_mut().zip(r.phases) {
            *t += x;
        }
    }
    let by: Vec<String> = grasp_synth::PHASES
        .iter()
        .zip(phases)
        .map(|(name, t)| format!("{name} {t:.0} s"))
        .collect();
    eprintln!(
        "synthesised {n} objects in {:.0} s ({jobs} at a time); worker time: {}",
        clock.elapsed().as_secs_f64(),
        by.join(", ")
    );
    Ok(())
}

pub fn run(cmd: DataCmd) -> anyhow::Result<()> {
    match cmd {
        DataCmd::Synth {
            objects,
            size,
            seed,
            model,
            hand: Some(urdf),
            config,
            out,
            ..
        } => {
            if model != "open" {
                bail!("--model and --hand: give one hand (--hand is a URDF robot hand)");
            }
            if out.extension().is_none_or(|e| e != "json") {
                bail!(
                    "{}: a robot hand's grasps are a JSON file (`tpgp hand grasps`'s); give --out FILE.json",
                    out.display()
                );
            }
            if size != "default" {
                bail!(
                    "--size {size}: a robot hand's grasps are made on the default procedural set (what `tpgp hand plan` reads back) or a folder of meshes"
                );
            }
            crate::hand::robot_grasps(&urdf, &objects, &[], config.as_deref(), seed, 0, &out)?;
        }
        DataCmd::Synth {
            objects,
            size,
            families,
            grasps_per_object,
            seed,
            model,
            hand: None,
            config,
            cache,
            jobs,
            out,
        } => {
            let mut cfg = load_config(config.as_deref())?;
            if let Some(s) = seed {
                cfg.seed = s;
            }
            let hand = mano::load_model(&model)
                .with_context(|| format!("loading hand model `{model}`"))?;
            let size = eval::pipeline::Size::parse(&size)
                .with_context(|| format!("--size {size}: expected `default` or `full`"))?;
            let k = grasps_per_object.unwrap_or(size.grasps_per_object());
            let jobs = jobs.unwrap_or_else(default_jobs);
            synth(
                &objects, size, &families, k, &hand, &cfg, &cache, jobs, &out,
            )?;
        }
        DataCmd::Grab {
            raw,
            grab_dir,
            model,
            config,
            cache,
            out,
        } => {
            let (cfg, hand) = config_and_hand(config.as_deref(), &model)?;
            let bar = ProgressBar::new(0);
            bar.set_style(
                ProgressStyle::with_template("[{bar:30}] {pos}/{len} sequences ({eta} left)")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let (recorded, report) =
                benchmark::grab::prepare(&raw, &grab_dir, &hand, &cfg, |i, n| {
                    bar.set_length(n as u64);
                    bar.set_position(i as u64);
                })
                .with_context(|| format!("preparing GRAB from {}", raw.display()))?;
            bar.finish_and_clear();
            finish_recorded(&hand, &cfg, &cache, recorded, &report, &out)?;
        }
        DataCmd::Contactpose {
            dir,
            objects,
            model,
            config,
            cache,
            out,
        } => {
            let (cfg, hand) = config_and_hand(config.as_deref(), &model)?;
            let (recorded, report) =
                benchmark::contactpose::prepare(&dir, &objects, &hand, &cfg)
                    .with_context(|| format!("preparing ContactPose from {}", dir.display()))?;
            finish_recorded(&hand, &cfg, &cache, recorded, &report, &out)?;
        }
        DataCmd::Info {
            file,
            evaluate,
            model,
            config,
        } => {
            let b = benchmark::Benchmark::load(&file)?;
            summary(&b, &file);
            if evaluate {
                let cfg = match &config {
                    Some(p) => tpgp_config::Config::from_file(p)?,
                    None => tpgp_config::Config::from_toml_str(&b.config, &file)?,
                };
                let hand = mano::load_model(&model)
                    .with_context(|| format!("loading hand model `{model}`"))?;
                let syn = grasp_synth::Synthesiser::new(&hand, &cfg, None)?;
                let all: Vec<usize> = (0..b.samples.len()).collect();
                let st = benchmark::motion::start_stats(&b, &all, &hand, &cfg);
                println!(
                    "starts: wrist turned {:.0}° / {:.0}° / {:.0}° (min / median / max) and the palm {:.1} / {:.1} / {:.1} cm from the grasp's; the straight line to the input target turns the palm more than {}° from the target's on {} of {} samples (C_dir active)",
                    st.rotation_deg[0],
                    st.rotation_deg[1],
                    st.rotation_deg[2],
                    100.0 * st.distance[0],
                    100.0 * st.distance[1],
                    100.0 * st.distance[2],
                    cfg.planner.palm_max_angle_deg,
                    st.linear_turns_palm,
                    st.samples
                );
                let [stored, retimed, line] = approach_smoothness(&b, &hand, &cfg)?;
                println!(
                    "smooth error (SE, cm/s³, mean / median over samples): the ground-truth approaches {:.0} / {:.0} ({} frames), the same reach in {f} frames {:.0} / {:.0}, the straight line from the start to the same grasp in {f} frames {:.0} / {:.0}",
                    stored[0],
                    stored[1],
                    b.samples
                        .first()
                        .map_or(0, |s| s.approach.len().saturating_sub(1)),
                    retimed[0],
                    retimed[1],
                    line[0],
                    line[1],
                    f = cfg.planner.frames,
                );
                let q = grasp_synth::target_quality(&b, &syn, &all)?;
                println!(
                    "{} samples          GPV cm³   CR %  GSR %  depth mm",
                    q.len()
                );
                let pairs: Vec<&Pair> = q.iter().collect();
                for (name, get) in [
                    (
                        "ground truth",
                        (|x| &x.0) as fn(&Pair) -> &judge::GraspQuality,
                    ),
                    ("noisy target", |x| &x.1),
                ] {
                    let [gpv, cr, gsr, depth] = means(&pairs, get);
                    println!("{name:<14} {gpv:>9.2} {cr:>6.1} {gsr:>6.1} {depth:>10.2}");
                }
                // Per family (per object for meshes from files), in object order.
                let mut groups: Vec<(&str, Vec<&Pair>)> = Vec::new();
                for (s, x) in b.samples.iter().zip(&q) {
                    let g = group(&b.objects[s.object]);
                    match groups.iter_mut().find(|(n, _)| *n == g) {
                        Some((_, v)) => v.push(x),
                        None => groups.push((g, vec![x])),
                    }
                }
                println!(
                    "per family          samples  GT GSR %  noisy GSR %  GT GPV cm³  noisy GPV cm³"
                );
                for (g, v) in &groups {
                    let (gt, noisy) = (means(v, |x| &x.0), means(v, |x| &x.1));
                    println!(
                        "  {g:<18} {:>7} {:>9.1} {:>12.1} {:>11.2} {:>14.2}",
                        v.len(),
                        gt[2],
                        noisy[2],
                        gt[0],
                        noisy[0]
                    );
                }
            }
        }
    }
    Ok(())
}
