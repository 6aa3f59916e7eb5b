//! `tpgp bench`: the performance report (every TPGP stage, whole trajectories at B = 1
//! and batched, the baselines, the physics and voxel metrics, a FLOP estimate).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::eval_cmd::{Inputs, Loaded};

#[derive(Args)]
pub struct BenchArgs {
    #[command(flatten)]
    inputs: Inputs,
    /// The large batch for the amortised figures.
    #[arg(long, default_value_t = 64)]
    batch: i64,
    /// Problems planned one at a time for the B = 1 figures (their mean is reported).
    #[arg(long, default_value_t = 4)]
    singles: usize,
    /// Seconds spent repeating each stage measurement (at least 3 repetitions).
    #[arg(long, default_value_t = 0.5)]
    budget: f64,
    /// Where report.md and report.json go.
    #[arg(long, default_value = "results/bench")]
    out: PathBuf,
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    if a.batch < 1 || a.singles < 1 || !(a.budget.is_finite() && a.budget >= 0.0) {
        anyhow::bail!("--batch and --singles must be ≥ 1 and --budget a non-negative number");
    }
    let Loaded {
        bench,
        cfg,
        device,
        model,
        prior,
        nets,
        ..
    } = {
        // Each learned method is timed when the refiners' folder holds its trained network.
        let dir = a.inputs.refiners()?;
        let learned: Vec<eval::Network> = eval::Network::ALL
            .into_iter()
            .filter(|&n| crate::refine_cmd::is_trained(&dir, n))
            .collect();
        a.inputs.load(true, &learned)?
    };
    let prior = prior.context("the benchmark needs the HPoser checkpoint")?;
    let samples = bench.samples_in(benchmark::Split::Test);
    let spec = eval::bench::BenchSpec {
        bench: &bench,
        model: &model,
        cfg: &cfg,
        prior: &prior,
        trained: nets.trained(),
        samples,
        batch: a.batch,
        singles: a.singles,
        budget_s: a.budget,
        cache: Some(&a.inputs.cache),
        device,
    };
    let report = eval::bench::run(&spec, &mut |e| {
        eprintln!(
            "{:<60} {:>10.3} ms  ({})",
            format!("{}: {}", e.group, e.name),
            e.median_s * 1e3,
            e.batch
        );
    })?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let md = report.markdown();
    let json = serde_json::to_string_pretty(&report)?;
    for (name, text) in [("report.md", &md), ("report.json", &json)] {
        let p = a.out.join(name);
        util::atomic::write_bytes(&p, text.as_bytes())?;
    }
    println!("{md}");
    println!("report: {}/report.md and report.json", a.out.display());
    Ok(())
}
