//! `Model`: an owned, immutable compiled MuJoCo model, loaded from a file or a string, with typed name lookups.
use std::ffi::{CStr, CString};
use std::os::raw::{c_char, c_int};
use std::path::Path;
use std::ptr::NonNull;

use super::ffi;
use super::handler;
use super::{Error, ObjKind, Result};

/// Generates a typed index for one kind of MuJoCo object.
macro_rules! typed_id {
    ($(#[$doc:meta])* $name:ident, $kind:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub struct $name(pub(crate) usize);
        impl $name {
            /// The object kind this id indexes.
            pub const KIND: ObjKind = $kind;
            /// The raw MuJoCo index.
            pub fn index(self) -> usize {
                self.0
            }
        }
    };
}

typed_id!(/// A body of the model.
    BodyId, ObjKind::Body);
typed_id!(/// A joint of the model.
    JointId, ObjKind::Joint);
typed_id!(/// A geom of the model.
    GeomId, ObjKind::Geom);
typed_id!(/// A site of the model.
    SiteId, ObjKind::Site);
typed_id!(/// A camera of the model.
    CameraId, ObjKind::Camera);
typed_id!(/// An actuator of the model.
    ActuatorId, ObjKind::Actuator);
typed_id!(/// A keyframe of the model.
    KeyId, ObjKind::Key);

/// Length of MuJoCo's error buffer for the XML loader.
const ERR_LEN: usize = 1000;

/// A compiled MuJoCo model (`mjModel`), immutable once loaded and shared between `Data`s
/// through `Arc<Model>`.
pub struct Model {
    ptr: NonNull<ffi::mjModel>,
}

// SAFETY: an mjModel is never written after compilation through this API (every accessor
// takes `&self` and reads), and MuJoCo's functions take it as `const mjModel*`, so sharing
// it between threads is sound.
unsafe impl Send for Model {}
// SAFETY: see `Send`; concurrent reads of an immutable C struct are data-race free.
unsafe impl Sync for Model {}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: `ptr` came from mj_loadXML and is freed exactly once, here.
        unsafe { ffi::mj_deleteModel(self.ptr.as_ptr()) }
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("nq", &self.nq())
            .field("nv", &self.nv())
            .field("nu", &self.nu())
            .field("nbody", &self.nbody())
            .finish()
    }
}

fn cstring(what: &str, s: &str) -> Result<CString> {
    CString::new(s)
        .map_err(|_| Error::InvalidArgument(format!("{what} contains a NUL byte: {s:?}")))
}

impl Model {
    /// Loads and compiles an MJCF file. MuJoCo's message is returned in the error on failure.
    pub fn from_xml_file(path: impl AsRef<Path>) -> Result<Self> {
        handler::install();
        let path = path.as_ref();
        if !path.is_file() {
            return Err(Error::Load {
                source_name: path.display().to_string(),
                message: "file not found (check the path)".into(),
            });
        }
        let cpath = cstring("model path", &path.to_string_lossy())?;
        Self::load(&path.display().to_string(), &cpath, std::ptr::null())
    }

    /// Compiles an MJCF document held in memory. It must be standalone: `<include>`s and
    /// asset files are not resolved (the scene generator inlines everything).
    pub fn from_xml_string(xml: &str) -> Result<Self> {
        handler::install();
        const NAME: &str = "model.xml";
        let cname = cstring("name", NAME)?;
        let len = c_int::try_from(xml.len())
            .map_err(|_| Error::InvalidArgument("MJCF string larger than 2 GiB".into()))?;
        Self::with_buffer_vfs(&cname, xml.as_bytes(), len, |vfs| {
            Self::load("<string>", &cname, vfs)
        })
    }

