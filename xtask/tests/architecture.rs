//! ARCHITECTURE.md's crate graph is the one the Cargo files declare: every workspace
//! crate is listed, with exactly its normal dependencies on other workspace crates.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

type Graph = BTreeMap<String, BTreeSet<String>>;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap()
}

/// The graph `cargo metadata` reports: workspace members → their non-dev dependencies
/// that are workspace members.
fn from_cargo() -> Graph {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(root())
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let packages = m["packages"].as_array().unwrap();
    let names: BTreeSet<String> = packages
        .iter()
        .map(|p| p["name"].as_str().unwrap().to_owned())
        .collect();
    packages
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["kind"].is_null() || d["kind"] == "build")
                .map(|d| d["name"].as_str().unwrap().to_owned())
                .filter(|n| names.contains(n))
                .collect();
            (p["name"].as_str().unwrap().to_owned(), deps)
        })
        .collect()
}

/// The table between the crate-graph markers of ARCHITECTURE.md.
fn from_doc() -> Graph {
    let text = std::fs::read_to_string(root().join("ARCHITECTURE.md")).unwrap();
    let begin = text
        .find("<!-- crate-graph:begin -->")
        .expect("begin marker");
    let end = text.find("<!-- crate-graph:end -->").expect("end marker");
    let names = |cell: &str| -> BTreeSet<String> {
        cell.split(',')
            .map(|c| c.trim().trim_matches('`').to_owned())
            .filter(|c| !c.is_empty() && c != "—")
            .collect()
    };
    text[begin..end]
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            let cells: Vec<&str> = l.trim_matches('|').split('|').collect();
            assert_eq!(cells.len(), 2, "a row of two cells: {l}");
            (
                cells[0].trim().trim_matches('`').to_owned(),
                names(cells[1]),
            )
        })
        .collect()
}

#[test]
fn architecture_md_lists_the_crates_and_edges_cargo_declares() {
    let (cargo, doc) = (from_cargo(), from_doc());
    let mut wrong = Vec::new();
    for (name, deps) in &cargo {
        match doc.get(name) {
            None => wrong.push(format!("`{name}` is missing from ARCHITECTURE.md")),
            Some(d) if d != deps => wrong.push(format!(
                "`{name}`: ARCHITECTURE.md says {d:?}, Cargo.toml says {deps:?}"
            )),
            _ => {}
        }
    }
    for name in doc.keys().filter(|n| !cargo.contains_key(*n)) {
        wrong.push(format!(
            "ARCHITECTURE.md lists `{name}`, which is not a workspace crate"
        ));
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn the_benchmark_crate_links_no_planner_physics_or_metrics() {
    let g = from_cargo();
    // Everything `benchmark` depends on, transitively.
    let mut seen = BTreeSet::new();
    let mut todo = vec!["benchmark".to_owned()];
    while let Some(c) = todo.pop() {
        for d in &g[&c] {
            if seen.insert(d.clone()) {
                todo.push(d.clone());
            }
        }
    }
    for banned in ["tpgp-opt", "baselines", "sim", "metrics", "judge", "hposer"] {
        assert!(!seen.contains(banned), "benchmark depends on {banned}");
    }
}
