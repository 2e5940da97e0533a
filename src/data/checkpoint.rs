//! Named tensors with string metadata in `safetensors` files: policy and model checkpoints.
//! Files are written to `<path>.partial`, flushed to disk and renamed, so an interrupted save
//! (even `kill -9` or a power cut) never corrupts the previous checkpoint. Every file carries
//! a CRC-32 of its tensor bytes (metadata `crc32`), checked on load: a truncated or altered
//! file is an error naming it, never a silently wrong resume.
//!
//! Saving streams: the header is written by hand (sorted keys, so the same checkpoint gives
//! the same bytes) and every tensor's bytes go straight from its owner's memory to the file
//! through a small buffer, in the tensor's own precision. Large arrays (replay buffers) are
//! passed borrowed ([`Borrowed`], [`Checkpoint::save_with`]), so a save needs no copy of
//! them: its transient memory is the write buffer (tested: `tests/checkpoint_memory.rs`).
//! Loading maps the file and validates it with `safetensors`.

use safetensors::tensor::{Dtype, SafeTensors};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The values of a stored tensor, in the precision they are stored in (a replay buffer
/// of f32 stays f32 in memory: saving it makes no widened copy).
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    F64(Vec<f64>),
    F32(Vec<f32>),
    /// One byte per value (the replay's termination flags); stored as safetensors `BOOL`.
    Bool(Vec<bool>),
}

