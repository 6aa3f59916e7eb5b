//! Typed helpers over HDF5 (libhdf5 through `hdf5-metno`): reads checked for presence,
//! shape and finiteness, writes of whole datasets and scalar attributes, and an atomic
//! file write. Every failure is a [`FileError`] naming the file and the dataset or
//! attribute.

use std::path::{Path, PathBuf};

use hdf5::H5Type;
use hdf5::types::VarLenUnicode;

use crate::FileError;

/// Writes an HDF5 file through `fill`, atomically ([`crate::atomic::write_via`]).
pub fn write(
    path: &Path,
    fill: impl FnOnce(&Writer<'_>) -> hdf5::Result<()>,
) -> Result<(), FileError> {
    crate::atomic::write_via(path, |tmp| -> hdf5::Result<()> {
        let f = hdf5::File::create(tmp)?;
        fill(&Writer { file: &f })?;
        f.flush()?;
        // An explicit close: a dropped handle may keep the file open (and locked).
        f.close()
    })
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

/// An open file whose reads name it in every error.
pub struct Reader {
    pub file: hdf5::File,
    pub path: PathBuf,
}

impl Reader {
    pub fn open(path: &Path) -> Result<Self, FileError> {
        if !path.is_file() {
            return Err(FileError::new(path, "no such file"));
        }
        let file = hdf5::File::open(path)
            .map_err(|e| FileError::new(path, format!("not a readable HDF5 file ({e})")))?;
        Ok(Self {
            file,
            path: path.to_owned(),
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
}
