//! `Data`: the simulation state (`mjData`) of one model, with stepping and state access.

use super::{sys, Model};
use std::ptr::NonNull;
use std::sync::Arc;

/// A simulation that went wrong in a way that would otherwise show up as NaN downstream.
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    #[error(
        "MuJoCo reported an unstable simulation ({warning}) at t = {time:.4} s; \
         the state was reset by MuJoCo and this episode cannot continue"
    )]
    Unstable { warning: &'static str, time: f64 },
    #[error("non-finite value in {what}")]
    NonFinite { what: &'static str },
    #[error("{what} has length {got}, expected {want}")]
    Shape {
        what: &'static str,
        got: usize,
        want: usize,
    },
}

/// Simulation data bound to a shared `Model`.
pub struct Data {
    model: Arc<Model>,
    ptr: NonNull<sys::mjData>,
}

// SAFETY: an mjData is exclusively owned by this value and only touched through &mut self
// (or &self for reads); MuJoCo keeps no thread-local state tied to it.
unsafe impl Send for Data {}

/// Warnings that mean the physics produced garbage (MuJoCo auto-resets on them).
const FATAL_WARNINGS: [(sys::mjtWarning, &str); 3] = [
    (sys::mjtWarning::mjWARN_BADQACC, "bad qacc"),
    (sys::mjtWarning::mjWARN_BADQVEL, "bad qvel"),
    (sys::mjtWarning::mjWARN_BADQPOS, "bad qpos"),
];

impl Data {
    /// Fresh data for `model`, at the model's reference configuration.
    pub fn new(model: Arc<Model>) -> Self {
        // SAFETY: the model is live; mj_makeData allocates or calls mju_error (which aborts).
        let raw = unsafe { sys::mj_makeData(model.as_ptr()) };
        let ptr = NonNull::new(raw).expect("mj_makeData returned null (out of memory)");
        Data { model, ptr }
    }

    /// The model this data belongs to.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// For MuJoCo calls that only read the data but take a mutable pointer (the renderer).
    pub(super) fn as_ptr(&self) -> *mut sys::mjData {
        self.ptr.as_ptr()
    }

    fn raw(&self) -> &sys::mjData {
        // SAFETY: ptr is live and owned by self.
        unsafe { self.ptr.as_ref() }
    }

    /// `mj_resetData`: back to `qpos0`, zero velocity, zero controls and warm-start.
    pub fn reset(&mut self) {
        // SAFETY: model and data are live and belong together.
        unsafe { sys::mj_resetData(self.model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// `mj_forward`: recompute all derived quantities from the current state.
    pub fn forward(&mut self) {
        // SAFETY: model and data are live and belong together.
        unsafe { sys::mj_forward(self.model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// `mj_rnePostConstraint`: fill `cacc`, `cfrc_int`, `cfrc_ext` after a step.
    pub fn rne_post_constraint(&mut self) {
        // SAFETY: model and data are live and belong together.
        unsafe { sys::mj_rnePostConstraint(self.model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// Runs `mj_step` `n` times; fails if MuJoCo flagged the physics as unstable.
    pub fn step(&mut self, n: usize) -> Result<(), SimulationError> {
        self.clear_warnings();
        for _ in 0..n {
            // SAFETY: model and data are live and belong together.
            unsafe { sys::mj_step(self.model.as_ptr(), self.ptr.as_ptr()) }
        }
        self.check_warnings()
    }

    /// `mj_step` `n` times with no warning checks: the bare loop benchmarks compare against.
    pub fn step_unchecked(&mut self, n: usize) {
        for _ in 0..n {
            // SAFETY: model and data are live and belong together.
            unsafe { sys::mj_step(self.model.as_ptr(), self.ptr.as_ptr()) }
        }
    }

    fn clear_warnings(&mut self) {
        // SAFETY: exclusive access through &mut self; warning is a plain array in mjData.
        let d = unsafe { self.ptr.as_mut() };
        for (w, _) in FATAL_WARNINGS {
            d.warning[w as usize].number = 0;
        }
    }

    fn check_warnings(&self) -> Result<(), SimulationError> {
        for (w, name) in FATAL_WARNINGS {
            if self.raw().warning[w as usize].number > 0 {
                return Err(SimulationError::Unstable {
                    warning: name,
                    time: self.time(),
                });
            }
        }
        Ok(())
    }

    /// Simulation time in seconds.
    pub fn time(&self) -> f64 {
        self.raw().time
    }

    /// Generalised positions, shape (nq,).
    pub fn qpos(&self) -> &[f64] {
        // SAFETY: qpos holds nq doubles while self lives.
        unsafe { std::slice::from_raw_parts(self.raw().qpos, self.model.nq()) }
    }
    /// Generalised velocities, shape (nv,).
    pub fn qvel(&self) -> &[f64] {
        // SAFETY: qvel holds nv doubles while self lives.
        unsafe { std::slice::from_raw_parts(self.raw().qvel, self.model.nv()) }
    }
    /// Controls, shape (nu,), mutable.
    pub fn ctrl_mut(&mut self) -> &mut [f64] {
        let nu = self.model.nu();
        // SAFETY: ctrl holds nu doubles; &mut self gives exclusive access.
        unsafe { std::slice::from_raw_parts_mut(self.raw().ctrl, nu) }
    }
    /// Body frame positions `xpos`, shape (nbody, 3) row-major.
    pub fn xpos(&self) -> &[f64] {
        // SAFETY: xpos holds nbody x 3 doubles while self lives.
        unsafe { std::slice::from_raw_parts(self.raw().xpos, 3 * self.model.nbody()) }
    }
    /// Com-based external forces `cfrc_ext`, shape (nbody, 6) row-major.
    pub fn cfrc_ext(&self) -> &[f64] {
        // SAFETY: cfrc_ext holds nbody x 6 doubles while self lives.
        unsafe { std::slice::from_raw_parts(self.raw().cfrc_ext, 6 * self.model.nbody()) }
    }

    /// Position of body `id`'s frame.
    pub fn body_xpos(&self, id: usize) -> [f64; 3] {
        let x = self.xpos();
        [x[3 * id], x[3 * id + 1], x[3 * id + 2]]
    }

    /// Sets `qpos` and `qvel` (Gymnasium's `set_state`) and runs `mj_forward`.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), SimulationError> {
        let (nq, nv) = (self.model.nq(), self.model.nv());
        if qpos.len() != nq {
            return Err(SimulationError::Shape {
                what: "qpos",
                got: qpos.len(),
                want: nq,
            });
        }
        if qvel.len() != nv {
            return Err(SimulationError::Shape {
                what: "qvel",
                got: qvel.len(),
                want: nv,
            });
        }
        if !qpos.iter().chain(qvel).all(|v| v.is_finite()) {
            return Err(SimulationError::NonFinite { what: "qpos/qvel" });
        }
        // SAFETY: qpos/qvel hold nq/nv doubles; exclusive access through &mut self.
        unsafe {
            std::slice::from_raw_parts_mut(self.raw().qpos, nq).copy_from_slice(qpos);
            std::slice::from_raw_parts_mut(self.raw().qvel, nv).copy_from_slice(qvel);
        }
        self.forward();
        Ok(())
    }
}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: ptr came from mj_makeData, is owned by self and dropped once.
        unsafe { sys::mj_deleteData(self.ptr.as_ptr()) }
    }
}
