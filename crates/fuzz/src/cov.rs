//! `tpgp-cov-fuzz`: one of `tpgp-fuzz`'s targets under libFuzzer, coverage-guided. Built
//! only with the `coverage` feature by `cargo xtask fuzz --coverage` (a nightly toolchain,
//! SanitizerCoverage on every Rust crate), and started by `tpgp-fuzz --coverage`, which
//! names the target in `TPGP_FUZZ_TARGET` and the HDF5 probe child in `TPGP_H5_PROBE`,
//! and passes libFuzzer's own arguments (corpus folders, `-runs`, `-max_total_time`, …).
//!
//! Each input goes through the same read as in `tpgp-fuzz`: written to a file, read by the
//! entry point the `tpgp` binary calls. An error is the expected answer to a damaged
//! file; a panic aborts (libFuzzer saves the input as a crash), as does an input slower
//! than libFuzzer's `-timeout`.

#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::Duration;

struct State {
    target: fuzz::Target,
    file: PathBuf,
    _dir: tempfile::TempDir,
}

static STATE: OnceLock<State> = OnceLock::new();

fn fail(msg: String) -> ! {
    eprintln!("tpgp-cov-fuzz: {msg}");
    std::process::exit(2)
}

fn init() {
    // The probe child is the uninstrumented `tpgp-h5-probe` of a normal build (this
    // binary loads libtorch, a third of a second a start); `tpgp-fuzz` names it.
    let probe = std::env::var_os("TPGP_H5_PROBE")
        .map(PathBuf::from)
        .unwrap_or_else(|| fail("set TPGP_H5_PROBE to the tpgp-h5-probe binary".into()));
    if !probe.is_file() {
        fail(format!("{} is missing (TPGP_H5_PROBE)", probe.display()));
    }
    util::h5::isolate_foreign_reads(probe);
    util::h5::limit_probe_time(Duration::from_secs(2));
    let name = std::env::var("TPGP_FUZZ_TARGET")
        .unwrap_or_else(|_| fail("set TPGP_FUZZ_TARGET to a target's name".into()));
    let targets = fuzz::targets(None).unwrap_or_else(|e| fail(format!("{e:#}")));
    let names: Vec<&str> = targets.iter().map(|t| t.name).collect();
    let names = names.join(", ");
    let Some(target) = targets.into_iter().find(|t| t.name == name) else {
        fail(format!("no target `{name}` (targets: {names})"))
    };
    let dir = tempfile::tempdir().unwrap_or_else(|e| fail(format!("a scratch folder: {e}")));
    let file = dir.path().join(target.file);
    let _ = STATE.set(State {
        target,
        file,
        _dir: dir,
    });
}

libfuzzer_sys::fuzz_target!(init: init(), |data: &[u8]| {
    let Some(s) = STATE.get() else {
        fail("not initialised".into())
    };
    if std::fs::write(&s.file, data).is_ok() {
        let _ = (s.target.read)(&s.file);
    }
});
