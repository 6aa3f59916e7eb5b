//! Typed helpers over HDF5 (libhdf5 through `hdf5-metno`): reads checked for presence,
//! shape and finiteness, writes of whole datasets and scalar attributes, and an atomic
//! file write. Every failure is a [`FileError`] naming the file and the dataset or
//! attribute.
//!
//! **Checked files.** Every file [`write()`] makes starts with a 512-byte HDF5 user block
//! (libhdf5 and h5py skip it; the superblock follows) holding the length and a 64-bit
//! checksum of everything after it. [`Reader::open`] verifies both before libhdf5 sees a
//! byte, so a damaged file is an error naming it — never a crash inside libhdf5 or a
//! changed value passed on — and any single changed byte is always caught (each step of
//! the checksum is a bijection of its state). [`Reader::open_foreign`] also takes files
//! without the block (written by h5py or another program), whose contents are then only
//! as good as the shape and finiteness checks of each read.
//!
//! **Foreign files in a child process.** libhdf5 can crash on a damaged file it did not
//! write (a segmentation fault, which no error handling survives). A program that calls
//! [`isolate_foreign_reads`] at start (the `tpgp` binary does) has every foreign file
//! first read in full by a child process — itself, run with [`PROBE_ARG`] — so that a
//! crash or a hang there becomes a [`FileError`] naming the file; a file the child read
//! to the end, or stopped at an error libhdf5 reported, is then opened in-process.

use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use hdf5::H5Type;
use hdf5::types::VarLenUnicode;

use crate::FileError;

/// Writes an HDF5 file through `fill`, atomically ([`crate::atomic::write_via`]).
pub fn write(
    path: &Path,
    fill: impl FnOnce(&Writer<'_>) -> hdf5::Result<()>,
) -> Result<(), FileError> {
    crate::atomic::write_via(path, |tmp| -> Result<(), String> {
        let made = || -> hdf5::Result<()> {
            let f = hdf5::File::with_options()
                .with_fcpl(|p| p.userblock(USERBLOCK as u64))
                .create(tmp)?;
            fill(&Writer { file: &f })?;
            f.flush()?;
            // An explicit close: a dropped handle may keep the file open (and locked).
            f.close()
        };
        made().map_err(|e| e.to_string())?;
        seal(tmp).map_err(|e| format!("writing its checksum: {e}"))
    })
}

/// The user block's size: libhdf5's smallest.
pub const USERBLOCK: usize = 512;
/// What a checked file's user block starts with.
const MAGIC: &[u8] = b"tpgp-rs checked HDF5 v1\n";
/// Where every HDF5 file without a user block starts.
const HDF5_SIGNATURE: &[u8] = b"\x89HDF\r\n\x1a\n";

/// Writes the user block of the finished file at `path`: the magic, the checksum and
/// the length of everything after the block.
fn seal(path: &Path) -> std::io::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)?;
    f.seek(SeekFrom::Start(USERBLOCK as u64))?;
    let (sum, len) = crate::checksum(&mut std::io::BufReader::new(&mut f))?;
    f.seek(SeekFrom::Start(0))?;
    f.write_all(&block(sum, len))
}

/// Rewrites the checksum block of a file [`write()`] made so that it vouches for the
/// file's current contents, whatever they are. For fuzzing and tests that need a file
/// whose contents changed while its checksum still holds (what a faulty writer would
/// leave); never for users' files.
pub fn reseal(path: &Path) -> std::io::Result<()> {
    seal(path)
}

/// The user block recording `sum` and `len`: the magic, two lines, zeros.
fn block(sum: u64, len: u64) -> Vec<u8> {
    let mut b = MAGIC.to_vec();
    b.extend_from_slice(format!("fnv1a64-4 {sum:016x}\nbytes {len}\n").as_bytes());
    b.resize(USERBLOCK, 0);
    b
}

/// What the first bytes of a file say it is.
enum Kind {
    /// Ours, its checksum and length verified.
    Checked,
    /// HDF5 without our user block (h5py, another program, or tpgp-rs before checksums).
    Plain,
}

