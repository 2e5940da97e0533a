//! Small typed reader/writer over `zip` and `npyz` for the project's `.npz` files (reference rollouts,
//! demo sets), with errors that name the file and the array.

use std::path::Path;

/// Why an `.npz` file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum NpzError {
    #[error("{path}: cannot open as .npz: {err}")]
    Open { path: String, err: std::io::Error },
    #[error("{path}: missing array `{key}`")]
    Missing { path: String, key: String },
    #[error("{path}: array `{key}` is malformed: {message}")]
    Malformed {
        path: String,
        key: String,
        message: String,
    },
    #[error("{path}: cannot write array `{key}`: {err}")]
    Write {
        path: String,
        key: String,
        err: std::io::Error,
    },
}

/// The zip entry of array `key` (NumPy's naming).
fn entry_name(key: &str) -> String {
    format!("{key}.npy")
}

/// An `.npz` archive opened for reading.
pub struct NpzIn {
    archive: zip::ZipArchive<std::io::BufReader<std::fs::File>>,
    path: String,
}

impl NpzIn {
    pub fn open(path: &Path) -> Result<Self, NpzError> {
        let p = path.display().to_string();
        let open = |err| NpzError::Open {
            path: p.clone(),
            err,
        };
        let file = std::fs::File::open(path).map_err(open)?;
        let archive = zip::ZipArchive::new(std::io::BufReader::new(file)).map_err(|e| {
            open(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                e.to_string(),
            ))
        })?;
        Ok(NpzIn { archive, path: p })
    }

    pub fn path(&self) -> &str {
        &self.path
    }

    /// An error about array `key` of this file.
    pub fn malformed(&self, key: &str, message: impl Into<String>) -> NpzError {
        NpzError::Malformed {
            path: self.path.clone(),
            key: key.into(),
            message: message.into(),
        }
    }

    pub fn has(&self, key: &str) -> bool {
        let name = entry_name(key);
        self.archive.file_names().any(|n| n == name)
    }

    /// Array `key` with its shape, read as `T` (the stored dtype must match `T`).
    pub fn array<T: npyz::Deserialize>(
        &mut self,
        key: &str,
    ) -> Result<(Vec<u64>, Vec<T>), NpzError> {
        let path = self.path.clone();
        let malformed = |message: String| NpzError::Malformed {
            path: path.clone(),
            key: key.into(),
            message,
        };
        let entry = match self.archive.by_name(&entry_name(key)) {
            Ok(entry) => entry,
            Err(zip::result::ZipError::FileNotFound) => {
                return Err(NpzError::Missing {
                    path: path.clone(),
                    key: key.into(),
                })
            }
            Err(e) => return Err(malformed(e.to_string())),
        };
        let npy = npyz::NpyFile::new(entry).map_err(|e| malformed(e.to_string()))?;
        let shape = npy.shape().to_vec();
        let dtype = npy.dtype().descr();
        let data = npy
            .into_vec::<T>()
            .map_err(|e| malformed(format!("{e} (dtype {dtype})")))?;
        Ok((shape, data))
    }

    /// A numeric array as f64, whatever its numeric dtype (f64, f32 or i64).
    pub fn array_f64(&mut self, key: &str) -> Result<(Vec<u64>, Vec<f64>), NpzError> {
        match self.array::<f64>(key) {
            Err(NpzError::Malformed { .. }) => self
                .array::<f32>(key)
                .map(|(s, v)| (s, v.into_iter().map(f64::from).collect()))
                .or_else(|_| {
                    self.array::<i64>(key)
                        .map(|(s, v)| (s, v.into_iter().map(|x| x as f64).collect()))
                }),
            other => other,
        }
    }

    /// A numeric array as f32 (stored as f32 or f64).
    pub fn array_f32(&mut self, key: &str) -> Result<(Vec<u64>, Vec<f32>), NpzError> {
        match self.array::<f32>(key) {
            Err(NpzError::Malformed { .. }) => self
                .array::<f64>(key)
                .map(|(s, v)| (s, v.into_iter().map(|x| x as f32).collect())),
            other => other,
        }
    }

    /// A scalar string array (NumPy `<U…`).
    pub fn string(&mut self, key: &str) -> Result<String, NpzError> {
        let (_, v) = self.array::<String>(key)?;
        v.into_iter()
            .next()
            .ok_or_else(|| self.malformed(key, "empty string array"))
    }

    /// A scalar integer.
    pub fn int(&mut self, key: &str) -> Result<i64, NpzError> {
        let (_, v) = self.array::<i64>(key)?;
        v.into_iter()
            .next()
            .ok_or_else(|| self.malformed(key, "empty integer array"))
    }
}

