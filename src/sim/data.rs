//! `Data`: one simulation state of a shared [`Model`].

use std::ptr::NonNull;
use std::sync::Arc;

use super::{ffi, Model, SimError};

/// One simulation state (`mjData`). Owned by one environment; not shared between threads.
pub struct Data {
    raw: NonNull<ffi::mjData>,
    model: Arc<Model>,
}

// SAFETY: an mjData is a heap block owned by this value alone; moving it to another thread is
// fine. It is not Sync: every mutation goes through `&mut self`.
unsafe impl Send for Data {}

/// MuJoCo's warnings that matter to a caller of `step`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Warning {
    /// Non-finite accelerations: MuJoCo reset the state to the model's defaults.
    BadQacc,
    BadQpos,
    BadQvel,
    BadCtrl,
    ContactFull,
    ConstraintFull,
}

impl Warning {
    fn index(self) -> usize {
        (match self {
            Warning::BadQacc => ffi::mjWARN_BADQACC,
            Warning::BadQpos => ffi::mjWARN_BADQPOS,
            Warning::BadQvel => ffi::mjWARN_BADQVEL,
            Warning::BadCtrl => ffi::mjWARN_BADCTRL,
            Warning::ContactFull => ffi::mjWARN_CONTACTFULL,
            Warning::ConstraintFull => ffi::mjWARN_CNSTRFULL,
        }) as usize
    }
}

