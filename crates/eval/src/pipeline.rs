//! The steps the main command chains on a fresh machine, as library calls: the default
//! benchmark made by the grasp synthesiser, and HPoser trained on a benchmark's pose
//! corpus (with its quality report). The binary only adds progress bars.

use std::path::Path;

use benchmark::{Benchmark, Object, Split};
use grasp_synth::ObjectReport;
use mano::HandModel;
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;

use crate::EvalError;

/// The two sizes of the procedural benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    /// What the main command makes: 3 objects per family (one per split).
    Default,
    /// 9 objects per family (3 test, 2 val, 4 train: of every four, the first is a
    /// test object, the second a validation object).
    Full,
}

impl Size {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "default" => Some(Self::Default),
            "full" => Some(Self::Full),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Default => "default",
            Self::Full => "full",
        }
    }

    /// Objects per procedural family.
    pub fn per_family(self) -> usize {
        match self {
            Self::Default => 3,
            Self::Full => 9,
        }
    }

    /// Samples kept per object (at most; diverse ones).
    pub fn grasps_per_object(self) -> usize {
        match self {
            Self::Default => 24,
            Self::Full => 32,
        }
    }
}

/// The objects `spec` names: `procedural` (the embedded families, `size.per_family()`
/// each, for `seed`) or a folder of meshes, placed on the table.
pub fn objects(spec: &str, seed: u64, size: Size) -> Result<Vec<Object>, EvalError> {
    Ok(if spec == "procedural" {
        benchmark::objects::procedural(seed, size.per_family())
    } else {
        benchmark::objects::from_dir(Path::new(spec))?
    })
}

/// Synthesises grasps on `objects` and assembles the benchmark (up to
/// `grasps_per_object` samples each), `workers.jobs` objects at once, resuming from
/// `workers.parts`; `progress(done, report)` as each object finishes. Returns the
/// benchmark and each object's report (what was rejected, and why).
pub fn synthesise_benchmark(
    model: &HandModel,
    cfg: &Config,
    objects: Vec<Object>,
    grasps_per_object: usize,
    workers: &grasp_synth::Workers,
    progress: impl FnMut(usize, &ObjectReport),
) -> Result<(Benchmark, Vec<ObjectReport>), EvalError> {
    Ok(grasp_synth::synthesise(
        model,
        cfg,
        objects,
        grasps_per_object,
        workers,
        progress,
    )?)
}

/// Writes `bench` to `out`, creating its folder.
pub fn save_benchmark(bench: &Benchmark, out: &Path) -> Result<(), EvalError> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| EvalError::File {
            path: dir.to_owned(),
            message: e.to_string(),
        })?;
    }
    Ok(bench.save(out)?)
}

/// What an HPoser is trained and measured on.
pub struct PriorData {
    /// The poses trained on, `[M, 45]`.
    pub corpus: Tensor,
    /// The poses validated on during training (the validation objects' corpus); `None`:
    /// a random `hposer.val_fraction` of the corpus.
    pub held_out: Option<Tensor>,
    /// Named pose sets whose reconstruction error is reported in `quality.json` (e.g. the
    /// test objects' ground-truth grasps and their noisy input targets).
    pub checks: Vec<(String, Tensor)>,
    /// One line saying what the corpus is (recorded in the checkpoint).
    pub data: String,
}

impl PriorData {
    /// A corpus alone: validated on a random share of itself, nothing else reported.
    pub fn corpus_only(corpus: Tensor, data: String) -> Self {
        Self {
            corpus,
            held_out: None,
            checks: Vec::new(),
            data,
        }
    }
}

fn poses(rows: &[[f64; 45]]) -> Tensor {
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    Tensor::from_slice(&flat).view([rows.len() as i64, 45])
}

