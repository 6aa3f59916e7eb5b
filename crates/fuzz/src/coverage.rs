//! Coverage-guided runs under libFuzzer: `tpgp-fuzz --coverage` starts `tpgp-cov-fuzz`
//! (built by `cargo xtask fuzz --coverage` with a nightly toolchain and SanitizerCoverage)
//! once per target, and the MANO pickle importer's atheris harness
//! (`scripts/fuzz_mano_pkl.py`) when asked; each run grows a corpus folder that persists
//! between runs, and its libFuzzer statistics are read back for the report.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

/// One libFuzzer run's figures, from its final statistics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CovReport {
    /// Inputs executed (`stat::number_of_executed_units`).
    pub execs: u64,
    /// Coverage counters hit (`cov:`: edges for Rust, bytecode branches for atheris).
    pub coverage: u64,
    /// libFuzzer's features (`ft:`: edges with hit-count buckets, compared values).
    pub features: u64,
    /// Inputs in the corpus at the end (`corp:`).
    pub corpus: u64,
    pub peak_rss_mb: u64,
    /// Seconds the run took.
    pub seconds: f64,
    /// Inputs libFuzzer saved as crashes, out-of-memory or timeouts during this run.
    pub findings: Vec<PathBuf>,
    /// The process ended as a finished run does (exit code 0).
    pub finished: bool,
}

/// Reads libFuzzer's output: the last status line's `cov:`, `ft:` and `corp:`, and the
/// `stat::` lines `-print_final_stats=1` adds.
pub fn parse(log: &str) -> CovReport {
    let mut r = CovReport::default();
    let after = |line: &str, key: &str| -> Option<u64> {
        let rest = &line[line.find(key)? + key.len()..];
        let digits: String = rest
            .trim_start()
            .chars()
            .take_while(char::is_ascii_digit)
            .collect();
        digits.parse().ok()
    };
    for line in log.lines() {
        if line.starts_with('#') && line.contains(" cov: ") {
            r.coverage = after(line, " cov:").unwrap_or(r.coverage);
            r.features = after(line, " ft:").unwrap_or(r.features);
            r.corpus = after(line, " corp:").unwrap_or(r.corpus);
        }
        if let Some(n) = line
            .strip_prefix("stat::number_of_executed_units:")
            .and_then(|s| s.trim().parse().ok())
        {
            r.execs = n;
        }
        if let Some(n) = line
            .strip_prefix("stat::peak_rss_mb:")
            .and_then(|s| s.trim().parse().ok())
        {
            r.peak_rss_mb = n;
        }
    }
    r
}

/// What libFuzzer names the inputs it saves.
const ARTIFACTS: [&str; 4] = ["crash-", "oom-", "timeout-", "leak-"];

fn artifacts(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| ARTIFACTS.iter().any(|a| n.starts_with(a)))
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// When a run stops.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Inputs.
    pub runs: u64,
    pub seconds: u64,
    /// An input slower than this is a finding.
    pub timeout_s: u64,
}

/// Runs `program` (a libFuzzer binary, or Python with the atheris harness, its arguments
/// already given) on `corpus` (grown in place) and `seeds` (read only) until a limit is
/// reached. Saved inputs go to `findings`; libFuzzer's whole output to `log`.
pub fn run(
    mut program: Command,
    [corpus, seeds, findings, log]: [&Path; 4],
    limits: Limits,
) -> std::io::Result<CovReport> {
    let Limits {
        runs,
        seconds,
        timeout_s,
    } = limits;
    for d in [corpus, findings] {
        std::fs::create_dir_all(d)?;
    }
    if let Some(parent) = log.parent() {
        std::fs::create_dir_all(parent)?;
    }
    let before = artifacts(findings);
    let mut prefix = findings.as_os_str().to_owned();
    prefix.push("/");
    let mut artifact = std::ffi::OsString::from("-artifact_prefix=");
    artifact.push(&prefix);
    program
        .arg(corpus)
        .arg(seeds)
        .arg(format!("-runs={runs}"))
        .arg(format!("-max_total_time={seconds}"))
        .arg(format!("-timeout={timeout_s}"))
        .arg("-rss_limit_mb=4096")
        .arg("-print_final_stats=1")
        .arg(artifact)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log)?);
    let t0 = Instant::now();
    let status = program.status()?;
    let text = String::from_utf8_lossy(&std::fs::read(log)?).into_owned();
    let mut r = parse(&text);
    r.seconds = t0.elapsed().as_secs_f64();
    r.finished = status.success();
    r.findings = artifacts(findings)
        .into_iter()
        .filter(|p| !before.contains(p))
        .collect();
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    // Lines of a real run's output (`cargo xtask fuzz --coverage`, target stl-ascii),
    // the NEW / REDUCE lines and the recommended dictionary left out.
    const LOG: &str = "\
INFO: Seed: 1120732666
INFO:        0 files found in results/fuzz/corpus/stl-ascii
INFO:        1 files found in /tmp/.tmptVjCRs/stl-ascii
#2	INITED cov: 412 ft: 413 corp: 1/17Kb exec/s: 0 rss: 163Mb
#65536	pulse  cov: 673 ft: 2248 corp: 229/1299Kb lim: 18193 exec/s: 2048 rss: 163Mb
#100000	DONE   cov: 673 ft: 2342 corp: 248/1243Kb lim: 18193 exec/s: 2222 rss: 163Mb
###### End of recommended dictionary. ######
Done 100000 runs in 45 second(s)
stat::number_of_executed_units: 100000
stat::average_exec_per_sec:     2222
stat::new_units_added:          1189
stat::slowest_unit_time_sec:    0
stat::peak_rss_mb:              163
";

    #[test]
    fn final_statistics_are_read_from_the_last_status_line_and_stat_lines() {
        let r = parse(LOG);
        assert_eq!(
            (r.execs, r.coverage, r.features, r.corpus, r.peak_rss_mb),
            (100000, 673, 2342, 248, 163)
        );
        assert_eq!(parse("no libFuzzer here"), CovReport::default());
    }
}