/// An `.npz` archive being written (deflate-compressed, like `np.savez_compressed`).
/// It is written to `<path>.partial` and renamed into place by `finish`, so an interrupted
/// write never leaves a truncated file under the real name.
pub struct NpzOut {
    writer: zip::ZipWriter<std::io::BufWriter<std::fs::File>>,
    path: std::path::PathBuf,
    partial: std::path::PathBuf,
}

impl NpzOut {
    pub fn create(path: &Path) -> Result<Self, NpzError> {
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let partial = std::path::PathBuf::from(partial);
        let file = std::fs::File::create(&partial).map_err(|err| NpzError::Open {
            path: partial.display().to_string(),
            err,
        })?;
        let writer = zip::ZipWriter::new(std::io::BufWriter::new(file));
        Ok(NpzOut {
            writer,
            path: path.to_path_buf(),
            partial,
        })
    }

    /// Completes the archive and moves it to its final name.
    pub fn finish(mut self) -> Result<(), NpzError> {
        let err = |e: std::io::Error| NpzError::Write {
            path: self.path.display().to_string(),
            key: "(archive)".into(),
            err: e,
        };
        self.writer
            .finish()
            .map_err(|e| err(std::io::Error::other(e)))?;
        std::fs::rename(&self.partial, &self.path).map_err(err)
    }

    /// Deflated entries with a fixed timestamp (1980-01-01, zip's epoch), so the same arrays
    /// always give the same file bytes.
    fn options() -> zip::write::FileOptions {
        zip::write::FileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            .last_modified_time(zip::DateTime::default())
    }

    /// Writes `data` as array `key` of `shape` (row-major).
    pub fn array<T: npyz::AutoSerialize + Copy>(
        &mut self,
        key: &str,
        shape: &[u64],
        data: &[T],
    ) -> Result<(), NpzError> {
        use npyz::WriterBuilder;
        let err = |err| NpzError::Write {
            path: self.path.display().to_string(),
            key: key.into(),
            err,
        };
        assert_eq!(
            shape.iter().product::<u64>() as usize,
            data.len(),
            "npz array `{key}`: shape {shape:?} vs {} values",
            data.len()
        );
        self.writer
            .start_file(entry_name(key), Self::options())
            .map_err(|e| err(e.into()))?;
        let mut w = npyz::WriteOptions::<T>::new()
            .writer(&mut self.writer)
            .default_dtype()
            .shape(shape)
            .begin_nd()
            .map_err(err)?;
        w.extend(data.iter().copied()).map_err(err)?;
        w.finish().map_err(err)
    }

    /// Writes a scalar string as NumPy `<U{len}`.
    pub fn string(&mut self, key: &str, value: &str) -> Result<(), NpzError> {
        use npyz::WriterBuilder;
        let err = |err| NpzError::Write {
            path: self.path.display().to_string(),
            key: key.into(),
            err,
        };
        let n = value.chars().count().max(1);
        let dtype = npyz::DType::Plain(format!("<U{n}").parse().expect("valid type string"));
        self.writer
            .start_file(entry_name(key), Self::options())
            .map_err(|e| err(e.into()))?;
        let mut w = npyz::WriteOptions::<str>::new()
            .writer(&mut self.writer)
            .dtype(dtype)
            .shape(&[])
            .begin_nd()
            .map_err(err)?;
        w.push(value).map_err(err)?;
        w.finish().map_err(err)
    }
}
