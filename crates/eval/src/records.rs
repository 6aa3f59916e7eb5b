//! The result store: one JSON object per line per (method, sample), appended and flushed
//! as each finishes. A line cut short by a kill is dropped (and cut from the file) when
//! the store is opened again, so the run resumes cleanly.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::inputs::RunInputs;

/// One (method, sample) result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub method: String,
    pub sample: usize,
    /// The evaluation seed: which draw of the input target noise (the benchmark's own
    /// seed = its stored targets) and the seed of stochastic methods (CEM). Records
    /// written before seeds existed read as 0, the default benchmark's seed.
    #[serde(default)]
    pub seed: u64,
    pub object: String,
    /// The object's procedural family; empty for meshes from files, recorded datasets and
    /// records written before families existed.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub family: String,
    /// The ground-truth grasp's type (`power`, `precision`, `lateral`); empty for
    /// recorded datasets and records written before it was kept (a run fills those in
    /// from its benchmark before its tables, [`crate::fill_grasp_types`]).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub grasp: String,
    /// The lift test's verdict and reason.
    pub success: bool,
    pub outcome: String,
    pub tpv_cm3: f64,
    pub gpv_cm3: f64,
    /// GraspTTA's surface-voxel variants of TPV and GPV (`metrics`), cm³; absent in
    /// records written before they existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tpv_surface_cm3: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gpv_surface_cm3: Option<f64>,
    pub se_cm_s3: f64,
    /// SE over the first, middle and last third of the windows, and of the wrist
    /// keypoint alone, cm/s³; absent in records written before they were kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub se_thirds: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub se_wrist: Option<f64>,
    pub in_contact: bool,
    pub max_depth_mm: f64,
    /// Simulation displacement of the last pose (GraspTTA's 35 steps), cm.
    pub sd_cm: f64,
    /// Planning time per trajectory: the batch's time divided by its size.
    pub seconds: f64,
    pub batch: usize,
    /// Why the planner stopped (`converged`, `max-iterations`, `failed: …`, `-`).
    pub status: String,
    /// The lift test's approach timeline: when (fraction of the approach's duration)
    /// the hand first touched the object and with which part (`palm`, `thumb`, …), and
    /// when the object had first moved 1 cm. Absent when it did not happen, and in
    /// records written before they were kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub touch_at: Option<f64>,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub touch_part: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moved_at: Option<f64>,
    /// How far the plan's last frame puts the palm centre from the input target's and
    /// from the ground-truth grasp's, cm: what the target's refinement moved (JTO, a
    /// learned refiner) and where it ended. Absent for robot hands and in records
    /// written before they were kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_moved_cm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from_gt_cm: Option<f64>,
}

/// What a record says about a plan besides its scores.
pub struct Planned {
    pub method: String,
    pub sample: usize,
    pub seed: u64,
    pub object: String,
    pub family: String,
    pub grasp: String,
    pub seconds: f64,
    pub batch: usize,
    pub status: String,
    /// [`Record::target_moved_cm`] and [`Record::from_gt_cm`].
    pub target_moved_cm: Option<f64>,
    pub from_gt_cm: Option<f64>,
}

impl Record {
    /// The record of a plan and its scores; `touch_part` names the part of the hand the
    /// lift test's first touch was with (empty: no touch).
    pub fn of(p: Planned, sc: &judge::Scores, touch_part: String) -> Self {
        Self {
            method: p.method,
            sample: p.sample,
            seed: p.seed,
            object: p.object,
            family: p.family,
            grasp: p.grasp,
            success: sc.success,
            outcome: format!("{:?}", sc.outcome),
            tpv_cm3: sc.tpv_cm3,
            gpv_cm3: sc.gpv_cm3,
            tpv_surface_cm3: Some(sc.tpv_surface_cm3),
            gpv_surface_cm3: Some(sc.gpv_surface_cm3),
            se_cm_s3: sc.se_cm_s3,
            se_thirds: Some(sc.se_thirds),
            se_wrist: Some(sc.se_wrist),
            in_contact: sc.in_contact,
            max_depth_mm: sc.max_depth_mm,
            sd_cm: sc.sd_cm,
            seconds: p.seconds,
            batch: p.batch,
            status: p.status,
            touch_at: sc.first_touch.map(|t| t.0),
            touch_part,
            moved_at: sc.moved_at,
            target_moved_cm: p.target_moved_cm,
            from_gt_cm: p.from_gt_cm,
        }
    }
}

