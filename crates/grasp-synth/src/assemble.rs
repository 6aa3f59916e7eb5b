//! Turning grasps into a [`Benchmark`]: the synthesiser's accepted grasps (diverse ones
//! per object, with noisy targets, start poses and ground-truth approaches, and the HPoser
//! corpus), a dataset's recorded problems measured the same way, and the quality of the
//! ground truth and the noisy targets.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

use benchmark::recorded::Recorded;
use benchmark::{BenchObject, Benchmark, Object, Pose51, Sample, Split, motion};
use judge::GraspQuality;
use mano::HandModel;
use tpgp_config::{Config, CorpusKind};

use crate::{ObjectReport, SynthError, Synthesiser, parts};

/// Greedy farthest-point choice of `k` grasps: distance = difference of approach
/// directions plus 1 when the grasp types differ; starts from the first accepted.
fn diverse(report: &ObjectReport, k: usize) -> Vec<usize> {
    let g = &report.accepted;
    let mut chosen: Vec<usize> = Vec::new();
    if g.is_empty() || k == 0 {
        return chosen;
    }
    chosen.push(0);
    let dist = |a: usize, b: usize| {
        let d: f64 = (0..3)
            .map(|i| (g[a].approach_dir[i] - g[b].approach_dir[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        d + f64::from(u8::from(g[a].kind != g[b].kind))
    };
    while chosen.len() < k.min(g.len()) {
        let next = (0..g.len())
            .filter(|i| !chosen.contains(i))
            .max_by(|&a, &b| {
                let da = chosen
                    .iter()
                    .map(|&c| dist(a, c))
                    .fold(f64::INFINITY, f64::min);
                let db = chosen
                    .iter()
                    .map(|&c| dist(b, c))
                    .fold(f64::INFINITY, f64::min);
                // Ties go to the earlier candidate.
                da.total_cmp(&db).then(b.cmp(&a))
            });
        match next {
            Some(n) => chosen.push(n),
            None => break,
        }
    }
    chosen
}

/// How [`synthesise`] runs: how many objects at once, where finished objects are kept
/// so that a killed run resumes ([`crate::parts`]), where grid SDFs are cached.
#[derive(Debug, Clone, Default)]
pub struct Workers {
    /// Objects synthesised at once, one worker thread each (0 counts as 1). Every
    /// worker's libtorch runs on one thread, so the result is the same for any number.
    pub jobs: usize,
    /// The parts folder; `None`: nothing is kept.
    pub parts: Option<PathBuf>,
    /// Where object grid SDFs are cached between runs; `None`: always rebuilt.
    pub sdf_cache: Option<PathBuf>,
}

/// The 21 (`synth.approach_frames / 2 + 1`) corpus poses of one plausible grasp, by
/// `synth.corpus`: the grasp scaled from the flat hand by the minimum-jerk weights of a
/// reach's second half, or that half's fingers — relaxed (drawn from `draws` as a
/// start's are), opened past the grasp, closed onto it — clamped into the joint
/// ranges (opening past a lightly flexed grasp can bend a joint backwards beyond them).
pub fn corpus_poses(
    cfg: &Config,
    reach: &motion::Reach<'_>,
    model: &HandModel,
    grasp: &Pose51,
    draws: &mut util::SplitMix,
) -> Vec<[f64; 45]> {
    let frames = cfg.synth.approach_frames;
    match cfg.synth.corpus {
        CorpusKind::Scaled => (frames / 2..=frames)
            .map(|i| {
                let w = motion::min_jerk((i as f64 / frames as f64 - 0.5) / 0.5);
                std::array::from_fn(|k| grasp[6 + k] * w)
            })
            .collect(),
        CorpusKind::Reach => {
            let relaxed = reach.relaxed(&cfg.data, draws);
            reach
                .preshaping(&relaxed, grasp, frames / 2)
                .iter()
                .map(|q| model.clamped_to_ranges(q))
                .collect()
        }
    }
}

/// Separates the corpus's random draws from the samples' (any odd constant would do).
const CORPUS_STREAM: u64 = 0x9E37_79B9_7F4A_7C15;

/// Runs the synthesiser on every object and assembles the benchmark: up to `k` diverse
/// grasps per object become samples (an object's synthesis stops after the round that
/// reaches `k` accepted grasps, [`Synthesiser::object`]); every plausible candidate of
/// train and val objects (passed the geometric checks, lifted or not) feeds the corpus
/// with 21 finger poses (`synth.corpus`: the grasp scaled from the flat hand, or a
/// reach's pre-shaping to it). Objects run in parallel
/// (`workers.jobs`); objects found in the parts folder are not run again.
/// `progress(done, report)` is called as each object finishes (or is found), in the
/// order they finish; the result does not depend on it.
pub fn synthesise(
    model: &HandModel,
    cfg: &Config,
    objects: Vec<Object>,
    k: usize,
    workers: &Workers,
    mut progress: impl FnMut(usize, &ObjectReport),
) -> Result<(Benchmark, Vec<ObjectReport>), SynthError> {
    let names: Vec<String> = objects.iter().map(|o| o.name.clone()).collect();
    if let Some(d) = names
        .iter()
        .enumerate()
        .find_map(|(i, n)| names[..i].contains(n).then_some(n))
    {
        return Err(SynthError::Input(format!(
            "two objects are named `{d}`: object names must be unique"
        )));
    }
    let split: Vec<Split> = objects.iter().map(|o| o.split).collect();
    let keys: Vec<String> = objects
        .iter()
        .map(|o| parts::key(cfg, model, o, k))
        .collect();
    let reach = motion::Reach::new(model, &cfg.data);
    let mut found: Vec<Option<ObjectReport>> = objects
        .iter()
        .zip(&keys)
        .map(|(o, key)| {
            workers
                .parts
                .as_deref()
                .and_then(|dir| parts::load(dir, key, o, &reach, cfg.synth.approach_frames))
        })
        .collect();
    let mut done = 0;
    for r in found.iter().flatten() {
        done += 1;
        progress(done, r);
    }
    let todo: Vec<usize> = (0..objects.len()).filter(|&i| found[i].is_none()).collect();
    let threads = tch::get_num_threads();
    let (next, stop) = (AtomicUsize::new(0), AtomicBool::new(false));
    let (objs, todo_ref, next_ref, stop_ref) = (&objects, &todo, &next, &stop);
    let ran = std::thread::scope(|scope| -> Result<(), SynthError> {
        let (tx, rx) = mpsc::channel();
        // No more workers than objects left (none when every object was resumed).
        for _ in 0..workers.jobs.max(1).min(todo.len()) {
            let tx = tx.clone();
            scope.spawn(move || {
                // One libtorch thread per worker: no oversubscription, and reductions
                // summed in one order whatever the number of workers.
                tch::set_num_threads(1);
                let syn = match Synthesiser::new(model, cfg, workers.sdf_cache.as_deref()) {
                    Ok(s) => s,
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return;
                    }
                };
                while !stop_ref.load(Ordering::Relaxed) {
                    let Some(&i) = todo_ref.get(next_ref.fetch_add(1, Ordering::Relaxed)) else {
                        break;
                    };
                    let r = syn.object(&objs[i], cfg.seed, k).map(|r| (i, r));
                    let failed = r.is_err();
                    if tx.send(r).is_err() || failed {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut first: Option<SynthError> = None;
        for msg in rx {
            let saved = msg.and_then(|(i, r)| match workers.parts.as_deref() {
                Some(dir) => parts::save(dir, &keys[i], &r).map(|()| (i, r)),
                None => Ok((i, r)),
            });
            match saved {
                Ok((i, r)) => {
                    done += 1;
                    progress(done, &r);
                    found[i] = Some(r);
                }
                Err(e) => {
                    stop_ref.store(true, Ordering::Relaxed);
                    first.get_or_insert(e);
                }
            }
        }
        first.map_or(Ok(()), Err)
    });
    tch::set_num_threads(threads);
    ran?;
    let reports: Vec<ObjectReport> = found.into_iter().flatten().collect();
    if reports.len() != objects.len() {
        return Err(SynthError::Input(format!(
            "{} of {} objects were not synthesised",
            objects.len() - reports.len(),
            objects.len()
        )));
    }
    let mut samples = Vec::new();
    let (mut corpus, mut corpus_object) = (Vec::new(), Vec::new());
    for (oi, (o, r)) in objects.iter().zip(&reports).enumerate() {
        let mut rng = util::SplitMix(cfg.seed ^ util::hash_str(&o.name).rotate_left(7));
        for gi in diverse(r, k) {
            let g = &r.accepted[gi];
            samples.push(Sample {
                object: oi,
                kind: Some(g.kind),
                gt: g.pose,
                target: motion::noisy(&g.pose, &cfg.data, &mut rng),
                start: g.start,
                approach: g.approach.clone(),
                gpv_cm3: g.gpv_cm3,
                max_depth_mm: g.max_depth_mm,
                lift_cm: g.lift_cm,
            });
        }
        if split[oi] != Split::Test {
            // Its own draws: the samples do not depend on the corpus.
            let mut draws =
                util::SplitMix(cfg.seed ^ util::hash_str(&o.name).rotate_left(23) ^ CORPUS_STREAM);
            for p in &r.plausible {
                let poses = corpus_poses(cfg, &reach, model, p, &mut draws);
                corpus_object.extend(std::iter::repeat_n(oi as u32, poses.len()));
                corpus.extend(poses);
            }
        }
    }
    let bench = Benchmark {
        hand_model: model.name.clone(),
        seed: cfg.seed,
        fps: cfg.data.fps,
        config: cfg.to_toml_string(),
        objects: objects
            .into_iter()
            .zip(&reports)
            .zip(split)
            .map(|((o, r), split)| BenchObject {
                name: o.name,
                source: o.source,
                family: o.family,
                split,
                offset: o.offset,
                mesh: o.mesh,
                candidates: r.candidates,
                accepted: r.accepted.len(),
            })
            .collect(),
        samples,
        corpus,
        corpus_object,
    };
    Ok((bench, reports))
}

/// Assembles the benchmark: the noisy target of each sample (seeded by the config's seed,
/// the object's name and the sample's index), and the ground-truth measurements (GPV,
/// depth, the lift test) from the synthesiser's evaluation.
pub fn assemble_recorded(
    syn: &Synthesiser<'_>,
    cfg: &Config,
    recorded: Recorded,
) -> Result<Benchmark, SynthError> {
    let Recorded {
        hand_model,
        objects,
        samples: recorded,
        corpus,
        corpus_object,
    } = recorded;
    let mut samples = Vec::with_capacity(recorded.len());
    for (oi, o) in objects.iter().enumerate() {
        let mine: Vec<&benchmark::recorded::RecordedSample> =
            recorded.iter().filter(|s| s.object == oi).collect();
        if mine.is_empty() {
            continue;
        }
        let cases: Vec<(Pose51, Pose51)> = mine.iter().map(|s| (s.start, s.gt)).collect();
        let quality = syn.evaluate(&o.mesh, &o.name, &cases)?;
        let mut rng = util::SplitMix(cfg.seed ^ util::hash_str(&o.name).rotate_left(7));
        for (s, q) in mine.into_iter().zip(quality) {
            let approach = s.approach.clone().unwrap_or_else(|| {
                let centre = benchmark::objects::bbox_centre(&o.mesh);
                syn.reach()
                    .approach(&s.start, &s.gt, cfg.synth.approach_frames, centre)
            });
            samples.push(Sample {
                object: oi,
                kind: None,
                gt: s.gt,
                target: motion::noisy(&s.gt, &cfg.data, &mut rng),
                start: s.start,
                approach,
                gpv_cm3: q.gpv_cm3,
                max_depth_mm: q.max_depth_mm,
                lift_cm: if q.lift == judge::Outcome::Success {
                    cfg.sim.lift_height * 100.0
                } else {
                    0.0
                },
            });
        }
    }
    let mut per_object = vec![0usize; objects.len()];
    for s in &samples {
        per_object[s.object] += 1;
    }
    Ok(Benchmark {
        hand_model,
        seed: cfg.seed,
        fps: cfg.data.fps,
        config: cfg.to_toml_string(),
        objects: objects
            .into_iter()
            .zip(per_object)
            .map(|(o, n)| BenchObject {
                name: o.name,
                source: o.source,
                family: String::new(),
                split: o.split,
                offset: o.offset,
                mesh: o.mesh,
                candidates: n,
                accepted: n,
            })
            .collect(),
        samples,
        corpus,
        corpus_object,
    })
}

/// Quality of the ground-truth grasps and of the noisy input targets of `samples`
/// (indices), per sample: `(gt, target)`.
pub fn target_quality(
    bench: &Benchmark,
    syn: &Synthesiser<'_>,
    samples: &[usize],
) -> Result<Vec<(GraspQuality, GraspQuality)>, SynthError> {
    let mut out = vec![None; bench.samples.len()];
    for (oi, o) in bench.objects.iter().enumerate() {
        let mine: Vec<usize> = samples
            .iter()
            .copied()
            .filter(|&i| bench.samples[i].object == oi)
            .collect();
        if mine.is_empty() {
            continue;
        }
        let cases: Vec<(Pose51, Pose51)> = mine
            .iter()
            .flat_map(|&i| {
                let s = &bench.samples[i];
                [(s.start, s.gt), (s.start, s.target)]
            })
            .collect();
        let q = syn.evaluate(&o.mesh, &o.name, &cases)?;
        for (k, &i) in mine.iter().enumerate() {
            out[i] = Some((q[2 * k], q[2 * k + 1]));
        }
    }
    Ok(samples.iter().filter_map(|&i| out[i]).collect())
}
