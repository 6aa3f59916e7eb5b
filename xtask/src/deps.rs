//! Native dependencies: find them, install what is missing, describe the environment.
//!
//! Installs are idempotent and safe to interrupt: libtorch goes into a temporary folder
//! that is renamed into place only once complete, so a half-finished download is never
//! mistaken for a usable libtorch.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The libtorch version tch 0.26 is built against.
pub const TORCH_VERSION: &str = "2.13.0";
/// PyPI has no CPU-only torch wheel; the CUDA wheel runs on CPU with these two beside it
/// (torch finds them through its RPATH, so they must share the `--target` folder).
const PIP_PACKAGES: [&str; 3] = [
    "torch==2.13.0",
    "nvidia-cuda-runtime==13.0.96",
    "nvidia-cuda-cupti==13.0.85",
];
const COMPLETE_MARKER: &str = ".tpgp-complete";

/// Python packages for the test suite's cross-checks (h5py as an independent reader of
/// our HDF5 files) and for `scripts/mano_pkl.py`.
const PY_PACKAGES: [&str; 2] = ["numpy==2.4.6", "h5py==3.16.0"];
const PY_DEPS_DIR: &str = "pydeps-numpy2.4.6-h5py3.16.0";

/// The environment the real commands need.
pub struct Env {
    libtorch: PathBuf,
    /// Folders of Python packages (numpy, h5py; torch and smplx for parity), if set up.
    pub python_path: Vec<PathBuf>,
    /// The browser cross-checks' Node packages (`node_modules`) and Chromium, if set up.
    pub web: Option<(PathBuf, PathBuf)>,
}

impl Env {
    /// Variables to set, in a stable order.
    pub fn vars(&self) -> Vec<(&'static str, String)> {
        let lib = self.libtorch.join("lib");
        let ld = match std::env::var("LD_LIBRARY_PATH") {
            Ok(old) if !old.is_empty() => {
                if old.split(':').any(|p| Path::new(p) == lib) {
                    old
                } else {
                    format!("{}:{old}", lib.display())
                }
            }
            _ => lib.display().to_string(),
        };
        let mut v = vec![
            ("LIBTORCH", self.libtorch.display().to_string()),
            // torch-sys gives our binaries no rpath; the loader needs this (tests included).
            ("LD_LIBRARY_PATH", ld),
            ("TPGP_PYTHON", python()),
        ];
        if !self.python_path.is_empty() {
            let joined: Vec<String> = self
                .python_path
                .iter()
                .map(|p| p.display().to_string())
                .collect();
            v.push(("PYTHONPATH", joined.join(":")));
            // Tests that cross-check against h5py / numpy must run here, not skip.
            v.push(("TPGP_REQUIRE_PYTHON_CHECKS", "1".into()));
        }
        if let Some((modules, chromium)) = &self.web {
            v.push(("TPGP_NODE_PATH", modules.display().to_string()));
            v.push(("TPGP_CHROMIUM", chromium.display().to_string()));
            // The glTF validator and browser checks must run here, not skip.
            v.push(("TPGP_REQUIRE_BROWSER_CHECKS", "1".into()));
        }
        v
    }

    pub fn apply(&self, c: &mut Command) {
        for (k, v) in self.vars() {
            c.env(k, v);
        }
    }
}

/// Ensures libtorch, libhdf5 and a C++ compiler. With `verbose`, says what it does.
pub fn ensure_all(verbose: bool) -> Result<Env, String> {
    ensure_cxx(verbose)?;
    ensure_hdf5(verbose)?;
    let libtorch = ensure_libtorch(verbose)?;
    Ok(Env {
        libtorch,
        python_path: Vec::new(),
        web: None,
    })
}

fn say(verbose: bool, msg: &str) {
    if verbose {
        eprintln!("xtask: {msg}");
    }
}

