//! Named tensors with string metadata in `safetensors` files: policy and model checkpoints.
//! Files are written to `<path>.partial`, flushed to disk and renamed, so an interrupted save
//! (even `kill -9` or a power cut) never corrupts the previous checkpoint. Every file carries
//! a CRC-32 of its tensor bytes (metadata `crc32`), checked on load: a truncated or altered
//! file is an error naming it, never a silently wrong resume.

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// The values of a stored tensor, in the precision they are stored in (a replay buffer
/// of f32 stays f32 in memory: saving it makes no widened copy).
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    F64(Vec<f64>),
    F32(Vec<f32>),
}

/// One stored tensor: shape and values (float64 or float32).
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub values: Values,
}

fn check_len(shape: &[usize], n: usize) {
    assert_eq!(
        shape.iter().product::<usize>(),
        n,
        "tensor shape {shape:?} vs {n} values"
    );
}

impl Tensor {
    pub fn f64(shape: &[usize], data: Vec<f64>) -> Self {
        check_len(shape, data.len());
        Tensor {
            shape: shape.to_vec(),
            values: Values::F64(data),
        }
    }
    /// A float32 tensor holding a copy of `data` (see [`Tensor::f32_owned`] to move it in).
    pub fn f32(shape: &[usize], data: &[f32]) -> Self {
        Self::f32_owned(shape, data.to_vec())
    }
    pub fn f32_owned(shape: &[usize], data: Vec<f32>) -> Self {
        check_len(shape, data.len());
        Tensor {
            shape: shape.to_vec(),
            values: Values::F32(data),
        }
    }
    pub fn is_f32(&self) -> bool {
        matches!(self.values, Values::F32(_))
    }
    /// The values as float64 (borrowed when stored as float64).
    pub fn to_f64(&self) -> Cow<'_, [f64]> {
        match &self.values {
            Values::F64(v) => Cow::Borrowed(v),
            Values::F32(v) => Cow::Owned(v.iter().map(|&x| f64::from(x)).collect()),
        }
    }
    /// The values as float32 (borrowed when stored as float32; float64 rounded).
    pub fn to_f32(&self) -> Cow<'_, [f32]> {
        match &self.values {
            Values::F32(v) => Cow::Borrowed(v),
            Values::F64(v) => Cow::Owned(v.iter().map(|&x| x as f32).collect()),
        }
    }
    /// The stored bytes, little-endian (borrowed on a little-endian machine): what the file
    /// holds and what its checksum covers; two tensors are bit-identical when these are equal.
    pub fn le_bytes(&self) -> Cow<'_, [u8]> {
        if cfg!(target_endian = "little") {
            return Cow::Borrowed(match &self.values {
                Values::F64(v) => bytemuck::cast_slice(v),
                Values::F32(v) => bytemuck::cast_slice(v),
            });
        }
        Cow::Owned(match &self.values {
            Values::F64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Values::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        })
    }
    fn all_finite(&self) -> bool {
        match &self.values {
            Values::F64(v) => v.iter().all(|x| x.is_finite()),
            Values::F32(v) => v.iter().all(|x| x.is_finite()),
        }
    }
}

/// A checkpoint: tensors by name plus string metadata.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    pub tensors: BTreeMap<String, Tensor>,
    pub metadata: BTreeMap<String, String>,
    /// Loaded from a file whose checksum matched (always `false` for one built in memory).
    pub verified: bool,
}

/// Metadata key of the CRC-32 (hex) over every tensor's bytes, in name order.
const CRC_KEY: &str = "crc32";

