//! `cargo xtask` — the project's bootstrapper.
//!
//! It links no native library, so it builds on a bare machine. Every command first makes
//! sure the native dependencies exist (libtorch 2.13.0 for tch 0.26, libhdf5, a C++
//! compiler), installing what is missing, then runs the real work with the right
//! environment: the test suite, lints, or the `tpgp` binary in release mode.

mod deps;
mod fuzz;
mod slurm;

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use clap::{Parser, Subcommand};

const AFTER_HELP: &str = "\
Any other command is passed to the `tpgp` binary (built in release mode):
  config   check / show experiment configs
  hand     hand models: info, export meshes, pose, save model files; robot hands (URDF): grasps, plan
  mesh     object meshes: check, signed distances, overlap volumes, the procedural set
  data     benchmarks: synthesise grasps and problems (synth), inspect files (info)
  sim      physics: the lift test (GSR) and simulation displacement (SD)
  train-hposer   train the pose prior (resumes from its --out folder)
  train-refiners train the learned baselines' networks (alias train-baselines): Table II's refiners (RefineNet, GraspTTA's ContactNet, ContactOpt's DeepContact) and Table I's GOAL (MNet) and TOCH; reimplemented; resumes
  eval     run methods on a benchmark and print Tables I-III (the main job); --hand URDF: a robot hand's
  ablate   Table III's ablation; with --dim-z 3,5,8,20 also Table IV
  tables / merge   re-render tables; merge shard runs
  plan     one trajectory for your own object and grasp
