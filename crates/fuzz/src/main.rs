//! `tpgp-fuzz`: runs every fuzz target (or those named) and prints a table; exits
//! non-zero when anything was found. `cargo xtask fuzz` builds and runs it; with
//! `--coverage`, each target runs under libFuzzer instead (`cargo xtask fuzz --coverage`).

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
    /// Coverage-guided instead: run this libFuzzer build of the targets
    /// (`tpgp-cov-fuzz`, made by `cargo xtask fuzz --coverage`) per target, for
    /// `--execs` inputs or `--seconds`, whichever first.
    #[arg(long, value_name = "TPGP_COV_FUZZ")]
    coverage: Option<PathBuf>,
    /// With --coverage: seconds per target.
    #[arg(long, default_value_t = 60)]
    seconds: u64,
    /// With --coverage: the corpus folders (one per target), grown from run to run.
    #[arg(long, default_value = "results/fuzz/corpus")]
    corpus: PathBuf,
    /// With --coverage: also run this atheris harness of the MANO pickle importer
    /// (`scripts/fuzz_mano_pkl.py`) as target `mano-pkl`, with $TPGP_PYTHON.
    #[arg(long, value_name = "SCRIPT")]
    python_fuzzer: Option<PathBuf>,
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
    // The inputs are kilobytes, read in milliseconds: a child still reading after 2 s is
    // in one of libhdf5's endless loops, refused as such (the default waits 20 s).
    util::h5::limit_probe_time(Duration::from_secs(2));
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
    let python = a.coverage.is_some() && a.python_fuzzer.is_some();
    if let Some(bad) = a
        .targets
        .iter()
        .find(|t| !(all.iter().any(|x| x.name == *t) || python && *t == "mano-pkl"))
    {
        let mut names: Vec<&str> = all.iter().map(|t| t.name).collect();
        if python {
            names.push("mano-pkl");
        }
        anyhow::bail!("no target `{bad}` (targets: {})", names.join(", "));
    }
    if let Some(cov) = &a.coverage {
        return coverage(&a, &all, cov);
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

fn write_seeds(t: &fuzz::Target, dir: &std::path::Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    for (k, seed) in t.seeds.iter().enumerate() {
        std::fs::write(dir.join(format!("seed-{k}-{}", t.file)), seed)?;
    }
    Ok(())
}

/// Every chosen target under libFuzzer, one after another; a table of the runs.
fn coverage(a: &Args, all: &[fuzz::Target], cov: &std::path::Path) -> anyhow::Result<bool> {
    use anyhow::Context;
    use std::process::Command;
    let cov = std::fs::canonicalize(cov).with_context(|| format!("{}", cov.display()))?;
    let probe = std::env::current_exe()?.with_file_name("tpgp-h5-probe");
    anyhow::ensure!(
        probe.is_file(),
        "{} is missing (cargo build --release -p fuzz --bins)",
        probe.display()
    );
    let chosen = |name: &str| a.targets.is_empty() || a.targets.iter().any(|n| n == name);
    let scratch = tempfile::tempdir()?;
    let logs = a.findings.join("logs");
    println!(
        "| target | seeds | execs | seconds | execs/s | coverage | features | corpus | peak RSS (MB) | findings |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let (mut total, mut found) = (0u64, 0usize);
    let mut jobs: Vec<(String, usize, Command)> = Vec::new();
    for t in all.iter().filter(|t| chosen(t.name)) {
        write_seeds(t, &scratch.path().join(t.name))?;
        let mut c = Command::new(&cov);
        c.env("TPGP_FUZZ_TARGET", t.name)
            .env("TPGP_H5_PROBE", &probe);
        jobs.push((t.name.to_owned(), t.seeds.len(), c));
    }
    if let Some(script) = a.python_fuzzer.as_ref().filter(|_| chosen("mano-pkl")) {
        let py = std::env::var("TPGP_PYTHON").unwrap_or_else(|_| "python3".into());
        let seeds = scratch.path().join("mano-pkl");
        let st = Command::new(&py)
            .arg(script)
            .arg("--write-seeds")
            .arg(&seeds)
            .status()
            .with_context(|| format!("running {py} {}", script.display()))?;
        anyhow::ensure!(
            st.success(),
            "{} --write-seeds failed ({st})",
            script.display()
        );
        let n = std::fs::read_dir(&seeds)?.count();
        let mut c = Command::new(&py);
        c.arg(script);
        jobs.push(("mano-pkl".into(), n, c));
    }
    for (name, seeds, c) in jobs {
        let r = fuzz::coverage::run(
            c,
            [
                &a.corpus.join(&name),
                &scratch.path().join(&name),
                &a.findings.join(format!("coverage-{name}")),
                &logs.join(format!("{name}.log")),
            ],
            fuzz::coverage::Limits {
                runs: a.execs,
                seconds: a.seconds,
                timeout_s: a.slow_s.ceil() as u64,
            },
        )?;
        let failed = r.findings.is_empty() && !r.finished;
        println!(
            "| {name} | {seeds} | {} | {:.0} | {:.0} | {} | {} | {} | {} | {} |",
            r.execs,
            r.seconds,
            r.execs as f64 / r.seconds.max(1e-9),
            r.coverage,
            r.features,
            r.corpus,
            r.peak_rss_mb,
            r.findings.len()
        );
        for f in &r.findings {
            eprintln!("  finding: {}", f.display());
        }
        if failed {
            eprintln!(
                "  {name}: the fuzzer stopped without finishing; see {}",
                logs.join(format!("{name}.log")).display()
            );
        }
        total += r.execs;
        found += r.findings.len() + usize::from(failed);
    }
    println!("\n{total} executions, {found} findings (coverage-guided)");
    Ok(found == 0)
}
