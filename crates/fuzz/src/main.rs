//! `tpgp-fuzz`: runs every fuzz target (or those named) and prints a table; exits
//! non-zero when anything was found. `cargo xtask fuzz` builds and runs it.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;

#[derive(Parser)]
#[command(about = "Mutation-fuzz the project's file parsers and loaders")]
struct Args {
    /// Inputs per target.
    #[arg(long, default_value_t = 100_000)]
    execs: u64,
    /// Only these targets (comma-separated); default: all.
    #[arg(long, value_delimiter = ',')]
    targets: Vec<String>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A folder of real OBJ meshes to seed the OBJ target with (e.g. the YCB scans).
    #[arg(long)]
    meshes: Option<PathBuf>,
    /// Where inputs that panicked or ran slow are saved.
    #[arg(long, default_value = "results/fuzz/findings")]
    findings: PathBuf,
    /// An input slower than this many seconds is a finding.
    #[arg(long, default_value_t = 5.0)]
    slow_s: f64,
}

fn main() -> ExitCode {
    // Foreign HDF5 inputs are read first by `tpgp-h5-probe`, built beside this binary
    // (libhdf5 only, so it starts fast); without it, by this binary itself.
    if let Some(code) = util::h5::serve_probe() {
        return code;
    }
    if let Ok(exe) = std::env::current_exe() {
        let probe = exe.with_file_name("tpgp-h5-probe");
        util::h5::isolate_foreign_reads(if probe.is_file() { probe } else { exe });
    }
    match run(Args::parse()) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(a: Args) -> anyhow::Result<bool> {
    let all = fuzz::targets(a.meshes.as_deref())?;
    if let Some(bad) = a.targets.iter().find(|t| !all.iter().any(|x| x.name == *t)) {
        let names: Vec<&str> = all.iter().map(|t| t.name).collect();
        anyhow::bail!("no target `{bad}` (targets: {})", names.join(", "));
    }
    let scratch = tempfile::tempdir()?;
    println!(
        "| target | seeds | execs | accepted | rejected | outcomes | findings | slowest (ms) | execs/s |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let (mut total, mut found) = (0u64, 0usize);
    for t in all
        .iter()
        .filter(|t| a.targets.is_empty() || a.targets.iter().any(|n| n == t.name))
    {
        let r = fuzz::run(
            t,
            a.execs,
            a.seed,
            scratch.path(),
            &a.findings,
            Duration::from_secs_f64(a.slow_s),
        )?;
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {:.1} | {:.0} |",
            t.name,
            t.seeds.len(),
            r.execs,
            r.accepted,
            r.rejected,
            r.outcomes,
            r.findings.len(),
            r.slowest.as_secs_f64() * 1e3,
            r.execs as f64 / r.elapsed.as_secs_f64().max(1e-9)
        );
        for (f, what) in &r.findings {
            eprintln!("  finding: {} — {what}", f.display());
        }
        total += r.execs;
        found += r.findings.len();
    }
    println!("\n{total} executions, {found} findings");
    Ok(found == 0)
}