e.g.
  cargo xtask eval
  cargo xtask config check configs/paper.toml
  cargo xtask hand info
  cargo xtask tpgp --help          (the binary's own help: every command it has)

Environment:
  LIBTORCH         use this libtorch instead of installing one (e.g. a CUDA build)
  TPGP_CACHE_DIR   where libtorch is installed (default: $XDG_CACHE_HOME/tpgp-rs or ~/.cache/tpgp-rs)
  TPGP_PYTHON      the Python used to fetch libtorch from PyPI (default: python3)
  HDF5_DIR         use this HDF5 installation instead of the system one";

#[derive(Parser)]
#[command(
    name = "cargo xtask",
    bin_name = "cargo xtask",
    about = "Set up native dependencies, then build, test or run tpgp-rs.",
    after_help = AFTER_HELP
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Install what is missing (libtorch into the cache dir, libhdf5 through apt) and report.
    Setup,
    /// Print shell `export` lines for using cargo directly: `eval "$(cargo xtask env)"`.
    Env,
    /// Run the whole test suite (`cargo test --workspace`: unit, integration and doc tests).
    Test {
        /// Extra arguments passed to the test binaries (after `--`), e.g. a name filter.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
    /// `cargo fmt --check` and `cargo clippy --workspace --all-targets -- -D warnings`
    /// (and the fuzz crate's libFuzzer binary with its `coverage` feature).
    Lint,
    /// Build the workspace in release mode (what the other commands run).
    Build,
    /// Import the licensed MANO_RIGHT.pkl into the project's HDF5 model file.
    ImportMano {
        /// Path to MANO_RIGHT.pkl (from the MANO website; never committed).
        pkl: PathBuf,
        /// Output model file.
        #[arg(long, default_value = "data/models/mano_right.h5")]
        out: PathBuf,
    },
    /// GRAB (licensed) → a benchmark with TOCH's protocol: reads the pickled sequences
    /// through scripts/grab_npz.py, then `tpgp data grab`.
    PrepareGrab {
        /// GRAB's folder: s1 … s10 with the sequence npz files, and tools/ (meshes).
        #[arg(long)]
        grab_dir: PathBuf,
        /// The MANO model: MANO_RIGHT.pkl (imported first) or an imported .h5.
        #[arg(long)]
        mano: PathBuf,
        #[arg(long, default_value = "data/grab.h5")]
        out: PathBuf,
    },
    /// ContactPose (licensed) → a benchmark with Contact2Grasp's split (`tpgp data contactpose`).
    PrepareContactpose {
        /// ContactPose's contactpose_data folder (full{p}_{use|handoff}/{object}/).
        #[arg(long)]
        dir: PathBuf,
        /// The MANO model: MANO_RIGHT.pkl (imported first) or an imported .h5.
        #[arg(long)]
        mano: PathBuf,
        /// The object models ({object}.ply); default: DIR/../object_models.
        #[arg(long)]
        objects: Option<PathBuf>,
        #[arg(long, default_value = "data/contactpose.h5")]
        out: PathBuf,
    },
    /// Check our hand layer against smplx's MANO layer (installs torch + smplx, ≈ 4.7 GB).
    Parity,
    /// Write a hand model as a MANO-format pickle that smplx / manopth can load.
    ExportManoPkl {
        /// `open` (the built-in open hand) or a hand-model .h5 file.
        #[arg(long, default_value = "open")]
        model: String,
        #[arg(long)]
        out: PathBuf,
    },
    /// Mutation-fuzz every file parser and loader (`tpgp-fuzz`; `cargo xtask fuzz --help`),
    /// seeded with the YCB scans when `../shared/data/ycb/lowpoly` exists. With
    /// `--coverage`: coverage-guided under libFuzzer (a nightly toolchain, installed
    /// through rustup when missing) and the MANO pickle importer under atheris.
    #[command(disable_help_flag = true)]
    Fuzz {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
    /// Run the sharded evaluation under a real SLURM: a one-node cluster on this machine
    /// (slurm-wlm + munge, installed through apt when missing), scripts/slurm's job array
    /// and merge against a single-process run, then a shard cancelled mid-run and
    /// resubmitted. Needs root; takes minutes; not part of `test`.
    SlurmTest,
    /// Pass everything after it to the `tpgp` binary (`cargo xtask tpgp --help`).
    #[command(disable_help_flag = true)]
    Tpgp {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
    #[command(external_subcommand)]
    External(Vec<OsString>),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli.cmd) {
        Ok(code) => code,
        Err(msg) => {
            eprintln!("xtask: error: {msg}");
            ExitCode::FAILURE
        }
    }
}

fn run(cmd: Cmd) -> Result<ExitCode, String> {
    if let Cmd::Env = cmd {
        let env = deps::ensure_all(false)?;
        for (k, v) in env.vars() {
            println!("export {k}={}", shell_quote(&v));
        }
        return Ok(ExitCode::SUCCESS);
    }
    let mut env = deps::ensure_all(true)?;
    if matches!(
        cmd,
        Cmd::Test { .. }
            | Cmd::ImportMano { .. }
            | Cmd::ExportManoPkl { .. }
            | Cmd::Parity
            | Cmd::PrepareGrab { .. }
            | Cmd::PrepareContactpose { .. }
    ) {
        deps::ensure_python_deps(&mut env, true)?;
    }
    if matches!(cmd, Cmd::Test { .. }) {
        deps::ensure_web_deps(&mut env, true);
    }
    if matches!(cmd, Cmd::Parity) {
        deps::ensure_parity_deps(&mut env, true)?;
    }
    match cmd {
        Cmd::Setup => {
            println!("xtask: ready.");
            for (k, v) in env.vars() {
                println!("  {k}={v}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Env => unreachable!("handled above"),
        Cmd::Test { args } => {
            let mut unit = cargo(&env, ["test", "--workspace", "--all-targets"]);
            if !args.is_empty() {
                unit.arg("--").args(&args);
            }
            let code = status(unit)?;
            if code != 0 {
                return Ok(exit(code));
            }
            let mut doc = cargo(&env, ["test", "--workspace", "--doc"]);
            if !args.is_empty() {
                doc.arg("--").args(&args);
            }
            Ok(exit(status(doc)?))
        }
        Cmd::Lint => {
            let code = status(cargo(&env, ["fmt", "--all", "--", "--check"]))?;
            if code != 0 {
                eprintln!("xtask: formatting differs; run `cargo fmt --all`.");
                return Ok(exit(code));
            }
            let clippy = cargo(
                &env,
                [
                    "clippy",
                    "--workspace",
                    "--all-targets",
                    "--",
                    "-D",
                    "warnings",
                ],
            );
            let code = status(clippy)?;
            if code != 0 {
                return Ok(exit(code));
            }
            // The libFuzzer binary, which only `fuzz --coverage` builds.
            let coverage = cargo(
                &env,
                [
                    "clippy",
                    "-p",
                    "fuzz",
                    "--features",
                    "coverage",
                    "--all-targets",
                    "--",
                    "-D",
                    "warnings",
                ],
            );
            Ok(exit(status(coverage)?))
        }
        Cmd::Build => Ok(exit(status(cargo(
            &env,
            ["build", "--release", "--workspace"],
        ))?)),
        Cmd::Parity => {
            let mut c = cargo(
                &env,
                [
                    "test",
                    "-p",
                    "mano",
                    "--test",
                    "smplx_parity",
                    "--",
                    "--nocapture",
                ],
            );
            c.env("TPGP_REQUIRE_SMPLX", "1");
            Ok(exit(status(c)?))
        }
        Cmd::ImportMano { pkl, out } => {
            if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
            }
            let code = status(script(&env, "import", &pkl, &out))?;
            if code != 0 {
                return Ok(exit(code));
            }
            let model = out.display().to_string();
            Ok(exit(status(tpgp(
                &env,
                ["hand", "info", "--model", &model],
            ))?))
        }
        Cmd::ExportManoPkl { model, out } => {
            let tmp = std::env::temp_dir().join(format!("tpgp-export-{}.h5", std::process::id()));
            let tmp_s = tmp.display().to_string();
            let code = status(tpgp(
                &env,
                ["hand", "save", "--model", &model, "--out", &tmp_s],
            ))?;
            if code != 0 {
                return Ok(exit(code));
            }
            let code = status(script(&env, "export", &tmp, &out))?;
            let _ = std::fs::remove_file(&tmp);
            Ok(exit(code))
        }
        Cmd::PrepareGrab {
            grab_dir,
            mano,
            out,
        } => {
            let Some(model) = mano_model(&env, &mano)? else {
                return Ok(exit(1));
            };
            let raw = out.with_extension("raw.h5");
            create_parent(&out)?;
            let mut read = python(&env, "grab_npz.py");
            read.arg("read").arg(&grab_dir).arg(&raw);
            let code = status(read)?;
            if code != 0 {
                return Ok(exit(code));
            }
            let mut c = tpgp(&env, ["data", "grab"]);
            c.arg("--raw").arg(&raw).arg("--grab-dir").arg(&grab_dir);
            c.arg("--model").arg(&model).arg("--out").arg(&out);
            Ok(exit(status(c)?))
        }
        Cmd::PrepareContactpose {
            dir,
            mano,
            objects,
            out,
        } => {
            let Some(model) = mano_model(&env, &mano)? else {
                return Ok(exit(1));
            };
            create_parent(&out)?;
            let objects = objects.unwrap_or_else(|| dir.join("..").join("object_models"));
            let mut c = tpgp(&env, ["data", "contactpose"]);
            c.arg("--dir").arg(&dir).arg("--objects").arg(&objects);
            c.arg("--model").arg(&model).arg("--out").arg(&out);
            Ok(exit(status(c)?))
        }
        Cmd::Fuzz { args } => Ok(exit(fuzz::run(&mut env, &args)?)),
        Cmd::SlurmTest => {
            let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
            let root = root.canonicalize().unwrap_or(root);
            slurm::run(&env, &root)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Tpgp { args } | Cmd::External(args) => {
            let mut c = tpgp(&env, []);
            c.args(args);
            Ok(exit(status(c)?))
        }
    }
}

fn cargo<const N: usize>(env: &deps::Env, args: [&str; N]) -> Command {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut c = Command::new(cargo);
    c.args(args);
    env.apply(&mut c);
    c
}

/// Cargo's target folder: `CARGO_TARGET_DIR` when set (relative to the current folder,
/// as cargo reads it), else `root/target`.
fn target_dir(root: &Path) -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR").filter(|d| !d.is_empty()) {
        Some(d) => {
            let d = PathBuf::from(d);
            if d.is_absolute() {
                d
            } else {
                std::env::current_dir().map(|c| c.join(&d)).unwrap_or(d)
            }
        }
        None => root.join("target"),
    }
}

/// The `tpgp` binary in release mode.
fn tpgp<const N: usize>(env: &deps::Env, args: [&str; N]) -> Command {
    let mut c = cargo(env, ["run", "--quiet", "--release", "-p", "tpgp", "--"]);
    c.args(args);
    c
}

/// `scripts/mano_pkl.py CMD SRC DST` with the cached numpy / h5py.
fn script(env: &deps::Env, cmd: &str, src: &Path, dst: &Path) -> Command {
    let mut c = python(env, "mano_pkl.py");
    c.arg(cmd).arg(src).arg(dst);
    c
}

/// `python3 scripts/NAME` with the cached numpy / h5py.
fn python(env: &deps::Env, name: &str) -> Command {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let py = std::env::var("TPGP_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut c = Command::new(py);
    c.arg(root.join("scripts").join(name));
    env.apply(&mut c);
    c
}

fn create_parent(out: &Path) -> Result<(), String> {
    match out.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display())),
        None => Ok(()),
    }
}

/// The hand-model file for `--mano`: an imported .h5 as it is; a MANO pickle is imported
/// into data/models/mano_right.h5 first. `None` when the import failed (it said why).
fn mano_model(env: &deps::Env, mano: &Path) -> Result<Option<PathBuf>, String> {
    if mano.extension().is_some_and(|e| e == "h5") {
        return Ok(Some(mano.to_owned()));
    }
    let h5 = PathBuf::from("data/models/mano_right.h5");
    create_parent(&h5)?;
    Ok((status(script(env, "import", mano, &h5))? == 0).then_some(h5))
}

fn status(mut c: Command) -> Result<i32, String> {
    let st = c
        .status()
        .map_err(|e| format!("could not start {:?}: {e}", c.get_program()))?;
    Ok(st.code().unwrap_or(1))
}

fn exit(code: i32) -> ExitCode {
    ExitCode::from(u8::try_from(code.clamp(0, 255)).unwrap_or(1))
}

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}