/// The HPoser data of the benchmark at `path`: its train objects' corpus to train on,
/// its validation objects' corpus held out (where it has one; recorded datasets feed
/// only train objects into theirs), and its test samples' ground-truth grasps and noisy
/// targets to report the reconstruction of; refused when the benchmark was made with
/// another hand.
pub fn benchmark_prior_data(
    path: &Path,
    model: &HandModel,
    dataset: &str,
) -> Result<PriorData, EvalError> {
    let bench = Benchmark::load(path)?;
    if bench.hand_model != model.name {
        return Err(EvalError::File {
            path: path.to_owned(),
            message: format!(
                "its corpus was made with hand `{}`, not `{}`",
                bench.hand_model, model.name
            ),
        });
    }
    let split_of = |o: u32| bench.objects.get(o as usize).map(|o| o.split);
    let (mut train, mut val) = (Vec::new(), Vec::new());
    for (p, &o) in bench.corpus.iter().zip(&bench.corpus_object) {
        if split_of(o) == Some(Split::Val) {
            val.push(*p);
        } else {
            train.push(*p);
        }
    }
    if train.len() < 10 {
        // Too few train-object poses to train on: the whole corpus, validated at random.
        train.append(&mut val);
    }
    let test = bench.samples_in(Split::Test);
    let theta = |p: &[f64; 51]| -> [f64; 45] { std::array::from_fn(|k| p[6 + k]) };
    let mut checks = Vec::new();
    if !test.is_empty() {
        let gt: Vec<[f64; 45]> = test.iter().map(|&i| theta(&bench.samples[i].gt)).collect();
        let noisy: Vec<[f64; 45]> = test
            .iter()
            .map(|&i| theta(&bench.samples[i].target))
            .collect();
        checks.push(("test grasps (ground truth)".to_owned(), poses(&gt)));
        checks.push(("test targets (noisy input)".to_owned(), poses(&noisy)));
    }
    let held = (!val.is_empty()).then(|| poses(&val));
    Ok(PriorData {
        data: format!(
            "{dataset} corpus: {} poses of {} from {} (seed {}){}",
            train.len(),
            model.name,
            path.display(),
            bench.seed,
            if val.is_empty() {
                String::new()
            } else {
                format!(
                    ", validated on {} poses of its validation objects",
                    val.len()
                )
            }
        ),
        corpus: poses(&train),
        held_out: held,
        checks,
    })
}

/// What `quality.json` holds: the prior's naturalness ([`hposer::quality`]) and its
/// reconstruction error (mm per vertex) on the held-out poses and each check set.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Quality {
    #[serde(flatten)]
    pub naturalness: hposer::quality::Naturalness,
    pub reconstruction_mm: std::collections::BTreeMap<String, f64>,
}

/// A trained (or resumed) HPoser checkpoint with what was measured on it.
pub struct Trained {
    pub sidecar: hposer::train::Sidecar,
    pub quality: Quality,
}

impl Trained {
    /// The last epoch's held-out reconstruction error, mm per vertex.
    pub fn val_vertex_mm(&self) -> f64 {
        self.sidecar
            .stats
            .last()
            .map_or(f64::NAN, |s| s.val_vertex_mm)
    }
}

/// Trains (or resumes) one HPoser on `data` into `out` with `cfg.hposer`, then writes
/// what was measured on it to `out/quality.json`. `progress(epoch, batch, batches, loss)`.
pub fn train_hposer(
    cfg: &Config,
    model: &HandModel,
    data: &PriorData,
    out: &Path,
    progress: impl FnMut(usize, usize, usize, f64),
) -> Result<Trained, EvalError> {
    let layer = mano::HandLayer::new(model, Device::Cpu, Kind::Float, true)?;
    let spec = hposer::train::TrainSpec {
        cfg: &cfg.hposer,
        seed: cfg.seed,
        corpus: &data.corpus,
        held_out: data.held_out.as_ref(),
        data: data.data.clone(),
        out_dir: out.to_owned(),
        stop_after: None,
        joints: None,
    };
    let (prior, sidecar) = hposer::train::train(&spec, &layer, progress)?;
    let naturalness = hposer::quality::naturalness(&prior, model, &data.corpus, 2000, cfg.seed)?;
    let mut reconstruction_mm = std::collections::BTreeMap::new();
    let held = data
        .held_out
        .as_ref()
        .map(|h| ("validation objects (held out)".to_owned(), h));
    for (name, t) in held
        .into_iter()
        .chain(data.checks.iter().map(|(n, t)| (n.clone(), t)))
    {
        let mm = hposer::train::reconstruction_mm(&prior, &layer, &t.to_kind(Kind::Float))?;
        reconstruction_mm.insert(name, mm);
    }
    let quality = Quality {
        naturalness,
        reconstruction_mm,
    };
    let qp = out.join("quality.json");
    let text = serde_json::to_string_pretty(&quality).map_err(|e| EvalError::File {
        path: qp.clone(),
        message: e.to_string(),
    })?;
    util::atomic::write_bytes(&qp, text.as_bytes()).map_err(|e| EvalError::File {
        path: e.path,
        message: e.message,
    })?;
    Ok(Trained { sidecar, quality })
}

