//! The result store: one JSON object per line per (method, sample), appended and flushed
//! as each finishes. A line cut short by a kill is dropped (and cut from the file) when
//! the store is opened again, so the run resumes cleanly.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::EvalError;

/// One (method, sample) result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub method: String,
    pub sample: usize,
    pub object: String,
    /// The lift test's verdict and reason.
    pub success: bool,
    pub outcome: String,
    pub tpv_cm3: f64,
    pub gpv_cm3: f64,
    pub se_cm_s3: f64,
    pub in_contact: bool,
    pub max_depth_mm: f64,
    /// Simulation displacement of the last pose (GraspTTA's 35 steps), cm.
    pub sd_cm: f64,
    /// Planning time per trajectory: the batch's time divided by its size.
    pub seconds: f64,
    pub batch: usize,
    /// Why the planner stopped (`converged`, `max-iterations`, `failed: …`, `-`).
    pub status: String,
}

/// The store of a run: `records.jsonl` in the run's folder.
pub struct Store {
    path: PathBuf,
    pub records: Vec<Record>,
}

impl Store {
    pub const FILE: &'static str = "records.jsonl";

    /// Opens (or creates) the store in `dir`, reading every complete record.
    pub fn open(dir: &Path) -> Result<Self, EvalError> {
        let ferr = |p: &Path, m: String| EvalError::File {
            path: p.to_owned(),
            message: m,
        };
        std::fs::create_dir_all(dir).map_err(|e| ferr(dir, format!("cannot create: {e}")))?;
        let path = dir.join(Self::FILE);
        let mut records = Vec::new();
        if path.is_file() {
            let text = std::fs::read_to_string(&path).map_err(|e| ferr(&path, e.to_string()))?;
            let complete = text.rfind('\n').map_or(0, |i| i + 1);
            for (n, line) in text[..complete].lines().enumerate() {
                if line.trim().is_empty() {
                    continue;
                }
                let r: Record = serde_json::from_str(line)
                    .map_err(|e| ferr(&path, format!("line {}: {e}", n + 1)))?;
                records.push(r);
            }
            if complete < text.len() {
                // A record cut short by a kill: drop it so the next append starts clean.
                let f = std::fs::OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .map_err(|e| ferr(&path, e.to_string()))?;
                f.set_len(complete as u64)
                    .map_err(|e| ferr(&path, e.to_string()))?;
            }
        }
        Ok(Self { path, records })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// (method, sample) pairs already done.
    pub fn done(&self) -> BTreeSet<(String, usize)> {
        self.records
            .iter()
            .map(|r| (r.method.clone(), r.sample))
            .collect()
    }

    /// Appends records (each one line, written whole, then flushed).
    pub fn append(&mut self, new: &[Record]) -> Result<(), EvalError> {
        let ferr = |m: String| EvalError::File {
            path: self.path.clone(),
            message: m,
        };
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.path)
            .map_err(|e| ferr(e.to_string()))?;
        for r in new {
            let mut line = serde_json::to_string(r).map_err(|e| ferr(e.to_string()))?;
            line.push('\n');
            f.write_all(line.as_bytes())
                .map_err(|e| ferr(e.to_string()))?;
        }
        f.sync_data().map_err(|e| ferr(e.to_string()))?;
        self.records.extend_from_slice(new);
        Ok(())
    }
}
