//! The compiled model (`mjModel`).

use super::{ffi, install_handlers, take_engine_error, MujocoError};
use std::ffi::{CStr, CString};
use std::os::raw::c_char;
use std::path::Path;

/// A compiled MuJoCo model. Read-only once loaded, so it can be shared between threads.
pub struct Model {
    ptr: *mut ffi::mjModel,
}

// SAFETY: an mjModel is never mutated after compilation through this wrapper; MuJoCo's
// stepping functions only read it, so concurrent use from several threads is sound.
unsafe impl Send for Model {}
unsafe impl Sync for Model {}

/// A numeric model array as `rows × cols` row-major f64 values (integer arrays converted).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelArray {
    /// The values, row-major.
    pub values: Vec<f64>,
    /// Entries per row (1 for per-element arrays).
    pub cols: usize,
}

const ERROR_LEN: usize = 1000;

impl Model {
    /// Loads and compiles an MJCF file.
    pub fn from_xml_file(path: &Path) -> Result<Model, MujocoError> {
        let source_name = path.display().to_string();
        let c_path = CString::new(source_name.as_str()).map_err(|_| MujocoError::Load {
            source_name: source_name.clone(),
            message: "the path contains a NUL byte".into(),
        })?;
        Self::load(&source_name, &c_path, std::ptr::null())
    }

    /// Compiles an MJCF document held in memory. `name` appears in error messages.
    ///
    /// MuJoCo 2.2.2 has no `mj_loadXMLString`: the text goes through a virtual file system.
    pub fn from_xml_str(name: &str, xml: &str) -> Result<Model, MujocoError> {
        install_handlers();
        let load_error = |message: &str| MujocoError::Load {
            source_name: name.to_string(),
            message: message.to_string(),
        };
        let file_name = CString::new("model.xml").expect("literal has no NUL");
        let vfs = Vfs::new();
        let bytes = xml.as_bytes();
        let size = i32::try_from(bytes.len()).map_err(|_| load_error("XML larger than 2 GiB"))?;
        // SAFETY: `vfs.ptr` is a valid, initialised mjVFS; the file name is NUL-terminated.
        let slot = unsafe {
            if ffi::mj_makeEmptyFileVFS(vfs.ptr, file_name.as_ptr(), size) != 0 {
                return Err(load_error("could not allocate the virtual file"));
            }
            ffi::mj_findFileVFS(vfs.ptr, file_name.as_ptr())
        };
        if slot < 0 {
            return Err(load_error("virtual file not found after creation"));
        }
        // SAFETY: MuJoCo allocated `size` bytes for this slot in mj_makeEmptyFileVFS.
        unsafe {
            let dst = (*vfs.ptr).filedata[slot as usize] as *mut u8;
            std::ptr::copy_nonoverlapping(bytes.as_ptr(), dst, bytes.len());
        }
        Self::load(name, &file_name, vfs.ptr)
    }

    fn load(source_name: &str, file: &CStr, vfs: *const ffi::mjVFS) -> Result<Model, MujocoError> {
        install_handlers();
        let mut error = vec![0 as c_char; ERROR_LEN];
        // SAFETY: `file` is NUL-terminated, `vfs` is null or a live mjVFS, and `error` has
        // ERROR_LEN writable bytes.
        let ptr =
            unsafe { ffi::mj_loadXML(file.as_ptr(), vfs, error.as_mut_ptr(), ERROR_LEN as i32) };
        let engine = take_engine_error();
        if ptr.is_null() {
            // SAFETY: MuJoCo NUL-terminates the error buffer it was given.
            let mut message = unsafe { CStr::from_ptr(error.as_ptr()) }
                .to_string_lossy()
                .trim()
                .to_string();
            if let Err(MujocoError::Engine(e)) = engine {
                message = format!("{message} {e}").trim().to_string();
            }
            if message.is_empty() {
                message = "unknown error".into();
            }
            return Err(MujocoError::Load {
                source_name: source_name.to_string(),
                message,
            });
        }
        let model = Model { ptr };
        engine?;
        Ok(model)
    }

    pub(super) fn raw(&self) -> *mut ffi::mjModel {
        self.ptr
    }

    fn m(&self) -> &ffi::mjModel {
        // SAFETY: `ptr` is a live model owned by self.
        unsafe { &*self.ptr }
    }