/// Reads the file's head and, for a checked file, verifies its checksum and length.
fn verify(path: &Path) -> Result<Kind, FileError> {
    let err = |m: String| FileError::new(path, m);
    let mut f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
    let mut head = vec![0u8; USERBLOCK];
    let mut got = 0;
    while got < USERBLOCK {
        match f.read(&mut head[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) => return Err(err(e.to_string())),
        }
    }
    if head[..got].starts_with(HDF5_SIGNATURE) {
        return Ok(Kind::Plain);
    }
    if !head[..got].starts_with(MAGIC) || got < USERBLOCK {
        return Err(err(
            "not an HDF5 file, or damaged in its first 512 bytes (neither an HDF5 signature nor \
             a tpgp-rs checksum block)"
                .into(),
        ));
    }
    let text = String::from_utf8_lossy(&head[MAGIC.len()..]);
    let field = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key))
            .map(str::to_owned)
    };
    let parsed = match (field("fnv1a64-4 "), field("bytes ")) {
        (Some(s), Some(l)) => u64::from_str_radix(&s, 16).ok().zip(l.parse::<u64>().ok()),
        _ => None,
    };
    // Byte for byte as written, padding included: no change to the block goes unseen.
    let Some((sum, len)) = parsed.filter(|&(s, l)| block(s, l) == head) else {
        return Err(err("damaged: its checksum block does not parse".into()));
    };
    let (found, n) =
        crate::checksum(&mut std::io::BufReader::new(f)).map_err(|e| err(e.to_string()))?;
    if n != len {
        return Err(err(format!(
            "damaged: {n} bytes after its checksum block where it was written with {len} \
             (truncated or extended)"
        )));
    }
    if found != sum {
        return Err(err(
            "damaged: its contents do not match the checksum written with them (the file \
             changed after it was written)"
                .into(),
        ));
    }
    Ok(Kind::Checked)
}

fn text(s: &str) -> hdf5::Result<VarLenUnicode> {
    s.parse::<VarLenUnicode>()
        .map_err(|e| hdf5::Error::from(e.to_string().as_str()))
}

/// Whole datasets and scalar attributes into an open file.
pub struct Writer<'a> {
    pub file: &'a hdf5::File,
}

impl Writer<'_> {
    /// A dataset of `shape` from row-major `data`.
    pub fn array<T: H5Type>(&self, name: &str, shape: &[usize], data: &[T]) -> hdf5::Result<()> {
        self.file
            .new_dataset::<T>()
            .shape(shape)
            .create(name)?
            .write_raw(data)
    }
    pub fn f64s(&self, name: &str, shape: &[usize], data: &[f64]) -> hdf5::Result<()> {
        self.array(name, shape, data)
    }
    pub fn u32s(&self, name: &str, shape: &[usize], data: &[u32]) -> hdf5::Result<()> {
        self.array(name, shape, data)
    }
    /// A 1-D dataset of UTF-8 strings.
    pub fn strings(&self, name: &str, data: &[String]) -> hdf5::Result<()> {
        let v = data
            .iter()
            .map(|s| text(s))
            .collect::<hdf5::Result<Vec<_>>>()?;
        self.array(name, &[v.len()], &v)
    }
    pub fn group(&self, name: &str) -> hdf5::Result<()> {
        self.file.create_group(name).map(|_| ())
    }
    /// A scalar attribute of the root.
    pub fn attr<T: H5Type>(&self, name: &str, value: &T) -> hdf5::Result<()> {
        self.file
            .new_attr::<T>()
            .shape(())
            .create(name)?
            .write_scalar(value)
    }
    pub fn attr_str(&self, name: &str, value: &str) -> hdf5::Result<()> {
        self.attr(name, &text(value)?)
    }
    pub fn attr_f64(&self, name: &str, value: f64) -> hdf5::Result<()> {
        self.attr(name, &value)
    }
    pub fn attr_u64(&self, name: &str, value: u64) -> hdf5::Result<()> {
        self.attr(name, &value)
    }
}

/// The argument that makes a program answer as [`probe_main`] (first on its command
/// line, the file second).
pub const PROBE_ARG: &str = "__tpgp-h5-probe";

