//! Small typed helpers over hdf5: every failure names the file and the dataset.

use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;

use crate::DataError;

pub(crate) fn err(path: &Path, message: impl Into<String>) -> DataError {
    DataError::File {
        path: path.to_owned(),
        message: message.into(),
    }
}

pub(crate) struct Writer<'a> {
    pub file: &'a hdf5::File,
}

impl Writer<'_> {
    pub fn f64s(&self, name: &str, shape: &[usize], data: &[f64]) -> hdf5::Result<()> {
        self.file
            .new_dataset::<f64>()
            .shape(shape)
            .create(name)?
            .write_raw(data)
    }
    pub fn u32s(&self, name: &str, shape: &[usize], data: &[u32]) -> hdf5::Result<()> {
        self.file
            .new_dataset::<u32>()
            .shape(shape)
            .create(name)?
            .write_raw(data)
    }
    pub fn strings(&self, name: &str, data: &[String]) -> hdf5::Result<()> {
        let v = data
            .iter()
            .map(|s| s.parse::<VarLenUnicode>())
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| hdf5::Error::from(e.to_string().as_str()))?;
        self.file
            .new_dataset::<VarLenUnicode>()
            .shape([v.len()])
            .create(name)?
            .write_raw(&v)
    }
    pub fn attr_str(&self, name: &str, value: &str) -> hdf5::Result<()> {
        let v = value
            .parse::<VarLenUnicode>()
            .map_err(|e| hdf5::Error::from(e.to_string().as_str()))?;
        self.file
            .new_attr::<VarLenUnicode>()
            .shape(())
            .create(name)?
            .write_scalar(&v)
    }
    pub fn attr_f64(&self, name: &str, value: f64) -> hdf5::Result<()> {
        self.file
            .new_attr::<f64>()
            .shape(())
            .create(name)?
            .write_scalar(&value)
    }
    pub fn attr_u64(&self, name: &str, value: u64) -> hdf5::Result<()> {
        self.file
            .new_attr::<u64>()
            .shape(())
            .create(name)?
            .write_scalar(&value)
    }
}

/// Writes through `fill` into a temporary file beside `path`, then renames it into
/// place: a crash never leaves a half-written file under the final name.
pub(crate) fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&Writer<'_>) -> hdf5::Result<()>,
) -> Result<(), DataError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp: PathBuf = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let r = (|| {
        let f = hdf5::File::create(&tmp)?;
        fill(&Writer { file: &f })?;
        f.flush()?;
        // An explicit close: a dropped handle may keep the file open (and locked).
        f.close()
    })()
    .map_err(|e| err(path, e.to_string()))
    .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| err(path, e.to_string())));
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

pub(crate) struct Reader<'a> {
    pub file: hdf5::File,
    pub path: &'a Path,
}

impl<'a> Reader<'a> {
    pub fn open(path: &'a Path) -> Result<Self, DataError> {
        if !path.is_file() {
            return Err(err(path, "no such file"));
        }
        let file = hdf5::File::open(path)
            .map_err(|e| err(path, format!("not a readable HDF5 file ({e})")))?;
        Ok(Self { file, path })
    }

    fn dataset(
        &self,
        name: &str,
        dims: &[Option<usize>],
    ) -> Result<(hdf5::Dataset, Vec<usize>), DataError> {
        if !self.file.link_exists(name) {
            return Err(err(self.path, format!("dataset `{name}` is missing")));
        }
        let d = self
            .file
            .dataset(name)
            .map_err(|e| err(self.path, format!("dataset `{name}`: {e}")))?;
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
            return Err(err(
                self.path,
                format!(
                    "dataset `{name}` has shape {shape:?}, expected [{}]",
                    want.join(", ")
                ),
            ));
        }
        Ok((d, shape))
    }

    /// A finite f64 array of the given shape (`None` = any length on that axis).
    pub fn f64s(
        &self,
        name: &str,
        dims: &[Option<usize>],
    ) -> Result<(Vec<f64>, Vec<usize>), DataError> {
        let (d, shape) = self.dataset(name, dims)?;
        let v = d
            .read_raw::<f64>()
            .map_err(|e| err(self.path, format!("dataset `{name}`: {e}")))?;
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(err(
                self.path,
                format!("dataset `{name}` holds a non-finite value at flat index {i}"),
            ));
        }
        Ok((v, shape))
    }

    pub fn u32s(
        &self,
        name: &str,
        dims: &[Option<usize>],
    ) -> Result<(Vec<u32>, Vec<usize>), DataError> {
        let (d, shape) = self.dataset(name, dims)?;
        let v = d
            .read_raw::<u32>()
            .map_err(|e| err(self.path, format!("dataset `{name}`: {e}")))?;
        Ok((v, shape))
    }

    pub fn strings(&self, name: &str, len: Option<usize>) -> Result<Vec<String>, DataError> {
        let (d, _) = self.dataset(name, &[len])?;
        let v = d
            .read_raw::<VarLenUnicode>()
            .map_err(|e| err(self.path, format!("dataset `{name}`: {e}")))?;
        Ok(v.iter().map(|s| s.as_str().to_owned()).collect())
    }

    pub fn attr_str(&self, name: &str) -> Result<String, DataError> {
        self.file
            .attr(name)
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .map(|s| s.as_str().to_owned())
            .map_err(|e| err(self.path, format!("attribute `{name}`: {e}")))
    }

    pub fn attr_f64(&self, name: &str) -> Result<f64, DataError> {
        self.file
            .attr(name)
            .and_then(|a| a.read_scalar::<f64>())
            .map_err(|e| err(self.path, format!("attribute `{name}`: {e}")))
    }

    pub fn attr_u64(&self, name: &str) -> Result<u64, DataError> {
        self.file
            .attr(name)
            .and_then(|a| a.read_scalar::<u64>())
            .map_err(|e| err(self.path, format!("attribute `{name}`: {e}")))
    }

    /// Whether `name` (a dataset or group path) exists.
    pub fn exists(&self, name: &str) -> bool {
        self.file.link_exists(name)
    }

    /// Member names of group `name`.
    pub fn members(&self, name: &str) -> Result<Vec<String>, DataError> {
        self.file
            .group(name)
            .and_then(|g| g.member_names())
            .map_err(|e| err(self.path, format!("group `{name}`: {e}")))
    }

    /// A string attribute of the group `group`.
    pub fn group_attr_str(&self, group: &str, name: &str) -> Result<String, DataError> {
        self.file
            .group(group)
            .and_then(|g| g.attr(name))
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .map(|s| s.as_str().to_owned())
            .map_err(|e| err(self.path, format!("attribute `{group}/@{name}`: {e}")))
    }

    /// A numeric attribute of the group `group`.
    pub fn group_attr_f64(&self, group: &str, name: &str) -> Result<f64, DataError> {
        self.file
            .group(group)
            .and_then(|g| g.attr(name))
            .and_then(|a| a.read_scalar::<f64>())
            .map_err(|e| err(self.path, format!("attribute `{group}/@{name}`: {e}")))
    }
}
