//! Fuzzing of the loaders that read users' files: meshes (OBJ, PLY ascii and binary,
//! STL), pose JSON, config TOML, a run's `records.jsonl` and `inputs.json`, safetensors
//! checkpoints, and HDF5 — a hand model and a trajectory as h5py writes them, a raw GRAB
//! conversion, and a benchmark. Each target reads an input through the project's own
//! entry point (the function the `tpgp` binary calls), so what is fuzzed is what a
//! user's file meets. A finding is a panic or an input slower than a limit; an error is
//! the expected answer to a damaged file and counts as a rejection.
//!
//! Two drivers share the targets. [`run`] mutates real seed files with outcome feedback:
//! an input that gives an outcome not seen before (a successful parse, or an error
//! message of a new kind) joins the target's corpus. It needs no special build and runs
//! in the test suite. [`coverage`] runs each target under libFuzzer, coverage-guided
//! (`tpgp-cov-fuzz`, a nightly build with SanitizerCoverage: `cargo xtask fuzz
//! --coverage`), beside an atheris harness of the MANO pickle importer.
//!
//! HDF5: the project's own files are refused on a checksum before libhdf5 sees them
//! (tested byte by byte in `util`). The foreign targets are read as `tpgp` reads a
//! foreign file: first by a child process (`tpgp-h5-probe`, `util::h5::probe`), so a
//! libhdf5 crash or hang there is the expected error, and a crash of the fuzzer itself
//! (a file the child passed but the in-process read dies on) is a real finding. The
//! benchmark target writes a checksum that vouches for each input, so the reader's own
//! checks of every dataset are what is fuzzed ([`read_resealed_benchmark`]'s note).
//! About a hundred HDF5 inputs a second: run them with fewer `--execs`.

pub mod coverage;

use std::collections::BTreeSet;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use util::SplitMix;

/// One parser under test.
pub struct Target {
    pub name: &'static str,
    /// The file name each mutated input is written to (its extension picks the parser).
    pub file: &'static str,
    /// Real files to start from.
    pub seeds: Vec<Vec<u8>>,
    /// Reads the file at the path through the project's entry point; `Err` = refused.
    pub read: fn(&Path) -> Result<(), String>,
}

/// What one target's run found.
#[derive(Debug, Clone, Default)]
pub struct Report {
    pub execs: u64,
    /// Inputs read without error.
    pub accepted: u64,
    /// Inputs refused with an error (the expected answer to damage).
    pub rejected: u64,
    /// Distinct outcomes seen (an accepted parse, or a kind of error).
    pub outcomes: usize,
    /// Saved inputs that panicked or ran past the time limit: (file, what happened).
    pub findings: Vec<(PathBuf, String)>,
    pub slowest: Duration,
    pub elapsed: Duration,
}

/// Byte-level mutations with a few text-aware ones (numbers are what text formats
/// carry), stacked 1–4 deep.
pub struct Mutator {
    rng: SplitMix,
}

const INTERESTING: &[&str] = &[
    "0",
    "-0",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "4294967295",
    "4294967296",
    "-1",
    "18446744073709551615",
    "99999999999999999999",
    "1.5e10",
    "",
    "0x10",
    "2147483647",
    "-2147483648",
    "1e999",
];