    /// Runs `f` on a VFS that holds one file, `name`, with the bytes `data` (`len` of them;
    /// MuJoCo 2.2.2: an inline file table of ~2 MB that rmi fills itself).
    #[cfg(not(feature = "mujoco4"))]
    fn with_buffer_vfs(
        name: &CStr,
        data: &[u8],
        len: c_int,
        f: impl FnOnce(*const ffi::mjVFS) -> Result<Self>,
    ) -> Result<Self> {
        // mjVFS is ~2 MB (2000 file names of 1000 bytes): keep it on the heap.
        let mut vfs: Box<std::mem::MaybeUninit<ffi::mjVFS>> = Box::new_uninit();
        // SAFETY: mj_defaultVFS initialises every field of the struct it is given.
        unsafe { ffi::mj_defaultVFS(vfs.as_mut_ptr()) };
        // SAFETY: initialised just above by mj_defaultVFS.
        let mut vfs = unsafe { vfs.assume_init() };
        // SAFETY: `vfs` is a valid, initialised VFS and `name` a NUL-terminated string.
        let rc = unsafe { ffi::mj_makeEmptyFileVFS(&mut *vfs, name.as_ptr(), len) };
        let result = if rc != 0 {
            Err(Error::Load {
                source_name: "<string>".into(),
                message: format!("mj_makeEmptyFileVFS failed ({rc})"),
            })
        } else {
            // SAFETY: the file was just created; mj_findFileVFS returns its index in 0..nfile.
            let idx = unsafe { ffi::mj_findFileVFS(&*vfs, name.as_ptr()) };
            if idx < 0 {
                Err(Error::Load {
                    source_name: "<string>".into(),
                    message: "VFS file vanished".into(),
                })
            } else {
                let idx = idx as usize;
                // SAFETY: mj_makeEmptyFileVFS allocated `len` bytes at filedata[idx]; we copy
                // exactly `len` bytes from `data`, which does not overlap that buffer.
                unsafe {
                    std::ptr::copy_nonoverlapping(
                        data.as_ptr(),
                        vfs.filedata[idx] as *mut u8,
                        data.len(),
                    );
                }
                f(&*vfs)
            }
        };
        // SAFETY: frees the buffers the VFS allocated; the model was compiled from a copy.
        unsafe { ffi::mj_deleteVFS(&mut *vfs) };
        result
    }

    /// Runs `f` on a VFS that holds one file, `name`, with the bytes `data` (`len` of them;
    /// MuJoCo 4.1: an opaque VFS that copies the buffer it is given).
    #[cfg(feature = "mujoco4")]
    fn with_buffer_vfs(
        name: &CStr,
        data: &[u8],
        len: c_int,
        f: impl FnOnce(*const ffi::mjVFS) -> Result<Self>,
    ) -> Result<Self> {
        let mut vfs = ffi::mjVFS::default();
        // SAFETY: mj_defaultVFS initialises the (one-pointer) struct it is given.
        unsafe { ffi::mj_defaultVFS(&mut vfs) };
        // SAFETY: `vfs` is initialised, `name` NUL-terminated, and `data` holds `len` bytes,
        // which MuJoCo copies before returning.
        let rc =
            unsafe { ffi::mj_addBufferVFS(&mut vfs, name.as_ptr(), data.as_ptr().cast(), len) };
        let result = if rc != 0 {
            Err(Error::Load {
                source_name: "<string>".into(),
                message: format!("mj_addBufferVFS failed ({rc})"),
            })
        } else {
            f(&vfs)
        };
        // SAFETY: frees the VFS's internal memory; the model was compiled from a copy.
        unsafe { ffi::mj_deleteVFS(&mut vfs) };
        result
    }

    fn load(source_name: &str, cpath: &CStr, vfs: *const ffi::mjVFS) -> Result<Self> {
        let mut err = vec![0 as c_char; ERR_LEN];
        let mut ptr = std::ptr::null_mut();
        // SAFETY: `cpath` is NUL-terminated, `vfs` is null or a valid VFS, `err` has
        // ERR_LEN bytes as we tell MuJoCo; the guarded call writes the model (or null) to
        // `ptr`, or returns an error code without it.
        let rc = unsafe {
            handler::rmi_mj_loadXML(
                cpath.as_ptr(),
                vfs,
                err.as_mut_ptr(),
                ERR_LEN as c_int,
                &mut ptr,
            )
        };
        // SAFETY: MuJoCo NUL-terminates the buffer (it was zeroed, and MuJoCo truncates).
        let msg = unsafe { CStr::from_ptr(err.as_ptr()) }
            .to_string_lossy()
            .trim()
            .to_string();
        let raised = handler::guarded(rc).err();
        match NonNull::new(ptr) {
            Some(ptr) => {
                let model = Model { ptr };
                if let Some(e) = raised {
                    return Err(Error::Load {
                        source_name: source_name.into(),
                        message: e,
                    });
                }
                if !msg.is_empty() {
                    tracing::warn!(model = source_name, "MuJoCo compiler warning: {msg}");
                }
                Ok(model)
            }
            None => Err(Error::Load {
                source_name: source_name.into(),
                message: if msg.is_empty() {
                    raised.unwrap_or_else(|| "unknown error".into())
                } else {
                    msg
                },
            }),
        }
    }

