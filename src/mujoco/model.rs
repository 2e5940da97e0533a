//! `Model`: an owned, compiled `mjModel` loaded from an MJCF file or string.

use super::sys;
use std::ffi::{CStr, CString};
use std::path::Path;
use std::ptr::NonNull;

/// Why a model could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("MuJoCo model file {path} does not exist")]
    Missing { path: String },
    #[error("MuJoCo could not load {source_name}: {message}")]
    Load {
        source_name: String,
        message: String,
    },
    #[error(
        "linked libmujoco is version {library} but the headers are {header}; \
         rebuild against one MuJoCo 3.17 install (see docs/setup.md)"
    )]
    VersionMismatch { library: i64, header: i64 },
    #[error("model has no {kind} named `{name}`")]
    UnknownName { kind: &'static str, name: String },
}

/// An owned compiled MuJoCo model. Immutable after load, so it may be shared across threads.
pub struct Model {
    ptr: NonNull<sys::mjModel>,
}

// SAFETY: an mjModel is never mutated after compilation by this crate; MuJoCo documents
// concurrent read-only use of one mjModel from several threads (each with its own mjData).
unsafe impl Send for Model {}
// SAFETY: see above; all access through &Model is read-only.
unsafe impl Sync for Model {}

const ERR_LEN: usize = 1000;

impl Model {
    /// Loads and compiles an MJCF file.
    pub fn from_xml_file(path: &Path) -> Result<Self, ModelError> {
        super::init()?;
        if !path.is_file() {
            return Err(ModelError::Missing {
                path: path.display().to_string(),
            });
        }
        let c_path =
            CString::new(path.to_string_lossy().as_bytes()).map_err(|_| ModelError::Load {
                source_name: path.display().to_string(),
                message: "path contains a NUL byte".into(),
            })?;
        let mut err = vec![0 as std::os::raw::c_char; ERR_LEN];
        // SAFETY: c_path is NUL-terminated; err is a writable buffer of ERR_LEN bytes; a null
        // VFS means "read from disk".
        let raw = unsafe {
            sys::mj_loadXML(
                c_path.as_ptr(),
                std::ptr::null(),
                err.as_mut_ptr(),
                ERR_LEN as i32,
            )
        };
        Self::from_raw(raw, &err, &path.display().to_string())
    }

    /// Compiles an MJCF document held in memory (`name` is used in error messages).
    pub fn from_xml_str(xml: &str, name: &str) -> Result<Self, ModelError> {
        super::init()?;
        let file = CString::new("model.xml").unwrap();
        let mut err = vec![0 as std::os::raw::c_char; ERR_LEN];
        let mut vfs = std::mem::MaybeUninit::<sys::mjVFS>::uninit();
        // SAFETY: mj_defaultVFS initialises the struct; we add one buffer (MuJoCo copies it),
        // load from it and delete the VFS before returning.
        let raw = unsafe {
            sys::mj_defaultVFS(vfs.as_mut_ptr());
            let mut vfs = vfs.assume_init();
            let added = sys::mj_addBufferVFS(
                &mut vfs,
                file.as_ptr(),
                xml.as_ptr().cast(),
                xml.len() as i32,
            );
            let raw = if added == 0 {
                sys::mj_loadXML(file.as_ptr(), &vfs, err.as_mut_ptr(), ERR_LEN as i32)
            } else {
                std::ptr::null_mut()
            };
            sys::mj_deleteVFS(&mut vfs);
            raw
        };
        Self::from_raw(raw, &err, name)
    }

    fn from_raw(
        raw: *mut sys::mjModel,
        err: &[std::os::raw::c_char],
        source_name: &str,
    ) -> Result<Self, ModelError> {
        NonNull::new(raw).map(|ptr| Model { ptr }).ok_or_else(|| {
            // SAFETY: MuJoCo writes a NUL-terminated message into the zeroed buffer.
            let message = unsafe { CStr::from_ptr(err.as_ptr()) }
                .to_string_lossy()
                .trim()
                .to_string();
            ModelError::Load {
                source_name: source_name.to_string(),
                message: if message.is_empty() {
                    "unknown error".into()
                } else {
                    message
                },
            }
        })
    }