impl Mutator {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: SplitMix(seed),
        }
    }

    fn below(&mut self, n: usize) -> usize {
        (self.rng.next_u64() % n.max(1) as u64) as usize
    }

    /// A mutated copy of `input`; `others` gives material to splice in.
    pub fn mutate(&mut self, input: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
        let mut v = input.to_vec();
        let depth = 1 + self.below(4);
        for _ in 0..depth {
            self.once(&mut v, others);
        }
        v.truncate(1 << 20);
        v
    }

    fn once(&mut self, v: &mut Vec<u8>, others: &[Vec<u8>]) {
        if v.is_empty() {
            v.push(self.rng.next_u64() as u8);
            return;
        }
        let n = v.len();
        match self.below(9) {
            0 => {
                let i = self.below(n);
                v[i] ^= 1 << self.below(8);
            }
            1 => {
                let i = self.below(n);
                v[i] = self.rng.next_u64() as u8;
            }
            2 => {
                let i = self.below(n);
                v[i] = *b"\0\xff\x7f\x80-.e9n \n{}[]\",:=#"
                    .get(self.below(20))
                    .unwrap_or(&0);
            }
            3 => {
                // Delete a range.
                let i = self.below(n);
                let len = 1 + self.below((n - i).min(64));
                v.drain(i..i + len);
            }
            4 => {
                // Duplicate a range somewhere else.
                let i = self.below(n);
                let len = 1 + self.below((n - i).min(256));
                let piece = v[i..i + len].to_vec();
                let at = self.below(n + 1);
                v.splice(at..at, piece);
            }
            5 => {
                // Insert random bytes.
                let at = self.below(n + 1);
                let len = 1 + self.below(16);
                let bytes: Vec<u8> = (0..len).map(|_| self.rng.next_u64() as u8).collect();
                v.splice(at..at, bytes);
            }
            6 => {
                // Replace a number by an interesting one.
                let starts: Vec<usize> = (0..n)
                    .filter(|&i| {
                        v[i].is_ascii_digit() && (i == 0 || !v[i - 1].is_ascii_alphanumeric())
                    })
                    .collect();
                if starts.is_empty() {
                    return;
                }
                let i = starts[self.below(starts.len())];
                let mut j = i;
                while j < n && (v[j].is_ascii_digit() || b".eE-+".contains(&v[j])) {
                    j += 1;
                }
                let with = INTERESTING[self.below(INTERESTING.len())]
                    .as_bytes()
                    .to_vec();
                v.splice(i..j, with);
            }
            7 => {
                // Splice in a piece of another corpus entry.
                if let Some(o) = others
                    .get(self.below(others.len()))
                    .filter(|o| !o.is_empty())
                {
                    let i = self.below(o.len());
                    let len = 1 + self.below((o.len() - i).min(256));
                    let at = self.below(n + 1);
                    v.splice(at..at, o[i..i + len].iter().copied());
                }
            }
            _ => {
                // Cut the end off.
                let keep = self.below(n);
                v.truncate(keep);
            }
        }
    }
}

/// The outcome's kind: `ok`, or the error message with its numbers and paths blanked, so
/// that one kind of error at many offsets counts once.
fn outcome_key(r: &Result<(), String>) -> String {
    match r {
        Ok(()) => "ok".into(),
        Err(m) => {
            let m = m.rsplit_once(": ").map_or(m.as_str(), |(_, tail)| tail);
            m.chars()
                .map(|c| if c.is_ascii_digit() { '#' } else { c })
                .take(80)
                .collect()
        }
    }
}

/// The last panic's message on a fuzzing thread, captured by [`quiet_panics`]' hook.
static PANIC: Mutex<String> = Mutex::new(String::new());

thread_local! {
    static FUZZING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Installs (once) a panic hook that keeps a fuzzing thread's panics quiet and records
/// their message, and leaves every other thread's panics to the previous hook.
fn quiet_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if FUZZING.with(|f| f.get()) {
                if let Ok(mut p) = PANIC.lock() {
                    *p = info.to_string();
                }
            } else {
                previous(info);
            }
        }));
    });
}

