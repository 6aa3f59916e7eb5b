//! `tpgp eval` and `tpgp tables`: run methods on a benchmark (resumable) and render the
//! paper's tables from the stored records.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

/// What every run on a benchmark needs: the problems, the hand, the prior, the config.
#[derive(Args)]
pub struct Inputs {
    /// `synthetic` (made on the fly), `ycb`, `grab` or `contactpose`: picks the default
    /// benchmark (data/{dataset}.h5), HPoser (data/hposer/dz5 for synthetic, else
    /// data/hposer/{dataset}-dz5; trained on that benchmark's corpus when missing) and hand
    /// model (MANO's data/models/mano_right.h5 for grab and contactpose).
    #[arg(long, default_value = "synthetic")]
    dataset: String,
    /// The benchmark file (default: the dataset's).
    #[arg(long)]
    benchmark: Option<PathBuf>,
    /// HPoser checkpoint folder (for the methods that use it; default: the dataset's,
    /// trained on its corpus when missing).
    #[arg(long)]
    hposer: Option<PathBuf>,
    /// The learned baselines' folder (RefineNet in REFINERS/refinenet, GraspTTA's
    /// ContactNet in REFINERS/grasptta, ContactOpt's DeepContact in
    /// REFINERS/contactopt, GOAL's MNet in REFINERS/goal, TOCH in REFINERS/toch, for the
    /// methods that use them;
    /// default: the dataset's data/refiners/{dataset}, trained on its train split when
    /// missing).
    #[arg(long)]
    refiners: Option<PathBuf>,
    /// `open` or a hand-model .h5 file, the one the benchmark was made with (default: the
    /// dataset's).
    #[arg(long)]
    model: Option<String>,
    /// Experiment config; default: the paper's (the benchmark file records the config it
    /// was made with, for provenance only).
    #[arg(long)]
    config: Option<PathBuf>,
    /// `cpu`, `cuda` or `cuda:N` (default: the config's).
    #[arg(long)]
    device: Option<String>,
    /// Grid-SDF cache folder.
    #[arg(long, default_value = "data/cache/sdf")]
    pub cache: PathBuf,
    /// Never make a missing benchmark, HPoser or learned network: refuse, naming it (a
    /// cluster job's shards, which must not race to build what the preparation job
    /// makes once; see scripts/slurm).
    #[arg(long)]
    pub no_prepare: bool,
}

/// The loaded [`Inputs`].
pub struct Loaded {
    pub bench: benchmark::Benchmark,
    pub cfg: tpgp_config::Config,
    pub device: tch::Device,
    pub model: mano::HandModel,
    pub prior: Option<hposer::Hposer>,
    pub nets: Nets,
}

/// The learned methods' trained networks, loaded.
#[derive(Default)]
pub struct Nets {
    pub refinenet: Option<refiners::RefineNet>,
    pub contactnet: Option<refiners::ContactNet>,
    pub deepcontact: Option<refiners::DeepContact>,
    pub mnet: Option<motion_nets::Mnet>,
    pub toch: Option<motion_nets::Toch>,
}

impl Nets {
    pub fn trained(&self) -> eval::Trained<'_> {
        eval::Trained {
            refinenet: self.refinenet.as_ref(),
            contactnet: self.contactnet.as_ref(),
            deepcontact: self.deepcontact.as_ref(),
            mnet: self.mnet.as_ref(),
            toch: self.toch.as_ref(),
        }
    }
}

impl Inputs {
    fn defaults(&self) -> anyhow::Result<crate::dataset::Defaults> {
        crate::dataset::defaults(&self.dataset)
    }

    /// The benchmark file: `--benchmark`, else the dataset's.
    pub fn benchmark(&self) -> anyhow::Result<PathBuf> {
        Ok(match &self.benchmark {
            Some(b) => b.clone(),
            None => self.defaults()?.benchmark,
        })
    }

    /// The HPoser folder: `--hposer`, else the dataset's.
    pub fn hposer(&self) -> anyhow::Result<PathBuf> {
        Ok(match &self.hposer {
            Some(h) => h.clone(),
            None => self.defaults()?.hposer,
        })
    }

