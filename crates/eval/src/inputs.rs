//! What a run's records depend on besides (method, sample, seed): the config, the
//! benchmark's problems and meshes, the hand model, the HPoser weights and the device.
//! Kept as `inputs.json` beside `records.jsonl`; a run resumes only on the same
//! inputs, so records made under another config (or with another benchmark or
//! prior) never end up in one table with new ones.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use util::Fnv;

use crate::{EvalError, RunSpec};

/// The inputs of a run, as stored in `inputs.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInputs {
    /// The whole experiment config.
    pub config: Value,
    /// FNV-1a of the benchmark's samples (object, ground truth, target, start) and meshes.
    pub benchmark: String,
    /// The hand model's name and FNV-1a of its template and faces.
    pub hand_model: String,
    /// FNV-1a of each HPoser checkpoint's weights by use (`default`, `dz3`, …); a run
    /// may add checkpoints (a new `tpgp-dzN` method), never change one.
    pub hposer: BTreeMap<String, String>,
    /// FNV-1a of each trained refiner's weights by name (`refinenet`, `contactnet`); as with HPoser a
    /// run may add one, never change one. Absent in runs made before refiners existed.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub refiners: BTreeMap<String, String>,
    pub device: String,
}

fn hposer_hash(h: &hposer::Hposer) -> Result<String, EvalError> {
    weights_hash(h.named_tensors())
}

pub(crate) fn weights_hash(named: Vec<(String, tch::Tensor)>) -> Result<String, EvalError> {
    let mut f = Fnv::new();
    for (name, t) in named {
        f.bytes(name.as_bytes());
        let v = Vec::<f64>::try_from(t.flatten(0, -1).to_kind(tch::Kind::Double))?;
        f.f64s(&v);
    }
    Ok(f.hex())
}

impl RunInputs {
    pub const FILE: &'static str = "inputs.json";

    /// The inputs of `spec`.
    pub fn of(spec: &RunSpec<'_>) -> Result<Self, EvalError> {
        let config = serde_json::to_value(spec.cfg)
            .map_err(|e| EvalError::Input(format!("cannot serialise the config: {e}")))?;
        let mut b = Fnv::new();
        for o in &spec.bench.objects {
            b.bytes(o.name.as_bytes());
            b.f64s(&o.offset);
            b.f64s(o.mesh.vertices.as_flattened());
            b.u32s(o.mesh.faces.as_flattened());
        }
        for s in &spec.bench.samples {
            b.bytes(&(s.object as u64).to_le_bytes());
            b.f64s(&s.gt);
            b.f64s(&s.target);
            b.f64s(&s.start);
        }
        let mut m = Fnv::new();
        m.f64s(spec.model.v_template.as_flattened());
        m.u32s(spec.model.faces.as_flattened());
        let mut hposer = BTreeMap::new();
        if let Some(p) = spec.prior {
            hposer.insert("default".to_owned(), hposer_hash(p)?);
        }
        for (dz, p) in &spec.priors_by_dz {
            hposer.insert(format!("dz{dz}"), hposer_hash(p)?);
        }
        let mut refiners = BTreeMap::new();
        for (name, vars) in spec.trained.named() {
            refiners.insert(name.to_owned(), weights_hash(vars)?);
        }
        Ok(Self {
            config,
            benchmark: b.hex(),
            hand_model: format!("{} {}", spec.model.name, m.hex()),
            hposer,
            refiners,
            device: format!("{:?}", spec.device),
        })
    }

