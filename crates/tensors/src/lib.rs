//! The tensor runtime every differentiable crate shares.
//!
//! - [`parse_device`]: `cpu` / `cuda` / `cuda:N` from a config or flag, with an error when
//!   CUDA is asked for but this libtorch has none (instead of a crash deep inside a kernel).
//! - [`save`] / [`load`]: safetensors files (readable from PyTorch and numpy) carrying a
//!   checksum of themselves in their `__metadata__`, verified before a byte is used, and
//!   whose tensor names and shapes are checked on load, so a damaged, wrong or truncated
//!   checkpoint gives an error naming the file (and the tensor).
//!
//! - [`Adam`]: Adam on plain tensors with a per-sample mask and savable state.
//!
//! Convention for all crates above this one: tensors are `f32` unless a doc says
//! otherwise, batch dims first (`[B, T, …]`), lengths in metres.

pub mod adam;
pub mod checkpoint;

pub use adam::{Adam, descend, trainable};

use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor};

/// A tensor-runtime error, naming the file or setting at fault.
#[derive(Debug, thiserror::Error)]
pub enum TensorError {
    #[error("unknown device {0:?}: use \"cpu\", \"cuda\" or \"cuda:N\"")]
    BadDevice(String),
    #[error(
        "device {requested:?} was asked for, but {reason}; use --device cpu or a CUDA build of \
         libtorch (set LIBTORCH to it)"
    )]
    NoCuda { requested: String, reason: String },
    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("cannot read {path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("{path}: tensor `{name}` is missing (the file has: {have})")]
    Missing {
        path: PathBuf,
        name: String,
        have: String,
    },
    #[error("{path}: tensor `{name}` has shape {got:?}, expected {expected:?}")]
    Shape {
        path: PathBuf,
        name: String,
        got: Vec<i64>,
        expected: Vec<i64>,
    },
    #[error("{path}: tensor `{name}` contains NaN or infinite values")]
    NonFinite { path: PathBuf, name: String },
}

/// Parses a device name and checks that it is usable here.
pub fn parse_device(name: &str) -> Result<Device, TensorError> {
    let dev = match name {
        "cpu" => return Ok(Device::Cpu),
        "cuda" => 0,
        other => other
            .strip_prefix("cuda:")
            .and_then(|n| n.parse::<usize>().ok())
            .ok_or_else(|| TensorError::BadDevice(name.to_owned()))?,
    };
    if !tch::Cuda::is_available() {
        return Err(TensorError::NoCuda {
            requested: name.to_owned(),
            reason: "this libtorch sees no CUDA device".into(),
        });
    }
    let count = tch::Cuda::device_count();
    if dev as i64 >= count {
        return Err(TensorError::NoCuda {
            requested: name.to_owned(),
            reason: format!("only {count} CUDA device(s) exist"),
        });
    }
    Ok(Device::Cuda(dev))
}

/// Writes named tensors as a safetensors file (moved to CPU, contiguous), atomically: the
/// data goes to a temporary file beside `path` that is renamed over it when complete.
pub fn save(path: &Path, tensors: &[(&str, &Tensor)]) -> Result<(), TensorError> {
    let werr = |message: String| TensorError::Write {
        path: path.to_owned(),
        message,
    };
    let cpu: Vec<(&str, Tensor)> = tensors
        .iter()
        .map(|(n, t)| (*n, t.detach().to_device(Device::Cpu).contiguous()))
        .collect();
    util::atomic::write_via(path, |tmp| -> Result<(), String> {
        Tensor::write_safetensors(&cpu, tmp).map_err(|e| e.to_string())?;
        let plain = std::fs::read(tmp).map_err(|e| e.to_string())?;
        std::fs::write(tmp, seal(&plain)?).map_err(|e| e.to_string())
    })
    .map_err(|e| werr(e.message))
}

/// The `__metadata__` entry that carries a checkpoint's checksum: its prefix, then 16
/// hex digits.
const CHECKSUM_ENTRY: &str = "\"tpgp-rs.checksum\":\"fnv1a64-4 ";

