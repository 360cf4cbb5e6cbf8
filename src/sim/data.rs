//! `Data`: the simulation state of one model, with stepping, resets, typed views, contacts and Jacobians.
use std::sync::Arc;

use nalgebra::{DMatrix, Matrix3, UnitQuaternion, Vector3};

use super::ffi;
use super::handler;
use super::model::{BodyId, CameraId, GeomId, KeyId, Model, SiteId};
use super::{Error, Result, Warning};

/// Generates a read-only and (optionally) a mutable slice accessor for an mjData array.
macro_rules! data_arrays {
    ($( $(#[$doc:meta])* $field:ident: $ty:ty, len = |$m:ident| $len:expr $(, mut $field_mut:ident)?; )*) => {
        $(
            $(#[$doc])*
            pub fn $field(&self) -> &[$ty] {
                let $m = self.model.raw();
                let len = ($len) as usize;
                // SAFETY: the array belongs to this mjData and has the length MuJoCo
                // gives it in mjxmacro.h (the expression above); it lives as long as `self`.
                unsafe { std::slice::from_raw_parts(self.raw().$field, len) }
            }
            $(
                #[doc = concat!("Mutable view of [`Data::", stringify!($field), "`].")]
                pub fn $field_mut(&mut self) -> &mut [$ty] {
                    let $m = self.model.raw();
                    let len = ($len) as usize;
                    // SAFETY: as above, and `&mut self` guarantees exclusive access.
                    unsafe { std::slice::from_raw_parts_mut(self.raw_mut().$field, len) }
                }
            )?
        )*
    };
}

/// One active contact between two geoms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// First geom.
    pub geom1: GeomId,
    /// Second geom.
    pub geom2: GeomId,
    /// Signed distance (negative: penetration), metres.
    pub dist: f64,
    /// Contact point in world coordinates.
    pub pos: Vector3<f64>,
    /// Contact normal (from geom1 to geom2) in world coordinates.
    pub normal: Vector3<f64>,
}

/// A copy of the integration state. Restoring it reproduces the future up to solver
/// round-off (about 1e-15); bit-exact replays start from [`Data::reset`] or a keyframe.
#[derive(Debug, Clone, PartialEq)]
pub struct SimState {
    pub time: f64,
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
    pub act: Vec<f64>,
    pub ctrl: Vec<f64>,
    pub qacc_warmstart: Vec<f64>,
    pub mocap_pos: Vec<f64>,
    pub mocap_quat: Vec<f64>,
}

/// The simulation state (`mjData`) of one [`Model`], which it keeps alive.
pub struct Data {
    ptr: std::ptr::NonNull<ffi::mjData>,
    model: Arc<Model>,
    /// Warning counters seen after the last step, to detect new warnings.
    seen: [i32; ffi::mjtWarning__mjNWARNING as usize],
    /// The call and message of a MuJoCo error this state saw since its last reset.
    poisoned: Option<(&'static str, String)>,
}

// SAFETY: an mjData is an owned heap block with no thread affinity; `Data` gives access
// only through `&self`/`&mut self`, so moving it to another thread is sound. It is not
// `Sync` (MuJoCo's functions may use its scratch stack even for reads).
unsafe impl Send for Data {}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: `ptr` came from mj_makeData and is freed exactly once, here.
        unsafe { ffi::mj_deleteData(self.ptr.as_ptr()) }
    }
}

impl Clone for Data {
    fn clone(&self) -> Self {
        handler::install();
        let mut p = std::ptr::null_mut();
        // SAFETY: a guarded mj_copyData allocates a new mjData (dest null) holding a full
        // copy of this one, made for the same model.
        let rc =
            unsafe { handler::rmi_mj_copyData(self.model.as_ptr(), self.ptr.as_ptr(), &mut p) };
        let ptr = match (handler::guarded(rc), std::ptr::NonNull::new(p)) {
            (Ok(()), Some(ptr)) => ptr,
            // MuJoCo's only error here is an allocation failure, which Rust treats as fatal.
            (e, _) => panic!("mj_copyData failed (out of memory): {e:?}"),
        };
        Data {
            ptr,
            model: Arc::clone(&self.model),
            seen: self.seen,
            poisoned: self.poisoned.clone(),
        }
    }
}

impl Data {
    /// Allocates the state for `model`, at the model's reference configuration, with
    /// positions computed (`mj_forward`).
    pub fn new(model: &Arc<Model>) -> Result<Self> {
        handler::install();
        let mut p = std::ptr::null_mut();
        // SAFETY: valid model pointer; the guarded mj_makeData writes the new data (or null
        // on allocation failure) to `p`, or returns an error code without it.
        let rc = unsafe { handler::rmi_mj_makeData(model.as_ptr(), &mut p) };
        if let Err(e) = handler::guarded(rc) {
            return Err(Error::Mujoco {
                call: "mj_makeData",
                message: e,
            });
        }
        let ptr = std::ptr::NonNull::new(p).ok_or(Error::Mujoco {
            call: "mj_makeData",
            message: "allocation failed".into(),
        })?;
        let mut d = Data {
            ptr,
            model: Arc::clone(model),
            seen: [0; ffi::mjtWarning__mjNWARNING as usize],
            poisoned: None,
        };
        d.forward()?;
        Ok(d)
    }

    /// The model this state belongs to.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    pub(crate) fn raw(&self) -> &ffi::mjData {
        // SAFETY: valid for our lifetime.
        unsafe { self.ptr.as_ref() }
    }
    fn raw_mut(&mut self) -> &mut ffi::mjData {
        // SAFETY: valid for our lifetime, exclusive through `&mut self`.
        unsafe { self.ptr.as_mut() }
    }
    pub(crate) fn as_mut_ptr(&mut self) -> *mut ffi::mjData {
        self.ptr.as_ptr()
    }

    /// Refuses a poisoned state.
    fn usable(&self) -> Result<()> {
        match &self.poisoned {
            Some((call, message)) => Err(Error::Poisoned {
                call,
                message: message.clone(),
            }),
            None => Ok(()),
        }
    }

    /// After a guarded call that changes the state: its error poisons the state, a physics
    /// warning is [`Error::Unstable`].
    fn check(&mut self, call: &'static str, rc: std::os::raw::c_int) -> Result<()> {
        if let Err(message) = handler::guarded(rc) {
            self.poisoned = Some((call, message.clone()));
            return Err(Error::Mujoco { call, message });
        }
        let _ = handler::take_warnings();
        let time = self.time();
        let warnings = self.raw().warning;
        for (i, stat) in warnings.iter().enumerate() {
            if stat.number > self.seen[i] {
                let w = Warning::from_index(i);
                let info = stat.lastinfo;
                self.seen[i] = stat.number;
                if w.is_unstable() {
                    return Err(Error::Unstable {
                        warning: w,
                        info,
                        time,
                    });
                }
                tracing::warn!(?w, info, time, "MuJoCo warning");
            }
        }
        Ok(())
    }

    fn sync_warnings(&mut self) {
        let mut seen = self.seen;
        for (i, s) in self.raw().warning.iter().enumerate() {
            seen[i] = s.number;
        }
        self.seen = seen;
    }

    /// Advances the simulation by one time step (`mj_step`). A physics warning (bad
    /// accelerations, full contact buffer, ...) is returned as [`Error::Unstable`]; MuJoCo
    /// has then already reset the state, so the episode must be restarted.
    /// After a MuJoCo error ([`Error::Mujoco`]) the state is unusable until [`Data::reset`]:
    /// every call that reads or advances it returns [`Error::Poisoned`].
    pub fn step(&mut self) -> Result<()> {
        self.usable()?;
        // SAFETY: model and data pointers are valid and belong together (same `Arc<Model>`);
        // the shim returns instead of continuing after an error.
        let rc = unsafe { handler::rmi_mj_step(self.model.as_ptr(), self.as_mut_ptr()) };
        self.check("mj_step", rc)
    }

    /// Advances `n` steps, stopping at the first error.
    pub fn step_n(&mut self, n: usize) -> Result<()> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// Recomputes positions, velocities and forces without integrating (`mj_forward`).
    pub fn forward(&mut self) -> Result<()> {
        self.usable()?;
        // SAFETY: as in `step`.
        let rc = unsafe { handler::rmi_mj_forward(self.model.as_ptr(), self.as_mut_ptr()) };
        self.check("mj_forward", rc)
    }

    /// Resets to the model's reference state (`mj_resetData`) and runs `forward`. It also
    /// makes a state poisoned by a MuJoCo error usable again.
    pub fn reset(&mut self) -> Result<()> {
        // SAFETY: as in `step`; resetting is valid whatever state the data is in.
        let rc = unsafe { handler::rmi_mj_resetData(self.model.as_ptr(), self.as_mut_ptr()) };
        self.check("mj_resetData", rc)?;
        self.poisoned = None;
        self.sync_warnings();
        self.forward()
    }

    /// Resets to a keyframe (`mj_resetDataKeyframe`) and runs `forward`.
    pub fn reset_keyframe(&mut self, key: KeyId) -> Result<()> {
        if key.0 >= self.model.nkey() {
            return Err(Error::InvalidArgument(format!(
                "keyframe {} out of range",
                key.0
            )));
        }
        // SAFETY: as in `reset`; the key index was checked above.
        let rc = unsafe {
            handler::rmi_mj_resetDataKeyframe(self.model.as_ptr(), self.as_mut_ptr(), key.0 as i32)
        };
        self.check("mj_resetDataKeyframe", rc)?;
        self.poisoned = None;
        self.sync_warnings();
        self.forward()
    }

    /// Simulation time in seconds.
    pub fn time(&self) -> f64 {
        self.raw().time
    }

    data_arrays! {
        /// Generalized coordinates (length nq).
        qpos: f64, len = |m| m.nq, mut qpos_mut;
        /// Generalized velocities (length nv).
        qvel: f64, len = |m| m.nv, mut qvel_mut;
        /// Generalized accelerations (length nv).
        qacc: f64, len = |m| m.nv;
        /// Actuator controls (length nu).
        ctrl: f64, len = |m| m.nu, mut ctrl_mut;
        /// Actuator activations (length na).
        act: f64, len = |m| m.na, mut act_mut;
        /// Applied generalized forces (length nv).
        qfrc_applied: f64, len = |m| m.nv, mut qfrc_applied_mut;
        /// Actuator forces in joint space (length nv).
        qfrc_actuator: f64, len = |m| m.nv;
        /// Bias forces: gravity, Coriolis, centrifugal (length nv).
        qfrc_bias: f64, len = |m| m.nv;
        /// Warm-start accelerations (length nv).
        qacc_warmstart: f64, len = |m| m.nv, mut qacc_warmstart_mut;
        /// Mocap body positions (length 3*nmocap).
        mocap_pos: f64, len = |m| 3 * m.nmocap, mut mocap_pos_mut;
        /// Mocap body orientations (length 4*nmocap).
        mocap_quat: f64, len = |m| 4 * m.nmocap, mut mocap_quat_mut;
        /// Body positions (length 3*nbody).
        xpos: f64, len = |m| 3 * m.nbody;
        /// Body orientations as quaternions w,x,y,z (length 4*nbody).
        xquat: f64, len = |m| 4 * m.nbody;
        /// Site positions (length 3*nsite).
        site_xpos: f64, len = |m| 3 * m.nsite;
        /// Site orientations, row-major 3x3 (length 9*nsite).
        site_xmat: f64, len = |m| 9 * m.nsite;
        /// Geom positions (length 3*ngeom).
        geom_xpos: f64, len = |m| 3 * m.ngeom;
        /// Camera positions (length 3*ncam).
        cam_xpos: f64, len = |m| 3 * m.ncam, mut cam_xpos_mut;
        /// Camera orientations, row-major 3x3 (length 9*ncam).
        cam_xmat: f64, len = |m| 9 * m.ncam, mut cam_xmat_mut;
        /// Light directions (length 3*nlight).
        light_xdir: f64, len = |m| 3 * m.nlight, mut light_xdir_mut;
        /// Sensor readings (length nsensordata).
        sensordata: f64, len = |m| m.nsensordata;
    }

    /// World position of a body.
    pub fn body_pos(&self, b: BodyId) -> Vector3<f64> {
        Vector3::from_column_slice(&self.xpos()[3 * b.0..3 * b.0 + 3])
    }
    /// World orientation of a body.
    pub fn body_quat(&self, b: BodyId) -> UnitQuaternion<f64> {
        let q = &self.xquat()[4 * b.0..4 * b.0 + 4];
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
    }
    /// World position of a site.
    pub fn site_pos(&self, s: SiteId) -> Vector3<f64> {
        Vector3::from_column_slice(&self.site_xpos()[3 * s.0..3 * s.0 + 3])
    }
    /// World orientation of a site (columns: the site's axes in world coordinates).
    pub fn site_mat(&self, s: SiteId) -> Matrix3<f64> {
        Matrix3::from_row_slice(&self.site_xmat()[9 * s.0..9 * s.0 + 9])
    }
    /// World position of a geom.
    pub fn geom_pos(&self, g: GeomId) -> Vector3<f64> {
        Vector3::from_column_slice(&self.geom_xpos()[3 * g.0..3 * g.0 + 3])
    }
    /// World pose of a camera: position and rotation (columns: camera x right, y up,
    /// z backward; the camera looks along -z).
    pub fn camera_pose(&self, c: CameraId) -> (Vector3<f64>, Matrix3<f64>) {
        (
            Vector3::from_column_slice(&self.cam_xpos()[3 * c.0..3 * c.0 + 3]),
            Matrix3::from_row_slice(&self.cam_xmat()[9 * c.0..9 * c.0 + 9]),
        )
    }

    /// Places camera `c` at `pos` with orientation `mat` (camera to world, the columns its
    /// axes) until the next `forward`/`step` recomputes it from the model: rendering in
    /// between sees the camera there.
    pub fn set_camera_pose(&mut self, c: CameraId, pos: &Vector3<f64>, mat: &Matrix3<f64>) {
        self.cam_xpos_mut()[3 * c.0..3 * c.0 + 3].copy_from_slice(pos.as_slice());
        let rows = mat.transpose();
        self.cam_xmat_mut()[9 * c.0..9 * c.0 + 9].copy_from_slice(rows.as_slice());
    }

    /// The active contacts after the last step/forward.
    pub fn contacts(&self) -> Vec<Contact> {
        let n = self.raw().ncon.max(0) as usize;
        if n == 0 {
            return Vec::new();
        }
        // SAFETY: d->contact holds `ncon` valid entries after mj_forward/mj_step.
        let cs = unsafe { std::slice::from_raw_parts(self.raw().contact, n) };
        cs.iter()
            .map(|c| Contact {
                // MuJoCo 4.1 deprecates geom1/geom2 for geom[0..2] (rmi's scenes have no flex,
                // whose contacts carry -1 there).
                #[cfg(not(feature = "mujoco4"))]
                geom1: GeomId(c.geom1 as usize),
                #[cfg(not(feature = "mujoco4"))]
                geom2: GeomId(c.geom2 as usize),
                #[cfg(feature = "mujoco4")]
                geom1: GeomId(c.geom[0] as usize),
                #[cfg(feature = "mujoco4")]
                geom2: GeomId(c.geom[1] as usize),
                dist: c.dist,
                pos: Vector3::from_column_slice(&c.pos),
                normal: Vector3::new(c.frame[0], c.frame[1], c.frame[2]),
            })
            .collect()
    }

    /// The 6D force/torque of contact `i` in its contact frame (`mj_contactForce`).
    pub fn contact_force(&self, i: usize) -> Result<[f64; 6]> {
        if i >= self.raw().ncon.max(0) as usize {
            return Err(Error::InvalidArgument(format!(
                "contact {i} out of range (ncon = {})",
                self.raw().ncon
            )));
        }
        self.usable()?;
        let mut f = [0.0; 6];
        // SAFETY: index checked; `f` has the 6 entries MuJoCo writes.
        let rc = unsafe {
            handler::rmi_mj_contactForce(
                self.model.as_ptr(),
                self.ptr.as_ptr(),
                i as i32,
                f.as_mut_ptr(),
            )
        };
        handler::guarded(rc).map_err(|message| Error::Mujoco {
            call: "mj_contactForce",
            message,
        })?;
        Ok(f)
    }

    /// Translational and rotational Jacobians (3 x nv each) of a site (`mj_jacSite`).
    pub fn jac_site(&mut self, s: SiteId) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
        self.usable()?;
        let nv = self.model.nv();
        let mut jp = vec![0.0; 3 * nv];
        let mut jr = vec![0.0; 3 * nv];
        // SAFETY: buffers hold 3*nv values as MuJoCo requires; the site id is typed and
        // came from this model.
        let rc = unsafe {
            handler::rmi_mj_jacSite(
                self.model.as_ptr(),
                self.ptr.as_ptr(),
                jp.as_mut_ptr(),
                jr.as_mut_ptr(),
                s.0 as i32,
            )
        };
        self.check("mj_jacSite", rc)?;
        Ok((
            DMatrix::from_row_slice(3, nv, &jp),
            DMatrix::from_row_slice(3, nv, &jr),
        ))
    }

    /// Translational and rotational Jacobians (3 x nv each) of a body's origin (`mj_jacBody`).
    pub fn jac_body(&mut self, b: BodyId) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
        self.usable()?;
        let nv = self.model.nv();
        let mut jp = vec![0.0; 3 * nv];
        let mut jr = vec![0.0; 3 * nv];
        // SAFETY: as in `jac_site`.
        let rc = unsafe {
            handler::rmi_mj_jacBody(
                self.model.as_ptr(),
                self.ptr.as_ptr(),
                jp.as_mut_ptr(),
                jr.as_mut_ptr(),
                b.0 as i32,
            )
        };
        self.check("mj_jacBody", rc)?;
        Ok((
            DMatrix::from_row_slice(3, nv, &jp),
            DMatrix::from_row_slice(3, nv, &jr),
        ))
    }

    /// A copy of the full integration state.
    pub fn state(&self) -> SimState {
        SimState {
            time: self.time(),
            qpos: self.qpos().to_vec(),
            qvel: self.qvel().to_vec(),
            act: self.act().to_vec(),
            ctrl: self.ctrl().to_vec(),
            qacc_warmstart: self.qacc_warmstart().to_vec(),
            mocap_pos: self.mocap_pos().to_vec(),
            mocap_quat: self.mocap_quat().to_vec(),
        }
    }

    /// Restores a state taken with [`Data::state`] from the same model, then runs `forward`.
    pub fn set_state(&mut self, s: &SimState) -> Result<()> {
        let check = |name: &str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(Error::SizeMismatch {
                    what: name.to_string(),
                    got,
                    expected: want,
                })
            }
        };
        check("qpos", s.qpos.len(), self.qpos().len())?;
        check("qvel", s.qvel.len(), self.qvel().len())?;
        check("act", s.act.len(), self.act().len())?;
        check("ctrl", s.ctrl.len(), self.ctrl().len())?;
        check(
            "qacc_warmstart",
            s.qacc_warmstart.len(),
            self.qacc_warmstart().len(),
        )?;
        check("mocap_pos", s.mocap_pos.len(), self.mocap_pos().len())?;
        check("mocap_quat", s.mocap_quat.len(), self.mocap_quat().len())?;
        self.raw_mut().time = s.time;
        self.qpos_mut().copy_from_slice(&s.qpos);
        self.qvel_mut().copy_from_slice(&s.qvel);
        self.act_mut().copy_from_slice(&s.act);
        self.ctrl_mut().copy_from_slice(&s.ctrl);
        self.qacc_warmstart_mut().copy_from_slice(&s.qacc_warmstart);
        self.mocap_pos_mut().copy_from_slice(&s.mocap_pos);
        self.mocap_quat_mut().copy_from_slice(&s.mocap_quat);
        self.forward()
    }
}
