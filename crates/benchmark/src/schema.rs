//! The benchmark: objects, grasps turned into problems (noisy target, start pose,
//! ground-truth approach), splits by object, and the HPoser pose corpus.
//!
//! # HDF5 schema (`format = "tpgp-benchmark"`, `version = 1`)
//!
//! Poses are 51 values — translation (m), global orient (axis-angle), θp (45, flat-hand
//! convention) — of the hand model named in `hand_model`, in object coordinates (z up,
//! the object standing on the table top z = 0).
//!
//! | dataset | type | shape | meaning |
//! | --- | --- | --- | --- |
//! | `objects/name` | str | `[O]` | object names |
//! | `objects/source` | str | `[O]` | `procedural:{name}` or the mesh file read |
//! | `objects/split` | str | `[O]` | `train`, `val` or `test` |
//! | `objects/offset` | f64 | `[O, 3]` | translation added to the source's vertices |
//! | `objects/candidates` | u32 | `[O]` | candidates the synthesiser optimised |
//! | `objects/accepted` | u32 | `[O]` | candidates that passed every check |
//! | `meshes/{name}/vertices` | f64 | `[V, 3]` | the placed mesh, metres |
//! | `meshes/{name}/faces` | u32 | `[F, 3]` | counter-clockwise outside |
//! | `samples/object` | u32 | `[N]` | index into `objects` |
//! | `samples/grasp_type` | str | `[N]` | `power`, `precision`, `lateral` or `recorded` (GRAB, ContactPose) |
//! | `samples/gt` | f64 | `[N, 51]` | the physically valid grasp |
//! | `samples/target` | f64 | `[N, 51]` | the noisy input target |
//! | `samples/start` | f64 | `[N, 51]` | the start pose |
//! | `samples/approach` | f64 | `[N, F + 1, 51]` | ground-truth approach at `fps` |
//! | `samples/approach_frames` | u32 | `[N]` | frames of each approach (recorded data differ; the rest repeats the last); absent = all F + 1 |
//! | `samples/gpv_cm3`, `samples/max_depth_mm`, `samples/lift_cm` | f64 | `[N]` | measured on `gt` |
//! | `corpus/hand_pose` | f64 | `[M, 45]` | HPoser poses, 21 per plausible grasp of train/val objects (`synth.corpus`: scaled from the flat hand, or a reach's pre-shaping) |
//! | `corpus/object` | u32 | `[M]` | their object |
//!
//! Root attributes: `format`, `version`, `hand_model`, `seed`, `fps`, `config` (the
//! TOML it was made with).
//!
//! ```python
//! import h5py; f = h5py.File("synthetic.h5"); f["samples/target"].shape  # (N, 51)
//! ```

use std::path::Path;

use mesh::TriMesh;
use util::h5::Reader;

use crate::motion::{self, DIM, Pose51};
use crate::{BenchmarkError, err};

pub const FORMAT: &str = "tpgp-benchmark";
pub const VERSION: u64 = 2;

/// The kind of grasp a synthesised sample holds (what touches the object).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub enum GraspType {
    /// Palm and fingers on the object.
    Power,
    /// Fingertips opposing the thumb; the palm off the object.
    Precision,
    /// Lateral (key) pinch: the thumb tip against the radial side of the index finger's
    /// middle phalanx, the other fingers tucked.
    Lateral,
}

impl GraspType {
    pub fn name(self) -> &'static str {
        match self {
            GraspType::Power => "power",
            GraspType::Precision => "precision",
            GraspType::Lateral => "lateral",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "power" => Some(GraspType::Power),
            "precision" => Some(GraspType::Precision),
            "lateral" => Some(GraspType::Lateral),
            _ => None,
        }
    }
}

/// Which part of the benchmark an object belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "train" => Some(Split::Train),
            "val" => Some(Split::Val),
            "test" => Some(Split::Test),
            _ => None,
        }
    }
}