    /// The refiners' folder: `--refiners`, else the dataset's.
    pub fn refiners(&self) -> anyhow::Result<PathBuf> {
        Ok(match &self.refiners {
            Some(r) => r.clone(),
            None => self.defaults()?.refiners,
        })
    }

    /// The hand model: `--model`, else the dataset's.
    pub fn model(&self) -> anyhow::Result<String> {
        Ok(match &self.model {
            Some(m) => m.clone(),
            None => self.defaults()?.model,
        })
    }

    /// Makes the default benchmark, HPoser and the learned methods' networks in
    /// `learned` when missing, then loads everything and checks that the hand is the
    /// benchmark's.
    pub fn load(&self, needs_hposer: bool, learned: &[eval::Network]) -> anyhow::Result<Loaded> {
        prepare(self, needs_hposer, learned)?;
        let (bench_path, hposer_path, model_name) =
            (self.benchmark()?, self.hposer()?, self.model()?);
        let bench = benchmark::Benchmark::load(&bench_path)?;
        let mut cfg = match &self.config {
            Some(p) => tpgp_config::Config::from_file(p)?,
            None => tpgp_config::Config::default(),
        };
        if let Some(d) = &self.device {
            cfg.device = d.clone();
            cfg.validate()
                .map_err(|(k, m)| anyhow::anyhow!("`{k}` {m}"))?;
        }
        let device = tensors::parse_device(&cfg.device)?;
        let model = mano::load_model(&model_name)
            .with_context(|| format!("loading hand model `{model_name}`"))?;
        if model.name != bench.hand_model {
            bail!(
                "{} was made with hand `{}`, not `{}` (pass it with --model)",
                bench_path.display(),
                bench.hand_model,
                model.name
            );
        }
        let prior = if needs_hposer {
            let (p, side) = hposer::train::load(&hposer_path, device).with_context(|| {
                format!(
                    "loading HPoser from {} (train it with `cargo xtask train-hposer --corpus {}`)",
                    hposer_path.display(),
                    bench_path.display()
                )
            })?;
            eprintln!(
                "HPoser: dz {} from {} ({})",
                side.dim_z,
                hposer_path.display(),
                side.data
            );
            Some(p)
        } else {
            None
        };
        let layer = mano::HandLayer::new(&model, device, tch::Kind::Float, true)?;
        let refiners_dir = self.refiners()?;
        let mut nets = Nets::default();
        for &n in learned {
            let dir = crate::refine_cmd::learner_dir(&refiners_dir, n);
            let (l, m, b) = (&layer, model.name.as_str(), bench_path.as_path());
            match n {
                eval::Network::RefineNet if nets.refinenet.is_none() => {
                    nets.refinenet = Some(load_learned(&dir, l, m, b)?);
                }
                eval::Network::ContactNet if nets.contactnet.is_none() => {
                    nets.contactnet = Some(load_learned(&dir, l, m, b)?);
                }
                eval::Network::DeepContact if nets.deepcontact.is_none() => {
                    nets.deepcontact = Some(load_learned(&dir, l, m, b)?);
                }
                eval::Network::Mnet if nets.mnet.is_none() => {
                    nets.mnet = Some(load_learned(&dir, l, m, b)?);
                }
                eval::Network::Toch if nets.toch.is_none() => {
                    nets.toch = Some(load_learned(&dir, l, m, b)?);
                }
                _ => {}
            }
        }
        Ok(Loaded {
            bench,
            cfg,
            device,
            model,
            prior,
            nets,
        })
    }
}

/// Loads a trained learned refiner `L` from `dir`, saying what it was trained on.
fn load_learned<L: refiners::train::Learner>(
    dir: &Path,
    layer: &mano::HandLayer,
    hand: &str,
    bench: &Path,
) -> anyhow::Result<L> {
    let (net, side) = refiners::train::load_learner::<L>(dir, layer, hand).with_context(|| {
        format!(
            "loading {} from {} (train it with `cargo xtask train-refiners --benchmark {}`)",
            L::NAME,
            dir.display(),
            bench.display()
        )
    })?;
    eprintln!(
        "{} (reimpl.): {} epochs from {} ({})",
        L::NAME,
        side.epochs_done,
        dir.display(),
        side.data
    );
    Ok(net)
}

