//! `tpgp train-hposer`: fit the pose prior, with a progress bar; resumes from `--out`.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use tch::{Device, Kind};

#[derive(Args)]
pub struct TrainArgs {
    /// Latent dimension (default: the config's, 5 in the paper).
    #[arg(long)]
    dim_z: Option<usize>,
    /// Epochs (default: the config's, 6 in the paper).
    #[arg(long)]
    epochs: Option<usize>,
    /// The pose corpus: `anatomical` (synthetic, see hposer::corpus). GRAB and the grasp
    /// synthesiser's corpus arrive with the datasets crate.
    #[arg(long, default_value = "anatomical")]
    dataset: String,
    /// Number of poses drawn for the anatomical corpus.
    #[arg(long, default_value_t = 20000)]
    samples: usize,
    /// `open` or a hand-model .h5 file (the vertex loss goes through it).
    #[arg(long, default_value = "open")]
    model: String,
    /// Experiment config (its [hposer] section and seed); default: the paper's.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Checkpoint folder; training resumes from it when it holds a checkpoint.
    #[arg(long, default_value = "data/hposer/dz5")]
    out: PathBuf,
}

pub fn run(a: TrainArgs) -> anyhow::Result<()> {
    let mut cfg = match &a.config {
        Some(p) => tpgp_config::Config::from_file(p)?,
        None => tpgp_config::Config::default(),
    };
    if let Some(d) = a.dim_z {
        cfg.hposer.dim_z = d;
    }
    if let Some(e) = a.epochs {
        cfg.hposer.epochs = e;
    }
    cfg.validate()
        .map_err(|(k, m)| anyhow::anyhow!("`{k}` {m}"))?;
    let model =
        mano::load_model(&a.model).with_context(|| format!("loading hand model `{}`", a.model))?;
    let corpus = match a.dataset.as_str() {
        "anatomical" => hposer::corpus::anatomical(&model, a.samples, cfg.seed),
        other => bail!(
            "unknown --dataset {other:?}: only `anatomical` exists so far (GRAB and the synthesised grasp corpus come with the datasets crate)"
        ),
    };
    let layer = mano::HandLayer::new(&model, Device::Cpu, Kind::Float, true)?;
    let spec = hposer::train::TrainSpec {
        cfg: &cfg.hposer,
        seed: cfg.seed,
        corpus: &corpus,
        data: format!(
            "anatomical corpus: {} poses of {}, seed {}",
            a.samples, model.name, cfg.seed
        ),
        out_dir: a.out.clone(),
        stop_after: None,
    };
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} batches, loss {msg} ({eta} left)",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let (_, side) = hposer::train::train(&spec, &layer, |epoch, b, n, loss| {
        if b == 0 {
            bar.set_length(n as u64);
            bar.set_position(0);
            bar.set_prefix(format!("epoch {}/{}", epoch + 1, cfg.hposer.epochs));
        }
        bar.set_position(b as u64 + 1);
        bar.set_message(format!("{loss:.4}"));
    })?;
    bar.finish_and_clear();
    for s in &side.stats {
        println!(
            "epoch {}: train loss {:.4}, held-out reconstruction {:.2} mm per vertex",
            s.epoch + 1,
            s.train_loss,
            s.val_vertex_mm
        );
    }
    println!(
        "checkpoint: {}/{{{}, {}}}",
        a.out.display(),
        hposer::train::WEIGHTS,
        hposer::train::SIDECAR
    );
    Ok(())
}