macro_rules! state_slice {
    ($(#[$doc:meta])* $get:ident, $get_mut:ident, $field:ident, $len:ident) => {
        $(#[$doc])*
        pub fn $get(&self) -> &[f64] {
            let len = self.model.$len();
            // SAFETY: MuJoCo allocates this mjData array with exactly this many entries for the
            // model it was made from, and the borrow of self keeps the data alive.
            unsafe { std::slice::from_raw_parts(self.raw().$field, len) }
        }

        $(#[$doc])*
        pub fn $get_mut(&mut self) -> &mut [f64] {
            let len = self.model.$len();
            // SAFETY: as above; `&mut self` makes this the only live reference into the array.
            unsafe { std::slice::from_raw_parts_mut(self.raw().$field, len) }
        }
    };
}

impl Data {
    /// A fresh state for `model` (MuJoCo's defaults: `qpos0`, zero velocities).
    pub fn new(model: Arc<Model>) -> Data {
        // SAFETY: the model pointer is valid for as long as the Arc we keep beside the data.
        let raw = unsafe { ffi::mj_makeData(model.as_ptr()) };
        // mj_makeData returns null only when allocation fails, like Box::new would abort.
        let raw = NonNull::new(raw).expect("MuJoCo could not allocate mjData");
        Data { raw, model }
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The raw state, for the renderer (`super::render`).
    pub(super) fn as_mut_ptr(&mut self) -> *mut ffi::mjData {
        self.raw.as_ptr()
    }

    fn raw(&self) -> &ffi::mjData {
        // SAFETY: the pointer came from mj_makeData and stays valid until Drop.
        unsafe { self.raw.as_ref() }
    }

    /// `mj_resetData`: the model's default state, warnings cleared.
    pub fn reset(&mut self) {
        // SAFETY: model and data are valid and belong together (the data was made from it).
        unsafe { ffi::mj_resetData(self.model.as_ptr(), self.raw.as_ptr()) }
    }

    /// `mj_forward`: recomputes every derived quantity from the current state.
    pub fn forward(&mut self) {
        // SAFETY: as for `reset`.
        unsafe { ffi::mj_forward(self.model.as_ptr(), self.raw.as_ptr()) }
    }

    /// `mj_step`: advances one timestep.
    pub fn step(&mut self) {
        // SAFETY: as for `reset`.
        unsafe { ffi::mj_step(self.model.as_ptr(), self.raw.as_ptr()) }
    }

    /// `mj_rnePostConstraint`: fills the force-related quantities (`cacc`, `cfrc_*`) after a step.
    pub fn rne_post_constraint(&mut self) {
        // SAFETY: as for `reset`.
        unsafe { ffi::mj_rnePostConstraint(self.model.as_ptr(), self.raw.as_ptr()) }
    }

    /// Simulation time in seconds.
    pub fn time(&self) -> f64 {
        self.raw().time
    }

    state_slice!(
        /// Generalised positions (`nq`).
        qpos, qpos_mut, qpos, nq
    );
    state_slice!(
        /// Generalised velocities (`nv`).
        qvel, qvel_mut, qvel, nv
    );
    state_slice!(
        /// Actuator controls (`nu`).
        ctrl, ctrl_mut, ctrl, nu
    );
    state_slice!(
        /// Bias forces: Coriolis, centrifugal and gravity (`nv`).
        qfrc_bias, qfrc_bias_mut, qfrc_bias, nv
    );

    /// Sets positions and velocities, clears activations, and runs `mj_forward`
    /// (what Gymnasium's `MujocoEnv.set_state` does).
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), SimError> {
        let (nq, nv) = (self.model.nq(), self.model.nv());
        if qpos.len() != nq {
            return Err(SimError::Length { what: "qpos", expected: nq, got: qpos.len() });
        }
        if qvel.len() != nv {
            return Err(SimError::Length { what: "qvel", expected: nv, got: qvel.len() });
        }
        self.qpos_mut().copy_from_slice(qpos);
        self.qvel_mut().copy_from_slice(qvel);
        self.forward();
        // MuJoCo 2.2.2's mj_forward normalises quaternions in qpos in place; 3.x computes with
        // a normalised copy and leaves qpos as given. Keep what the caller set, as 3.x (and
        // Gymnasium on it) does, so an unnormalised quaternion is observed as it was written.
        // The next mj_step normalises it in both releases.
        self.qpos_mut().copy_from_slice(qpos);
        Ok(())
    }

    /// World position of a site (after `forward` or `step`).
    pub fn site_xpos(&self, site: usize) -> [f64; 3] {
        assert!(site < self.model.nsite(), "site id {site} out of range");
        // SAFETY: site_xpos holds nsite×3 values; the index is checked above.
        let p = unsafe { std::slice::from_raw_parts(self.raw().site_xpos.add(3 * site), 3) };
        [p[0], p[1], p[2]]
    }

    /// World orientation of a site as a row-major 3×3 matrix.
    pub fn site_xmat(&self, site: usize) -> [f64; 9] {
        assert!(site < self.model.nsite(), "site id {site} out of range");
        // SAFETY: site_xmat holds nsite×9 values; the index is checked above.
        let m = unsafe { std::slice::from_raw_parts(self.raw().site_xmat.add(9 * site), 9) };
        let mut out = [0.0; 9];
        out.copy_from_slice(m);
        out
    }

    /// World position of a joint's anchor and its axis (after `forward` or `step`).
    pub fn joint_frame(&self, joint: usize) -> ([f64; 3], [f64; 3]) {
        assert!(joint < self.model.njnt(), "joint id {joint} out of range");
        // SAFETY: xanchor and xaxis hold njnt×3 values each; the index is checked above.
        let (anchor, axis) = unsafe {
            (
                std::slice::from_raw_parts(self.raw().xanchor.add(3 * joint), 3),
                std::slice::from_raw_parts(self.raw().xaxis.add(3 * joint), 3),
            )
        };
        ([anchor[0], anchor[1], anchor[2]], [axis[0], axis[1], axis[2]])
    }

    /// Translational and rotational Jacobians of a site, each 3×nv row-major.
    pub fn jac_site(&self, site: usize) -> (Vec<f64>, Vec<f64>) {
        assert!(site < self.model.nsite(), "site id {site} out of range");
        let nv = self.model.nv();
        let (mut jacp, mut jacr) = (vec![0.0; 3 * nv], vec![0.0; 3 * nv]);
        // SAFETY: both buffers hold 3×nv values, as mj_jacSite writes; the site id is checked.
        unsafe {
            ffi::mj_jacSite(
                self.model.as_ptr(),
                self.raw.as_ptr(),
                jacp.as_mut_ptr(),
                jacr.as_mut_ptr(),
                site as std::os::raw::c_int,
            )
        };
        (jacp, jacr)
    }

    /// How many times MuJoCo raised this warning since the last reset.
    pub fn warning_count(&self, warning: Warning) -> i32 {
        self.raw().warning[warning.index()].number
    }
}

impl Clone for Data {
    fn clone(&self) -> Data {
        let copy = Data::new(self.model.clone());
        // SAFETY: both data blocks were made from the same model, as mj_copyData requires.
        unsafe { ffi::mj_copyData(copy.raw.as_ptr(), self.model.as_ptr(), self.raw.as_ptr()) };
        copy
    }
}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: we own the data (from mj_makeData); nothing refers to it after this.
        unsafe { ffi::mj_deleteData(self.raw.as_ptr()) }
    }
}
