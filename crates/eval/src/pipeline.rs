//! The steps the main command chains on a fresh machine, as library calls: the default
//! benchmark made by the grasp synthesiser, and HPoser trained on a benchmark's pose
//! corpus (with its quality report). The binary only adds progress bars.

use std::path::Path;

use benchmark::{Benchmark, Object};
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

/// The HPoser corpus of the benchmark at `path` (`[M, 45]`) and a line saying what it
/// is; refused when the benchmark was made with another hand.
pub fn benchmark_corpus(
    path: &Path,
    model: &HandModel,
    dataset: &str,
) -> Result<(Tensor, String), EvalError> {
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
    let flat: Vec<f64> = bench.corpus.iter().flatten().copied().collect();
    Ok((
        Tensor::from_slice(&flat).view([bench.corpus.len() as i64, 45]),
        format!(
            "{dataset} corpus: {} poses of {} from {} (seed {})",
            bench.corpus.len(),
            model.name,
            path.display(),
            bench.seed
        ),
    ))
}

/// A trained (or resumed) HPoser checkpoint with what was measured on it.
pub struct Trained {
    pub sidecar: hposer::train::Sidecar,
    pub quality: hposer::quality::Naturalness,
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

/// Trains (or resumes) one HPoser on `corpus` into `out` with `cfg.hposer`, then writes
/// its naturalness report to `out/quality.json`. `progress(epoch, batch, batches, loss)`.
pub fn train_hposer(
    cfg: &Config,
    model: &HandModel,
    corpus: &Tensor,
    data: &str,
    out: &Path,
    progress: impl FnMut(usize, usize, usize, f64),
) -> Result<Trained, EvalError> {
    let layer = mano::HandLayer::new(model, Device::Cpu, Kind::Float, true)?;
    let spec = hposer::train::TrainSpec {
        cfg: &cfg.hposer,
        seed: cfg.seed,
        corpus,
        data: data.to_owned(),
        out_dir: out.to_owned(),
        stop_after: None,
    };
    let (prior, sidecar) = hposer::train::train(&spec, &layer, progress)?;
    let quality = hposer::quality::naturalness(&prior, model, corpus, 2000, cfg.seed)?;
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
