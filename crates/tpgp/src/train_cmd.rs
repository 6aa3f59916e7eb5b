//! `tpgp train-hposer`: fit the pose prior, with a progress bar; resumes from `--out`.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Args)]
pub struct TrainArgs {
    /// Latent dimension (default: the config's, 5 in the paper), or a comma-separated
    /// list (e.g. 2,3,4,5,6,8,10,12,16,20): one model each in --out/dz{N}, plus the
    /// reconstruction-error curve (Fig. 4) as CSV and SVG in --out.
    #[arg(long)]
    dim_z: Option<String>,
    /// Exactly this many epochs (default: the config's 6, the paper's, extended to at
    /// least `hposer.min_steps` optimiser steps on a small corpus).
    #[arg(long)]
    epochs: Option<usize>,
    /// The pose corpus: a benchmark's — `synthetic` (the grasp synthesiser's poses),
    /// `ycb`, `grab` (the train split's recorded frames, as the paper) or `contactpose` —
    /// read from --corpus (default: data/{dataset}.h5), or `anatomical` (random anatomical
    /// poses, see hposer::corpus).
    #[arg(long, default_value = "synthetic")]
    dataset: String,
    /// The benchmark file whose corpus is used (default: the dataset's).
    #[arg(long)]
    corpus: Option<PathBuf>,
    /// Number of poses drawn for the anatomical corpus.
    #[arg(long, default_value_t = 20000)]
    samples: usize,
    /// `open` or a hand-model .h5 file (the vertex loss goes through it; default: the
    /// dataset's — MANO's data/models/mano_right.h5 for grab and contactpose).
    #[arg(long)]
    model: Option<String>,
    /// Experiment config (its [hposer] section and seed); default: the paper's.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Checkpoint folder; training resumes from it when it holds a checkpoint (default:
    /// the dataset's: data/hposer/dz5 for synthetic, else data/hposer/{dataset}-dz5).
    #[arg(long)]
    out: Option<PathBuf>,
}

impl TrainArgs {
    /// Train only latent size `n`.
    pub fn set_dim_z(&mut self, n: u8) {
        self.dim_z = Some(n.to_string());
    }

    /// The defaults (the paper's settings) on the synthetic corpus of `corpus`.
    pub fn on_corpus(
        corpus: PathBuf,
        out: PathBuf,
        model: String,
        config: Option<PathBuf>,
    ) -> Self {
        Self {
            dim_z: None,
            epochs: None,
            dataset: "synthetic".into(),
            corpus: Some(corpus),
            samples: 20000,
            model: Some(model),
            config,
            out: Some(out),
        }
    }
}