/// How long a child may take to read a foreign file of `len` bytes before it is killed
/// and the file refused: 20 s and 1 s per 10 MiB (libhdf5 reads hundreds of MiB a
/// second; a damaged file can send it into an endless loop).
pub fn probe_timeout(len: u64) -> std::time::Duration {
    PROBE_LIMIT
        .get()
        .copied()
        .unwrap_or_else(|| std::time::Duration::from_secs(20 + len / (10 << 20)))
}

static PROBE_LIMIT: std::sync::OnceLock<std::time::Duration> = std::sync::OnceLock::new();

/// From now on a probe child may take at most `limit` whatever the file's size, instead
/// of [`probe_timeout`]'s default: for the fuzzer, whose small inputs read in
/// milliseconds, so that libhdf5's endless loops are refused quickly. Set once.
pub fn limit_probe_time(limit: std::time::Duration) {
    let _ = PROBE_LIMIT.set(limit);
}

/// Copies the root datasets (f64, u32, i64) and root attributes (strings, i64) of `src`
/// into a new plain HDF5 file at `dst` — no user block, so no checksum: the file another
/// program (h5py) would write with the same contents. For tests and fuzzing of the
/// foreign-file path; other types are an error naming them.
pub fn plain_copy(src: &Path, dst: &Path) -> Result<(), FileError> {
    use hdf5::types::TypeDescriptor as T;
    let at = |p: &Path, what: &str| {
        let p = p.to_path_buf();
        let what = what.to_owned();
        move |e: hdf5::Error| FileError::new(&p, format!("{what}: {e}"))
    };
    let from = hdf5::File::open(src).map_err(at(src, "open"))?;
    let to = hdf5::File::create(dst).map_err(at(dst, "create"))?;
    fn copy<X: H5Type>(ds: &hdf5::Dataset, to: &hdf5::File, name: &str) -> hdf5::Result<()> {
        to.new_dataset::<X>()
            .shape(ds.shape())
            .create(name)?
            .write_raw(&ds.read_raw::<X>()?)
    }
    for name in from.member_names().map_err(at(src, "members"))? {
        let ds = from.dataset(&name).map_err(at(src, &name))?;
        let desc = ds
            .dtype()
            .and_then(|t| t.to_descriptor())
            .map_err(at(src, &name))?;
        match desc {
            T::Float(_) => copy::<f64>(&ds, &to, &name),
            T::Unsigned(_) => copy::<u32>(&ds, &to, &name),
            T::Integer(_) => copy::<i64>(&ds, &to, &name),
            other => {
                return Err(FileError::new(
                    src,
                    format!("dataset {name}: type {other:?} is not copied"),
                ));
            }
        }
        .map_err(at(dst, &name))?;
    }
    for name in from.attr_names().map_err(at(src, "attributes"))? {
        let a = from.attr(&name).map_err(at(src, &name))?;
        let desc = a
            .dtype()
            .and_then(|t| t.to_descriptor())
            .map_err(at(src, &name))?;
        match desc {
            T::VarLenUnicode => {
                let v: VarLenUnicode = a.read_scalar().map_err(at(src, &name))?;
                to.new_attr::<VarLenUnicode>()
                    .create(name.as_str())
                    .and_then(|b| b.write_scalar(&v))
            }
            T::Integer(_) => {
                let v: i64 = a.read_scalar().map_err(at(src, &name))?;
                to.new_attr::<i64>()
                    .create(name.as_str())
                    .and_then(|b| b.write_scalar(&v))
            }
            other => {
                return Err(FileError::new(
                    src,
                    format!("attribute {name}: type {other:?} is not copied"),
                ));
            }
        }
        .map_err(at(dst, &name))?;
    }
    to.close().map_err(at(dst, "close"))
}

/// Groups nested deeper than this are refused (a damaged file's links can make a cycle).
const PROBE_MAX_DEPTH: usize = 64;

static PROBE_EXE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();

/// From now on [`Reader::open_foreign`] has `exe PROBE_ARG FILE` read every foreign file
/// in a child process before this one opens it. `exe` must call [`probe_main`] when its
/// first argument is [`PROBE_ARG`]. Set once; later calls change nothing.
pub fn isolate_foreign_reads(exe: PathBuf) {
    let _ = PROBE_EXE.set(exe);
}