/// A tensor's values borrowed from their owner for one save.
#[derive(Clone, Copy, Debug)]
pub enum View<'a> {
    F64(&'a [f64]),
    F32(&'a [f32]),
    Bool(&'a [bool]),
}

/// A tensor written by [`Checkpoint::save_with`] straight from its owner's memory.
#[derive(Clone, Debug)]
pub struct Borrowed<'a> {
    pub name: String,
    pub shape: Vec<usize>,
    pub view: View<'a>,
}

impl<'a> Borrowed<'a> {
    pub fn new(name: String, shape: &[usize], view: View<'a>) -> Self {
        check_len(shape, view.len());
        Borrowed {
            name,
            shape: shape.to_vec(),
            view,
        }
    }
}

/// Bytes per chunk when a tensor is converted on its way to the file or the checksum.
const CHUNK: usize = 1 << 16;

impl View<'_> {
    pub fn len(&self) -> usize {
        match self {
            View::F64(v) => v.len(),
            View::F32(v) => v.len(),
            View::Bool(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn dtype(&self) -> Dtype {
        match self {
            View::F64(_) => Dtype::F64,
            View::F32(_) => Dtype::F32,
            View::Bool(_) => Dtype::BOOL,
        }
    }
    fn byte_len(&self) -> usize {
        self.len() * self.dtype().size()
    }
    /// Calls `f` on the stored little-endian bytes in order: the values' own memory on a
    /// little-endian machine, else (and for flags) converted [`CHUNK`] bytes at a time.
    fn for_each_le_chunk<E>(&self, mut f: impl FnMut(&[u8]) -> Result<(), E>) -> Result<(), E> {
        fn converted<T: Copy, E, const N: usize>(
            v: &[T],
            le: impl Fn(T) -> [u8; N],
            f: &mut impl FnMut(&[u8]) -> Result<(), E>,
        ) -> Result<(), E> {
            let mut buf = Vec::with_capacity(CHUNK);
            for part in v.chunks(CHUNK / N) {
                buf.clear();
                buf.extend(part.iter().flat_map(|&x| le(x)));
                f(&buf)?;
            }
            Ok(())
        }
        match *self {
            View::F64(v) if cfg!(target_endian = "little") => f(bytemuck::cast_slice(v)),
            View::F32(v) if cfg!(target_endian = "little") => f(bytemuck::cast_slice(v)),
            View::F64(v) => converted(v, f64::to_le_bytes, &mut f),
            View::F32(v) => converted(v, f32::to_le_bytes, &mut f),
            View::Bool(v) => converted(v, |b| [b as u8], &mut f),
        }
    }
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
    /// The values borrowed, in their stored precision.
    pub fn view(&self) -> View<'_> {
        match &self.values {
            Values::F64(v) => View::F64(v),
            Values::F32(v) => View::F32(v),
            Values::Bool(v) => View::Bool(v),
        }
    }
    /// The values as float64 (borrowed when stored as float64; flags as 0 / 1).
    pub fn to_f64(&self) -> Cow<'_, [f64]> {
        match &self.values {
            Values::F64(v) => Cow::Borrowed(v),
            Values::F32(v) => Cow::Owned(v.iter().map(|&x| f64::from(x)).collect()),
            Values::Bool(v) => Cow::Owned(v.iter().map(|&x| f64::from(u8::from(x))).collect()),
        }
    }
    /// The values as float32 (borrowed when stored as float32; float64 rounded; flags 0 / 1).
    pub fn to_f32(&self) -> Cow<'_, [f32]> {
        match &self.values {
            Values::F32(v) => Cow::Borrowed(v),
            Values::F64(v) => Cow::Owned(v.iter().map(|&x| x as f32).collect()),
            Values::Bool(v) => Cow::Owned(v.iter().map(|&x| f32::from(u8::from(x))).collect()),
        }
    }
    /// The stored bytes, little-endian: what the file holds and what its checksum covers;
    /// two tensors are bit-identical when these are equal.
    pub fn le_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.view().byte_len());
        self.view()
            .for_each_le_chunk(|b| {
                out.extend_from_slice(b);
                Ok::<(), ()>(())
            })
            .expect("infallible");
        out
    }
    fn all_finite(&self) -> bool {
        match &self.values {
            Values::F64(v) => v.iter().all(|x| x.is_finite()),
            Values::F32(v) => v.iter().all(|x| x.is_finite()),
            Values::Bool(_) => true,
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
    /// The file it was loaded from, named in every error of [`Checkpoint::tensor`],
    /// [`Checkpoint::checked`] and [`Checkpoint::get_meta`] (empty for one built in memory).
    pub source: PathBuf,
}

/// Metadata key of the CRC-32 (hex) over every tensor's bytes, in name order.
const CRC_KEY: &str = "crc32";

/// Writes `<path>.partial` with `write` (through a buffer), flushes it to disk, renames it
/// over `path` and flushes the directory entry: after a crash `path` holds either the old or
/// the new contents, whole. `CONTRAIRL_TEST_SLOW_WRITE_MS` (tests only) sleeps between the
/// write and the rename, so a test can kill the process in the middle of a checkpoint.
pub fn write_durably_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    let partial = std::path::PathBuf::from(partial);
    let mut f = std::io::BufWriter::with_capacity(CHUNK, std::fs::File::create(&partial)?);
    write(&mut f)?;
    let f = f.into_inner().map_err(|e| e.into_error())?;
    if let Some(ms) = std::env::var_os("CONTRAIRL_TEST_SLOW_WRITE_MS") {
        let ms: u64 = ms.to_str().and_then(|s| s.parse().ok()).unwrap_or(0);
        std::thread::sleep(std::time::Duration::from_millis(ms));
    }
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

/// [`write_durably_with`] for bytes already in memory.
pub fn write_durably(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_durably_with(path, |w| w.write_all(bytes))
}

/// The safetensors header of `tensors` (name, shape, values) laid out in the order given,
/// with `metadata`: JSON with sorted keys, padded with spaces to 8 bytes as the format does.
fn header_json(
    tensors: &[(&str, &[usize], View<'_>)],
    metadata: &BTreeMap<String, String>,
) -> Vec<u8> {
    use serde_json::{json, Value};
    let mut header: BTreeMap<&str, Value> = BTreeMap::new();
    header.insert("__metadata__", json!(metadata));
    let mut offset = 0;
    for &(name, shape, view) in tensors {
        let end = offset + view.byte_len();
        header.insert(
            name,
            json!({ "dtype": view.dtype(), "shape": shape, "data_offsets": [offset, end] }),
        );
        offset = end;
    }
    let mut json = serde_json::to_vec(&header).expect("a JSON header serialises");
    json.resize(json.len().div_ceil(8) * 8, b' ');
    json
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
        self.save_with(path, &[])
    }

    /// Saves this checkpoint's tensors together with `borrowed` ones, each written straight
    /// from its owner's memory in its own precision: the file is the same as if they had
    /// been inserted. Tensors are laid out widest dtype first, then by name (the layout of
    /// `safetensors::serialize`, so every value is aligned to its size); the checksum covers
    /// them in name order. A name given twice is a bug and panics.
    pub fn save_with(&self, path: &Path, borrowed: &[Borrowed<'_>]) -> Result<(), CheckpointError> {
        let io = |err| CheckpointError::Io {
            path: path.display().to_string(),
            err,
        };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(io)?;
        }
        let mut all: BTreeMap<&str, (&[usize], View<'_>)> = self
            .tensors
            .iter()
            .map(|(n, t)| (n.as_str(), (t.shape.as_slice(), t.view())))
            .collect();
        for b in borrowed {
            let clash = all.insert(&b.name, (&b.shape, b.view));
            assert!(clash.is_none(), "tensor `{}` saved twice", b.name);
        }
        let mut crc = crc32fast::Hasher::new();
        for (_, view) in all.values() {
            view.for_each_le_chunk(|b| {
                crc.update(b);
                Ok::<(), ()>(())
            })
            .expect("infallible");
        }
        let mut layout: Vec<(&str, &[usize], View<'_>)> = all
            .iter()
            .map(|(&n, &(shape, view))| (n, shape, view))
            .collect();
        // widest dtype first (stable: by name within a dtype, `all` is sorted)
        layout.sort_by_key(|&(_, _, view)| std::cmp::Reverse(view.dtype().size()));
        let mut meta = self.metadata.clone();
        meta.insert(CRC_KEY.into(), format!("{:08x}", crc.finalize()));
        let header = header_json(&layout, &meta);
        write_durably_with(path, |w| {
            w.write_all(&(header.len() as u64).to_le_bytes())?;
            w.write_all(&header)?;
            for (_, _, view) in &layout {
                view.for_each_le_chunk(|b| w.write_all(b))?;
            }
            Ok(())
        })
        .map_err(io)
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
        let io = |err| CheckpointError::Io {
            path: p.clone(),
            err,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        // SAFETY: checkpoints are replaced by rename, never rewritten in place, so the mapped
        // file does not change while it is read.
        let bytes = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        let format = |message: String| CheckpointError::Format {
            path: p.clone(),
            message,
        };
        let st = SafeTensors::deserialize(&bytes).map_err(|e| format(e.to_string()))?;
        let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| format(e.to_string()))?;
        let mut ck = Checkpoint {
            source: path.to_path_buf(),
            ..Checkpoint::default()
        };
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
                Dtype::BOOL => Values::Bool(v.data().iter().map(|&b| b != 0).collect()),
                other => {
                    return Err(format(format!(
                        "tensor `{name}` has dtype {other:?}; only F32/F64/BOOL are used here"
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
    pub fn tensor(&self, name: &str, shape: &[usize]) -> Result<Cow<'_, [f64]>, CheckpointError> {
        Ok(self.checked(name, shape)?.to_f64())
    }

    /// Tensor `name`, checked to have `shape`.
    pub fn checked(&self, name: &str, shape: &[usize]) -> Result<&Tensor, CheckpointError> {
        let p = self.source_name();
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
    pub fn get_meta(&self, key: &str) -> Result<&str, CheckpointError> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| CheckpointError::MissingMeta {
                path: self.source_name(),
                key: key.into(),
            })
    }

    /// [`Checkpoint::source`] as errors name it.
    fn source_name(&self) -> String {
        if self.source.as_os_str().is_empty() {
            "(checkpoint in memory)".to_string()
        } else {
            self.source.display().to_string()
        }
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

    /// Borrowed tensors (one of them flags) give the same file as the same tensors inserted,
    /// and load back in their own precision; `safetensors` itself reads the layout.
    #[test]
    fn borrowed_tensors_stream_into_the_same_file() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.st"), dir.path().join("b.st"));
        let obs: Vec<f32> = (0..7001).map(|i| i as f32 * 0.5 - 3.0).collect();
        let flags: Vec<bool> = (0..70001).map(|i| i % 3 == 0).collect();
        let borrowed = [
            Borrowed::new("r.obs".into(), &[7001], View::F32(&obs)),
            Borrowed::new("r.done".into(), &[70001], View::Bool(&flags)),
        ];
        sample().save_with(&a, &borrowed).unwrap();
        let mut whole = sample();
        whole.insert("r.obs", Tensor::f32(&[7001], &obs));
        whole.insert(
            "r.done",
            Tensor {
                shape: vec![70001],
                values: Values::Bool(flags.clone()),
            },
        );
        whole.save(&b).unwrap();
        let bytes = std::fs::read(&a).unwrap();
        assert_eq!(bytes, std::fs::read(&b).unwrap());
        let back = Checkpoint::load_verified(&a).unwrap();
        assert_eq!(back.tensors, whole.tensors);
        assert_eq!(back.tensors["r.done"].to_f32()[..3], [1.0, 0.0, 0.0]);
        let st = SafeTensors::deserialize(&bytes).unwrap();
        assert_eq!(st.tensor("r.done").unwrap().dtype(), Dtype::BOOL);
        // widest first: the float64 tensor starts the data section, aligned
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert_eq!(n % 8, 0);
        assert_eq!(&bytes[8 + n..8 + n + 8], &0.5f64.to_le_bytes());
    }
}