    /// Number of generalized coordinates.
    pub fn nq(&self) -> usize {
        self.m().nq as usize
    }
    /// Number of degrees of freedom.
    pub fn nv(&self) -> usize {
        self.m().nv as usize
    }
    /// Number of actuators.
    pub fn nu(&self) -> usize {
        self.m().nu as usize
    }
    /// Number of bodies, the world included.
    pub fn nbody(&self) -> usize {
        self.m().nbody as usize
    }
    /// Number of geoms.
    pub fn ngeom(&self) -> usize {
        self.m().ngeom as usize
    }
    /// Number of joints.
    pub fn njnt(&self) -> usize {
        self.m().njnt as usize
    }
    /// Physics timestep in seconds.
    pub fn timestep(&self) -> f64 {
        self.m().opt.timestep
    }
    /// Integrator: 0 Euler, 1 RK4.
    pub fn integrator(&self) -> i32 {
        self.m().opt.integrator
    }
    /// Gravity vector.
    pub fn gravity(&self) -> [f64; 3] {
        self.m().opt.gravity
    }
    /// The reference configuration `qpos0`.
    pub fn qpos0(&self) -> &[f64] {
        self.slice(self.m().qpos0, self.nq())
    }
    /// Actuator control ranges as (low, high) pairs.
    pub fn actuator_ctrlrange(&self) -> Vec<[f64; 2]> {
        self.slice(self.m().actuator_ctrlrange, 2 * self.nu())
            .chunks(2)
            .map(|c| [c[0], c[1]])
            .collect()
    }

    /// The solver option named as in `mjOption` (`timestep`, `iterations`, `tolerance`, `cone`,
    /// `jacobian`, `solver`, `impratio`, `noslip_iterations`, `disableflags`, `enableflags`,
    /// `viscosity`, `density`, `integrator`, `o_margin`), as f64.
    pub fn option(&self, name: &str) -> Option<f64> {
        let o = &self.m().opt;
        Some(match name {
            "timestep" => o.timestep,
            "iterations" => o.iterations as f64,
            "tolerance" => o.tolerance,
            "cone" => o.cone as f64,
            "jacobian" => o.jacobian as f64,
            "solver" => o.solver as f64,
            "impratio" => o.impratio,
            "noslip_iterations" => o.noslip_iterations as f64,
            "disableflags" => o.disableflags as f64,
            "enableflags" => o.enableflags as f64,
            "viscosity" => o.viscosity,
            "density" => o.density,
            "integrator" => o.integrator as f64,
            "o_margin" => o.o_margin,
            _ => return None,
        })
    }

    /// Body names in model order (`None` for unnamed bodies).
    pub fn body_names(&self) -> Vec<Option<String>> {
        self.names(self.m().name_bodyadr, self.nbody())
    }
    /// Joint names in model order.
    pub fn joint_names(&self) -> Vec<Option<String>> {
        self.names(self.m().name_jntadr, self.njnt())
    }
    /// Actuator names in model order.
    pub fn actuator_names(&self) -> Vec<Option<String>> {
        self.names(self.m().name_actuatoradr, self.nu())
    }
    /// Geom names in model order.
    pub fn geom_names(&self) -> Vec<Option<String>> {
        self.names(self.m().name_geomadr, self.ngeom())
    }

    /// Id of the body with this name.
    pub fn body_id(&self, name: &str) -> Option<usize> {
        self.body_names()
            .iter()
            .position(|n| n.as_deref() == Some(name))
    }