    pub(crate) fn raw(&self) -> &sys::mjModel {
        // SAFETY: ptr is a live model owned by self.
        unsafe { self.ptr.as_ref() }
    }

    pub(crate) fn as_ptr(&self) -> *const sys::mjModel {
        self.ptr.as_ptr()
    }

    /// Number of generalised coordinates.
    pub fn nq(&self) -> usize {
        self.raw().nq as usize
    }
    /// Number of degrees of freedom.
    pub fn nv(&self) -> usize {
        self.raw().nv as usize
    }
    /// Number of actuators.
    pub fn nu(&self) -> usize {
        self.raw().nu as usize
    }
    /// Number of bodies (including the world body 0).
    pub fn nbody(&self) -> usize {
        self.raw().nbody as usize
    }
    /// Physics time step `opt.timestep` in seconds.
    pub fn timestep(&self) -> f64 {
        self.raw().opt.timestep
    }

    /// Reference configuration `qpos0`, shape (nq,).
    pub fn qpos0(&self) -> &[f64] {
        // SAFETY: qpos0 holds nq doubles for the model's lifetime.
        unsafe { std::slice::from_raw_parts(self.raw().qpos0, self.nq()) }
    }

    /// Control range of each actuator, `(low, high)`; unlimited actuators give ±inf.
    pub fn ctrl_range(&self) -> Vec<(f64, f64)> {
        let m = self.raw();
        // SAFETY: actuator_ctrlrange holds nu x 2 doubles, actuator_ctrllimited nu bytes.
        let (range, limited) = unsafe {
            (
                std::slice::from_raw_parts(m.actuator_ctrlrange, 2 * self.nu()),
                std::slice::from_raw_parts(m.actuator_ctrllimited, self.nu()),
            )
        };
        (0..self.nu())
            .map(|i| {
                if limited[i] {
                    (range[2 * i], range[2 * i + 1])
                } else {
                    (f64::NEG_INFINITY, f64::INFINITY)
                }
            })
            .collect()
    }

    /// Id of the named object of `kind`.
    fn name2id(
        &self,
        kind: sys::mjtObj,
        kind_name: &'static str,
        name: &str,
    ) -> Result<usize, ModelError> {
        let c = CString::new(name).map_err(|_| ModelError::UnknownName {
            kind: kind_name,
            name: name.into(),
        })?;
        // SAFETY: the model is live and c is NUL-terminated.
        let id = unsafe { sys::mj_name2id(self.as_ptr(), kind as i32, c.as_ptr()) };
        if id < 0 {
            Err(ModelError::UnknownName {
                kind: kind_name,
                name: name.into(),
            })
        } else {
            Ok(id as usize)
        }
    }

    /// Body id by name.
    pub fn body_id(&self, name: &str) -> Result<usize, ModelError> {
        self.name2id(sys::mjtObj::mjOBJ_BODY, "body", name)
    }

    /// Ids of the actuators that drive the named joint.
    pub fn actuators_of_joint(&self, joint: &str) -> Result<Vec<usize>, ModelError> {
        let jid = self.name2id(sys::mjtObj::mjOBJ_JOINT, "joint", joint)?;
        let m = self.raw();
        // SAFETY: actuator_trntype holds nu ints and actuator_trnid nu x 2 ints.
        let (trntype, trnid) = unsafe {
            (
                std::slice::from_raw_parts(m.actuator_trntype, self.nu()),
                std::slice::from_raw_parts(m.actuator_trnid, 2 * self.nu()),
            )
        };
        Ok((0..self.nu())
            .filter(|&a| trntype[a] == sys::mjtTrn_mjTRN_JOINT as i32 && trnid[2 * a] == jid as i32)
            .collect())
    }
}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: ptr came from mj_loadXML, is owned by self and dropped once.
        unsafe { sys::mj_deleteModel(self.ptr.as_ptr()) }
    }
}