/// Fuzzes `target` for `execs` inputs from `seed`, writing each input under `scratch` and
/// every finding into `findings`. Inputs slower than `slow` are findings too.
pub fn run(
    target: &Target,
    execs: u64,
    seed: u64,
    scratch: &Path,
    findings: &Path,
    slow: Duration,
) -> std::io::Result<Report> {
    let dir = scratch.join(target.name);
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(target.file);
    let mut corpus = target.seeds.clone();
    let mut seen = BTreeSet::new();
    let mut m = Mutator::new(seed ^ util::hash_str(target.name));
    let mut rep = Report::default();
    let clock = Instant::now();
    quiet_panics();
    for k in 0..execs {
        let base = &corpus[(k as usize) % corpus.len()];
        let input = if k < target.seeds.len() as u64 {
            base.clone()
        } else {
            m.mutate(base, &corpus)
        };
        std::fs::write(&path, &input)?;
        let t0 = Instant::now();
        FUZZING.with(|f| f.set(true));
        let got = catch_unwind(AssertUnwindSafe(|| (target.read)(&path)));
        FUZZING.with(|f| f.set(false));
        let took = t0.elapsed();
        rep.execs += 1;
        rep.slowest = rep.slowest.max(took);
        let finding = match &got {
            Err(_) => Some(format!(
                "panic: {}",
                PANIC.lock().map(|p| p.clone()).unwrap_or_default()
            )),
            Ok(_) if took > slow => Some(format!("slow: {:.1} s", took.as_secs_f64())),
            Ok(_) => None,
        };
        if let Some(what) = finding {
            std::fs::create_dir_all(findings)?;
            let mut h = util::Fnv::new();
            h.bytes(&input);
            let f = findings.join(format!("{}-{}-{}", target.name, h.hex(), target.file));
            std::fs::write(&f, &input)?;
            rep.findings.push((f, what));
            continue;
        }
        let Ok(r) = got else { continue };
        match r {
            Ok(()) => rep.accepted += 1,
            Err(_) => rep.rejected += 1,
        }
        if seen.insert(outcome_key(&r)) && corpus.len() < 512 && k >= target.seeds.len() as u64 {
            corpus.push(input);
        }
    }
    rep.outcomes = seen.len();
    rep.elapsed = clock.elapsed();
    Ok(rep)
}

fn e(x: impl std::fmt::Display) -> String {
    x.to_string()
}

