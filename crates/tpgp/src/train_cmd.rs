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
    /// The pose corpus: `synthetic` (the grasp synthesiser's poses in --corpus, made by
    /// `tpgp data synth`) or `anatomical` (random anatomical poses, see hposer::corpus).
    #[arg(long, default_value = "synthetic")]
    dataset: String,
    /// The benchmark file whose corpus `--dataset synthetic` trains on.
    #[arg(long, default_value = "data/synthetic.h5")]
    corpus: PathBuf,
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
    let (corpus, data) = match a.dataset.as_str() {
        "anatomical" => (
            hposer::corpus::anatomical(&model, a.samples, cfg.seed),
            format!(
                "anatomical corpus: {} poses of {}, seed {}",
                a.samples, model.name, cfg.seed
            ),
        ),
        "synthetic" => {
            if !a.corpus.is_file() {
                bail!(
                    "{}: no such benchmark file; make it first with `tpgp data synth --out {}`",
                    a.corpus.display(),
                    a.corpus.display()
                );
            }
            let b = datasets::Benchmark::load(&a.corpus)?;
            if b.hand_model != model.name {
                bail!(
                    "{}: its corpus was made with hand `{}`, not `{}`",
                    a.corpus.display(),
                    b.hand_model,
                    model.name
                );
            }
            let flat: Vec<f64> = b.corpus.iter().flatten().copied().collect();
            let t = tch::Tensor::from_slice(&flat).view([b.corpus.len() as i64, 45]);
            (
                t,
                format!(
                    "synthetic corpus: {} poses of {} from {} (seed {})",
                    b.corpus.len(),
                    model.name,
                    a.corpus.display(),
                    b.seed
                ),
            )
        }
        other => bail!(
            "unknown --dataset {other:?}: `synthetic` or `anatomical` (GRAB comes with its loader)"
        ),
    };
    let layer = mano::HandLayer::new(&model, Device::Cpu, Kind::Float, true)?;
    let spec = hposer::train::TrainSpec {
        cfg: &cfg.hposer,
        seed: cfg.seed,
        corpus: &corpus,
        data,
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