#[derive(Args)]
pub struct EvalArgs {
    #[command(flatten)]
    inputs: Inputs,
    /// Comma-separated methods: tpgp, tpgp-nojto, tpgp-nohposer, tpgp-nojto-nohposer,
    /// chomp, chomp-jto, cem, linear, tpgp-dzN; GOAL's MNet rolled out to the target or
    /// to JTO's: goal, goal-jto (reimpl.); TOCH's denoised field of the straight line,
    /// the motion fitted to it: toch (reimpl.); the grasp refiners of Table II, each
    /// then reached by the straight line: jto, refinenet, grasptta, contactopt (the last
    /// three reimpl.); and
    /// for each learned refiner R, tpgp-R (TPGP to its target, without JTO), tpgp-R-jto
    /// (with JTO from it) and tpgp-R-close. Default: tpgp,linear for eval; Table III's
    /// for ablate.
    #[arg(long)]
    methods: Option<String>,
    /// Latent sizes for Table IV (e.g. 3,5,8,20): adds tpgp-dzN per size, training
    /// missing checkpoints into the --hposer folder's parent as dzN.
    #[arg(long)]
    dim_z: Option<String>,
    /// Which samples: `test`, `val`, `train` or `all`.
    #[arg(long, default_value = "test")]
    split: String,
    /// Only the first N samples of the split.
    #[arg(long)]
    limit: Option<usize>,
    /// Render the first N samples for every method (PNG: object and ghosted hand frames,
    /// penetrating triangles red) into OUT/renders/.
    #[arg(long, default_value_t = 2)]
    renders: usize,
    /// Write the first N samples for every method as animated glTF 2.0 (the straight
    /// line beside the plan, penetrating frames red) into OUT/motions/; `report.html`
    /// plays them.
    #[arg(long, default_value_t = 2)]
    gltf: usize,
    /// Write the planned frames of the first N samples for every method and seed as HDF5
    /// (`frames` [T + 1, 51], `start`, `target`) into OUT/trajectories/ (the human hand).
    #[arg(long, default_value_t = 0)]
    trajectories: usize,
    /// Evaluation seeds, comma-separated (e.g. 0,1,2): each draws the input targets' noise
    /// afresh (the benchmark's own seed keeps its stored targets) and seeds CEM; the
    /// tables pool every (sample, seed). Default: the benchmark's seed.
    #[arg(long)]
    seeds: Option<String>,
    /// Run only shard k of n (`k/n`, k from 1): every n-th sample of the split, for a
    /// cluster's job array; give each shard its own --out, then `tpgp merge`.
    #[arg(long)]
    shard: Option<String>,
    /// The run's folder: records.jsonl (resumed when present), tables.md, tables.csv.
    #[arg(long, default_value = "results/synthetic")]
    out: PathBuf,
    /// Make what the run needs (the default benchmark, HPoser, learned networks) and
    /// stop before planning: a cluster's preparation job, run once before the shards.
    #[arg(long, conflicts_with = "no_prepare")]
    prepare_only: bool,
    /// A URDF robot hand: evaluate it instead of the human hand — its grasps made on
    /// `--objects` into OUT/grasps.json when missing (`tpgp hand grasps`), then reaches
    /// to them planned and judged (`tpgp hand plan`): Tables I–III for the robot hand,
    /// in OUT (default results/robot-NAME). Methods: tpgp, tpgp-nojto (through the
    /// hand's own HPoser, cross-fitted by object into OUT/hposer/), tpgp-nohposer,
    /// tpgp-nojto-nohposer, chomp-jto, chomp, cem, linear (default: all).
    #[arg(long)]
    hand: Option<PathBuf>,
    /// With --hand: `procedural` (the embedded set) or a folder of meshes (.obj/.ply/.stl,
    /// metres, z up), e.g. ../shared/data/ycb/lowpoly.
    #[arg(long, default_value = "procedural", requires = "hand")]
    objects: String,
    /// With --hand: grasps planned per object (its first accepted ones).
    #[arg(long, default_value_t = 3, requires = "hand")]
    per_object: usize,
}

#[derive(Args)]
pub struct MergeArgs {
    /// The merged run's folder.
    #[arg(long)]
    out: PathBuf,
    /// Shard folders (each with records.jsonl).
    #[arg(required = true)]
    shards: Vec<PathBuf>,
}

