//! `tpgp` — grasp-motion planning for MANO-style hands. A thin binary: each subcommand
//! parses its arguments and calls one library crate.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};

mod bench_cmd;
mod data_cmd;
mod dataset;
mod eval_cmd;
mod hand;
mod mesh_cmd;
mod plan_cmd;
mod refine_cmd;
mod sim_cmd;
mod train_cmd;

#[derive(Parser)]
#[command(
    name = "tpgp",
    version,
    about = "Temporal-parametric grasp-motion planning (TPGP) for MANO-style hands."
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Experiment configuration files.
    #[command(subcommand)]
    Config(ConfigCmd),
    /// Hand models: inspect, pose, export meshes, write model files.
    #[command(subcommand)]
    Hand(hand::HandCmd),
    /// Object meshes: validate, signed distances, overlap volumes, the procedural set.
    #[command(subcommand)]
    Mesh(mesh_cmd::MeshCmd),
    /// Benchmarks: synthesise grasps and problems, inspect benchmark files.
    #[command(subcommand)]
    Data(data_cmd::DataCmd),
    /// Physics evaluation: the lift test (GSR) and simulation displacement (SD).
    #[command(subcommand)]
    Sim(sim_cmd::SimCmd),
    /// Plan one grasping trajectory for your own object and grasp.
    Plan(plan_cmd::PlanArgs),
    /// Run methods on a benchmark (resumable) and write the paper's tables.
    Eval(eval_cmd::EvalArgs),
    /// Table III's ablation (TPGP × JTO × HPoser, CHOMP ± JTO, linear) and, with
    /// --dim-z 3,5,8,20, Table IV; trains missing HPoser checkpoints first.
    Ablate(eval_cmd::EvalArgs),
    /// Merge the records of shard runs (`eval --shard k/n`) and render their tables.
    Merge(eval_cmd::MergeArgs),
    /// Re-render the tables of a run from its stored records.
    Tables(eval_cmd::TablesArgs),
    /// One method of run A against one of run B (e.g. two configs) on their common
    /// (sample, seed) episodes: rows, verdicts, paired test.
    Compare(eval_cmd::CompareArgs),
    /// The performance report: TPGP per stage, whole trajectories at B = 1 and batched,
    /// CHOMP and CEM, the lift test, SD and TPV (results/bench/report.md, .json).
    Bench(bench_cmd::BenchArgs),
    /// Train the HPoser pose prior (checkpoints every epoch; resumes from --out).
    TrainHposer(train_cmd::TrainArgs),
    /// Train the learned baselines' networks — Table II's refiners (RefineNet, GraspTTA's
    /// ContactNet, ContactOpt's DeepContact; TOCH's last frame too) and Table I's GOAL (its
    /// MNet) and TOCH;
    /// reimplemented — on a benchmark's train split (checkpoints every epoch; resumes
    /// from --out). Also `train-baselines`.
    #[command(alias = "train-baselines")]
    TrainRefiners(refine_cmd::RefineArgs),
}

#[derive(Subcommand)]
enum ConfigCmd {
    /// Parse and validate a config; non-zero exit and the offending key on error.
    Check {
        /// TOML file, e.g. configs/paper.toml.
        file: PathBuf,
    },
    /// Print a config with every key resolved (defaults filled in).
    Show {
        /// TOML file; without it, the built-in paper defaults.
        file: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    // A child asked to read a foreign HDF5 file (util::h5::isolate_foreign_reads).
    if let Some(code) = util::h5::serve_probe() {
        return code;
    }
    tensors::tune_allocator();
    report_oversized_writes();
    if let Ok(exe) = std::env::current_exe() {
        util::h5::isolate_foreign_reads(exe);
    }
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A write past the file-size limit (`ulimit -f`) then fails with an error naming the
/// file (EFBIG), as a full disk does, instead of the kernel's SIGXFSZ killing the
/// process mid-record. A no-op outside Unix.
fn report_oversized_writes() {
    #[cfg(unix)]
    // SAFETY: installs the "ignore" disposition for one signal before any thread starts;
    // no handler code runs.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Config(ConfigCmd::Check { file }) => {
            let cfg = tpgp_config::Config::from_file(&file)?;
            println!(
                "{}: ok (T = {}, dz = {}, seed = {}, device = {})",
                file.display(),
                cfg.planner.frames,
                cfg.hposer.dim_z,
                cfg.seed,
                cfg.device
            );
        }
        Cmd::Config(ConfigCmd::Show { file }) => {
            let cfg = match &file {
                Some(f) => tpgp_config::Config::from_file(f)
                    .with_context(|| format!("loading {}", f.display()))?,
                None => tpgp_config::Config::default(),
            };
            print!("{}", cfg.to_toml_string());
        }
        Cmd::Hand(cmd) => hand::run(cmd)?,
        Cmd::Mesh(cmd) => mesh_cmd::run(cmd)?,
        Cmd::Sim(cmd) => sim_cmd::run(cmd)?,
        Cmd::Data(cmd) => data_cmd::run(cmd)?,
        Cmd::Eval(a) => eval_cmd::eval(a)?,
        Cmd::Plan(a) => plan_cmd::run(a)?,
        Cmd::Tables(a) => eval_cmd::tables(a)?,
        Cmd::Compare(a) => eval_cmd::compare(a)?,
        Cmd::Bench(a) => bench_cmd::run(a)?,
        Cmd::Merge(a) => eval_cmd::merge(a)?,
        Cmd::Ablate(a) => eval_cmd::ablate(a)?,
        Cmd::TrainHposer(a) => train_cmd::run(a)?,
        Cmd::TrainRefiners(a) => refine_cmd::run(a)?,
    }
    Ok(())
}