/// The store of a run: `records.jsonl` in the run's folder.
pub struct Store {
    path: PathBuf,
    pub records: Vec<Record>,
    /// Held by a store opened for writing: no second writer of the folder meanwhile.
    _lock: Option<util::lock::Lock>,
}

impl Store {
    pub const FILE: &'static str = "records.jsonl";

    /// Opens (or creates) the store in `dir` for writing, reading every complete record:
    /// the folder is locked while the store lives, so a second writer (another `tpgp
    /// eval --out` of the same folder) is refused instead of doubling records.
    pub fn open(dir: &Path) -> Result<Self, EvalError> {
        let ferr = |p: &Path, m: String| EvalError::File {
            path: p.to_owned(),
            message: m,
        };
        std::fs::create_dir_all(dir).map_err(|e| ferr(dir, format!("cannot create: {e}")))?;
        let lock = util::lock::Lock::acquire(dir).map_err(|e| ferr(&e.path, e.message))?;
        let mut store = Self::load(dir, true)?;
        store._lock = Some(lock);
        Ok(store)
    }

    /// Reads the store in `dir` without writing or locking it (tables, comparisons — also
    /// of a run still going): a last line cut short is left out, not cut from the file.
    pub fn read(dir: &Path) -> Result<Self, EvalError> {
        Self::load(dir, false)
    }