pub fn run(a: TrainArgs) -> anyhow::Result<()> {
    let mut cfg = match &a.config {
        Some(p) => tpgp_config::Config::from_file(p)?,
        None => tpgp_config::Config::default(),
    };
    let dims: Vec<usize> = match &a.dim_z {
        None => vec![cfg.hposer.dim_z],
        Some(list) => list
            .split(',')
            .map(|x| {
                x.trim()
                    .parse::<usize>()
                    .map_err(|_| anyhow::anyhow!("--dim-z: `{x}` is not a whole number"))
            })
            .collect::<anyhow::Result<_>>()?,
    };
    if let Some(e) = a.epochs {
        // Exactly the epochs asked for, however small the corpus.
        cfg.hposer.epochs = e;
        cfg.hposer.min_steps = 0;
    }
    cfg.validate()
        .map_err(|(k, m)| anyhow::anyhow!("`{k}` {m}"))?;
    let d = if a.dataset == "anatomical" {
        // Needs no benchmark: the synthetic dataset's hand, its own checkpoint folder.
        crate::dataset::Defaults {
            hposer: "data/hposer/anatomical-dz5".into(),
            ..crate::dataset::defaults("synthetic")?
        }
    } else {
        crate::dataset::defaults(&a.dataset).map_err(|e| anyhow::anyhow!("{e} (or anatomical)"))?
    };
    let model_name = a.model.clone().unwrap_or(d.model);
    let corpus_path = a.corpus.clone().unwrap_or(d.benchmark);
    let out_root = a.out.clone().unwrap_or(d.hposer);
    let model = mano::load_model(&model_name)
        .with_context(|| format!("loading hand model `{model_name}`"))?;
    let data = match a.dataset.as_str() {
        "anatomical" => eval::pipeline::PriorData::corpus_only(
            hposer::corpus::anatomical(&model, a.samples, cfg.seed),
            format!(
                "anatomical corpus: {} poses of {}, seed {}",
                a.samples, model.name, cfg.seed
            ),
        ),
        dataset => {
            if !corpus_path.is_file() {
                bail!(
                    "{}: no such benchmark file; make it first with `{}`",
                    corpus_path.display(),
                    d.make.unwrap_or("tpgp data synth --out data/synthetic.h5")
                );
            }
            eval::pipeline::benchmark_prior_data(&corpus_path, &model, dataset)?
        }
    };
    let sweep = dims.len() > 1;
    let mut curve = Vec::new();
    for &dz in &dims {
        cfg.hposer.dim_z = dz;
        cfg.validate()
            .map_err(|(k, m)| anyhow::anyhow!("`{k}` {m}"))?;
        let out = if sweep {
            out_root.join(format!("dz{dz}"))
        } else {
            out_root.clone()
        };
        let err = train_one(&cfg, &model, &data, &out)?;
        curve.push((dz as f64, err));
    }
    if sweep {
        let (csv, svg) = eval::pipeline::reconstruction_curve(&curve, &model.name);
        for (name, text) in [("reconstruction.csv", csv), ("reconstruction.svg", svg)] {
            let p = out_root.join(name);
            util::atomic::write_bytes(&p, text.as_bytes())?;
        }
        println!(
            "curve: {}/reconstruction.csv and reconstruction.svg",
            out_root.display()
        );
    }
    Ok(())
}

/// Trains (or resumes) one model into `out` with a progress bar and prints what was
/// measured; returns its final held-out error (mm).
fn train_one(
    cfg: &tpgp_config::Config,
    model: &mano::HandModel,
    data: &eval::pipeline::PriorData,
    out: &std::path::Path,
) -> anyhow::Result<f64> {
    let planned = hposer::train::planned_epochs(
        &cfg.hposer,
        data.corpus.size()[0] as usize,
        data.held_out.is_some(),
    );
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} batches, loss {msg} ({eta} left)",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let t = eval::pipeline::train_hposer(cfg, model, data, out, |epoch, b, n, loss| {
        if b == 0 {
            bar.set_length(n as u64);
            bar.set_position(0);
            bar.set_prefix(format!(
                "dz {} epoch {}/{}",
                cfg.hposer.dim_z,
                epoch + 1,
                planned
            ));
        }
        bar.set_position(b as u64 + 1);
        bar.set_message(format!("{loss:.4}"));
    })?;
    bar.finish_and_clear();
    for s in &t.sidecar.stats {
        println!(
            "dz {}: epoch {}: train loss {:.4}, held-out reconstruction {:.2} mm per vertex",
            cfg.hposer.dim_z,
            s.epoch + 1,
            s.train_loss,
            s.val_vertex_mm
        );
    }
    let q = &t.quality.naturalness;
    for (what, r) in [
        ("random latent samples", &q.latent_samples),
        ("random θp (corpus spread)", &q.random_theta),
        ("the corpus", &q.corpus),
        ("the reconstructed corpus", &q.reconstructed),
    ] {
        println!(
            "dz {}: {what}: {:.1} % of poses and {:.1} % of joints within the joint ranges, {:.2}° beyond them per joint",
            cfg.hposer.dim_z,
            100.0 * r.poses,
            100.0 * r.joints,
            r.excess_deg
        );
    }
    for (what, mm) in &t.quality.reconstruction_mm {
        println!(
            "dz {}: reconstruction of {what}: {mm:.2} mm per vertex",
            cfg.hposer.dim_z
        );
    }
    println!(
        "checkpoint: {}/{{{}, {}}} and quality.json",
        out.display(),
        hposer::train::WEIGHTS,
        hposer::train::SIDECAR
    );
    Ok(t.val_vertex_mm())
}
