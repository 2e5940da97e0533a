//! Named tensors with string metadata in `safetensors` files: policy and model checkpoints.
//! Files are written to `<path>.partial` and renamed, so an interrupted save never corrupts
//! the previous checkpoint.

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// One stored tensor: shape and values (stored as float64 or float32).
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
    /// Store as float32 instead of float64.
    pub f32: bool,
}

impl Tensor {
    pub fn f64(shape: &[usize], data: Vec<f64>) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "tensor shape {shape:?} vs {} values",
            data.len()
        );
        Tensor {
            shape: shape.to_vec(),
            data,
            f32: false,
        }
    }
    pub fn f32(shape: &[usize], data: &[f32]) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "tensor shape {shape:?} vs {} values",
            data.len()
        );
        Tensor {
            shape: shape.to_vec(),
            data: data.iter().map(|&x| f64::from(x)).collect(),
            f32: true,
        }
    }
}

/// A checkpoint: tensors by name plus string metadata.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    pub tensors: BTreeMap<String, Tensor>,
    pub metadata: BTreeMap<String, String>,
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
        let bytes: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(n, t)| {
                let (dtype, b) = if t.f32 {
                    (
                        Dtype::F32,
                        t.data
                            .iter()
                            .flat_map(|&x| (x as f32).to_le_bytes())
                            .collect(),
                    )
                } else {
                    (
                        Dtype::F64,
                        t.data.iter().flat_map(|&x| x.to_le_bytes()).collect(),
                    )
                };
                (n.clone(), dtype, t.shape.clone(), b)
            })
            .collect();
        let views: Vec<(String, TensorView)> = bytes
            .iter()
            .map(|(n, d, s, b)| {
                (
                    n.clone(),
                    TensorView::new(*d, s.clone(), b).expect("consistent tensor view"),
                )
            })
            .collect();
        let meta: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let partial = std::path::PathBuf::from(partial);
        safetensors::serialize_to_file(views, &Some(meta), &partial).map_err(|e| {
            CheckpointError::Format {
                path: path.display().to_string(),
                message: e.to_string(),
            }
        })?;
        std::fs::rename(&partial, path).map_err(io)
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
        for name in st.names() {
            let v = st.tensor(name).map_err(|e| format(e.to_string()))?;
            let data: Vec<f64> = match v.dtype() {
                Dtype::F64 => v
                    .data()
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
                Dtype::F32 => v
                    .data()
                    .chunks_exact(4)
                    .map(|c| f64::from(f32::from_le_bytes(c.try_into().unwrap())))
                    .collect(),
                other => {
                    return Err(format(format!(
                        "tensor `{name}` has dtype {other:?}; only F32/F64 are used here"
                    )))
                }
            };
            if data.iter().any(|x| !x.is_finite()) {
                return Err(CheckpointError::NonFinite {
                    path: p.clone(),
                    name: name.clone(),
                });
            }
            ck.tensors.insert(
                name.clone(),
                Tensor {
                    shape: v.shape().to_vec(),
                    data,
                    f32: v.dtype() == Dtype::F32,
                },
            );
        }
        Ok(ck)
    }

    /// Tensor `name`, checked to have `shape`.
    pub fn tensor(
        &self,
        path: &Path,
        name: &str,
        shape: &[usize],
    ) -> Result<&[f64], CheckpointError> {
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
        Ok(&t.data)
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