    fn load(dir: &Path, repair: bool) -> Result<Self, EvalError> {
        let ferr = |p: &Path, m: String| EvalError::File {
            path: p.to_owned(),
            message: m,
        };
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
            if repair && complete < text.len() {
                // A record cut short by a kill: drop it so the next append starts clean.
                let f = std::fs::OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .map_err(|e| ferr(&path, e.to_string()))?;
                f.set_len(complete as u64)
                    .map_err(|e| ferr(&path, e.to_string()))?;
            }
        }
        Ok(Self {
            path,
            records,
            _lock: None,
        })
    }

    /// The same records with the folder's lock released (for a finished writer).
    pub fn unlocked(mut self) -> Self {
        self._lock = None;
        self
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// (method, sample, seed) triples already done.
    pub fn done(&self) -> BTreeSet<(String, usize, u64)> {
        self.records
            .iter()
            .map(|r| (r.method.clone(), r.sample, r.seed))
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

/// `k/n` with 1 ≤ k ≤ n.
pub fn parse_shard(spec: &str) -> Result<(usize, usize), String> {
    let bad = || format!("--shard {spec:?}: expected k/n with 1 <= k <= n, e.g. 2/8");
    let (k, n) = spec.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if k == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

/// Merges the stores of `shards` into `out` (records already in `out` are kept; a
/// (method, sample, seed) present twice is taken once). Returns the number of records
/// added.
///
/// Shards must share their inputs ([`RunInputs`]: config, benchmark, hand model,
/// checkpoints, device), which `out` then takes; shards from before `inputs.json`
/// existed merge as before, but never together with shards that have one.
pub fn merge(shards: &[PathBuf], out: &Path) -> Result<usize, EvalError> {
    let mut stored = Vec::with_capacity(shards.len());
    for dir in shards {
        if !dir.join(Store::FILE).is_file() {
            return Err(EvalError::File {
                path: dir.clone(),
                message: format!("no {} here", Store::FILE),
            });
        }
        stored.push(RunInputs::read(dir)?);
    }
    if let (Some(with), Some(without)) = (
        stored.iter().position(Option::is_some),
        stored.iter().position(Option::is_none),
    ) {
        return Err(EvalError::File {
            path: shards[without].join(RunInputs::FILE),
            message: format!(
                "missing, while {} has one: this shard's inputs are unknown, so it is not \
                 merged with runs of known inputs",
                shards[with].display()
            ),
        });
    }
    let mut common: Option<(PathBuf, RunInputs)> = None;
    for (dir, p) in shards.iter().zip(stored) {
        let Some(p) = p else {
            continue;
        };
        match &mut common {
            None => common = Some((dir.clone(), p)),
            Some((first, c)) => {
                let diff = p.differences(c);
                if !diff.is_empty() {
                    return Err(EvalError::File {
                        path: dir.join(RunInputs::FILE),
                        message: format!(
                            "this shard was run with other inputs than {} ({})",
                            first.display(),
                            diff.join("; ")
                        ),
                    });
                }
                c.hposer.extend(p.hposer);
            }
        }
    }
    let mut dest = Store::open(out)?;
    if let Some((_, p)) = &common {
        p.check_or_write(out, !dest.records.is_empty())?;
    }
    let mut seen = dest.done();
    let mut added = 0;
    for dir in shards {
        let src = Store::read(dir)?;
        let new: Vec<Record> = src
            .records
            .into_iter()
            .filter(|r| seen.insert((r.method.clone(), r.sample, r.seed)))
            .collect();
        added += new.len();
        dest.append(&new)?;
    }
    Ok(added)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(method: &str, sample: usize) -> Record {
        Record {
            method: method.into(),
            sample,
            seed: 0,
            object: "ball".into(),
            family: String::new(),
            grasp: String::new(),
            success: sample.is_multiple_of(2),
            outcome: "Success".into(),
            tpv_cm3: 0.1,
            gpv_cm3: 0.2,
            tpv_surface_cm3: Some(0.3),
            gpv_surface_cm3: Some(0.4),
            se_cm_s3: 3.0,
            in_contact: true,
            max_depth_mm: 1.0,
            sd_cm: 0.5,
            seconds: 0.01,
            batch: 1,
            status: "-".into(),
            se_thirds: None,
            se_wrist: None,
            touch_at: None,
            touch_part: String::new(),
            moved_at: None,
            target_moved_cm: None,
            from_gt_cm: None,
        }
    }

    #[test]
    fn a_store_has_one_writer_and_any_number_of_readers() {
        let d = tempfile::tempdir().unwrap();
        let mut w = Store::open(d.path()).unwrap();
        w.append(&[rec("tpgp", 0)]).unwrap();
        let e = Store::open(d.path()).err().unwrap().to_string();
        assert!(e.contains("another process is writing"), "{e}");
        // A reader sees the complete records and leaves a half-written line alone.
        let path = d.path().join(Store::FILE);
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap();
        f.write_all(b"{\"method\":\"tp").unwrap();
        let len = std::fs::metadata(&path).unwrap().len();
        assert_eq!(Store::read(d.path()).unwrap().records.len(), 1);
        assert_eq!(std::fs::metadata(&path).unwrap().len(), len);
        drop(w);
        // The next writer cuts the broken line and carries on.
        let w = Store::open(d.path()).unwrap();
        assert_eq!(w.records.len(), 1);
        assert!(std::fs::metadata(&path).unwrap().len() < len);
    }

    #[test]
    fn shards_parse_and_merge_without_duplicates() {
        assert_eq!(parse_shard("2/8"), Ok((2, 8)));
        for bad in ["0/3", "4/3", "2", "a/b"] {
            assert!(parse_shard(bad).is_err(), "{bad}");
        }
        let d = tempfile::tempdir().unwrap();
        let (a, b, out) = (d.path().join("a"), d.path().join("b"), d.path().join("all"));
        Store::open(&a)
            .unwrap()
            .append(&[rec("tpgp", 0), rec("tpgp", 2)])
            .unwrap();
        Store::open(&b)
            .unwrap()
            .append(&[rec("tpgp", 1), rec("tpgp", 2)])
            .unwrap();
        assert_eq!(merge(&[a.clone(), b.clone()], &out).unwrap(), 3);
        let m = Store::read(&out).unwrap();
        let mut s: Vec<usize> = m.records.iter().map(|r| r.sample).collect();
        s.sort();
        assert_eq!(s, vec![0, 1, 2]);
        // Merging again adds nothing; another seed of a sample is a record of its own.
        assert_eq!(merge(&[a.clone(), b.clone()], &out).unwrap(), 0);
        let c = d.path().join("c");
        let mut other = rec("tpgp", 2);
        other.seed = 7;
        Store::open(&c).unwrap().append(&[other]).unwrap();
        assert_eq!(merge(&[c], &out).unwrap(), 1);
        // An old record without a seed reads as seed 0.
        let old = r#"{"method":"linear","sample":4,"object":"ball","success":true,"outcome":"Success","tpv_cm3":0.1,"gpv_cm3":0.2,"se_cm_s3":3.0,"in_contact":true,"max_depth_mm":1.0,"sd_cm":0.5,"seconds":0.0,"batch":1,"status":"-"}"#;
        let r: Record = serde_json::from_str(old).unwrap();
        assert_eq!(r.seed, 0);
        // A folder without records is an error naming it.
        let e = merge(&[d.path().join("nothing")], &out)
            .unwrap_err()
            .to_string();
        assert!(e.contains("nothing") && e.contains("records.jsonl"), "{e}");
    }
}