/// Every target with its seeds: files the project writes, `configs/paper.toml`, and,
/// where `shared` names a folder of OBJ meshes (e.g. the YCB scans), a few of those.
pub fn targets(shared: Option<&Path>) -> anyhow::Result<Vec<Target>> {
    let tmp = std::env::temp_dir().join(format!("tpgp-fuzz-seeds-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let ball = mesh::primitives::icosphere([0.0, 0.0, 0.04], 0.03, 1);
    let can = mesh::primitives::cylinder(0.03, 0.1, 12);
    let mut objs = Vec::new();
    let mut plys = Vec::new();
    for (i, m) in [&ball, &can].into_iter().enumerate() {
        let o = tmp.join(format!("{i}.obj"));
        mesh::write::obj(m, &o)?;
        objs.push(std::fs::read(&o)?);
        let p = tmp.join(format!("{i}.ply"));
        mesh::write::ply(m, &p)?;
        plys.push(std::fs::read(&p)?);
    }
    if let Some(dir) = shared.filter(|d| d.is_dir()) {
        let mut names: Vec<PathBuf> = std::fs::read_dir(dir)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "obj"))
            .collect();
        names.sort();
        for p in names.iter().take(3) {
            objs.push(std::fs::read(p)?);
        }
    }
    let ascii_ply = [&ball, &can].map(ascii_ply).to_vec();
    let stls = [&ball, &can].map(binary_stl).to_vec();
    let ascii_stl = vec![ascii_stl(&ball)];
    let poses = vec![
        serde_json::to_vec(&serde_json::json!([{
            "transl": [0.0, -0.1, 0.05],
            "global_orient": [0.1, 0.2, -0.3],
            "hand_pose": (0..45).map(|i| 0.01 * i as f64).collect::<Vec<_>>(),
            "betas": [0.5, -0.2]
        }]))?,
        serde_json::to_vec(&serde_json::json!({
            "transl": [0, 0, 0], "global_orient": [0, 0, 0], "hand_pose": vec![0; 45]
        }))?,
    ];
    let configs = vec![
        include_bytes!("../../../configs/paper.toml").to_vec(),
        b"seed = 3\n[planner]\nmax_iters = 5\nframes = 10\n[jto]\nomega = [1.0, 2.0, 0.5]\n"
            .to_vec(),
    ];
    let record = eval::Record {
        method: "tpgp".into(),
        sample: 3,
        seed: 0,
        object: "can_0".into(),
        family: "can".into(),
        grasp: "power".into(),
        success: true,
        outcome: "Success".into(),
        tpv_cm3: 0.25,
        gpv_cm3: 1.5,
        tpv_surface_cm3: Some(0.1),
        gpv_surface_cm3: Some(0.7),
        se_cm_s3: 965.0,
        se_thirds: Some([10.0, 20.0, 30.0]),
        se_wrist: Some(5.0),
        in_contact: true,
        max_depth_mm: 2.5,
        sd_cm: 0.4,
        seconds: 0.66,
        batch: 24,
        status: "converged".into(),
        touch_at: Some(0.78),
        touch_part: "thumb".into(),
        moved_at: None,
        target_moved_cm: None,
        from_gt_cm: None,
    };
    let mut other = record.clone();
    other.method = "linear".into();
    other.success = false;
    other.outcome = "KnockedOver".into();
    let records = vec![
        [&record, &other]
            .iter()
            .map(|r| serde_json::to_string(r).map(|s| s + "\n"))
            .collect::<Result<String, _>>()?
            .into_bytes(),
    ];
    let inputs = eval::RunInputs {
        config: serde_json::to_value(tpgp_config::Config::default())?,
        benchmark: "0123456789abcdef".into(),
        hand_model: "open-hand 0123456789abcdef".into(),
        hposer: [("default".to_owned(), "fedcba9876543210".to_owned())].into(),
        refiners: Default::default(),
        device: "cpu".into(),
    };
    let inputs = vec![serde_json::to_vec_pretty(&inputs)?];
    let st = tmp.join("w.safetensors");
    let w = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]).view([2, 3]);
    tensors::save(&st, &[("layer.weight", &w)])?;
    let checkpoints = vec![std::fs::read(&st)?];
    let (ours, plain) = (tmp.join("ours.h5"), tmp.join("plain.h5"));
    mano::file::save(mano::open_hand(), &ours)?;
    util::h5::plain_copy(&ours, &plain)
        .map_err(|e| anyhow::anyhow!("{}: {}", e.path.display(), e.message))?;
    let hand_models = vec![std::fs::read(&plain)?];
    let bench = tmp.join("bench.h5");
    benchmark::Benchmark::minimal().save(&bench)?;
    let benchmarks = vec![std::fs::read(&bench)?[util::h5::USERBLOCK..].to_vec()];
    let (traj, plain_traj) = (tmp.join("traj.h5"), tmp.join("plain-traj.h5"));
    let frames: Vec<[f64; 51]> = (0..3).map(|k| [0.01 * k as f64; 51]).collect();
    mano::pose::write_trajectory(&traj, &frames, &frames[0], &frames[2])?;
    util::h5::plain_copy(&traj, &plain_traj)
        .map_err(|e| anyhow::anyhow!("{}: {}", e.path.display(), e.message))?;
    let trajectories = vec![std::fs::read(&plain_traj)?];
    // A trained (one epoch, narrow) HPoser checkpoint: the input is its sidecar, read
    // beside these weights.
    let hp = tmp.join("hposer");
    let layer = mano::HandLayer::new(mano::open_hand(), tch::Device::Cpu, tch::Kind::Float, true)?;
    let hcfg = tpgp_config::HposerConfig {
        hidden: 16,
        epochs: 1,
        min_steps: 0,
        ..Default::default()
    };
    hposer::train::train(
        &hposer::train::TrainSpec {
            cfg: &hcfg,
            seed: 1,
            corpus: &hposer::corpus::anatomical(mano::open_hand(), 64, 1),
            held_out: None,
            data: "fuzz seed".into(),
            out_dir: hp.clone(),
            stop_after: None,
            joints: None,
        },
        &layer,
        |_, _, _, _| {},
    )?;
    let _ = HPOSER_WEIGHTS.set(std::fs::read(hp.join(hposer::train::WEIGHTS))?);
    let sidecars = vec![std::fs::read(hp.join(hposer::train::SIDECAR))?];
    let cfg = tpgp_config::Config::default();
    let learners = vec![
        learner_sidecar::<refiners::RefineNet>(cfg.refinenet.clone())?,
        learner_sidecar::<refiners::ContactNet>(cfg.grasptta.clone())?,
        learner_sidecar::<refiners::DeepContact>(cfg.contactopt.clone())?,
        learner_sidecar::<motion_nets::Mnet>(cfg.goal.clone())?,
        learner_sidecar::<motion_nets::Toch>(cfg.toch.clone())?,
    ];
    let mut urdfs = vec![SMALL_URDF.as_bytes().to_vec()];
    if let Some(dir) = shared
        .and_then(|d| d.ancestors().nth(2))
        .map(|d| d.join("robot-hands"))
    {
        // The bundled Allegro hand (in ../shared/data beside the YCB scans), its mesh
        // paths made absolute: inputs are read from a scratch folder.
        let hand = dir.join("allegro_hand");
        if let Ok(text) = std::fs::read_to_string(hand.join("allegro_hand_right.urdf")) {
            let at = format!("filename=\"{}/", hand.display());
            urdfs.push(text.replace("filename=\"", &at).into_bytes());
        }
    }
    let grab = tmp.join("grab.h5");
    test_fixtures::grab::raw(&grab, 3, |_, _| {})?;
    let grabs = vec![std::fs::read(&grab)?];
    let _ = std::fs::remove_dir_all(&tmp);

    Ok(vec![
        Target {
            name: "obj",
            file: "m.obj",
            seeds: objs,
            read: |p| mesh::read::read(p).map(|_| ()).map_err(e),
        },
        Target {
            name: "ply-binary",
            file: "m.ply",
            seeds: plys,
            read: |p| mesh::read::read(p).map(|_| ()).map_err(e),
        },
        Target {
            name: "ply-ascii",
            file: "m.ply",
            seeds: ascii_ply,
            read: |p| mesh::read::read(p).map(|_| ()).map_err(e),
        },
        Target {
            name: "stl-binary",
            file: "m.stl",
            seeds: stls,
            read: |p| mesh::read::read(p).map(|_| ()).map_err(e),
        },
        Target {
            name: "stl-ascii",
            file: "m.stl",
            seeds: ascii_stl,
            read: |p| mesh::read::read(p).map(|_| ()).map_err(e),
        },
        Target {
            name: "pose-json",
            file: "poses.json",
            seeds: poses,
            read: |p| mano::pose::load(p).map(|_| ()).map_err(e),
        },
        Target {
            name: "config-toml",
            file: "config.toml",
            seeds: configs,
            read: |p| tpgp_config::Config::from_file(p).map(|_| ()).map_err(e),
        },
        Target {
            name: "records-jsonl",
            file: "records.jsonl",
            seeds: records,
            read: |p| {
                let dir = p.parent().ok_or("no folder")?;
                eval::Store::read(dir).map(|_| ()).map_err(e)
            },
        },
        Target {
            name: "inputs-json",
            file: "inputs.json",
            seeds: inputs,
            read: |p| {
                let dir = p.parent().ok_or("no folder")?;
                eval::RunInputs::read(dir).map(|_| ()).map_err(e)
            },
        },
        Target {
            name: "safetensors",
            file: "w.safetensors",
            seeds: checkpoints,
            read: |p| {
                let expect = [tensors::Expect {
                    name: "layer.weight",
                    shape: &[2, 3],
                }];
                tensors::load(p, &expect, tch::Device::Cpu)
                    .map(|_| ())
                    .map_err(e)
            },
        },
        Target {
            name: "hand-model-h5",
            file: "hand.h5",
            seeds: hand_models,
            read: |p| mano::file::load(p).map(|_| ()).map_err(e),
        },
        Target {
            name: "trajectory-h5",
            file: "trajectory.h5",
            seeds: trajectories,
            read: |p| mano::pose::read_trajectory(p).map(|_| ()).map_err(e),
        },
        Target {
            name: "grab-h5",
            file: "grab.h5",
            seeds: grabs,
            read: |p| {
                benchmark::grab::check_raw(p, mano::open_hand())
                    .map(|_| ())
                    .map_err(e)
            },
        },
        Target {
            name: "hposer-sidecar",
            file: "hposer.json",
            seeds: sidecars,
            read: read_hposer_checkpoint,
        },
        Target {
            name: "learner-sidecar",
            file: "sidecar.json",
            seeds: learners,
            read: read_learner_sidecars,
        },
        Target {
            name: "urdf",
            file: "hand.urdf",
            seeds: urdfs,
            read: |p| robot_hand::RobotHand::load(p).map(|_| ()).map_err(e),
        },
        Target {
            name: "robot-grasps-json",
            file: "grasps.json",
            seeds: vec![ROBOT_GRASPS.as_bytes().to_vec()],
            read: read_robot_grasps,
        },
        Target {
            name: "contactpose-fits",
            file: "mano_fits_15.json",
            seeds: CONTACTPOSE_FITS
                .iter()
                .map(|s| s.as_bytes().to_vec())
                .collect(),
            read: read_contactpose_fits,
        },
        Target {
            name: "benchmark-h5",
            file: "benchmark.h5",
            seeds: benchmarks,
            read: read_resealed_benchmark,
        },
    ])
}