/// The same file with its JSON header re-serialised with sorted keys: `safetensors` writes
/// the metadata map in hash order, which changes from process to process, and the same
/// checkpoint must give the same bytes. Tensor offsets are relative to the data section, so
/// only the header (padded with spaces to 8 bytes, as the format does) and its length change.
fn canonical_header(file: Vec<u8>) -> Vec<u8> {
    let n = u64::from_le_bytes(file[..8].try_into().expect("8-byte length")) as usize;
    let mut header: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(&file[8..8 + n]).expect("safetensors wrote a JSON header");
    if let Some(meta) = header.get_mut("__metadata__") {
        let sorted: BTreeMap<String, String> =
            serde_json::from_value(meta.take()).expect("string metadata");
        *meta = serde_json::to_value(sorted).expect("a map serialises");
    }
    let mut json = serde_json::to_vec(&header).expect("a JSON header serialises");
    json.resize(json.len().div_ceil(8) * 8, b' ');
    let mut out = Vec::with_capacity(8 + json.len() + file.len() - 8 - n);
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&file[8 + n..]);
    out
}

/// Writes `bytes` to `<path>.partial`, flushes it to disk, renames it over `path` and flushes
/// the directory entry: after a crash `path` holds either the old or the new contents, whole.
/// `CONTRAIRL_TEST_SLOW_WRITE_MS` (tests only) sleeps between the write and the rename, so a
/// test can kill the process in the middle of a checkpoint.
pub fn write_durably(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    let partial = std::path::PathBuf::from(partial);
    let mut f = std::fs::File::create(&partial)?;
    let half = bytes.len() / 2;
    f.write_all(&bytes[..half])?;
    if let Some(ms) = std::env::var_os("CONTRAIRL_TEST_SLOW_WRITE_MS") {
        let ms: u64 = ms.to_str().and_then(|s| s.parse().ok()).unwrap_or(0);
        f.flush()?;
        std::thread::sleep(std::time::Duration::from_millis(ms));
    }
    f.write_all(&bytes[half..])?;
    f.sync_all()?;
    drop(f);
    std::fs::rename(&partial, path)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        // the rename itself is durable once the directory is synced (not possible everywhere)
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {err}")]
    Io { path: String, err: std::io::Error },
    #[error("{path}: not a valid safetensors file: {message}")]
    Format { path: String, message: String },
    #[error("{path}: missing tensor `{name}`")]
    MissingTensor { path: String, name: String },
    #[error("{path}: tensor `{name}` has shape {got:?}, expected {want:?}")]
    Shape {
        path: String,
        name: String,
        got: Vec<usize>,
        want: Vec<usize>,
    },
    #[error("{path}: missing metadata `{key}`")]
    MissingMeta { path: String, key: String },
    #[error("{path}: tensor `{name}` holds a non-finite value")]
    NonFinite { path: String, name: String },
    #[error("{path}: checksum mismatch (stored crc32 {stored}, contents {actual}): the file is corrupt; delete it (and resume from an earlier copy, or start the run again)")]
    Checksum {
        path: String,
        stored: String,
        actual: String,
    },
    #[error("{path}: no checksum (written by an older version or another tool); refusing to resume from an unverified checkpoint")]
    NoChecksum { path: String },
}