/// The safetensors file `plain` with a checksum of itself in its header's
/// `__metadata__` ([`util::checksum`] over the whole file, the 16 digits counted as
/// zeros): any changed byte, header or data, then fails [`verify`]. The data offsets are
/// relative to the data section, so a longer header moves nothing; it is padded with
/// spaces to 8 bytes, as safetensors' own writer does.
fn seal(plain: &[u8]) -> Result<Vec<u8>, String> {
    let (header, data) = split(plain).ok_or("not a safetensors file")?;
    let body = header.trim_end();
    let rest = body
        .strip_prefix('{')
        .filter(|_| !body.contains("__metadata__"))
        .ok_or("unexpected safetensors header")?;
    let comma = if rest.trim_start().starts_with('}') {
        ""
    } else {
        ","
    };
    let mut h = format!(
        "{{\"__metadata__\":{{{CHECKSUM_ENTRY}{}\"}}{comma}{rest}",
        "0".repeat(16)
    );
    while (h.len() + 8) % 8 != 0 {
        h.push(' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(data);
    let (sum, _) = util::checksum(&mut out.as_slice()).map_err(|e| e.to_string())?;
    let at = 8 + h.find(CHECKSUM_ENTRY).ok_or("checksum entry lost")? + CHECKSUM_ENTRY.len();
    out[at..at + 16].copy_from_slice(format!("{sum:016x}").as_bytes());
    Ok(out)
}

/// A safetensors file's header (UTF-8) and data section.
fn split(bytes: &[u8]) -> Option<(&str, &[u8])> {
    let n = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?);
    let end = usize::try_from(n).ok()?.checked_add(8)?;
    let header = std::str::from_utf8(bytes.get(8..end)?).ok()?;
    Some((header, &bytes[end..]))
}

/// Checks a checkpoint written by [`save`] against the checksum in its header before
/// anything reads it; a file without one (another program's, or written before
/// checkpoints carried one) is refused.
fn verify(path: &Path) -> Result<(), TensorError> {
    let bad = |message: &str| TensorError::Read {
        path: path.to_owned(),
        message: message.to_owned(),
    };
    let mut bytes = std::fs::read(path).map_err(|e| bad(&e.to_string()))?;
    let Some((header, _)) = split(&bytes) else {
        return Err(bad("not a safetensors file, or damaged in its header"));
    };
    let Some(at) = header
        .find(CHECKSUM_ENTRY)
        .map(|i| 8 + i + CHECKSUM_ENTRY.len())
    else {
        return Err(bad(
            "has no tpgp-rs checksum (written before checkpoints carried one, by another \
             program, or damaged in its header); train it again with this version",
        ));
    };
    let stored = bytes
        .get(at..at + 16)
        .and_then(|d| std::str::from_utf8(d).ok())
        .filter(|d| {
            d.bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
        })
        .and_then(|d| u64::from_str_radix(d, 16).ok())
        .ok_or_else(|| bad("damaged: its checksum entry does not parse"))?;
    bytes[at..at + 16].fill(b'0');
    let (sum, _) = util::checksum(&mut bytes.as_slice()).map_err(|e| bad(&e.to_string()))?;
    if sum != stored {
        return Err(bad(
            "damaged: its contents do not match the checksum written with them (the file \
             changed after it was written)",
        ));
    }
    Ok(())
}

/// What [`load`] expects of one tensor: its name and shape (`-1` = any size on that axis).
#[derive(Debug, Clone)]
pub struct Expect<'a> {
    pub name: &'a str,
    pub shape: &'a [i64],
}

/// Reads a safetensors file and returns the expected tensors, in order, as `f32` on
/// `device`. Every expected tensor must exist with a matching shape and finite values.
/// Extra tensors in the file are ignored.
pub fn load(
    path: &Path,
    expect: &[Expect<'_>],
    device: Device,
) -> Result<Vec<Tensor>, TensorError> {
    verify(path)?;
    let found = Tensor::read_safetensors(path).map_err(|e| TensorError::Read {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    let mut out = Vec::with_capacity(expect.len());
    for ex in expect {
        let Some((_, t)) = found.iter().find(|(n, _)| n == ex.name) else {
            let mut have: Vec<&str> = found.iter().map(|(n, _)| n.as_str()).collect();
            have.sort_unstable();
            return Err(TensorError::Missing {
                path: path.to_owned(),
                name: ex.name.to_owned(),
                have: have.join(", "),
            });
        };
        let got = t.size();
        let fits =
            got.len() == ex.shape.len() && got.iter().zip(ex.shape).all(|(g, e)| *e < 0 || g == e);
        if !fits {
            return Err(TensorError::Shape {
                path: path.to_owned(),
                name: ex.name.to_owned(),
                got,
                expected: ex.shape.to_vec(),
            });
        }
        let t = t.to_kind(Kind::Float);
        if t.numel() > 0 && !bool::try_from(t.isfinite().all()).unwrap_or(false) {
            return Err(TensorError::NonFinite {
                path: path.to_owned(),
                name: ex.name.to_owned(),
            });
        }
        out.push(t.to_device(device));
    }
    Ok(out)
}

/// Process-wide settings for planning on the CPU; call once at start-up, before large
/// tensors exist (the `tpgp` binary does).
///
/// glibc hands every allocation above its mmap threshold (at most 32 MB, adjusted on the
/// fly) back to the kernel on free, so each planner iteration at B = 64 — with
/// intermediates of 50–150 MB — page-faults and zero-fills them afresh: measured here,
/// that was 40 % of the hand layer's time. Raising the threshold and the trim limit
/// keeps the freed buffers in the heap for reuse; the price is that the process keeps
/// its peak memory until it exits. A no-op outside glibc.
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; it is called before other
    // threads allocate, and a rejected value leaves the defaults in place.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

/// Hands the heap's free memory back to the kernel now — what [`tune_allocator`] keeps
/// for reuse — so that a peak-memory reading taken next starts from what is in use.
/// A no-op outside glibc.
pub fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free pages of the heap; live allocations are
    // untouched and it is safe to call from any thread.
    unsafe {
        libc::malloc_trim(0);
    }
}