/// The benchmark target. A damaged benchmark never reaches libhdf5 (its checksum fails
/// first, tested byte by byte in `util`), so mutating a whole file would only fuzz the
/// checksum. The input is instead the file after its checksum block, and a block that
/// vouches for it is written in front: a file as a faulty writer would leave it, whose
/// every dataset the reader's own checks must judge. libhdf5 reads it in a child first;
/// a crash there is libhdf5's on a file no damage can bring to it, so it counts as a
/// refusal, not a finding.
pub fn read_resealed_benchmark(p: &Path) -> Result<(), String> {
    let sealed = p.with_extension("sealed.h5");
    let mut bytes = vec![0u8; util::h5::USERBLOCK];
    bytes.extend(std::fs::read(p).map_err(e)?);
    std::fs::write(&sealed, &bytes).map_err(e)?;
    util::h5::reseal(&sealed).map_err(e)?;
    util::h5::probe_isolated(&sealed).map_err(e)?;
    benchmark::Benchmark::load(&sealed).map(|_| ()).map_err(e)
}

/// A three-link finger with every supported joint and solid kind: a box palm, a
/// revolute joint, a sphere, a mimic joint, a cylinder, a fixed joint, a box tip.
const SMALL_URDF: &str = r#"<?xml version="1.0"?>
<robot name="finger">
  <link name="palm"><collision><origin xyz="0 0 -0.02" rpy="0 0 0.1"/><geometry><box size="0.06 0.02 0.04"/></geometry></collision></link>
  <link name="knuckle"><collision><geometry><sphere radius="0.01"/></geometry></collision></link>
  <link name="phalanx"><collision><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.008" length="0.03"/></geometry></collision></link>
  <link name="tip"><collision><geometry><box size="0.014 0.014 0.01"/></geometry></collision></link>
  <joint name="mcp" type="revolute"><parent link="palm"/><child link="knuckle"/><origin xyz="0.02 0 0.01" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-0.3" upper="1.6" effort="0.9" velocity="6"/></joint>
  <joint name="pip" type="revolute"><parent link="knuckle"/><child link="phalanx"/><origin xyz="0 0 0.012"/><axis xyz="0 1 0"/><limit lower="0" upper="1.5" effort="0.7" velocity="6"/><mimic joint="mcp" multiplier="0.8" offset="0.05"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="phalanx"/><child link="tip"/><origin xyz="0 0 0.035" rpy="0.1 0.2 0.3"/></joint>