    pub(crate) fn raw(&self) -> &ffi::mjModel {
        // SAFETY: `ptr` is valid for the model's lifetime and only read.
        unsafe { self.ptr.as_ref() }
    }

    pub(crate) fn as_ptr(&self) -> *const ffi::mjModel {
        self.ptr.as_ptr()
    }

    /// Number of generalized coordinates.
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
    /// Number of bodies (including the world body).
    pub fn nbody(&self) -> usize {
        self.raw().nbody as usize
    }
    /// Number of geoms.
    pub fn ngeom(&self) -> usize {
        self.raw().ngeom as usize
    }
    /// Number of cameras.
    pub fn ncam(&self) -> usize {
        self.raw().ncam as usize
    }
    /// Number of lights (the headlight is not one).
    pub fn nlight(&self) -> usize {
        self.raw().nlight as usize
    }
    /// Whether the headlight is on (`<visual><headlight active>`).
    pub fn headlight_active(&self) -> bool {
        self.raw().vis.headlight.active != 0
    }
    /// Number of keyframes.
    pub fn nkey(&self) -> usize {
        self.raw().nkey as usize
    }
    /// Physics time step in seconds.
    pub fn timestep(&self) -> f64 {
        self.raw().opt.timestep
    }
    /// The model's spatial extent (`stat.extent`), which scales znear/zfar.
    pub fn extent(&self) -> f64 {
        self.raw().stat.extent
    }
    /// Near and far clipping planes in metres.
    pub fn clip_planes(&self) -> (f64, f64) {
        let vis = &self.raw().vis;
        let e = self.extent();
        (vis.map.znear as f64 * e, vis.map.zfar as f64 * e)
    }
    /// Size of the off-screen framebuffer (`visual/global offwidth, offheight`).
    pub fn offscreen_size(&self) -> (usize, usize) {
        let g = &self.raw().vis.global;
        (g.offwidth as usize, g.offheight as usize)
    }

    fn count(&self, kind: ObjKind) -> usize {
        let m = self.raw();
        (match kind {
            ObjKind::Body => m.nbody,
            ObjKind::Joint => m.njnt,
            ObjKind::Geom => m.ngeom,
            ObjKind::Site => m.nsite,
            ObjKind::Camera => m.ncam,
            ObjKind::Actuator => m.nu,
            ObjKind::Key => m.nkey,
        }) as usize
    }