#[derive(Args)]
pub struct CompareArgs {
    /// Run A's folder (holds records.jsonl).
    run_a: PathBuf,
    /// The method of run A to compare.
    method_a: String,
    /// Run B's folder.
    run_b: PathBuf,
    /// The method of run B.
    method_b: String,
}

#[derive(Args)]
pub struct TablesArgs {
    /// A run's folder (holds records.jsonl).
    #[arg(long, default_value = "results/synthetic")]
    results: PathBuf,
}

fn write(p: &Path, text: &str) -> anyhow::Result<()> {
    Ok(util::atomic::write_bytes(p, text.as_bytes())?)
}

fn provenance(out: &Path) -> String {
    std::fs::read_to_string(out.join("provenance.txt"))
        .unwrap_or_else(|_| "records in this folder".into())
        .trim()
        .to_owned()
}

/// Writes the tables of `records` into `out` (Markdown and CSV) and prints them.
fn write_tables(out: &Path, records: &[eval::Record]) -> anyhow::Result<()> {
    let mut methods: Vec<String> = Vec::new();
    for m in eval::Method::ALL {
        if records.iter().any(|r| r.method == m.name()) {
            methods.push(m.name());
        }
    }
    // Table IV's variants by latent size (dz3 before dz20).
    let mut dz: Vec<u8> = records
        .iter()
        .filter_map(|r| eval::Method::parse(&r.method).and_then(eval::Method::dim_z))
        .collect();
    dz.sort();
    dz.dedup();
    let dz = dz.into_iter().map(|n| eval::Method::TpgpDz(n).name());
    methods.extend(dz);
    let names: Vec<&str> = methods.iter().map(String::as_str).collect();
    let t = eval::tables::tables(records, &names, &provenance(out));
    write(&out.join("tables.md"), &t.markdown)?;
    write(&out.join("tables.csv"), &t.csv)?;
    let title = format!("tpgp evaluation: {}", out.display());
    let page = eval::report::write(out, &title, &t.markdown)?;
    println!("{}", t.markdown);
    println!(
        "tables: {}/tables.md and tables.csv; records: {}/{}; report: {}",
        out.display(),
        out.display(),
        eval::Store::FILE,
        page.display()
    );
    Ok(())
}

/// The default benchmark and HPoser checkpoint, made when missing (the main command on
/// a fresh machine).
fn prepare(a: &Inputs, needs_hposer: bool, learned: &[eval::Network]) -> anyhow::Result<()> {
    let d = a.defaults()?;
    let (bench, hposer, model) = (a.benchmark()?, a.hposer()?, a.model()?);
    let refuse = |what: &Path, which: &str| -> anyhow::Result<()> {
        if a.no_prepare {
            bail!(
                "{}: no {which}, and --no-prepare says not to make it here; run the \
                 preparation first (`tpgp eval --prepare-only` with the same arguments, \
                 scripts/slurm/prepare.sbatch on a cluster)",
                what.display()
            );
        }
        Ok(())
    };
    if !bench.is_file() {
        if bench != d.benchmark {
            bail!("{}: no such benchmark file", bench.display());
        }
        refuse(&bench, "benchmark")?;
        if let Some(make) = d.make {
            bail!(
                "{}: no {} benchmark yet; make it with `{make}`",
                bench.display(),
                a.dataset
            );
        }
        eprintln!(
            "no benchmark at {}: synthesising the default one (procedural objects)",
            bench.display()
        );
        let cfg = match &a.config {
            Some(p) => tpgp_config::Config::from_file(p)?,
            None => tpgp_config::Config::default(),
        };
        let hand =
            mano::load_model(&model).with_context(|| format!("loading hand model `{model}`"))?;
        let size = eval::pipeline::Size::Default;
        crate::data_cmd::synth(
            "procedural",
            size,
            &[],
            size.grasps_per_object(),
            &hand,
            &cfg,
            &a.cache,
            crate::data_cmd::default_jobs(),
            &bench,
        )?;
    }
    let trained = hposer::train::read_sidecar(&hposer).is_ok_and(|s| s.is_complete());
    if needs_hposer && !trained {
        if hposer != d.hposer {
            bail!(
                "{}: no trained HPoser checkpoint (train one with `cargo xtask train-hposer --out {}`)",
                hposer.display(),
                hposer.display()
            );
        }
        refuse(&hposer, "trained HPoser checkpoint")?;
        eprintln!(
            "no trained HPoser at {}: training it on {}'s corpus",
            hposer.display(),
            bench.display()
        );
        crate::train_cmd::run(crate::train_cmd::TrainArgs::on_corpus(
            bench.clone(),
            hposer,
            model.clone(),
            a.config.clone(),
        ))?;
    }
    let refiners_dir = a.refiners()?;
    for r in eval::Network::ALL {
        let only = r.short();
        let dir = crate::refine_cmd::learner_dir(&refiners_dir, r);
        if !learned.contains(&r) || crate::refine_cmd::is_trained(&refiners_dir, r) {
            continue;
        }
        if refiners_dir != d.refiners {
            bail!(
                "{}: no trained {only} (train one with `cargo xtask train-refiners --only {only} --out {}`)",
                dir.display(),
                refiners_dir.display()
            );
        }
        refuse(&dir, &format!("trained {only}"))?;
        eprintln!(
            "no trained {only} at {}: training it on {}'s train split",
            dir.display(),
            bench.display()
        );
        crate::refine_cmd::run(crate::refine_cmd::RefineArgs {
            dataset: a.dataset.clone(),
            benchmark: Some(bench.clone()),
            model: Some(model.clone()),
            config: a.config.clone(),
            cache: a.cache.clone(),
            out: Some(refiners_dir.clone()),
            only: Some(only.into()),
        })?;
    }
    Ok(())
}