</robot>
"#;

/// Grasps of [`SMALL_URDF`]'s hand as `tpgp hand grasps` writes them (the fields
/// `tpgp hand plan` reads: per object its accepted grasps' poses — wrist 6 + the one
/// degree of freedom — and approach directions).
const ROBOT_GRASPS: &str = r#"{
  "hand": "finger",
  "dofs": ["mcp"],
  "objects": [
    {"object": "can", "accepted": [
      {"pose": [0.01, -0.02, 0.1, 0.3, 0.0, 1.2, 0.7], "approach_dir": [1.0, 0.0, 0.0]},
      {"pose": [0.0, 0.0, 0.12, 0.0, 1.5, 0.0, 1.1], "approach_dir": [0.0, 0.0, 1.0]}
    ]},
    {"object": "box", "accepted": []}
  ]
}"#;

/// ContactPose fits in both of the layouts its files use (`mTc` as a translation and a
/// quaternion, and as a 4×4 matrix), and a file whose right hand is marked invalid.
const CONTACTPOSE_FITS: [&str; 3] = [
    r#"[null, {"valid": true, "pose": [0.1, -0.2, 0.3, 0.5, -0.4, 0.3, -0.2, 0.1, 0.0, 0.1, -0.1, 0.2, -0.2, 0.3, -0.3, 0.2, 0.1, 0.05], "betas": [0.8, 0, 0, 0, 0, 0, 0, 0, 0, 0], "mTc": {"translation": [0.05, -0.12, 0.3], "rotation": [0.94, 0.12, -0.2, 0.16]}}]"#,
    r#"[{"valid": true}, {"valid": true, "pose": [0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], "betas": [0, 0, 0, 0, 0, 0, 0, 0, 0, 0], "mTc": [[0, -1, 0, 0.1], [1, 0, 0, 0.0], [0, 0, 1, 0.4], [0, 0, 0, 1]]}]"#,
    r#"[null, {"valid": false}]"#,
];

