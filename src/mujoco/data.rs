//! The simulation state (`mjData`).

use super::{ffi, take_engine_error, Model, MujocoError};
use std::sync::Arc;

/// Simulation state for one [`Model`]. Owns a reference to its model.
pub struct Data {
    model: Arc<Model>,
    ptr: *mut ffi::mjData,
}

// SAFETY: an mjData is only touched through `&mut self` (or `&self` for reads), so moving it
// to another thread is sound; it is not Sync-shared.
unsafe impl Send for Data {}

/// Names of MuJoCo's warning kinds, indexed as `mjtWarning`.
const WARNING_NAMES: [&str; 8] = [
    "(near) singular inertia matrix",
    "too many contacts in contact list",
    "too many constraints",
    "too many visual geoms",
    "bad number in qpos",
    "bad number in qvel",
    "bad number in qacc",
    "bad number in ctrl",
];

impl Data {
    /// Allocates a fresh state for `model` (qpos = qpos0, everything else zero).
    pub fn new(model: Arc<Model>) -> Result<Data, MujocoError> {
        // SAFETY: the model pointer is live for as long as `model` is.
        let ptr = unsafe { ffi::mj_makeData(model.raw()) };
        take_engine_error()?;
        if ptr.is_null() {
            return Err(MujocoError::Engine("mj_makeData returned null".into()));
        }
        Ok(Data { model, ptr })
    }

    /// The model this state belongs to.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    fn d(&self) -> &ffi::mjData {
        // SAFETY: `ptr` is a live mjData owned by self.
        unsafe { &*self.ptr }
    }

    /// `mj_resetData`: time 0, qpos = qpos0, qvel/ctrl/act/warm-start zero.
    pub fn reset(&mut self) {
        // SAFETY: model and data are live and belong together.
        unsafe { ffi::mj_resetData(self.model.raw(), self.ptr) }
    }

    /// `mj_forward`: recompute all derived quantities for the current state.
    pub fn forward(&mut self) -> Result<(), MujocoError> {
        self.checked(|m, d| unsafe { ffi::mj_forward(m, d) })
    }

    /// One `mj_step`. A MuJoCo warning raised during the step (for instance a bad number in
    /// qacc, after which MuJoCo resets the state) is returned as an error.
    pub fn step(&mut self) -> Result<(), MujocoError> {
        self.checked(|m, d| unsafe { ffi::mj_step(m, d) })
    }

    /// Runs `f` on the raw pointers and reports any error or new warning it raised.
    fn checked(
        &mut self,
        f: impl FnOnce(*const ffi::mjModel, *mut ffi::mjData),
    ) -> Result<(), MujocoError> {
        let before: [i32; WARNING_NAMES.len()] =
            std::array::from_fn(|i| self.d().warning.get(i).map_or(0, |w| w.number));
        f(self.model.raw(), self.ptr);
        take_engine_error()?;
        let time = self.time();
        for (kind, (w, n0)) in self.d().warning.iter().zip(before).enumerate() {
            // Buffer-full warnings (contacts/constraints/visual geoms) degrade but don't
            // invalidate the state; the bad-number and inertia ones do.
            let fatal = matches!(kind, 0 | 4..=7);
            if fatal && w.number > n0 {
                return Err(MujocoError::Simulation {
                    kind: WARNING_NAMES
                        .get(kind)
                        .copied()
                        .unwrap_or("unknown warning"),
                    info: w.lastinfo,
                    time,
                });
            }
        }
        Ok(())
    }

    /// Simulation time.
    pub fn time(&self) -> f64 {
        self.d().time
    }

    /// Generalized positions (nq).
    pub fn qpos(&self) -> &[f64] {
        self.slice(self.d().qpos, self.model.nq())
    }
    /// Generalized velocities (nv).
    pub fn qvel(&self) -> &[f64] {
        self.slice(self.d().qvel, self.model.nv())
    }
    /// Actuator controls (nu).
    pub fn ctrl(&self) -> &[f64] {
        self.slice(self.d().ctrl, self.model.nu())
    }
    /// Cartesian body frame positions, `nbody × 3` row-major.
    pub fn xpos(&self) -> &[f64] {
        self.slice(self.d().xpos, 3 * self.model.nbody())
    }
    /// External contact forces per body, `nbody × 6` (only filled by `mj_rnePostConstraint`).
    pub fn cfrc_ext(&self) -> &[f64] {
        self.slice(self.d().cfrc_ext, 6 * self.model.nbody())
    }
    /// Number of active contacts.
    pub fn ncon(&self) -> usize {
        self.d().ncon as usize
    }

    /// Mutable generalized positions.
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        let n = self.model.nq();
        self.slice_mut(self.d().qpos, n)
    }
    /// Mutable generalized velocities.
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        let n = self.model.nv();
        self.slice_mut(self.d().qvel, n)
    }
    /// Mutable actuator controls.
    pub fn ctrl_mut(&mut self) -> &mut [f64] {
        let n = self.model.nu();
        self.slice_mut(self.d().ctrl, n)
    }

    /// Writes qpos and qvel (time, act and ctrl stay as they are), like gym's `set_state`
    /// without the trailing `mj_forward`.
    pub fn set_qpos_qvel(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), MujocoError> {
        check_len("qpos", qpos.len(), self.model.nq())?;
        check_len("qvel", qvel.len(), self.model.nv())?;
        self.qpos_mut().copy_from_slice(qpos);
        self.qvel_mut().copy_from_slice(qvel);
        Ok(())
    }

    /// Writes the controls.
    pub fn set_ctrl(&mut self, ctrl: &[f64]) -> Result<(), MujocoError> {
        check_len("ctrl", ctrl.len(), self.model.nu())?;
        self.ctrl_mut().copy_from_slice(ctrl);
        Ok(())
    }

    /// Fills `cfrc_ext` (`mj_rnePostConstraint`). D4RL's envs never call it; offered for
    /// models that want real contact forces.
    pub fn rne_post_constraint(&mut self) -> Result<(), MujocoError> {
        self.checked(|m, d| unsafe { ffi::mj_rnePostConstraint(m, d) })
    }

    fn slice(&self, ptr: *const f64, len: usize) -> &[f64] {
        if len == 0 {
            return &[];
        }
        // SAFETY: the mjData buffers hold exactly the model-sized arrays requested here.
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }

    fn slice_mut(&mut self, ptr: *mut f64, len: usize) -> &mut [f64] {
        if len == 0 {
            return &mut [];
        }
        // SAFETY: as in `slice`, and `&mut self` guarantees exclusive access.
        unsafe { std::slice::from_raw_parts_mut(ptr, len) }
    }
}

fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), MujocoError> {
    if got == expected {
        Ok(())
    } else {
        Err(MujocoError::Length {
            what,
            got,
            expected,
        })
    }
}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: `ptr` came from mj_makeData and is freed exactly once.
        unsafe { ffi::mj_deleteData(self.ptr) }
    }
}