/// For a program's `main`, first thing: when this process was started as a probe child
/// (`exe PROBE_ARG FILE`), [`probe_main`]'s exit code — the process does only that, so a
/// crash inside libhdf5 takes only it down; otherwise `None`.
pub fn serve_probe() -> Option<std::process::ExitCode> {
    let mut args = std::env::args_os().skip(1);
    if args.next().is_none_or(|a| a != PROBE_ARG) {
        return None;
    }
    Some(match args.next() {
        Some(file) => probe_main(Path::new(&file)),
        None => std::process::ExitCode::FAILURE,
    })
}

/// What a program runs for `PROBE_ARG FILE`: [`probe`] the file; exit code 0 when it
/// was read to the end, 1 with the error on stderr when not.
pub fn probe_main(file: &Path) -> std::process::ExitCode {
    match probe(file) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Reads every group, dataset (all of its values, as f64, i64, u64, bool or strings —
/// what this project's readers ask libhdf5 for) and attribute of an HDF5 file: what
/// libhdf5 does for any read of it, so that a file this survives does not crash a
/// reader. Other types' values are not read (their metadata is).
pub fn probe(path: &Path) -> Result<(), FileError> {
    let err = |e: hdf5::Error| FileError::new(path, format!("not a readable HDF5 file ({e})"));
    let budget = value_budget(path);
    let file = hdf5::File::open(path).map_err(err)?;
    let mut stack = vec![((*file).clone(), 0)];
    while let Some((g, depth)) = stack.pop() {
        if depth > PROBE_MAX_DEPTH {
            return Err(FileError::new(
                path,
                format!("groups nested more than {PROBE_MAX_DEPTH} deep (damaged: a cycle?)"),
            ));
        }
        probe_attrs(&g, budget).map_err(err)?;
        for ds in g.datasets().map_err(err)? {
            probe_attrs(&ds, budget).map_err(err)?;
            probe_values(&ds, budget).map_err(err)?;
        }
        stack.extend(g.groups().map_err(err)?.into_iter().map(|s| (s, depth + 1)));
    }
    file.close().map_err(err)
}

/// The most bytes of values a read of `path` may allocate: 64 times the file's size
/// (compression) and at least 256 MiB.
fn value_budget(path: &Path) -> u64 {
    let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    len.saturating_mul(64).max(256 << 20)
}

fn probe_attrs(loc: &hdf5::Location, budget: u64) -> hdf5::Result<()> {
    for name in loc.attr_names()? {
        let a = loc.attr(&name)?;
        probe_values(&a, budget)?;
    }
    Ok(())
}

fn probe_values(c: &hdf5::Container, budget: u64) -> hdf5::Result<()> {
    use hdf5::types::{TypeDescriptor as T, VarLenAscii};
    // A damaged shape can declare terabytes; allocating them would abort the child as if
    // libhdf5 had crashed. Such a dataset's values are left to the readers, which check
    // every shape before they read.
    if (c.size() as u64).saturating_mul(8) > budget {
        return Ok(());
    }
    match c.dtype()?.to_descriptor()? {
        T::Float(_) => drop(c.read_raw::<f64>()?),
        T::Integer(_) => drop(c.read_raw::<i64>()?),
        T::Unsigned(_) => drop(c.read_raw::<u64>()?),
        T::Boolean => drop(c.read_raw::<bool>()?),
        T::VarLenUnicode => drop(c.read_raw::<VarLenUnicode>()?),
        T::VarLenAscii => drop(c.read_raw::<VarLenAscii>()?),
        _ => {}
    }
    Ok(())
}

/// [`probe`]s `path` in a child process, as [`Reader::open_foreign`] does before it opens
/// a foreign file (`Ok` when no executable is registered): a crash or hang of libhdf5
/// becomes an error naming the file.
pub fn probe_isolated(path: &Path) -> Result<(), FileError> {
    probe_in_child(path)
}

/// Has the registered executable ([`isolate_foreign_reads`]) read `path` in a child:
/// `Ok` when the child read it to the end or stopped at an error libhdf5 reported (the
/// in-process read then meets the same error, or reads only parts the damage spares), or
/// when no executable is registered; an error naming the file when the child was killed
/// by a signal (libhdf5 crashed) or ran past [`probe_timeout`].
fn probe_in_child(path: &Path) -> Result<(), FileError> {
    let Some(exe) = PROBE_EXE.get() else {
        return Ok(());
    };
    let err = |m: String| FileError::new(path, m);
    let mut child = std::process::Command::new(exe)
        .arg(PROBE_ARG)
        .arg(path)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .map_err(|e| err(format!("could not start {} to read it: {e}", exe.display())))?;
    let started = std::time::Instant::now();
    let limit = probe_timeout(std::fs::metadata(path).map(|m| m.len()).unwrap_or(0));
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break s,
            Ok(None) if started.elapsed() > limit => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(err(format!(
                    "libhdf5 did not finish reading it in {} s, in a separate process \
                     (damaged: an endless loop?)",
                    limit.as_secs_f64()
                )));
            }
            Ok(None) => std::thread::sleep(std::time::Duration::from_millis(2)),
            Err(e) => return Err(err(format!("waiting for the reader process: {e}"))),
        }
    };
    match status.code() {
        Some(0 | 1) => Ok(()),
        Some(c) => Err(err(format!(
            "the process reading it ({}) exited with code {c}",
            exe.display()
        ))),
        None => Err(err(format!(
            "reading it crashed the separate process that tried ({status}): the file is \
             damaged or not HDF5 as libhdf5 expects"
        ))),
    }
}