/// Fig. 4's curve: held-out error per latent size, as CSV and SVG text.
pub fn reconstruction_curve(curve: &[(f64, f64)], hand: &str) -> (String, String) {
    let mut csv = String::from("dim_z,val_vertex_mm\n");
    for (d, e) in curve {
        csv.push_str(&format!("{d},{e}\n"));
    }
    let svg = crate::figures::line_chart_svg(
        curve,
        &format!("HPoser reconstruction error vs latent size ({hand})"),
        "latent dimension dz",
        "held-out error (mm per vertex)",
    );
    (csv, svg)
}

/// What the learned refiners train on: each train and validation object's planner grid (one row
/// per object) and its ground-truth grasps.
pub struct RefinerData {
    pub field: sdf::GridSdf,
    pub train: refiners::train::Grasps,
    pub val: refiners::train::Grasps,
    pub data: String,
}

/// The learned refiners' data from the benchmark at `path`: the train objects' ground-truth
/// grasps to train on, the validation objects' to validate on (the test objects are
/// never seen); grids from `cache` (made there when missing). Refused when the benchmark
/// was made with another hand.
pub fn benchmark_refiner_data(
    path: &Path,
    model: &HandModel,
    cfg: &Config,
    cache: Option<&Path>,
) -> Result<RefinerData, EvalError> {
    let bench = Benchmark::load(path)?;
    if bench.hand_model != model.name {
        return Err(EvalError::File {
            path: path.to_owned(),
            message: format!(
                "its grasps were made with hand `{}`, not `{}`",
                bench.hand_model, model.name
            ),
        });
    }
    let mut rows: Vec<usize> = Vec::new();
    let (mut train, mut val) = (
        refiners::train::Grasps::default(),
        refiners::train::Grasps::default(),
    );
    for s in &bench.samples {
        let set = match bench.objects[s.object].split {
            Split::Train => &mut train,
            Split::Val => &mut val,
            Split::Test => continue,
        };
        let row = match rows.iter().position(|&o| o == s.object) {
            Some(r) => r,
            None => {
                rows.push(s.object);
                rows.len() - 1
            }
        };
        set.gt.push(s.gt);
        set.object.push(row);
        set.approach.push(s.approach.clone());
    }
    if train.gt.len() < 2 {
        return Err(EvalError::File {
            path: path.to_owned(),
            message: format!(
                "has {} grasps on train objects; the learned refiners need at least 2",
                train.gt.len()
            ),
        });
    }
    let grids = rows
        .iter()
        .map(|&o| {
            let obj = &bench.objects[o];
            sdf::grid::planner_grid(&obj.mesh, &obj.name, &cfg.grid, cache)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&sdf::grid::GridData> = grids.iter().collect();
    let field = sdf::GridSdf::new(&refs, Device::Cpu, Kind::Float)?;
    let objects = |g: &refiners::train::Grasps| {
        let mut o = g.object.clone();
        o.sort_unstable();
        o.dedup();
        o.len()
    };
    Ok(RefinerData {
        data: format!(
            "{} ground-truth grasps of {} train objects from {} (seed {}), validated on {} of {} validation objects",
            train.gt.len(),
            objects(&train),
            path.display(),
            bench.seed,
            val.gt.len(),
            objects(&val)
        ),
        field,
        train,
        val,
    })
}

/// Trains (or resumes) a learned refiner `L` (RefineNet, ContactNet) on `data` into
/// `out` with its config section `section`, perturbing with `cfg.data`'s noise model and
/// seeded by `cfg.seed`; `progress(epoch, batch, batches, loss)`.
pub fn train_refiner<L: refiners::train::Learner>(
    cfg: &Config,
    section: &L::Config,
    model: &HandModel,
    data: &RefinerData,
    out: &Path,
    progress: impl FnMut(usize, usize, usize, f64),
) -> Result<refiners::train::Sidecar<L::Config>, EvalError> {
    let layer = mano::HandLayer::new(model, Device::Cpu, Kind::Float, true)?;
    let td = refiners::train::TrainData {
        field: &data.field,
        train: data.train.clone(),
        val: data.val.clone(),
        noise: &cfg.data,
        data: data.data.clone(),
    };
    let spec = refiners::train::TrainSpec {
        cfg: section,
        seed: cfg.seed,
        data: &td,
        hand_model: model.name.clone(),
        out_dir: out.to_owned(),
        stop_after: None,
    };
    let (_, side) = refiners::train::fit::<L>(&spec, &layer, progress)?;
    Ok(side)
}