/// The ContactPose target: [`benchmark::contactpose::read_fits`] through the open hand
/// given a PCA basis (the fits are PCA poses; MANO's own basis is licensed): component
/// i is unit axis i of the 45 finger values.
fn read_contactpose_fits(p: &Path) -> Result<(), String> {
    static HAND: std::sync::OnceLock<mano::HandModel> = std::sync::OnceLock::new();
    let hand = HAND.get_or_init(|| {
        let mut h = mano::open_hand().clone();
        h.hands_components = Some(
            (0..45 * 45)
                .map(|k| f64::from(u8::from(k / 45 == k % 45)))
                .collect(),
        );
        h
    });
    benchmark::contactpose::read_fits(p, hand)
        .map(|_| ())
        .map_err(e)
}

/// The robot-grasps target: [`eval::robot::read_grasps`] for [`SMALL_URDF`]'s hand,
/// loaded once (from a file of its own in the temporary folder).
fn read_robot_grasps(p: &Path) -> Result<(), String> {
    static HAND: std::sync::OnceLock<Result<robot_hand::RobotHand, String>> =
        std::sync::OnceLock::new();
    let hand = HAND.get_or_init(|| {
        let f = std::env::temp_dir().join(format!("tpgp-fuzz-finger-{}.urdf", std::process::id()));
        std::fs::write(&f, SMALL_URDF).map_err(e)?;
        let h = robot_hand::RobotHand::load(&f).map_err(e);
        let _ = std::fs::remove_file(&f);
        h
    });
    let hand = hand.as_ref().map_err(|m| format!("the fuzz hand: {m}"))?;
    eval::robot::read_grasps(p, hand).map(|_| ()).map_err(e)
}

