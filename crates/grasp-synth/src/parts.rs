//! Finished objects kept on disk while a benchmark is synthesised, so that a killed run
//! resumes where it stopped: one JSON file per object, `{object}.json` in a parts folder,
//! written atomically when the object is done. Each file carries a key over everything
//! the object's result depends on (the format, the configuration, the hand model, the
//! object's name and mesh); a file whose key differs is synthesised again. The
//! ground-truth approaches are not stored: they are recomputed from the start and the
//! grasp, by the same function, so a resumed object is bit-identical to a fresh one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use benchmark::{DIM, GraspType, Object, motion};
use mano::HandModel;
use serde::{Deserialize, Serialize};
use tpgp_config::Config;

use crate::{Grasp, ObjectReport, SynthError};

/// Bumped whenever what a part holds, or what the synthesiser computes from the same
/// inputs, changes.
const FORMAT: u64 = 3;

#[derive(Serialize, Deserialize)]
struct PartGrasp {
    kind: String,
    pose: Vec<f64>,
    approach_dir: [f64; 3],
    start: Vec<f64>,
    gpv_cm3: f64,
    max_depth_mm: f64,
    lift_cm: f64,
}

#[derive(Serialize, Deserialize)]
struct Part {
    key: String,
    object: String,
    candidates: usize,
    accepted: Vec<PartGrasp>,
    rejected: BTreeMap<String, usize>,
    plausible: Vec<Vec<f64>>,
    seconds: f64,
    phases: [f64; 5],
}

/// The key of one object's part: the format, the whole configuration, the hand model
/// (name and rest vertices), the object (name and mesh) and the grasps kept per object
/// (where the synthesiser stops).
pub fn key(cfg: &Config, model: &HandModel, obj: &Object, per_object: usize) -> String {
    let mut h = util::Fnv::new();
    h.word(FORMAT);
    h.word(per_object as u64);
    h.bytes(cfg.to_toml_string().as_bytes());
    h.bytes(model.name.as_bytes());
    h.f64s(
        &model
            .v_template
            .iter()
            .flatten()
            .copied()
            .collect::<Vec<_>>(),
    );
    h.bytes(obj.name.as_bytes());
    h.word(sdf::mesh_hash(&obj.mesh));
    h.hex()
}

/// Where object `name`'s part lives in `dir`.
pub fn path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.json"))
}

/// Writes `report` as `obj`'s part in `dir` (created when missing).
pub fn save(dir: &Path, key: &str, report: &ObjectReport) -> Result<(), SynthError> {
    let file = path(dir, &report.object);
    let io = |e: String| SynthError::Input(format!("{}: {e}", file.display()));
    std::fs::create_dir_all(dir).map_err(|e| io(e.to_string()))?;
    let part = Part {
        key: key.to_owned(),
        object: report.object.clone(),
        candidates: report.candidates,
        accepted: report
            .accepted
            .iter()
            .map(|g| PartGrasp {
                kind: g.kind.name().to_owned(),
                pose: g.pose.to_vec(),
                approach_dir: g.approach_dir,
                start: g.start.to_vec(),
                gpv_cm3: g.gpv_cm3,
                max_depth_mm: g.max_depth_mm,
                lift_cm: g.lift_cm,
            })
            .collect(),
        rejected: report.rejected.clone(),
        plausible: report.plausible.iter().map(|p| p.to_vec()).collect(),
        seconds: report.seconds,
        phases: report.phases,
    };
    let text = serde_json::to_vec(&part).map_err(|e| io(e.to_string()))?;
    util::atomic::write_bytes(&file, &text).map_err(|e| io(e.message))
}

/// `obj`'s part in `dir` when there is one made with `key`; `None` when there is none,
/// it was made from other inputs, or it cannot be read (it is then made again and
/// replaced). The approaches are rebuilt with `reach` and `frames` frames.
pub fn load(
    dir: &Path,
    key: &str,
    obj: &Object,
    reach: &motion::Reach<'_>,
    frames: usize,
) -> Option<ObjectReport> {
    let bytes = std::fs::read(path(dir, &obj.name)).ok()?;
    let part = serde_json::from_slice::<Part>(&bytes).ok()?;
    if part.key != key || part.object != obj.name {
        return None;
    }
    let pose = |v: &[f64]| <[f64; DIM]>::try_from(v).ok();
    let centre = obj.centre();
    let accepted = part
        .accepted
        .iter()
        .map(|g| {
            let (p, start) = (pose(&g.pose)?, pose(&g.start)?);
            Some(Grasp {
                kind: GraspType::parse(&g.kind)?,
                pose: p,
                approach_dir: g.approach_dir,
                start,
                approach: reach.approach(&start, &p, frames, centre),
                gpv_cm3: g.gpv_cm3,
                max_depth_mm: g.max_depth_mm,
                lift_cm: g.lift_cm,
            })
        })
        .collect::<Option<Vec<_>>>()?;
    let plausible = part
        .plausible
        .iter()
        .map(|p| pose(p))
        .collect::<Option<Vec<_>>>()?;
    Some(ObjectReport {
        object: part.object,
        candidates: part.candidates,
        accepted,
        rejected: part.rejected,
        plausible,
        seconds: part.seconds,
        phases: part.phases,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_follows_the_inputs_of_an_object_and_nothing_else() {
        let cfg = Config::default();
        let model = mano::open_hand();
        let objs = benchmark::objects::named(0);
        let (a, b) = (&objs[0], &objs[1]);
        let k = key(&cfg, model, a, 24);
        assert_eq!(k, key(&cfg, model, &a.clone(), 24));
        assert_ne!(k, key(&cfg, model, b, 24));
        // Where the synthesiser stops depends on the grasps kept per object.
        assert_ne!(k, key(&cfg, model, a, 32));
        let mut seed = cfg.clone();
        seed.seed += 1;
        assert_ne!(k, key(&seed, model, a, 24));
        let mut iters = cfg.clone();
        iters.synth.iterations += 1;
        assert_ne!(k, key(&iters, model, a, 24));
        let mut moved = a.clone();
        moved.mesh.vertices[0][2] += 1e-9;
        assert_ne!(k, key(&cfg, model, &moved, 24));
        let mut renamed = a.clone();
        renamed.name.push('x');
        assert_ne!(k, key(&cfg, model, &renamed, 24));
        // The split is not an input of synthesis.
        let mut other = a.clone();
        other.split = if a.split == benchmark::Split::Test {
            benchmark::Split::Train
        } else {
            benchmark::Split::Test
        };
        assert_eq!(k, key(&cfg, model, &other, 24));
    }
}
