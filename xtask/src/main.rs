//! `cargo xtask` — the project's bootstrapper.
//!
//! It links no native library, so it builds on a bare machine. Every command first makes
//! sure the native dependencies exist (libtorch 2.13.0 for tch 0.26, libhdf5, a C++
//! compiler), installing what is missing, then runs the real work with the right
//! environment: the test suite, lints, or the `tpgp` binary in release mode.

mod deps;

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use clap::{Parser, Subcommand};

const AFTER_HELP: &str = "\
Any other command is passed to the `tpgp` binary (built in release mode):
  config   check / show experiment configs
  hand     hand models: info, export meshes, pose, save model files
  mesh     object meshes: check, signed distances, overlap volumes, the procedural set
  data     benchmarks: synthesise grasps and problems (synth), inspect files (info)
  sim      physics: the lift test (GSR) and simulation displacement (SD)
  train-hposer   train the pose prior (resumes from its --out folder)
  eval     run methods on a benchmark and print Tables I-III (the main job)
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
    /// `cargo fmt --check` and `cargo clippy --workspace --all-targets -- -D warnings`.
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
        Cmd::Test { .. } | Cmd::ImportMano { .. } | Cmd::ExportManoPkl { .. } | Cmd::Parity
    ) {
        deps::ensure_python_deps(&mut env, true)?;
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
            Ok(exit(status(clippy)?))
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

/// The `tpgp` binary in release mode.
fn tpgp<const N: usize>(env: &deps::Env, args: [&str; N]) -> Command {
    let mut c = cargo(env, ["run", "--quiet", "--release", "-p", "tpgp", "--"]);
    c.args(args);
    c
}

/// `scripts/mano_pkl.py CMD SRC DST` with the cached numpy / h5py.
fn script(env: &deps::Env, cmd: &str, src: &Path, dst: &Path) -> Command {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let py = std::env::var("TPGP_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut c = Command::new(py);
    c.arg(root.join("scripts").join("mano_pkl.py"))
        .arg(cmd)
        .arg(src)
        .arg(dst);
    env.apply(&mut c);
    c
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