    /// The name of object `index` of `kind`, if it has one.
    pub fn name_of(&self, kind: ObjKind, index: usize) -> Option<String> {
        if index >= self.count(kind) {
            return None;
        }
        // SAFETY: the index was bounds-checked above; MuJoCo returns null or a pointer
        // into the model's name buffer, valid while the model lives.
        let p = unsafe { ffi::mj_id2name(self.as_ptr(), kind.raw(), index as c_int) };
        if p.is_null() {
            None
        } else {
            // SAFETY: non-null names are NUL-terminated strings in `m->names`.
            Some(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
        }
    }

    /// All names of a kind, in index order (unnamed objects skipped).
    pub fn names(&self, kind: ObjKind) -> Vec<String> {
        (0..self.count(kind))
            .filter_map(|i| self.name_of(kind, i))
            .collect()
    }

    fn lookup(&self, kind: ObjKind, name: &str) -> Result<usize> {
        let c = cstring("name", name)?;
        // SAFETY: valid model pointer and NUL-terminated name.
        let id = unsafe { ffi::mj_name2id(self.as_ptr(), kind.raw(), c.as_ptr()) };
        if id < 0 {
            Err(Error::NotFound {
                kind,
                name: name.into(),
                available: self.names(kind),
            })
        } else {
            Ok(id as usize)
        }
    }

    /// Resolves a body name.
    pub fn body(&self, name: &str) -> Result<BodyId> {
        self.lookup(ObjKind::Body, name).map(BodyId)
    }
    /// Resolves a joint name.
    pub fn joint(&self, name: &str) -> Result<JointId> {
        self.lookup(ObjKind::Joint, name).map(JointId)
    }
    /// Resolves a geom name.
    pub fn geom(&self, name: &str) -> Result<GeomId> {
        self.lookup(ObjKind::Geom, name).map(GeomId)
    }
    /// Resolves a site name.
    pub fn site(&self, name: &str) -> Result<SiteId> {
        self.lookup(ObjKind::Site, name).map(SiteId)
    }
    /// Resolves a camera name.
    pub fn camera(&self, name: &str) -> Result<CameraId> {
        self.lookup(ObjKind::Camera, name).map(CameraId)
    }
    /// Resolves an actuator name.
    pub fn actuator(&self, name: &str) -> Result<ActuatorId> {
        self.lookup(ObjKind::Actuator, name).map(ActuatorId)
    }
    /// Resolves a keyframe name.
    pub fn keyframe(&self, name: &str) -> Result<KeyId> {
        self.lookup(ObjKind::Key, name).map(KeyId)
    }

    /// Address of a joint's first coordinate in `qpos`.
    pub fn joint_qpos_adr(&self, j: JointId) -> usize {
        self.slice(self.raw().jnt_qposadr, self.count(ObjKind::Joint))[j.0] as usize
    }
    /// Address of a joint's first degree of freedom in `qvel`.
    pub fn joint_dof_adr(&self, j: JointId) -> usize {
        self.slice(self.raw().jnt_dofadr, self.count(ObjKind::Joint))[j.0] as usize
    }
    /// A joint's range, if it is limited.
    pub fn joint_range(&self, j: JointId) -> Option<(f64, f64)> {
        let n = self.count(ObjKind::Joint);
        let limited = self.slice(self.raw().jnt_limited, n)[j.0].is_set();
        let r = self.slice(self.raw().jnt_range, 2 * n);
        limited.then(|| (r[2 * j.0], r[2 * j.0 + 1]))
    }
    /// An actuator's control range, if it is limited.
    pub fn actuator_ctrl_range(&self, a: ActuatorId) -> Option<(f64, f64)> {
        let n = self.nu();
        let limited = self.slice(self.raw().actuator_ctrllimited, n)[a.0].is_set();
        let r = self.slice(self.raw().actuator_ctrlrange, 2 * n);
        limited.then(|| (r[2 * a.0], r[2 * a.0 + 1]))
    }
    /// The body a geom belongs to.
    pub fn geom_body(&self, g: GeomId) -> BodyId {
        BodyId(self.slice(self.raw().geom_bodyid, self.ngeom())[g.0] as usize)
    }
    /// A geom's size parameters (meaning depends on its type; half sizes for boxes).
    pub fn geom_size(&self, g: GeomId) -> [f64; 3] {
        let s = self.slice(self.raw().geom_size, 3 * self.ngeom());
        [s[3 * g.0], s[3 * g.0 + 1], s[3 * g.0 + 2]]
    }
    /// A geom's RGBA colour.
    pub fn geom_rgba(&self, g: GeomId) -> [f32; 4] {
        let s = self.slice(self.raw().geom_rgba, 4 * self.ngeom());
        [s[4 * g.0], s[4 * g.0 + 1], s[4 * g.0 + 2], s[4 * g.0 + 3]]
    }
    /// A camera's vertical field of view in degrees.
    pub fn camera_fovy(&self, c: CameraId) -> f64 {
        self.slice(self.raw().cam_fovy, self.count(ObjKind::Camera))[c.0]
    }
    /// A body's mass in kilograms.
    pub fn body_mass(&self, b: BodyId) -> f64 {
        self.slice(self.raw().body_mass, self.nbody())[b.0]
    }
    /// The qpos of a keyframe.
    pub fn key_qpos(&self, k: KeyId) -> &[f64] {
        let nq = self.nq();
        &self.slice(self.raw().key_qpos, nq * self.nkey())[k.0 * nq..(k.0 + 1) * nq]
    }
    /// The ctrl of a keyframe.
    pub fn key_ctrl(&self, k: KeyId) -> &[f64] {
        let nu = self.nu();
        &self.slice(self.raw().key_ctrl, nu * self.nkey())[k.0 * nu..(k.0 + 1) * nu]
    }

    /// A model array as a slice; `len` comes from the model's sizes (see mjxmacro.h).
    fn slice<T>(&self, ptr: *const T, len: usize) -> &[T] {
        if len == 0 || ptr.is_null() {
            return &[];
        }
        // SAFETY: `ptr` is a field of this mjModel whose length MuJoCo defines as `len`
        // (the callers pass the mjxmacro.h size); it lives as long as `self`.
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }
}

/// A MuJoCo flag array's element: `mjtByte` (0/1) in 2.2.2, `mjtBool` (C `bool`) in 4.1.
trait Flag {
    fn is_set(&self) -> bool;
}

impl Flag for u8 {
    fn is_set(&self) -> bool {
        *self != 0
    }
}

impl Flag for bool {
    fn is_set(&self) -> bool {
        *self
    }
}