/// An open file whose reads name it in every error.
pub struct Reader {
    pub file: hdf5::File,
    pub path: PathBuf,
    /// [`value_budget`] of the file, taken once at open.
    budget: u64,
}

impl Reader {
    /// Opens a file this project wrote ([`write()`]), after verifying its checksum; a file
    /// without one is refused.
    pub fn open(path: &Path) -> Result<Self, FileError> {
        Self::open_as(path, false)
    }

    /// Opens a file another program may have written (a hand model from h5py, GRAB's
    /// conversion): verified when it carries our checksum, else read as it is.
    pub fn open_foreign(path: &Path) -> Result<Self, FileError> {
        Self::open_as(path, true)
    }

    fn open_as(path: &Path, foreign: bool) -> Result<Self, FileError> {
        if !path.is_file() {
            return Err(FileError::new(path, "no such file"));
        }
        if let Kind::Plain = verify(path)? {
            if !foreign {
                return Err(FileError::new(
                    path,
                    "has no tpgp-rs checksum (written before files carried one, or by another \
                     program); make it again with this version",
                ));
            }
            probe_in_child(path)?;
        }
        let file = hdf5::File::open(path)
            .map_err(|e| FileError::new(path, format!("not a readable HDF5 file ({e})")))?;
        Ok(Self {
            file,
            path: path.to_owned(),
            budget: value_budget(path),
        })
    }

    pub fn err(&self, message: impl Into<String>) -> FileError {
        FileError::new(&self.path, message)
    }

    /// Closes the file now (a dropped handle may keep it open and locked a while).
    pub fn close(self) -> Result<(), FileError> {
        let path = self.path;
        self.file
            .close()
            .map_err(|e| FileError::new(path, e.to_string()))
    }

    /// The dataset `name` with a shape matching `dims` (`None` = any length there).
    fn dataset(
        &self,
        name: &str,
        dims: &[Option<usize>],
    ) -> Result<(hdf5::Dataset, Vec<usize>), FileError> {
        if !self.file.link_exists(name) {
            return Err(self.err(format!("dataset `{name}` is missing")));
        }
        let d = self
            .file
            .dataset(name)
            .map_err(|e| self.err(format!("dataset `{name}`: {e}")))?;
        let shape = d.shape();
        let fits = shape.len() == dims.len()
            && shape
                .iter()
                .zip(dims)
                .all(|(s, e)| e.is_none_or(|e| e == *s));
        if !fits {
            let want: Vec<String> = dims
                .iter()
                .map(|e| e.map_or("*".into(), |e| e.to_string()))
                .collect();
            return Err(self.err(format!(
                "dataset `{name}` has shape {shape:?}, expected [{}]",
                want.join(", ")
            )));
        }
        // A damaged shape can declare terabytes, whose allocation would abort the process.
        let values = shape.iter().fold(1u64, |n, &s| n.saturating_mul(s as u64));
        if values.saturating_mul(8) > self.budget {
            return Err(self.err(format!(
                "dataset `{name}` declares shape {shape:?} ({values} values), more than a file \
                 of this size can hold (damaged?)"
            )));
        }
        Ok((d, shape))
    }