/// Splits by object: objects ordered by a hash of their name (not the seed, so a split
/// is the same for every seed), then the first 60 % train, the next 20 % val, the rest
/// test — at least one test object once there are three.
pub fn splits(names: &[String]) -> Vec<Split> {
    let mut order: Vec<usize> = (0..names.len()).collect();
    order.sort_by_key(|&i| (util::hash_str(&names[i]), i));
    let n = names.len();
    let test = if n >= 3 {
        (n as f64 * 0.2).round().max(1.0) as usize
    } else {
        0
    };
    let val = if n >= 3 {
        (n as f64 * 0.2).round().max(1.0) as usize
    } else {
        0
    };
    let mut out = vec![Split::Train; n];
    for (rank, &i) in order.iter().enumerate() {
        out[i] = if rank >= n - test {
            Split::Test
        } else if rank >= n - test - val {
            Split::Val
        } else {
            Split::Train
        };
    }
    out
}

/// One object of the benchmark.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchObject {
    pub name: String,
    pub source: String,
    /// The procedural family; empty for meshes read from files and recorded datasets.
    pub family: String,
    pub split: Split,
    pub offset: [f64; 3],
    pub mesh: TriMesh,
    pub candidates: usize,
    pub accepted: usize,
}

/// One problem: reach the target grasp from the start pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub object: usize,
    /// The synthesiser's grasp type; `None` for a grasp recorded in a dataset.
    pub kind: Option<GraspType>,
    pub gt: Pose51,
    pub target: Pose51,
    pub start: Pose51,
    pub approach: Vec<Pose51>,
    pub gpv_cm3: f64,
    pub max_depth_mm: f64,
    pub lift_cm: f64,
}

/// The whole benchmark, in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Benchmark {
    pub hand_model: String,
    pub seed: u64,
    pub fps: f64,
    pub config: String,
    pub objects: Vec<BenchObject>,
    pub samples: Vec<Sample>,
    pub corpus: Vec<[f64; 45]>,
    pub corpus_object: Vec<u32>,
}

impl Benchmark {
    /// The smallest benchmark [`Benchmark::load`] accepts: one 5 cm cube (test split),
    /// one power-grasp sample whose poses are all 0.01 with a four-frame approach, one
    /// corpus pose. For tests and the fuzzer's seed.
    pub fn minimal() -> Self {
        let pose = [0.01; DIM];
        Self {
            hand_model: "open-hand".into(),
            seed: 3,
            fps: 30.0,
            config: tpgp_config::Config::default().to_toml_string(),
            objects: vec![BenchObject {
                name: "cube".into(),
                source: "test".into(),
                family: "cube".into(),
                split: Split::Test,
                offset: [0.0; 3],
                mesh: mesh::primitives::cuboid([-0.025, -0.025, 0.0], [0.025, 0.025, 0.05]),
                candidates: 2,
                accepted: 1,
            }],
            samples: vec![Sample {
                object: 0,
                kind: Some(GraspType::Power),
                gt: pose,
                target: pose,
                start: pose,
                approach: vec![pose; 4],
                gpv_cm3: 0.0,
                max_depth_mm: 0.0,
                lift_cm: 20.0,
            }],
            corpus: vec![[0.0; 45]],
            corpus_object: vec![0],
        }
    }

