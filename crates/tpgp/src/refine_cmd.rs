//! `tpgp train-refiners`: train the learned baselines' networks — Table II's grasp
//! refiners (RefineNet, GraspTTA's ContactNet, ContactOpt's DeepContact) and Table I's
//! GOAL (its MNet) — on a benchmark's train split, with a progress bar; resumes from
//! `--out`.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Args)]
pub struct RefineArgs {
    /// `synthetic`, `ycb`, `grab` or `contactpose`: picks the default benchmark, hand
    /// model and checkpoint folder.
    #[arg(long, default_value = "synthetic")]
    pub dataset: String,
    /// The benchmark whose train split is trained on (default: the dataset's).
    #[arg(long)]
    pub benchmark: Option<PathBuf>,
    /// `open` or a hand-model .h5 file, the benchmark's (default: the dataset's).
    #[arg(long)]
    pub model: Option<String>,
    /// Experiment config (its [refinenet], [grasptta], [contactopt], [goal], [toch] and [data]
    /// sections and seed);
    /// default: ours.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Grid-SDF cache folder.
    #[arg(long, default_value = "data/cache/sdf")]
    pub cache: PathBuf,
    /// Checkpoint folder (RefineNet's files go into OUT/refinenet, ContactNet's into
    /// OUT/grasptta, DeepContact's into OUT/contactopt, MNet's into OUT/goal, TOCH's
    /// into OUT/toch); training
    /// resumes from it (default: data/refiners/{dataset}).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Train only `refinenet`, `grasptta`, `contactopt`, `goal` or `toch` (default: all;
    /// a complete one is kept).
    #[arg(long, value_parser = ["refinenet", "grasptta", "contactopt", "goal", "toch"])]
    pub only: Option<String>,
}

/// Network `n`'s folder inside a refiners folder (its `--only` name).
pub fn learner_dir(refiners: &Path, n: eval::Network) -> PathBuf {
    refiners.join(n.short())
}

/// Whether `refiners` holds a complete training of `n`.
pub fn is_trained(refiners: &Path, n: eval::Network) -> bool {
    use refiners::train::read_learner_sidecar as side;
    let dir = learner_dir(refiners, n);
    match n {
        eval::Network::RefineNet => {
            side::<refiners::RefineNet>(&dir).is_ok_and(|s| s.is_complete())
        }
        eval::Network::ContactNet => {
            side::<refiners::ContactNet>(&dir).is_ok_and(|s| s.is_complete())
        }
        eval::Network::DeepContact => {
            side::<refiners::DeepContact>(&dir).is_ok_and(|s| s.is_complete())
        }
        eval::Network::Mnet => side::<motion_nets::Mnet>(&dir).is_ok_and(|s| s.is_complete()),
        eval::Network::Toch => side::<motion_nets::Toch>(&dir).is_ok_and(|s| s.is_complete()),
    }
}

pub fn run(a: RefineArgs) -> anyhow::Result<()> {
    let cfg = match &a.config {
        Some(p) => tpgp_config::Config::from_file(p)?,
        None => tpgp_config::Config::default(),
    };
    let d = crate::dataset::defaults(&a.dataset)?;
    let bench = a.benchmark.clone().unwrap_or(d.benchmark);
    let model_name = a.model.clone().unwrap_or(d.model);
    let out = a.out.clone().unwrap_or(d.refiners);
    if !bench.is_file() {
        bail!(
            "{}: no such benchmark file; make it first with `{}`",
            bench.display(),
            d.make
                .unwrap_or("cargo xtask eval (it synthesises the default one)")
        );
    }
    let model = mano::load_model(&model_name)
        .with_context(|| format!("loading hand model `{model_name}`"))?;
    eprintln!(
        "learned refiners: reading {} and its objects' grids",
        bench.display()
    );
    let data = eval::pipeline::benchmark_refiner_data(&bench, &model, &cfg, Some(&a.cache))?;
    for n in eval::Network::ALL {
        if a.only.as_deref().is_some_and(|o| o != n.short()) {
            continue;
        }
        let dir = learner_dir(&out, n);
        match n {
            eval::Network::RefineNet => {
                train_one::<refiners::RefineNet>(&cfg, &cfg.refinenet, &model, &data, &dir)?
            }
            eval::Network::ContactNet => {
                train_one::<refiners::ContactNet>(&cfg, &cfg.grasptta, &model, &data, &dir)?
            }
            eval::Network::DeepContact => {
                train_one::<refiners::DeepContact>(&cfg, &cfg.contactopt, &model, &data, &dir)?
            }
            eval::Network::Mnet => {
                train_one::<motion_nets::Mnet>(&cfg, &cfg.goal, &model, &data, &dir)?
            }
            eval::Network::Toch => {
                train_one::<motion_nets::Toch>(&cfg, &cfg.toch, &model, &data, &dir)?
            }
        }
    }
    Ok(())
}

/// Trains (or resumes) one learned refiner into `dir` with a progress bar, then prints
/// its per-epoch losses.
fn train_one<L: refiners::train::Learner>(
    cfg: &tpgp_config::Config,
    section: &L::Config,
    model: &mano::HandModel,
    data: &eval::pipeline::RefinerData,
    dir: &Path,
) -> anyhow::Result<()> {
    let planned = L::schedule(section).planned_epochs(data.train.gt.len());
    eprintln!("{} (reimpl.): {}; {planned} epochs", L::NAME, data.data);
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} batches, loss {msg} ({eta} left)",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let side =
        eval::pipeline::train_refiner::<L>(cfg, section, model, data, dir, |epoch, b, n, loss| {
            if b == 0 {
                bar.set_length(n as u64);
                bar.set_position(0);
                bar.set_prefix(format!("{} epoch {}/{planned}", L::NAME, epoch + 1));
            }
            bar.set_position(b as u64 + 1);
            bar.set_message(format!("{loss:.4}"));
        })?;
    bar.finish_and_clear();
    let every = (side.stats.len() / 10).max(1);
    for s in side
        .stats
        .iter()
        .filter(|s| s.epoch % every == 0 || s.epoch + 1 == side.stats.len())
    {
        println!(
            "{}: epoch {}: train loss {:.4}, validation {:.4}",
            L::NAME,
            s.epoch + 1,
            s.train_loss,
            s.val_error
        );
    }
    println!(
        "{}: validation: {}; the validation objects' noisy inputs give {:.4}",
        L::NAME,
        side.val_metric,
        side.val_input_error
    );
    println!(
        "checkpoint: {}/{{{}, {}}}",
        dir.display(),
        L::WEIGHTS,
        L::SIDECAR
    );
    Ok(())
}
