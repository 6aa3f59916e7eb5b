//! The Node.js cross-checks' shared rule: run where `cargo xtask test` installed their npm
//! packages (`TPGP_NODE_PATH`), skip with a message elsewhere, and never skip when
//! `TPGP_REQUIRE_BROWSER_CHECKS` says they were installed.

use std::ffi::OsString;
use std::path::Path;
use std::process::Command;

/// The `node_modules` folder of the cross-checks, or `None` (and a message naming `what`
/// was skipped) when there is none. Panics when the checks are required but missing.
pub fn node_path(what: &str) -> Option<OsString> {
    let p = std::env::var_os("TPGP_NODE_PATH");
    if p.is_none() {
        assert!(
            std::env::var("TPGP_REQUIRE_BROWSER_CHECKS").is_err(),
            "TPGP_REQUIRE_BROWSER_CHECKS is set but TPGP_NODE_PATH is not"
        );
        eprintln!("skipped {what}: no TPGP_NODE_PATH (cargo xtask test installs it)");
    }
    p
}

/// Runs `node SCRIPT ARGS…` with `NODE_PATH`; panics unless it succeeds. Returns stdout.
pub fn run(node_path: &OsString, script: &Path, args: &[&Path], env: &[(&str, &str)]) -> String {
    let mut c = Command::new("node");
    c.arg(script).args(args).env("NODE_PATH", node_path);
    for (k, v) in env {
        c.env(k, v);
    }
    let out = c.output().expect("running node");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// The Khronos glTF validator (npm `gltf-validator`) on `glb`: asserts no errors and no
/// warnings; skipped as [`node_path`] says.
pub fn assert_valid_gltf(glb: &Path) {
    let Some(node_path) = node_path("the Khronos glTF validator") else {
        return;
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("js/validate.js");
    let text = run(&node_path, &script, &[glb], &[]);
    eprintln!("{text}");
    assert!(
        text.contains("\"errors\":0") && text.contains("\"warnings\":0"),
        "{text}"
    );
}
