//! `cargo xtask fuzz`: the mutation fuzzer (`tpgp-fuzz`, a stable release build), or with
//! `--coverage` the same targets under libFuzzer: `tpgp-cov-fuzz` built by a nightly
//! toolchain with SanitizerCoverage into `target/fuzz-cov` (under `CARGO_TARGET_DIR` when set), and the MANO pickle
//! importer's atheris harness.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::{cargo, deps, status, target_dir};

/// What `cargo fuzz` gives every crate (inline 8-bit counters, PC table, comparison
/// tracing, stack depth), plus debug assertions and overflow checks, so arithmetic that
/// would wrap silently in a release build is a panic, and so a finding.
const RUSTFLAGS: &str = "-Cpasses=sancov-module \
    -Cllvm-args=-sanitizer-coverage-level=4 \
    -Cllvm-args=-sanitizer-coverage-inline-8bit-counters \
    -Cllvm-args=-sanitizer-coverage-pc-table \
    -Cllvm-args=-sanitizer-coverage-trace-compares \
    -Cllvm-args=-sanitizer-coverage-stack-depth \
    -Cdebug-assertions -Coverflow-checks --cfg fuzzing";
/// Named explicitly so that RUSTFLAGS reach only the target's code, not build scripts
/// and proc macros.
const TRIPLE: &str = "x86_64-unknown-linux-gnu";

pub fn run(env: &mut deps::Env, args: &[OsString]) -> Result<i32, String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let root = root.canonicalize().unwrap_or(root);
    // `tpgp-h5-probe` is the fast child for foreign HDF5 inputs in both modes.
    let built = status(cargo(
        env,
        ["build", "--quiet", "--release", "-p", "fuzz", "--bins"],
    ))?;
    if built != 0 {
        return Ok(built);
    }
    let coverage = args.iter().any(|a| a == "--coverage");
    let mut forwarded: Vec<OsString> = Vec::new();
    if coverage {
        deps::ensure_python_deps(env, true)?;
        deps::ensure_fuzz_python_deps(env, true)?;
        let bin = build_coverage(env, &root)?;
        forwarded.push("--coverage".into());
        forwarded.push(bin.into());
        if !args.iter().any(|a| a == "--python-fuzzer") {
            forwarded.push("--python-fuzzer".into());
            forwarded.push(root.join("scripts/fuzz_mano_pkl.py").into());
        }
    }
    forwarded.extend(args.iter().filter(|a| *a != "--coverage").cloned());
    let mut c = Command::new(target_dir(&root).join("release/tpgp-fuzz"));
    env.apply(&mut c);
    let ycb = root.join("../shared/data/ycb/lowpoly");
    let asks = |flag: &str| args.iter().any(|a| a == flag);
    if ycb.is_dir() && !asks("--meshes") && !asks("--help") {
        c.arg("--meshes").arg(&ycb);
    }
    c.args(forwarded);
    status(c)
}

/// Builds `tpgp-cov-fuzz` with the nightly toolchain (installing it through rustup when
/// missing) and returns its path.
fn build_coverage(env: &deps::Env, root: &Path) -> Result<PathBuf, String> {
    let has_nightly = Command::new("rustup")
        .args(["run", "nightly", "rustc", "--version"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_nightly {
        eprintln!("xtask: installing the nightly toolchain (rustup, minimal profile)");
        let st = Command::new("rustup")
            .args(["toolchain", "install", "nightly", "--profile", "minimal"])
            .status()
            .map_err(|e| format!("cannot run rustup ({e}); install a nightly Rust toolchain"))?;
        if !st.success() {
            return Err(format!("`rustup toolchain install nightly` failed ({st})"));
        }
    }
    let target_dir = target_dir(root).join("fuzz-cov");
    eprintln!(
        "xtask: building tpgp-cov-fuzz (nightly, SanitizerCoverage) into {}",
        target_dir.display()
    );
    let mut b = Command::new("rustup");
    b.args([
        "run",
        "nightly",
        "cargo",
        "build",
        "--release",
        "-p",
        "fuzz",
    ])
    .args(["--features", "coverage", "--bin", "tpgp-cov-fuzz"])
    .args(["--target", TRIPLE, "--target-dir"])
    .arg(&target_dir)
    .current_dir(root);
    env.apply(&mut b);
    b.env("RUSTFLAGS", RUSTFLAGS);
    let code = status(b)?;
    if code != 0 {
        return Err(format!("building tpgp-cov-fuzz failed (exit code {code})"));
    }
    Ok(target_dir.join(TRIPLE).join("release/tpgp-cov-fuzz"))
}