    /// Reads `dir`'s `inputs.json`, if any.
    pub fn read(dir: &Path) -> Result<Option<Self>, EvalError> {
        let path = dir.join(Self::FILE);
        if !path.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| EvalError::File {
            path: path.clone(),
            message: e.to_string(),
        })?;
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| EvalError::File {
                path,
                message: format!("not a run's inputs file: {e}"),
            })
    }

    /// Writes it to `dir` (whole, then renamed into place).
    pub fn write(&self, dir: &Path) -> Result<(), EvalError> {
        let path = dir.join(Self::FILE);
        let ferr = |m: String| EvalError::File {
            path: path.clone(),
            message: m,
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| ferr(e.to_string()))?;
        util::atomic::write_bytes(&path, (text + "\n").as_bytes()).map_err(|e| ferr(e.message))
    }

    /// What differs from `old` (config keys as `section.key: old → new`), ignoring
    /// checkpoints only one side has; empty when a run may resume on `old`.
    pub fn differences(&self, old: &Self) -> Vec<String> {
        let mut out = Vec::new();
        let (mut a, mut b) = (BTreeMap::new(), BTreeMap::new());
        flatten("", &old.config, &mut a);
        flatten("", &self.config, &mut b);
        for k in a.keys().chain(b.keys().filter(|k| !a.contains_key(*k))) {
            let (x, y) = (a.get(k), b.get(k));
            if x != y {
                let show = |v: Option<&String>| v.cloned().unwrap_or_else(|| "absent".into());
                out.push(format!("config {k}: {} → {}", show(x), show(y)));
            }
        }
        if self.benchmark != old.benchmark {
            out.push("the benchmark's problems or meshes".into());
        }
        if self.hand_model != old.hand_model {
            out.push(format!(
                "hand model {} → {}",
                old.hand_model, self.hand_model
            ));
        }
        for (k, v) in &self.hposer {
            if old.hposer.get(k).is_some_and(|o| o != v) {
                out.push(format!("HPoser checkpoint `{k}` (other weights)"));
            }
        }
        for (k, v) in &self.refiners {
            if old.refiners.get(k).is_some_and(|o| o != v) {
                out.push(format!("{k} checkpoint (other weights)"));
            }
        }
        if self.device != old.device {
            out.push(format!("device {} → {}", old.device, self.device));
        }
        out
    }

    /// Before a run appends to `dir`: a folder without records takes these inputs; one
    /// with records resumes only when nothing differs. The stored file gains any new
    /// HPoser checkpoints.
    pub fn check_or_write(&self, dir: &Path, has_records: bool) -> Result<(), EvalError> {
        let stored = Self::read(dir)?;
        let path = dir.join(Self::FILE);
        match stored {
            None if has_records => Err(EvalError::File {
                path,
                message: "missing, but the folder holds records (of an earlier build?): \
                          they may come from another config, benchmark or prior, so this run \
                          will not add to them; give another --out or remove records.jsonl"
                    .into(),
            }),
            Some(old) if has_records => {
                let diff = self.differences(&old);
                if !diff.is_empty() {
                    return Err(EvalError::File {
                        path,
                        message: format!(
                            "this folder's records were made with other inputs ({}); give \
                             another --out, or remove records.jsonl to start over",
                            diff.join("; ")
                        ),
                    });
                }
                // Rewritten only when a new checkpoint joins (a read-only resume writes
                // nothing here).
                let mut merged = old.clone();
                merged.hposer.extend(self.hposer.clone());
                merged.refiners.extend(self.refiners.clone());
                if merged == old {
                    return Ok(());
                }
                merged.write(dir)
            }
            _ => self.write(dir),
        }
    }
}

fn flatten(prefix: &str, v: &Value, out: &mut BTreeMap<String, String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        other => {
            out.insert(prefix.to_owned(), other.to_string());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(cfg: &tpgp_config::Config) -> RunInputs {
        RunInputs {
            config: serde_json::to_value(cfg).unwrap(),
            benchmark: "b".into(),
            hand_model: "open-hand h".into(),
            hposer: BTreeMap::from([("default".to_owned(), "w".to_owned())]),
            refiners: BTreeMap::new(),
            device: "Cpu".into(),
        }
    }

    #[test]
    fn differences_name_each_changed_input_and_allow_new_checkpoints() {
        let cfg = tpgp_config::Config::default();
        let a = inputs(&cfg);
        assert!(a.differences(&a).is_empty());
        let mut c2 = cfg.clone();
        c2.planner.lr = 0.05;
        c2.jto.omega[0] = 200.0;
        let mut b = inputs(&c2);
        b.benchmark = "other".into();
        b.hposer.insert("dz3".into(), "x".into());
        let d = b.differences(&a);
        assert_eq!(d.len(), 3, "{d:?}");
        assert!(
            d.iter().any(|x| x == "config planner.lr: 0.02 → 0.05"),
            "{d:?}"
        );
        assert!(
            d.iter().any(|x| x.starts_with("config jto.omega: [100.0,")),
            "{d:?}"
        );
        assert!(d.iter().any(|x| x.contains("benchmark")), "{d:?}");
        // A new checkpoint alone is no difference; another weight for a used one is.
        let mut e = inputs(&cfg);
        e.hposer.insert("dz3".into(), "x".into());
        assert!(e.differences(&a).is_empty());
        e.hposer.insert("default".into(), "v".into());
        assert_eq!(
            e.differences(&a),
            ["HPoser checkpoint `default` (other weights)"]
        );
    }

    #[test]
    fn a_folder_keeps_its_inputs_and_a_corrupt_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = tpgp_config::Config::default();
        let a = inputs(&cfg);
        a.check_or_write(dir.path(), false).unwrap();
        assert_eq!(RunInputs::read(dir.path()).unwrap(), Some(a.clone()));
        let mut with_dz = a.clone();
        with_dz.hposer.insert("dz8".into(), "y".into());
        with_dz.check_or_write(dir.path(), true).unwrap();
        assert_eq!(RunInputs::read(dir.path()).unwrap(), Some(with_dz));
        std::fs::write(dir.path().join(RunInputs::FILE), "{ not json").unwrap();
        let e = RunInputs::read(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains(RunInputs::FILE) && e.contains("inputs file"),
            "{e}"
        );
    }
}