    /// The input target of sample `i` for evaluation seed `seed`: the stored one for the
    /// benchmark's own seed, otherwise the ground truth with a fresh draw of the same
    /// noise model (seeded by `seed`, the object's name and `i`), so repeated seeds are
    /// independent problems, not copies.
    pub fn target_for_seed(&self, i: usize, seed: u64, cfg: &tpgp_config::DataConfig) -> Pose51 {
        let s = &self.samples[i];
        if seed == self.seed {
            return s.target;
        }
        let name = &self.objects[s.object].name;
        let mut rng = util::SplitMix(
            seed ^ util::hash_str(name).rotate_left(7)
                ^ (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        motion::noisy(&s.gt, cfg, &mut rng)
    }

    /// Indices of the samples whose object is in `split`.
    pub fn samples_in(&self, split: Split) -> Vec<usize> {
        (0..self.samples.len())
            .filter(|&i| self.objects[self.samples[i].object].split == split)
            .collect()
    }

    /// Writes the benchmark (atomically).
    pub fn save(&self, path: &Path) -> Result<(), BenchmarkError> {
        let n = self.samples.len();
        let frames = self
            .samples
            .iter()
            .map(|s| s.approach.len())
            .max()
            .unwrap_or(0);
        if self.samples.iter().any(|s| s.approach.is_empty()) {
            return Err(err(path, "a sample has an empty approach"));
        }
        util::h5::write(path, |w| {
            let f = w.file;
            f.create_group("objects")?;
            f.create_group("meshes")?;
            f.create_group("samples")?;
            f.create_group("corpus")?;
            let o = &self.objects;
            w.strings(
                "objects/name",
                &o.iter().map(|x| x.name.clone()).collect::<Vec<_>>(),
            )?;
            w.strings(
                "objects/source",
                &o.iter().map(|x| x.source.clone()).collect::<Vec<_>>(),
            )?;
            w.strings(
                "objects/family",
                &o.iter().map(|x| x.family.clone()).collect::<Vec<_>>(),
            )?;
            w.strings(
                "objects/split",
                &o.iter()
                    .map(|x| x.split.name().to_owned())
                    .collect::<Vec<_>>(),
            )?;
            w.f64s(
                "objects/offset",
                &[o.len(), 3],
                &o.iter().flat_map(|x| x.offset).collect::<Vec<_>>(),
            )?;
            w.u32s(
                "objects/candidates",
                &[o.len()],
                &o.iter().map(|x| x.candidates as u32).collect::<Vec<_>>(),
            )?;
            w.u32s(
                "objects/accepted",
                &[o.len()],
                &o.iter().map(|x| x.accepted as u32).collect::<Vec<_>>(),
            )?;
            for x in o {
                f.create_group(&format!("meshes/{}", x.name))?;
                let v: Vec<f64> = x.mesh.vertices.iter().flatten().copied().collect();
                w.f64s(
                    &format!("meshes/{}/vertices", x.name),
                    &[x.mesh.vertices.len(), 3],
                    &v,
                )?;
                let fc: Vec<u32> = x.mesh.faces.iter().flatten().copied().collect();
                w.u32s(
                    &format!("meshes/{}/faces", x.name),
                    &[x.mesh.faces.len(), 3],
                    &fc,
                )?;
            }
            let s = &self.samples;
            w.u32s(
                "samples/object",
                &[n],
                &s.iter().map(|x| x.object as u32).collect::<Vec<_>>(),
            )?;
            w.strings(
                "samples/grasp_type",
                &s.iter()
                    .map(|x| x.kind.map_or("recorded", GraspType::name).to_owned())
                    .collect::<Vec<_>>(),
            )?;
            let poses = |get: fn(&Sample) -> &Pose51| -> Vec<f64> {
                s.iter().flat_map(|x| *get(x)).collect()
            };
            w.f64s("samples/gt", &[n, DIM], &poses(|x| &x.gt))?;
            w.f64s("samples/target", &[n, DIM], &poses(|x| &x.target))?;
            w.f64s("samples/start", &[n, DIM], &poses(|x| &x.start))?;
            // Shorter approaches repeat their last pose; `approach_frames` says how many
            // are real.
            let app: Vec<f64> = s
                .iter()
                .flat_map(|x| {
                    let last = x.approach[x.approach.len() - 1];
                    x.approach
                        .iter()
                        .copied()
                        .chain(std::iter::repeat_n(last, frames - x.approach.len()))
                        .flatten()
                })
                .collect();
            w.f64s("samples/approach", &[n, frames, DIM], &app)?;
            w.u32s(
                "samples/approach_frames",
                &[n],
                &s.iter()
                    .map(|x| x.approach.len() as u32)
                    .collect::<Vec<_>>(),
            )?;
            w.f64s(
                "samples/gpv_cm3",
                &[n],
                &s.iter().map(|x| x.gpv_cm3).collect::<Vec<_>>(),
            )?;
            w.f64s(
                "samples/max_depth_mm",
                &[n],
                &s.iter().map(|x| x.max_depth_mm).collect::<Vec<_>>(),
            )?;
            w.f64s(
                "samples/lift_cm",
                &[n],
                &s.iter().map(|x| x.lift_cm).collect::<Vec<_>>(),
            )?;
            let m = self.corpus.len();
            w.f64s(
                "corpus/hand_pose",
                &[m, 45],
                &self.corpus.iter().flatten().copied().collect::<Vec<_>>(),
            )?;
            w.u32s("corpus/object", &[m], &self.corpus_object)?;
            w.attr_str("format", FORMAT)?;
            w.attr_u64("version", VERSION)?;
            w.attr_str("hand_model", &self.hand_model)?;
            w.attr_u64("seed", self.seed)?;
            w.attr_f64("fps", self.fps)?;
            w.attr_str("config", &self.config)
        })?;
        Ok(())
    }

    /// Reads and checks a benchmark file; every missing, ill-shaped or inconsistent
    /// array is an error naming the file and the dataset.
    pub fn load(path: &Path) -> Result<Self, BenchmarkError> {
        let r = Reader::open(path)?;
        let format = r.attr_str("format").unwrap_or_default();
        if format != FORMAT {
            return Err(err(
                path,
                format!(
                    "attribute `format` is {format:?}, expected {FORMAT:?}: not a tpgp-rs benchmark (make one with `tpgp data synth`)"
                ),
            ));
        }
        let version = r.attr_u64("version")?;
        if version != VERSION {
            return Err(err(
                path,
                format!(
                    "benchmark version {version}; this build reads {VERSION} (make it again with `tpgp data synth`, or delete it and let `cargo xtask eval` do so)"
                ),
            ));
        }
        let names = r.strings("objects/name", None)?;
        let no = names.len();
        let sources = r.strings("objects/source", Some(no))?;
        let families = r.strings("objects/family", Some(no))?;
        let split_names = r.strings("objects/split", Some(no))?;
        let (offsets, _) = r.f64s("objects/offset", &[Some(no), Some(3)])?;
        let (cands, _) = r.u32s("objects/candidates", &[Some(no)])?;
        let (acc, _) = r.u32s("objects/accepted", &[Some(no)])?;
        let mut objects = Vec::with_capacity(no);
        for i in 0..no {
            let split = Split::parse(&split_names[i]).ok_or_else(|| {
                err(
                    path,
                    format!(
                        "objects/split[{i}] is {:?}, expected train, val or test",
                        split_names[i]
                    ),
                )
            })?;
            let (v, vs) = r.f64s(&format!("meshes/{}/vertices", names[i]), &[None, Some(3)])?;
            let (f, _) = r.u32s(&format!("meshes/{}/faces", names[i]), &[None, Some(3)])?;
            if let Some(bad) = f.iter().find(|&&x| x as usize >= vs[0]) {
                return Err(err(
                    path,
                    format!(
                        "meshes/{}/faces refers to vertex {bad} of {}",
                        names[i], vs[0]
                    ),
                ));
            }
            objects.push(BenchObject {
                name: names[i].clone(),
                source: sources[i].clone(),
                family: families[i].clone(),
                split,
                offset: [offsets[3 * i], offsets[3 * i + 1], offsets[3 * i + 2]],
                mesh: TriMesh::new(
                    v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
                    f.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
                ),
                candidates: cands[i] as usize,
                accepted: acc[i] as usize,
            });
        }
        let (obj, _) = r.u32s("samples/object", &[None])?;
        let n = obj.len();
        if let Some(bad) = obj.iter().find(|&&o| o as usize >= no) {
            return Err(err(
                path,
                format!("samples/object refers to object {bad} of {no}"),
            ));
        }
        let kinds = r.strings("samples/grasp_type", Some(n))?;
        let pose = |name: &str| -> Result<Vec<Pose51>, BenchmarkError> {
            let (v, _) = r.f64s(name, &[Some(n), Some(DIM)])?;
            Ok(v.chunks(DIM)
                .map(|c| std::array::from_fn(|k| c[k]))
                .collect())
        };
        let (gt, target, start) = (
            pose("samples/gt")?,
            pose("samples/target")?,
            pose("samples/start")?,
        );
        let (app, ashape) = r.f64s("samples/approach", &[Some(n), None, Some(DIM)])?;
        let frames = ashape[1];
        let lengths = if r.exists("samples/approach_frames") {
            let (l, _) = r.u32s("samples/approach_frames", &[Some(n)])?;
            if let Some(i) = l.iter().position(|&x| x == 0 || x as usize > frames) {
                return Err(err(
                    path,
                    format!(
                        "samples/approach_frames[{i}] is {}, expected 1..={frames}",
                        l[i]
                    ),
                ));
            }
            l.into_iter().map(|x| x as usize).collect()
        } else {
            vec![frames; n]
        };
        let scalar = |name: &str| r.f64s(name, &[Some(n)]).map(|x| x.0);
        let (gpv, depth, lift) = (
            scalar("samples/gpv_cm3")?,
            scalar("samples/max_depth_mm")?,
            scalar("samples/lift_cm")?,
        );
        let mut samples = Vec::with_capacity(n);
        for i in 0..n {
            let kind = match kinds[i].as_str() {
                "recorded" => None,
                k => Some(GraspType::parse(k).ok_or_else(|| {
                err(
                    path,
                    format!(
                        "samples/grasp_type[{i}] is {:?}, expected power, precision, lateral or recorded",
                        kinds[i]
                    ),
                )
            })?),
            };
            samples.push(Sample {
                object: obj[i] as usize,
                kind,
                gt: gt[i],
                target: target[i],
                start: start[i],
                approach: (0..lengths[i])
                    .map(|f| std::array::from_fn(|k| app[(i * frames + f) * DIM + k]))
                    .collect(),
                gpv_cm3: gpv[i],
                max_depth_mm: depth[i],
                lift_cm: lift[i],
            });
        }
        let (c, _) = r.f64s("corpus/hand_pose", &[None, Some(45)])?;
        let corpus: Vec<[f64; 45]> = c
            .chunks(45)
            .map(|x| std::array::from_fn(|k| x[k]))
            .collect();
        let (corpus_object, _) = r.u32s("corpus/object", &[Some(corpus.len())])?;
        let fps = r.attr_f64("fps")?;
        if !crate::is_frame_rate(fps) {
            return Err(err(
                path,
                format!(
                    "attribute `fps` is {fps}, expected 0 < fps ≤ {}",
                    crate::MAX_FPS
                ),
            ));
        }
        let b = Self {
            hand_model: r.attr_str("hand_model")?,
            seed: r.attr_u64("seed")?,
            fps,
            config: r.attr_str("config")?,
            objects,
            samples,
            corpus,
            corpus_object,
        };
        b.check_ranges().map_err(|m| err(path, m))?;
        Ok(b)
    }

    /// Every pose within the physical ranges a pose file must respect
    /// ([`mano::pose::Pose::validate`]): a value no synthesis makes is refused, naming
    /// the dataset, the sample and the frame.
    fn check_ranges(&self) -> Result<(), String> {
        let check = |p: &Pose51, what: String| mano::pose::Pose::from_flat(p).validate(&what);
        for (i, s) in self.samples.iter().enumerate() {
            check(&s.gt, format!("samples/gt[{i}]"))?;
            check(&s.target, format!("samples/target[{i}]"))?;
            check(&s.start, format!("samples/start[{i}]"))?;
            for (f, p) in s.approach.iter().enumerate() {
                check(p, format!("samples/approach[{i}] frame {f}"))?;
            }
        }
        for (i, c) in self.corpus.iter().enumerate() {
            let mut p = [0.0; DIM];
            p[6..].copy_from_slice(c);
            check(&p, format!("corpus/hand_pose[{i}]"))?;
        }
        Ok(())
    }
}