    /// A compiled array by its `mjModel` field name (e.g. `body_mass`, `geom_solimp`,
    /// `actuator_gainprm`), or `None` for a name this wrapper does not expose.
    pub fn array(&self, name: &str) -> Option<ModelArray> {
        let m = self.m();
        let (nb, ng, nj, nu, nv, nq) = (
            self.nbody(),
            self.ngeom(),
            self.njnt(),
            self.nu(),
            self.nv(),
            self.nq(),
        );
        let f = |p: *const f64, n: usize, cols: usize| ModelArray {
            values: self.slice(p, n * cols).to_vec(),
            cols,
        };
        let i = |p: *const i32, n: usize, cols: usize| ModelArray {
            values: self.slice(p, n * cols).iter().map(|&v| v as f64).collect(),
            cols,
        };
        let u8s = |p: *const u8, n: usize| ModelArray {
            values: self.slice(p, n).iter().map(|&v| v as f64).collect(),
            cols: 1,
        };
        Some(match name {
            "body_mass" => f(m.body_mass, nb, 1),
            "body_inertia" => f(m.body_inertia, nb, 3),
            "body_pos" => f(m.body_pos, nb, 3),
            "body_quat" => f(m.body_quat, nb, 4),
            "body_ipos" => f(m.body_ipos, nb, 3),
            "body_iquat" => f(m.body_iquat, nb, 4),
            "body_parentid" => i(m.body_parentid, nb, 1),
            "geom_type" => i(m.geom_type, ng, 1),
            "geom_size" => f(m.geom_size, ng, 3),
            "geom_pos" => f(m.geom_pos, ng, 3),
            "geom_quat" => f(m.geom_quat, ng, 4),
            "geom_friction" => f(m.geom_friction, ng, 3),
            "geom_solref" => f(m.geom_solref, ng, ffi::mjNREF as usize),
            "geom_solimp" => f(m.geom_solimp, ng, ffi::mjNIMP as usize),
            "geom_solmix" => f(m.geom_solmix, ng, 1),
            "geom_margin" => f(m.geom_margin, ng, 1),
            "geom_gap" => f(m.geom_gap, ng, 1),
            "geom_condim" => i(m.geom_condim, ng, 1),
            "geom_contype" => i(m.geom_contype, ng, 1),
            "geom_conaffinity" => i(m.geom_conaffinity, ng, 1),
            "geom_priority" => i(m.geom_priority, ng, 1),
            "geom_bodyid" => i(m.geom_bodyid, ng, 1),
            "jnt_type" => i(m.jnt_type, nj, 1),
            "jnt_range" => f(m.jnt_range, nj, 2),
            "jnt_limited" => u8s(m.jnt_limited, nj),
            "jnt_pos" => f(m.jnt_pos, nj, 3),
            "jnt_axis" => f(m.jnt_axis, nj, 3),
            "jnt_stiffness" => f(m.jnt_stiffness, nj, 1),
            "jnt_bodyid" => i(m.jnt_bodyid, nj, 1),
            "jnt_solref" => f(m.jnt_solref, nj, ffi::mjNREF as usize),
            "jnt_solimp" => f(m.jnt_solimp, nj, ffi::mjNIMP as usize),
            "jnt_margin" => f(m.jnt_margin, nj, 1),
            "qpos0" => f(m.qpos0, nq, 1),
            "qpos_spring" => f(m.qpos_spring, nq, 1),
            "dof_damping" => f(m.dof_damping, nv, 1),
            "dof_armature" => f(m.dof_armature, nv, 1),
            "dof_frictionloss" => f(m.dof_frictionloss, nv, 1),
            "actuator_gear" => f(m.actuator_gear, nu, 6),
            "actuator_ctrlrange" => f(m.actuator_ctrlrange, nu, 2),
            "actuator_ctrllimited" => u8s(m.actuator_ctrllimited, nu),
            "actuator_forcerange" => f(m.actuator_forcerange, nu, 2),
            "actuator_forcelimited" => u8s(m.actuator_forcelimited, nu),
            "actuator_trnid" => i(m.actuator_trnid, nu, 2),
            "actuator_gainprm" => f(m.actuator_gainprm, nu, ffi::mjNGAIN as usize),
            "actuator_biasprm" => f(m.actuator_biasprm, nu, ffi::mjNBIAS as usize),
            "actuator_dyntype" => i(m.actuator_dyntype, nu, 1),
            "actuator_gaintype" => i(m.actuator_gaintype, nu, 1),
            "actuator_biastype" => i(m.actuator_biastype, nu, 1),
            _ => return None,
        })
    }

    fn names(&self, adr: *const i32, n: usize) -> Vec<Option<String>> {
        let m = self.m();
        self.slice(adr, n)
            .iter()
            .map(|&a| {
                // SAFETY: name addresses index into the NUL-separated `names` buffer.
                let s = unsafe { CStr::from_ptr(m.names.add(a as usize)) };
                let s = s.to_string_lossy();
                (!s.is_empty()).then(|| s.into_owned())
            })
            .collect()
    }

    fn slice<T>(&self, ptr: *const T, len: usize) -> &[T] {
        if len == 0 || ptr.is_null() {
            return &[];
        }
        // SAFETY: `ptr` points into the model's buffer, which holds `len` elements for the
        // sizes the callers pass (taken from the model's own counts).
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }
}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: `ptr` came from mj_loadXML and is freed exactly once.
        unsafe { ffi::mj_deleteModel(self.ptr) }
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Model {{ nq: {}, nv: {}, nu: {}, nbody: {} }}",
            self.nq(),
            self.nv(),
            self.nu(),
            self.nbody()
        )
    }
}

/// A heap-allocated virtual file system (an mjVFS is about 2 MB: never on the stack).
struct Vfs {
    ptr: *mut ffi::mjVFS,
}

impl Vfs {
    fn new() -> Vfs {
        let layout = std::alloc::Layout::new::<ffi::mjVFS>();
        // SAFETY: the layout has non-zero size; zeroed memory is a valid mjVFS, which
        // mj_defaultVFS then initialises.
        let ptr = unsafe {
            let p = std::alloc::alloc_zeroed(layout) as *mut ffi::mjVFS;
            if p.is_null() {
                std::alloc::handle_alloc_error(layout);
            }
            ffi::mj_defaultVFS(p);
            p
        };
        Vfs { ptr }
    }
}

impl Drop for Vfs {
    fn drop(&mut self) {
        // SAFETY: frees the file buffers MuJoCo allocated, then our own allocation.
        unsafe {
            ffi::mj_deleteVFS(self.ptr);
            std::alloc::dealloc(self.ptr as *mut u8, std::alloc::Layout::new::<ffi::mjVFS>());
        }
    }
}
