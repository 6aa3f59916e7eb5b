//! `tpgp train-refiners`: train the learned grasp refiners of Table II (RefineNet) on a
//! benchmark's train split, with a progress bar; resumes from `--out`.

use std::path::PathBuf;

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
    /// Experiment config (its [refinenet] and [data] sections and seed); default: ours.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Grid-SDF cache folder.
    #[arg(long, default_value = "data/cache/sdf")]
    pub cache: PathBuf,
    /// Checkpoint folder (RefineNet's files go into OUT/refinenet); training resumes
    /// from it (default: data/refiners/{dataset}).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The RefineNet folder inside a refiners folder.
pub fn refinenet_dir(refiners: &std::path::Path) -> PathBuf {
    refiners.join("refinenet")
}

pub fn run(a: RefineArgs) -> anyhow::Result<()> {
    let cfg = match &a.config {
        Some(p) => tpgp_config::Config::from_file(p)?,
        None => tpgp_config::Config::default(),
    };
    let d = crate::dataset::defaults(&a.dataset)?;
    let bench = a.benchmark.clone().unwrap_or(d.benchmark);
    let model_name = a.model.clone().unwrap_or(d.model);
    let out = refinenet_dir(&a.out.clone().unwrap_or(d.refiners));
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
        "RefineNet: reading {} and its objects' grids",
        bench.display()
    );
    let data = eval::pipeline::benchmark_refiner_data(&bench, &model, &cfg, Some(&a.cache))?;
    let planned = refiners::train::planned_epochs(&cfg.refinenet, data.train.gt.len());
    eprintln!("RefineNet (reimpl.): {}; {planned} epochs", data.data);
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} batches, loss {msg} ({eta} left)",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let side = eval::pipeline::train_refinenet(&cfg, &model, &data, &out, |epoch, b, n, loss| {
        if b == 0 {
            bar.set_length(n as u64);
            bar.set_position(0);
            bar.set_prefix(format!("RefineNet epoch {}/{planned}", epoch + 1));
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
            "RefineNet: epoch {}: train loss {:.4}, validation {:.2} mm per vertex",
            s.epoch + 1,
            s.train_loss,
            s.val_vertex_mm
        );
    }
    println!(
        "RefineNet: the validation objects' noisy inputs are {:.2} mm per vertex from their ground truth",
        side.val_input_vertex_mm
    );
    println!(
        "checkpoint: {}/{{{}, {}}}",
        out.display(),
        refiners::train::WEIGHTS,
        refiners::train::SIDECAR
    );
    Ok(())
}