/// A learned baseline's sidecar as its training writes it (one epoch done of one).
fn learner_sidecar<L: refiners::train::Learner>(config: L::Config) -> anyhow::Result<Vec<u8>> {
    let side = refiners::train::Sidecar {
        format: L::FORMAT.into(),
        hand_model: "open-hand".into(),
        vertices: 1300,
        seed: 0,
        data: "fuzz seed".into(),
        data_fnv: "0123456789abcdef".into(),
        epochs_done: 1,
        epochs_planned: 1,
        val_metric: L::VAL_METRIC.into(),
        val_input_error: 1.5,
        stats: vec![refiners::train::EpochStats {
            epoch: 0,
            train_loss: 0.25,
            val_error: 1.25,
        }],
        config,
    };
    Ok(serde_json::to_vec_pretty(&side)?)
}

/// The learned baselines' sidecars: the input is read as each of the five learners'
/// (what decides the network built before its weights are read); each must refuse what
/// is not its own. Accepted when one reader takes it.
fn read_learner_sidecars(p: &Path) -> Result<(), String> {
    use refiners::train::{Learner, read_learner_sidecar};
    fn one<L: Learner>(dir: &Path, bytes: &[u8]) -> Result<(), String> {
        std::fs::write(dir.join(L::SIDECAR), bytes).map_err(e)?;
        read_learner_sidecar::<L>(dir).map(|_| ()).map_err(e)
    }
    let dir = p.parent().ok_or("no folder")?;
    let bytes = std::fs::read(p).map_err(e)?;
    let got = [
        one::<refiners::RefineNet>(dir, &bytes),
        one::<refiners::ContactNet>(dir, &bytes),
        one::<refiners::DeepContact>(dir, &bytes),
        one::<motion_nets::Mnet>(dir, &bytes),
        one::<motion_nets::Toch>(dir, &bytes),
    ];
    if got.iter().any(Result::is_ok) {
        return Ok(());
    }
    // The most telling refusal: the one that got past the format check, if any.
    let errs: Vec<String> = got.into_iter().filter_map(Result::err).collect();
    Err(errs
        .iter()
        .find(|m| !m.contains("format `"))
        .unwrap_or(&errs[0])
        .clone())
}

/// The seed checkpoint's weights, which every `hposer-sidecar` input is read beside.
static HPOSER_WEIGHTS: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();

/// The HPoser target: the input is the sidecar of a checkpoint whose weights are the
/// seed's, loaded as `tpgp` loads a prior (`hposer::train::load`).
fn read_hposer_checkpoint(p: &Path) -> Result<(), String> {
    let dir = p.parent().ok_or("no folder")?;
    let w = dir.join(hposer::train::WEIGHTS);
    if !w.is_file() {
        std::fs::write(&w, HPOSER_WEIGHTS.get().ok_or("no seed weights")?).map_err(e)?;
    }
    hposer::train::load(dir, tch::Device::Cpu)
        .map(|_| ())
        .map_err(e)
}

fn ascii_ply(m: &mesh::TriMesh) -> Vec<u8> {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
         property float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        m.vertices.len(),
        m.faces.len()
    );
    for v in &m.vertices {
        s += &format!("{} {} {}\n", v[0], v[1], v[2]);
    }
    for f in &m.faces {
        s += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
    }
    s.into_bytes()
}

fn binary_stl(m: &mesh::TriMesh) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&(m.faces.len() as u32).to_le_bytes());
    for f in &m.faces {
        b.extend_from_slice(&[0u8; 12]);
        for &i in f {
            for c in m.vertices[i as usize] {
                b.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
        b.extend_from_slice(&[0u8; 2]);
    }
    b
}

fn ascii_stl(m: &mesh::TriMesh) -> Vec<u8> {
    let mut s = String::from("solid m\n");
    for f in &m.faces {
        s += " facet normal 0 0 0\n  outer loop\n";
        for &i in f {
            let v = m.vertices[i as usize];
            s += &format!("   vertex {} {} {}\n", v[0], v[1], v[2]);
        }
        s += "  endloop\n endfacet\n";
    }
    s += "endsolid m\n";
    s.into_bytes()
}