fn cache_dir() -> Result<PathBuf, String> {
    if let Some(d) = std::env::var_os("TPGP_CACHE_DIR") {
        return Ok(PathBuf::from(d));
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return Ok(PathBuf::from(d).join("tpgp-rs"));
    }
    match std::env::var_os("HOME") {
        Some(h) => Ok(PathBuf::from(h).join(".cache").join("tpgp-rs")),
        None => Err("neither TPGP_CACHE_DIR, XDG_CACHE_HOME nor HOME is set; \
                     set TPGP_CACHE_DIR to a writable folder"
            .into()),
    }
}

fn looks_like_libtorch(dir: &Path) -> bool {
    dir.join("lib").join("libtorch_cpu.so").is_file() && dir.join("include").join("torch").is_dir()
}

fn ensure_libtorch(verbose: bool) -> Result<PathBuf, String> {
    if let Some(user) = std::env::var_os("LIBTORCH") {
        let p = PathBuf::from(user);
        if !looks_like_libtorch(&p) {
            return Err(format!(
                "LIBTORCH={} has no lib/libtorch_cpu.so or include/torch; \
                 point it at a libtorch {TORCH_VERSION} folder, or unset it to let xtask install one",
                p.display()
            ));
        }
        say(
            verbose,
            &format!("using LIBTORCH={} (from the environment)", p.display()),
        );
        return Ok(p);
    }
    let cache = cache_dir()?;
    let dest = cache.join(format!("libtorch-{TORCH_VERSION}-pypi"));
    let torch = dest.join("torch");
    if dest.join(COMPLETE_MARKER).is_file() && looks_like_libtorch(&torch) {
        say(
            verbose,
            &format!("libtorch {TORCH_VERSION}: {}", torch.display()),
        );
        return Ok(torch);
    }
    say(
        verbose,
        &format!(
            "installing libtorch {TORCH_VERSION} from PyPI into {} (about 530 MB; once per machine)",
            dest.display()
        ),
    );
    pip_install_atomic(&PIP_PACKAGES, &dest, true).map_err(|e| {
        format!(
            "{e}; check your network access to PyPI, or set LIBTORCH to an existing \
             libtorch {TORCH_VERSION}"
        )
    })?;
    if !looks_like_libtorch(&torch) {
        let _ = fs::remove_dir_all(&dest);
        return Err("the torch wheel did not contain lib/libtorch_cpu.so and include/torch".into());
    }
    say(
        verbose,
        &format!("libtorch {TORCH_VERSION}: {}", torch.display()),
    );
    Ok(torch)
}