    /// A whole array of the given shape, row-major, with its shape.
    pub fn array<T: H5Type>(
        &self,
        name: &str,
        dims: &[Option<usize>],
    ) -> Result<(Vec<T>, Vec<usize>), FileError> {
        let (d, shape) = self.dataset(name, dims)?;
        let v = d
            .read_raw::<T>()
            .map_err(|e| self.err(format!("dataset `{name}`: {e}")))?;
        Ok((v, shape))
    }

    /// A finite f64 array of the given shape (`None` = any length on that axis).
    pub fn f64s(
        &self,
        name: &str,
        dims: &[Option<usize>],
    ) -> Result<(Vec<f64>, Vec<usize>), FileError> {
        let (v, shape) = self.array::<f64>(name, dims)?;
        self.finite(name, v.iter().map(|x| x.is_finite()))?;
        Ok((v, shape))
    }

    /// A finite f32 array of the given shape.
    pub fn f32s(
        &self,
        name: &str,
        dims: &[Option<usize>],
    ) -> Result<(Vec<f32>, Vec<usize>), FileError> {
        let (v, shape) = self.array::<f32>(name, dims)?;
        self.finite(name, v.iter().map(|x| x.is_finite()))?;
        Ok((v, shape))
    }

    fn finite(&self, name: &str, mut ok: impl Iterator<Item = bool>) -> Result<(), FileError> {
        match ok.position(|f| !f) {
            Some(i) => Err(self.err(format!(
                "dataset `{name}` holds a non-finite value at flat index {i}"
            ))),
            None => Ok(()),
        }
    }

    pub fn u32s(
        &self,
        name: &str,
        dims: &[Option<usize>],
    ) -> Result<(Vec<u32>, Vec<usize>), FileError> {
        self.array(name, dims)
    }

    /// A 1-D dataset of strings (`len`: its expected length, if known).
    pub fn strings(&self, name: &str, len: Option<usize>) -> Result<Vec<String>, FileError> {
        let (v, _) = self.array::<VarLenUnicode>(name, &[len])?;
        Ok(v.iter().map(|s| s.as_str().to_owned()).collect())
    }

    /// A scalar attribute of the root.
    pub fn attr<T: H5Type>(&self, name: &str) -> Result<T, FileError> {
        self.file
            .attr(name)
            .and_then(|a| a.read_scalar::<T>())
            .map_err(|e| self.err(format!("attribute `{name}`: {e}")))
    }

    pub fn attr_str(&self, name: &str) -> Result<String, FileError> {
        self.attr::<VarLenUnicode>(name)
            .map(|s| s.as_str().to_owned())
    }

    pub fn attr_f64(&self, name: &str) -> Result<f64, FileError> {
        self.attr(name)
    }

    pub fn attr_u64(&self, name: &str) -> Result<u64, FileError> {
        self.attr(name)
    }

    /// Whether `name` (a dataset or group path) exists.
    pub fn exists(&self, name: &str) -> bool {
        self.file.link_exists(name)
    }

    /// Member names of group `name`.
    pub fn members(&self, name: &str) -> Result<Vec<String>, FileError> {
        self.file
            .group(name)
            .and_then(|g| g.member_names())
            .map_err(|e| self.err(format!("group `{name}`: {e}")))
    }

    /// A scalar attribute of the group `group`.
    pub fn group_attr<T: H5Type>(&self, group: &str, name: &str) -> Result<T, FileError> {
        self.file
            .group(group)
            .and_then(|g| g.attr(name))
            .and_then(|a| a.read_scalar::<T>())
            .map_err(|e| self.err(format!("attribute `{group}/@{name}`: {e}")))
    }

    pub fn group_attr_str(&self, group: &str, name: &str) -> Result<String, FileError> {
        self.group_attr::<VarLenUnicode>(group, name)
            .map(|s| s.as_str().to_owned())
    }