impl Checkpoint {
    pub fn insert(&mut self, name: &str, t: Tensor) {
        self.tensors.insert(name.to_string(), t);
    }
    pub fn meta(&mut self, key: &str, value: impl ToString) {
        self.metadata.insert(key.to_string(), value.to_string());
    }

    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let io = |err| CheckpointError::Io {
            path: path.display().to_string(),
            err,
        };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(io)?;
        }
        // borrowed views of the tensors' own bytes: no copy before serialisation
        let bytes: Vec<(&String, Dtype, &Tensor, Cow<'_, [u8]>)> = self
            .tensors
            .iter()
            .map(|(n, t)| {
                let dtype = if t.is_f32() { Dtype::F32 } else { Dtype::F64 };
                (n, dtype, t, t.le_bytes())
            })
            .collect();
        let views: Vec<(String, TensorView)> = bytes
            .iter()
            .map(|(n, d, t, b)| {
                (
                    (*n).clone(),
                    TensorView::new(*d, t.shape.clone(), b).expect("consistent tensor view"),
                )
            })
            .collect();
        let mut crc = crc32fast::Hasher::new();
        for (_, _, _, b) in &bytes {
            crc.update(b);
        }
        let mut meta: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        meta.insert(CRC_KEY.into(), format!("{:08x}", crc.finalize()));
        let data =
            safetensors::serialize(views, &Some(meta)).map_err(|e| CheckpointError::Format {
                path: path.display().to_string(),
                message: e.to_string(),
            })?;
        write_durably(path, &canonical_header(data)).map_err(io)
    }

    /// [`Checkpoint::load`], refusing a file without a checksum (for resuming a run, where a
    /// silently wrong state would make the rest of the run wrong).
    pub fn load_verified(path: &Path) -> Result<Self, CheckpointError> {
        let ck = Self::load(path)?;
        if !ck.verified {
            return Err(CheckpointError::NoChecksum {
                path: path.display().to_string(),
            });
        }
        Ok(ck)
    }

    /// The metadata of a checkpoint file read from its header alone (the first 8 bytes give
    /// the header's length, the header is JSON): cheap on a file of any size, and not
    /// verified — for status views, never for resuming.
    pub fn read_metadata(path: &Path) -> Result<BTreeMap<String, String>, CheckpointError> {
        use std::io::Read;
        let p = path.display().to_string();
        let io = |err| CheckpointError::Io {
            path: p.clone(),
            err,
        };
        let format = |message: String| CheckpointError::Format {
            path: p.clone(),
            message,
        };
        let mut f = std::fs::File::open(path).map_err(io)?;
        let mut len = [0u8; 8];
        f.read_exact(&mut len).map_err(io)?;
        let len = u64::from_le_bytes(len);
        let file_len = f.metadata().map_err(io)?.len();
        if len > file_len.saturating_sub(8) {
            return Err(format(format!(
                "header length {len} exceeds the file ({file_len} bytes)"
            )));
        }
        let mut header = vec![0u8; len as usize];
        f.read_exact(&mut header).map_err(io)?;
        let json: serde_json::Value =
            serde_json::from_slice(&header).map_err(|e| format(format!("header: {e}")))?;
        let mut out = BTreeMap::new();
        if let Some(m) = json.get("__metadata__").and_then(|m| m.as_object()) {
            for (k, v) in m {
                if let Some(v) = v.as_str() {
                    out.insert(k.clone(), v.to_string());
                }
            }
        }
        Ok(out)
    }

    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|err| CheckpointError::Io {
            path: p.clone(),
            err,
        })?;
        let format = |message: String| CheckpointError::Format {
            path: p.clone(),
            message,
        };
        let st = SafeTensors::deserialize(&bytes).map_err(|e| format(e.to_string()))?;
        let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| format(e.to_string()))?;
        let mut ck = Checkpoint::default();
        if let Some(m) = header.metadata() {
            ck.metadata = m.clone().into_iter().collect();
        }
        if let Some(stored) = ck.metadata.remove(CRC_KEY) {
            // tensors in the order `save` hashed them: sorted by name
            let mut names: Vec<&String> = st.names();
            names.sort();
            let mut crc = crc32fast::Hasher::new();
            for name in names {
                crc.update(st.tensor(name).map_err(|e| format(e.to_string()))?.data());
            }
            let actual = format!("{:08x}", crc.finalize());
            if actual != stored {
                return Err(CheckpointError::Checksum {
                    path: p,
                    stored,
                    actual,
                });
            }
            ck.verified = true;
        }
        for name in st.names() {
            let v = st.tensor(name).map_err(|e| format(e.to_string()))?;
            let values = match v.dtype() {
                Dtype::F64 => Values::F64(
                    v.data()
                        .chunks_exact(8)
                        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                        .collect(),
                ),
                Dtype::F32 => Values::F32(
                    v.data()
                        .chunks_exact(4)
                        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                        .collect(),
                ),
                other => {
                    return Err(format(format!(
                        "tensor `{name}` has dtype {other:?}; only F32/F64 are used here"
                    )))
                }
            };
            let t = Tensor {
                shape: v.shape().to_vec(),
                values,
            };
            if !t.all_finite() {
                return Err(CheckpointError::NonFinite {
                    path: p.clone(),
                    name: name.clone(),
                });
            }
            ck.tensors.insert(name.clone(), t);
        }
        Ok(ck)
    }

    /// Tensor `name` as float64, checked to have `shape`.
    pub fn tensor(
        &self,
        path: &Path,
        name: &str,
        shape: &[usize],
    ) -> Result<Cow<'_, [f64]>, CheckpointError> {
        Ok(self.checked(path, name, shape)?.to_f64())
    }

    /// Tensor `name`, checked to have `shape`.
    pub fn checked(
        &self,
        path: &Path,
        name: &str,
        shape: &[usize],
    ) -> Result<&Tensor, CheckpointError> {
        let p = path.display().to_string();
        let t = self
            .tensors
            .get(name)
            .ok_or_else(|| CheckpointError::MissingTensor {
                path: p.clone(),
                name: name.into(),
            })?;
        if t.shape != shape {
            return Err(CheckpointError::Shape {
                path: p,
                name: name.into(),
                got: t.shape.clone(),
                want: shape.to_vec(),
            });
        }
        Ok(t)
    }

    /// Metadata `key`.
    pub fn get_meta(&self, path: &Path, key: &str) -> Result<&str, CheckpointError> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| CheckpointError::MissingMeta {
                path: path.display().to_string(),
                key: key.into(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Checkpoint {
        let mut ck = Checkpoint::default();
        ck.insert(
            "b.weights",
            Tensor::f32(&[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
        );
        ck.insert("a.bias", Tensor::f64(&[2], vec![0.5, -0.25]));
        for k in ["epoch", "env", "wall_s", "context", "zeta", "alpha"] {
            ck.meta(k, format!("{k}-value"));
        }
        ck
    }

    /// The same checkpoint gives the same bytes (metadata in a fixed order) and loads back
    /// verified; a flipped data byte and a truncation are errors naming the file.
    #[test]
    fn the_header_alone_gives_the_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ck.safetensors");
        let mut ck = sample();
        ck.meta("epoch", 7);
        ck.save(&path).unwrap();
        let meta = Checkpoint::read_metadata(&path).unwrap();
        assert_eq!(meta.get("epoch").map(String::as_str), Some("7"));
        assert_eq!(
            meta.get("epoch"),
            Checkpoint::load(&path).unwrap().metadata.get("epoch")
        );
        std::fs::write(&path, [255u8; 16]).unwrap();
        let err = Checkpoint::read_metadata(&path).unwrap_err().to_string();
        assert!(err.contains("header length"), "{err}");
    }

    #[test]
    fn saves_are_byte_identical_and_damage_is_detected() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (
            dir.path().join("a.safetensors"),
            dir.path().join("b.safetensors"),
        );
        sample().save(&a).unwrap();
        sample().save(&b).unwrap();
        let bytes = std::fs::read(&a).unwrap();
        assert_eq!(bytes, std::fs::read(&b).unwrap());
        let back = Checkpoint::load_verified(&a).unwrap();
        assert!(back.verified);
        assert_eq!(back.tensors, sample().tensors);
        assert_eq!(back.metadata, sample().metadata);
        let mut flipped = bytes.clone();
        let last = flipped.len() - 1;
        flipped[last] ^= 1;
        std::fs::write(&b, &flipped).unwrap();
        let err = Checkpoint::load(&b).unwrap_err().to_string();
        assert!(
            err.contains("b.safetensors") && err.contains("checksum"),
            "{err}"
        );
        std::fs::write(&b, &bytes[..bytes.len() - 5]).unwrap();
        let err = Checkpoint::load(&b).unwrap_err().to_string();
        assert!(
            err.contains("b.safetensors") && err.contains("not a valid"),
            "{err}"
        );
    }
}