/// Table III's methods (and Table IV's with --dim-z).
pub fn ablate(mut a: EvalArgs) -> anyhow::Result<()> {
    if a.methods.is_none() {
        a.methods =
            Some("tpgp,tpgp-nojto,tpgp-nohposer,tpgp-nojto-nohposer,chomp,chomp-jto,linear".into());
    }
    eval(a)
}

/// The checkpoint folder of latent size `n` beside `--hposer`: its name with the trailing
/// `dz{k}` turned into `dz{n}` (data/hposer/dz5 → dz3, grab-dz5 → grab-dz3).
fn dz_dir(hposer: &Path, n: u8) -> PathBuf {
    let name = hposer
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name.trim_end_matches(|c: char| c.is_ascii_digit());
    let prefix = stem.strip_suffix("dz").unwrap_or(stem);
    hposer
        .parent()
        .unwrap_or(Path::new("."))
        .join(format!("{prefix}dz{n}"))
}

pub fn eval(a: EvalArgs) -> anyhow::Result<()> {
    if let Some(urdf) = &a.hand {
        return robot_eval(&a, urdf);
    }
    let mut list = a.methods.clone().unwrap_or_else(|| "tpgp,linear".into());
    if let Some(d) = &a.dim_z {
        for n in d.split(',').map(str::trim).filter(|x| !x.is_empty()) {
            list.push_str(&format!(",tpgp-dz{n}"));
        }
    }
    let methods = eval::Method::parse_list(&list).map_err(anyhow::Error::msg)?;
    let needs_hposer = methods.iter().any(|m| m.uses_hposer());
    let learned: Vec<eval::Network> = methods.iter().filter_map(|m| m.network()).collect();
    let (bench_path, hposer_path, model_name) =
        (a.inputs.benchmark()?, a.inputs.hposer()?, a.inputs.model()?);
    let Loaded {
        bench,
        cfg,
        device,
        model,
        prior,
        nets,
    } = a.inputs.load(needs_hposer, &learned)?;
    let mut by_dz = Vec::new();
    for n in methods.iter().filter_map(|m| m.dim_z()) {
        let dir = dz_dir(&hposer_path, n);
        if !hposer::train::read_sidecar(&dir).is_ok_and(|s| s.is_complete()) {
            if a.inputs.no_prepare {
                bail!(
                    "{}: no trained HPoser with dz {n}, and --no-prepare says not to make it \
                     here; run `tpgp eval --prepare-only` with the same arguments first",
                    dir.display()
                );
            }
            eprintln!(
                "no trained HPoser with dz {n} at {}: training it",
                dir.display()
            );
            let mut t = crate::train_cmd::TrainArgs::on_corpus(
                bench_path.clone(),
                dir.clone(),
                model_name.clone(),
                a.inputs.config.clone(),
            );
            t.set_dim_z(n);
            crate::train_cmd::run(t)?;
        }
        by_dz.push((n, dir));
    }
    if a.prepare_only {
        eprintln!(
            "prepared: {} and what its methods need (HPoser, learned networks); no samples run",
            bench_path.display()
        );
        return Ok(());
    }
    let samples: Vec<usize> = match a.split.as_str() {
        "all" => (0..bench.samples.len()).collect(),
        s => {
            let split = benchmark::Split::parse(s)
                .ok_or_else(|| anyhow::anyhow!("--split {s:?}: use test, val, train or all"))?;
            bench.samples_in(split)
        }
    };
    let shard = match &a.shard {
        Some(x) => eval::records::parse_shard(x).map_err(anyhow::Error::msg)?,
        None => (1, 1),
    };
    let samples: Vec<usize> = samples
        .into_iter()
        .enumerate()
        .filter(|(k, _)| k % shard.1 == shard.0 - 1)
        .map(|(_, i)| i)
        .take(a.limit.unwrap_or(usize::MAX))
        .collect();
    if samples.is_empty() {
        bail!(
            "{}: no samples in split `{}`",
            bench_path.display(),
            a.split
        );
    }
    let mut loaded_dz = Vec::new();
    for (n, dir) in &by_dz {
        let (p, side) = hposer::train::load(dir, device)
            .with_context(|| format!("loading HPoser from {}", dir.display()))?;
        if side.dim_z != i64::from(*n) {
            bail!(
                "{} holds an HPoser with dz {}, not {n}",
                dir.display(),
                side.dim_z
            );
        }
        loaded_dz.push((*n, p));
    }
    let seeds: Vec<u64> = match &a.seeds {
        None => vec![bench.seed],
        Some(list) => list
            .split(',')
            .map(str::trim)
            .filter(|x| !x.is_empty())
            .map(|x| {
                x.parse::<u64>()
                    .map_err(|_| anyhow::anyhow!("--seeds: `{x}` is not a whole number"))
            })
            .collect::<anyhow::Result<_>>()?,
    };
    if seeds.is_empty() {
        bail!("--seeds: give at least one seed");
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    write(
        &a.out.join("provenance.txt"),
        &format!(
            "hand `{}`; benchmark {} ({} samples, split {}, seeds {:?}); lift test and SD in rapier3d; planning on {} with {} threads",
            model.name,
            bench_path.display(),
            samples.len(),
            a.split,
            seeds,
            cfg.device,
            tch::get_num_threads()
        ),
    )?;
    let spec = eval::RunSpec {
        bench: &bench,
        model: &model,
        cfg: &cfg,
        methods,
        samples,
        prior: prior.as_ref(),
        priors_by_dz: loaded_dz.iter().map(|(n, p)| (*n, p)).collect(),
        trained: nets.trained(),
        cache: Some(&a.inputs.cache),
        out: &a.out,
        device,
        renders: a.renders,
        gltf: a.gltf,
        trajectories: a.trajectories,
        seeds: seeds.clone(),
    };
    let bar = ProgressBar::new((spec.methods.len() * spec.samples.len() * spec.seeds.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("[{bar:30}] {pos}/{len} (method, sample) {msg} ({eta} left)")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut wins = std::collections::BTreeMap::<String, (usize, usize)>::new();
    let store = eval::run(&spec, |r, done, _| {
        let e = wins.entry(r.method.clone()).or_default();
        e.0 += usize::from(r.success);
        e.1 += 1;
        bar.set_position(done as u64);
        let line: Vec<String> = wins
            .iter()
            .map(|(m, (s, n))| format!("{m} GSR {:.0}%", 100.0 * *s as f64 / *n as f64))
            .collect();
        bar.set_message(line.join(", "));
    })?;
    bar.finish_and_clear();
    let mut mine: Vec<eval::Record> = store
        .records
        .iter()
        .filter(|r| spec.samples.contains(&r.sample))
        .cloned()
        .collect();
    eval::fill_grasp_types(&mut mine, &bench);
    write_tables(&a.out, &mine)
}

pub fn tables(a: TablesArgs) -> anyhow::Result<()> {
    if !a.results.join(eval::Store::FILE).is_file() {
        bail!(
            "{}: no {} here (run `tpgp eval --out {}` first)",
            a.results.display(),
            eval::Store::FILE,
            a.results.display()
        );
    }
    let store = eval::Store::read(&a.results)?;
    write_tables(&a.results, &store.records)
}

pub fn compare(a: CompareArgs) -> anyhow::Result<()> {
    let open = |dir: &Path| -> anyhow::Result<Vec<eval::Record>> {
        if !dir.join(eval::Store::FILE).is_file() {
            bail!("{}: no {} here", dir.display(), eval::Store::FILE);
        }
        Ok(eval::Store::read(dir)?.records)
    };
    let (ra, rb) = (open(&a.run_a)?, open(&a.run_b)?);
    let md = eval::tables::compare(&ra, &a.method_a, &rb, &a.method_b)
        .map_err(|e| anyhow::anyhow!("{} against {}: {e}", a.run_a.display(), a.run_b.display()))?;
    println!(
        "A = {} in {}, B = {} in {}\n\n{md}",
        a.method_a,
        a.run_a.display(),
        a.method_b,
        a.run_b.display()
    );
    Ok(())
}

pub fn merge(a: MergeArgs) -> anyhow::Result<()> {
    let n = eval::records::merge(&a.shards, &a.out)?;
    if let Some(p) = a.shards.first() {
        let prov = p.join("provenance.txt");
        if prov.is_file() {
            std::fs::copy(&prov, a.out.join("provenance.txt"))
                .with_context(|| format!("copying {}", prov.display()))?;
        }
    }
    let files = eval::report::gather(&a.shards, &a.out)?;
    eprintln!(
        "merged {n} records from {} shards into {} (and {files} motion and render files)",
        a.shards.len(),
        a.out.display()
    );
    let store = eval::Store::read(&a.out)?;
    write_tables(&a.out, &store.records)
}

/// `tpgp eval --hand URDF`: the robot hand's grasps (made when missing), then its
/// reaches planned and judged into Tables I–III.
fn robot_eval(a: &EvalArgs, urdf: &Path) -> anyhow::Result<()> {
    let human_only = [
        (a.inputs.benchmark.is_some(), "--benchmark"),
        (a.inputs.hposer.is_some(), "--hposer"),
        (a.inputs.model.is_some(), "--model"),
        (a.dim_z.is_some(), "--dim-z"),
        (a.limit.is_some(), "--limit"),
        (a.seeds.is_some(), "--seeds"),
        (a.shard.is_some(), "--shard"),
        (a.prepare_only, "--prepare-only"),
        (a.trajectories > 0, "--trajectories"),
    ];
    if let Some((_, flag)) = human_only.iter().find(|(given, _)| *given) {
        bail!("{flag} is for the human hand's benchmark, not for --hand (a robot hand)");
    }
    let hand = robot_hand::RobotHand::load(urdf)?;
    let out = if a.out == Path::new("results/synthetic") {
        PathBuf::from(format!("results/robot-{}", hand.name))
    } else {
        a.out.clone()
    };
    let methods: Vec<String> = match &a.methods {
        Some(m) => m.split(',').map(|x| x.trim().to_owned()).collect(),
        None => eval::robot::DEFAULT_METHODS.map(String::from).to_vec(),
    };
    eval::robot::check_methods(&methods)?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let grasps = out.join("grasps.json");
    if grasps.is_file() {
        eprintln!(
            "grasps: {} (made before; remove it to make them again)",
            grasps.display()
        );
    } else if a.inputs.no_prepare {
        bail!(
            "{}: no grasps, and --no-prepare says not to make them here",
            grasps.display()
        );
    } else {
        crate::hand::robot_grasps(
            urdf,
            &a.objects,
            &[],
            a.inputs.config.as_deref(),
            None,
            0,
            &grasps,
        )?;
    }
    crate::hand::robot_plan(
        urdf,
        &grasps,
        &a.objects,
        a.per_object,
        &methods,
        eval::robot::Figures {
            renders: a.renders,
            gltf: a.gltf,
            export_meshes: 0,
        },
        a.inputs.config.as_deref(),
        None,
        &a.inputs.cache,
        &out,
    )
}