    pub fn group_attr_f64(&self, group: &str, name: &str) -> Result<f64, FileError> {
        self.group_attr(group, name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors_name_the_file_and_dataset() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.h5");
        write(&p, |w| {
            w.group("g")?;
            w.f64s("g/a", &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])?;
            w.f64s("bad", &[2], &[1.0, f64::NAN])?;
            w.strings("names", &["a".into(), "bé".into()])?;
            w.attr_u64("version", 3)
        })
        .unwrap();
        let r = Reader::open(&p).unwrap();
        let (a, s) = r.f64s("g/a", &[None, Some(3)]).unwrap();
        assert_eq!((a.len(), s), (6, vec![2, 3]));
        assert_eq!(r.strings("names", Some(2)).unwrap(), ["a", "bé"]);
        assert_eq!(r.attr_u64("version").unwrap(), 3);
        let e = r.f64s("g/a", &[Some(3), Some(3)]).unwrap_err().to_string();
        assert!(
            e.contains("x.h5") && e.contains("g/a") && e.contains("[3, 3]"),
            "{e}"
        );
        let e = r.f64s("bad", &[None]).unwrap_err().to_string();
        assert!(e.contains("non-finite") && e.contains("index 1"), "{e}");
        let e = r.f64s("nope", &[None]).unwrap_err().to_string();
        assert!(e.contains("`nope` is missing"), "{e}");
        let e = Reader::open(&dir.path().join("none.h5"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("none.h5") && e.contains("no such file"), "{e}");
    }

    fn small(p: &Path) {
        write(p, |w| {
            w.f64s("a", &[4, 8], &(0..32).map(f64::from).collect::<Vec<_>>())?;
            w.u32s("i", &[5], &[1, 2, 3, 4, 5])?;
            w.strings("names", &["can_0".into(), "box_1".into()])?;
            w.attr_str("format", "test")?;
            w.attr_u64("seed", 7)
        })
        .unwrap();
    }

    #[test]
    fn every_changed_byte_of_a_written_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("checked.h5");
        small(&p);
        let good = std::fs::read(&p).unwrap();
        assert!(good.starts_with(MAGIC) && good[USERBLOCK..].starts_with(HDF5_SIGNATURE));
        Reader::open(&p).unwrap().close().unwrap();
        let mut rng = crate::SplitMix(3);
        for at in 0..good.len() {
            let mut bad = good.clone();
            // A random non-zero change of this byte.
            bad[at] ^= 1 + (rng.next_u64() % 255) as u8;
            std::fs::write(&p, &bad).unwrap();
            for foreign in [false, true] {
                let e = Reader::open_as(&p, foreign)
                    .err()
                    .unwrap_or_else(|| panic!("byte {at} changed, accepted"))
                    .to_string();
                assert!(e.contains("checked.h5"), "{e}");
            }
        }
        // Truncated and extended copies.
        std::fs::write(&p, &good[..good.len() - 1]).unwrap();
        let e = Reader::open(&p).err().unwrap().to_string();
        assert!(e.contains("truncated or extended"), "{e}");
        std::fs::write(&p, [good.as_slice(), b"x"].concat()).unwrap();
        assert!(Reader::open(&p).is_err());
        std::fs::write(&p, &good[..100]).unwrap();
        assert!(Reader::open(&p).is_err());
    }

    #[test]
    fn a_file_without_the_checksum_is_read_only_as_foreign() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("plain.h5");
        {
            let f = hdf5::File::create(&p).unwrap();
            f.new_dataset::<f64>()
                .shape([2])
                .create("a")
                .unwrap()
                .write_raw(&[1.5, 2.5])
                .unwrap();
            f.close().unwrap();
        }
        let e = Reader::open(&p).err().unwrap().to_string();
        assert!(
            e.contains("plain.h5") && e.contains("no tpgp-rs checksum"),
            "{e}"
        );
        let r = Reader::open_foreign(&p).unwrap();
        assert_eq!(r.f64s("a", &[Some(2)]).unwrap().0, [1.5, 2.5]);
        // A checked file reads the same either way.
        let q = dir.path().join("checked.h5");
        small(&q);
        let a = Reader::open(&q).unwrap().f64s("a", &[None, None]).unwrap();
        let b = Reader::open_foreign(&q)
            .unwrap()
            .f64s("a", &[None, None])
            .unwrap();
        assert_eq!(a, b);
    }
}