fn python() -> String {
    std::env::var("TPGP_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// Installs numpy and h5py into the cache (once) for the Python cross-checks and scripts.
pub fn ensure_python_deps(env: &mut Env, verbose: bool) -> Result<(), String> {
    ensure_pip_folder(env, verbose, &PY_PACKAGES, PY_DEPS_DIR, false, "")
}

/// Installs `packages` into the cache folder `folder` (once, [`pip_install_atomic`]) and
/// puts it on the environment's Python path; `note` is added to the message.
fn ensure_pip_folder(
    env: &mut Env,
    verbose: bool,
    packages: &[&str],
    folder: &str,
    no_deps: bool,
    note: &str,
) -> Result<(), String> {
    let dest = cache_dir()?.join(folder);
    if !dest.join(COMPLETE_MARKER).is_file() {
        say(
            verbose,
            &format!(
                "installing {} into {}{note}",
                packages.join(" "),
                dest.display()
            ),
        );
        pip_install_atomic(packages, &dest, no_deps)?;
    }
    env.python_path.push(dest);
    Ok(())
}

/// npm packages of the browser cross-checks: the Khronos glTF validator and Playwright's
/// browser driver (it drives Debian's Chromium; no browser download).
const NPM_PACKAGES: [&str; 2] = ["gltf-validator@2.0.0-dev.3.10", "playwright-core@1.64.1"];
const NPM_DEPS_DIR: &str = "npm-gltf-validator2.0.0-dev.3.10-playwright-core1.64.1";
const CHROMIUM: &str = "/usr/bin/chromium";

/// Node packages into the cache (once) and Debian's Chromium (when root) for the glTF
/// and report checks. Not fatal: without them those tests skip and say why.
pub fn ensure_web_deps(env: &mut Env, verbose: bool) {
    match web_deps(verbose) {
        Ok(w) => env.web = Some(w),
        Err(e) => eprintln!(
            "xtask: warning: {e}; the glTF-validator and browser checks of the report will be skipped"
        ),
    }
}

fn web_deps(verbose: bool) -> Result<(PathBuf, PathBuf), String> {
    if !have("node", &["--version"]) || !have("npm", &["--version"]) {
        return Err("Node.js and npm are not installed".into());
    }
    let dest = cache_dir()?.join(NPM_DEPS_DIR);
    if !dest.join(COMPLETE_MARKER).is_file() {
        say(
            verbose,
            &format!(
                "installing {} into {}",
                NPM_PACKAGES.join(" "),
                dest.display()
            ),
        );
        install_atomic(&NPM_PACKAGES, &dest, |tmp| {
            let st = Command::new("npm")
                .args([
                    "install",
                    "--no-audit",
                    "--no-fund",
                    "--no-save",
                    "--silent",
                    "--prefix",
                ])
                .arg(tmp)
                .args(NPM_PACKAGES)
                .env("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")
                .status()
                .map_err(|e| format!("cannot run npm: {e}"))?;
            if st.success() {
                Ok(())
            } else {
                Err(format!(
                    "`npm install {}` failed ({st})",
                    NPM_PACKAGES.join(" ")
                ))
            }
        })?;
    }
    if !Path::new(CHROMIUM).is_file() {
        apt_install(
            verbose,
            "Chromium (for the report's browser check)",
            &["chromium"],
        )?;
    }
    if !have(CHROMIUM, &["--version"]) {
        return Err(format!("{CHROMIUM} does not run"));
    }
    Ok((dest.join("node_modules"), PathBuf::from(CHROMIUM)))
}

/// atheris (libFuzzer for Python) into the cache (once), for the coverage-guided fuzzing
/// of the MANO pickle importer; numpy and h5py come from [`ensure_python_deps`].
pub fn ensure_fuzz_python_deps(env: &mut Env, verbose: bool) -> Result<(), String> {
    ensure_pip_folder(
        env,
        verbose,
        &["atheris==2.3.0"],
        "pyfuzz-atheris2.3.0",
        true,
        "",
    )
}

/// torch and smplx for the parity check against smplx's MANO layer (≈ 4.7 GB: torch
/// brings its CUDA libraries), installed once into the cache.
pub fn ensure_parity_deps(env: &mut Env, verbose: bool) -> Result<(), String> {
    ensure_pip_folder(
        env,
        verbose,
        &["torch==2.13.0", "smplx==0.1.28"],
        "parity-torch2.13.0-smplx0.1.28",
        false,
        " (≈ 4.7 GB, once)",
    )
}

/// `pip install --target` into a temporary folder beside `dest`, renamed into place
/// only when complete (so an interrupted install is never mistaken for a finished one).
pub fn pip_install_atomic(packages: &[&str], dest: &Path, no_deps: bool) -> Result<(), String> {
    install_atomic(packages, dest, |tmp| {
        let py = python();
        let mut pip = Command::new(&py);
        pip.args([
            "-m",
            "pip",
            "install",
            "--no-cache-dir",
            "--disable-pip-version-check",
            "--quiet",
        ]);
        if no_deps {
            pip.arg("--no-deps");
        }
        pip.arg("--target").arg(tmp).args(packages);
        let st = pip
            .status()
            .map_err(|e| format!("cannot run `{py} -m pip` ({e}); install Python 3 with pip"))?;
        if st.success() {
            Ok(())
        } else {
            Err(format!(
                "`{py} -m pip install {}` failed ({st})",
                packages.join(" ")
            ))
        }
    })
}

/// Runs `install` into a temporary folder beside `dest` and renames it into place only
/// when it succeeded, with a marker listing `packages`; a failed install leaves nothing.
fn install_atomic(
    packages: &[&str],
    dest: &Path,
    install: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), String> {
    let parent = dest.parent().ok_or("install folder has no parent")?;
    fs::create_dir_all(parent).map_err(|e| format!("cannot create {}: {e}", parent.display()))?;
    remove_stale_partials(parent);
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    fs::create_dir_all(&tmp).map_err(|e| format!("cannot create {}: {e}", tmp.display()))?;
    if let Err(e) = install(&tmp) {
        let _ = fs::remove_dir_all(&tmp);
        return Err(e);
    }
    fs::write(tmp.join(COMPLETE_MARKER), packages.join("\n"))
        .map_err(|e| format!("cannot write to {}: {e}", tmp.display()))?;
    if dest.exists() {
        fs::remove_dir_all(dest).map_err(|e| format!("cannot remove {}: {e}", dest.display()))?;
    }
    fs::rename(&tmp, dest)
        .map_err(|e| format!("cannot move {} to {}: {e}", tmp.display(), dest.display()))
}

/// Partial installs left by interrupted runs whose process is gone.
fn remove_stale_partials(cache: &Path) {
    let Ok(entries) = fs::read_dir(cache) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some((_, pid)) = name.split_once(".partial-") else {
            continue;
        };
        let alive = Path::new("/proc").join(pid).exists();
        if !alive {
            let _ = fs::remove_dir_all(e.path());
        }
    }
}

fn have(cmd: &str, args: &[&str]) -> bool {
    Command::new(cmd)
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// Installs Debian packages when we are root and have apt; otherwise says what to run.
pub fn apt_install(verbose: bool, what: &str, packages: &[&str]) -> Result<(), String> {
    let cmd = format!("apt-get install -y {}", packages.join(" "));
    if !(is_root() && have("apt-get", &["--version"])) {
        return Err(format!(
            "{what} is missing. Install it, then rerun:\n    sudo {cmd}\n\
             (or the equivalent for your system)"
        ));
    }
    say(
        verbose,
        &format!("{what} is missing; running `apt-get update && {cmd}`"),
    );
    let update = Command::new("apt-get")
        .args(["update", "-qq"])
        .env("DEBIAN_FRONTEND", "noninteractive")
        .status()
        .map_err(|e| format!("apt-get update: {e}"))?;
    if !update.success() {
        return Err(format!("apt-get update failed ({update}); then run: {cmd}"));
    }
    let st = Command::new("apt-get")
        .args(["install", "-y", "-qq", "--no-install-recommends"])
        .args(packages)
        .env("DEBIAN_FRONTEND", "noninteractive")
        .status()
        .map_err(|e| format!("apt-get install: {e}"))?;
    if !st.success() {
        return Err(format!("`{cmd}` failed ({st})"));
    }
    Ok(())
}

fn hdf5_present() -> bool {
    std::env::var_os("HDF5_DIR").is_some() || have("pkg-config", &["--exists", "hdf5"])
}

fn ensure_hdf5(verbose: bool) -> Result<(), String> {
    if hdf5_present() {
        return Ok(());
    }
    apt_install(
        verbose,
        "libhdf5 (headers and pkg-config file)",
        &["libhdf5-dev", "pkg-config"],
    )?;
    if !hdf5_present() {
        return Err(
            "libhdf5-dev is installed but `pkg-config --exists hdf5` still fails; \
                    set HDF5_DIR to your HDF5 installation"
                .into(),
        );
    }
    Ok(())
}

fn ensure_cxx(verbose: bool) -> Result<(), String> {
    if std::env::var_os("CXX").is_some()
        || have("c++", &["--version"])
        || have("g++", &["--version"])
    {
        return Ok(());
    }
    apt_install(
        verbose,
        "a C++ compiler (torch-sys builds a small C++ shim)",
        &["g++"],
    )
}
