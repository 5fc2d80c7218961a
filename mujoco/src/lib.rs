//! Safe binding to the parts of MuJoCo 2.2.2 (Debian's `libmujoco-dev`) that
//! anf's tasks need: load an MJCF model, make/reset/step/forward its data, and
//! read or write the handful of state arrays Gym's v3 tasks use.
//!
//! This is the only crate of the workspace with `extern "C"` blocks. It is not
//! a general MuJoCo binding (no rendering, no sensors, no VFS) and it knows
//! nothing about tasks, rewards or noise: that lives in `tasks`.
//!
//! Struct layouts differ between MuJoCo versions, so every model load checks
//! that the library reports version 2.2.2 and refuses any other. MuJoCo's own
//! warnings and errors go to stderr ([`warnings_seen`] counts the warnings).

mod ffi;
mod messages;

pub use messages::warnings_seen;

use std::ffi::{CStr, CString, c_char, c_int};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::{Arc, OnceLock};

/// The only MuJoCo version this binding accepts, as `mj_version()` reports it.
pub const REQUIRED_VERSION: i32 = 222;

/// What a user should run when the library or headers are missing.
pub const SETUP_HINT: &str = "run `bash scripts/setup.sh` (it installs Debian's libmujoco-dev 2.2.2)";

/// The loaded shared library is not MuJoCo 2.2.2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "libmujoco reports version {found} but anf is built for {REQUIRED_VERSION} (MuJoCo 2.2.2; struct layouts differ between versions): {SETUP_HINT}"
)]
pub struct VersionError {
    /// What `mj_version()` returned.
    pub found: i32,
}

/// `libmujoco` cannot be loaded, or is not MuJoCo 2.2.2.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LibraryError {
    /// The shared library or one of its functions is missing.
    #[error("cannot load MuJoCo 2.2.2 ({message}): {SETUP_HINT}")]
    Missing {
        /// What the dynamic loader said.
        message: String,
    },
    /// Another MuJoCo version.
    #[error(transparent)]
    Version(#[from] VersionError),
}

/// The process-wide MuJoCo API, loaded and version-checked on first use.
fn api() -> Result<&'static ffi::Api, LibraryError> {
    static API: OnceLock<Result<ffi::Api, LibraryError>> = OnceLock::new();
    API.get_or_init(|| {
        let api = ffi::Api::load().map_err(|message| LibraryError::Missing { message })?;
        check_version_of(&api)?;
        Ok(api)
    })
    .as_ref()
    .map_err(Clone::clone)
}

/// Checks that the MuJoCo library found at run time is 2.2.2.
pub fn check_version() -> Result<(), LibraryError> {
    api().map(|_| ())
}

fn check_version_of(api: &ffi::Api) -> Result<(), VersionError> {
    // SAFETY: mj_version takes no arguments and only returns a constant.
    let found = unsafe { (api.mj_version)() };
    // SAFETY: the shim function returns a compile-time constant.
    let header = unsafe { ffi::anf_header_version() };
    if found != REQUIRED_VERSION || header != REQUIRED_VERSION {
        return Err(VersionError { found });
    }
    Ok(())
}

/// Why a model could not be loaded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LoadError {
    /// The library is missing or not MuJoCo 2.2.2.
    #[error(transparent)]
    Library(#[from] LibraryError),
    /// The model file does not exist.
    #[error("MuJoCo model file {path} does not exist")]
    NotFound {
        /// The path that was asked for.
        path: PathBuf,
    },
    /// The path cannot be passed to C (it contains a NUL byte or is not UTF-8).
    #[error("MuJoCo model path {path} cannot be passed to the C library (NUL byte or not UTF-8)")]
    BadPath {
        /// The path that was asked for.
        path: PathBuf,
    },
    /// MuJoCo's XML compiler rejected the file.
    #[error("MuJoCo could not load {path}: {message}")]
    Compile {
        /// The model file.
        path: PathBuf,
        /// MuJoCo's own error text.
        message: String,
    },
}

/// MuJoCo could not allocate an `mjData`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("MuJoCo could not allocate simulation data (mj_makeData returned NULL)")]
pub struct MakeDataError;

/// Kinds of named MuJoCo objects that can be looked up with
/// [`Model::name_to_id`] (values of `mjtObj`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    /// `mjOBJ_BODY`
    Body = 1,
    /// `mjOBJ_JOINT`
    Joint = 3,
    /// `mjOBJ_GEOM`
    Geom = 5,
    /// `mjOBJ_ACTUATOR`
    Actuator = 18,
}

/// A compiled MuJoCo model (`mjModel`). Immutable after loading.
pub struct Model {
    ptr: NonNull<ffi::MjModel>,
    view: ffi::ModelView,
    api: &'static ffi::Api,
}

// SAFETY: anf never mutates an mjModel after mj_loadXML; MuJoCo only reads it
// during simulation, so sharing or moving it across threads is sound.
unsafe impl Send for Model {}
// SAFETY: see the Send impl: all access through &Model is read-only.
unsafe impl Sync for Model {}

impl Model {
    /// Loads and compiles an MJCF file.
    pub fn from_xml(path: &Path) -> Result<Model, LoadError> {
        let api = api()?;
        if !path.exists() {
            return Err(LoadError::NotFound { path: path.to_owned() });
        }
        let c_path = path
            .to_str()
            .and_then(|s| CString::new(s).ok())
            .ok_or_else(|| LoadError::BadPath { path: path.to_owned() })?;
        let mut error = [0 as c_char; 1024];
        // SAFETY: c_path is NUL-terminated, a null VFS is allowed, and the
        // error buffer's real size is passed.
        let raw =
            unsafe { (api.mj_load_xml)(c_path.as_ptr(), std::ptr::null(), error.as_mut_ptr(), error.len() as c_int) };
        let Some(ptr) = NonNull::new(raw) else {
            // SAFETY: MuJoCo writes a NUL-terminated message into the buffer,
            // and the buffer was zeroed so it is terminated even if it did not.
            let message = unsafe { CStr::from_ptr(error.as_ptr()) }.to_string_lossy().into_owned();
            return Err(LoadError::Compile { path: path.to_owned(), message });
        };
        let mut view = std::mem::MaybeUninit::<ffi::ModelView>::uninit();
        // SAFETY: ptr is a valid model and the shim fills every field of view.
        let view = unsafe {
            ffi::anf_model_view_get(ptr.as_ptr(), view.as_mut_ptr());
            view.assume_init()
        };
        Ok(Model { ptr, view, api })
    }

    /// Number of position coordinates.
    pub fn nq(&self) -> usize {
        self.view.nq as usize
    }

    /// Number of degrees of freedom (velocity coordinates).
    pub fn nv(&self) -> usize {
        self.view.nv as usize
    }

    /// Number of actuators (controls).
    pub fn nu(&self) -> usize {
        self.view.nu as usize
    }

    /// Number of bodies, world body included.
    pub fn nbody(&self) -> usize {
        self.view.nbody as usize
    }

    /// Physics time step (`opt.timestep`) in seconds.
    pub fn timestep(&self) -> f64 {
        self.view.timestep
    }

    /// Reference configuration `qpos0` (nq values).
    pub fn qpos0(&self) -> &[f64] {
        // SAFETY: qpos0 points to nq doubles owned by the model, which lives
        // as long as &self.
        unsafe { std::slice::from_raw_parts(self.view.qpos0, self.nq()) }
    }

    /// Mass of every body (nbody values).
    pub fn body_mass(&self) -> &[f64] {
        // SAFETY: body_mass points to nbody doubles owned by the model.
        unsafe { std::slice::from_raw_parts(self.view.body_mass, self.nbody()) }
    }

    /// Control range `[low, high]` of every actuator.
    pub fn actuator_ctrlrange(&self) -> &[[f64; 2]] {
        // SAFETY: actuator_ctrlrange points to nu x 2 doubles owned by the
        // model; [f64; 2] has the layout of two consecutive doubles.
        unsafe { std::slice::from_raw_parts(self.view.actuator_ctrlrange.cast::<[f64; 2]>(), self.nu()) }
    }

    /// Id of the named object, if the model has one of that kind and name.
    pub fn name_to_id(&self, kind: ObjectKind, name: &str) -> Option<usize> {
        let c_name = CString::new(name).ok()?;
        // SAFETY: the model is valid and c_name is NUL-terminated.
        let id = unsafe { (self.api.mj_name2id)(self.ptr.as_ptr(), kind as c_int, c_name.as_ptr()) };
        usize::try_from(id).ok()
    }
}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: the model came from mj_loadXML and every Data holding it
        // keeps an Arc, so nothing uses it after this point.
        unsafe { (self.api.mj_delete_model)(self.ptr.as_ptr()) }
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("nq", &self.nq())
            .field("nv", &self.nv())
            .field("nu", &self.nu())
            .field("nbody", &self.nbody())
            .field("timestep", &self.timestep())
            .finish()
    }
}

/// The state arrays [`Data`] exposes.
#[derive(Debug, Clone, Copy)]
enum Field {
    Qpos,
    Qvel,
    Ctrl,
    Xipos,
    Cinert,
    Cvel,
    QfrcActuator,
    CfrcExt,
    Time,
    QaccWarmstart,
}

/// Simulation state of one model (`mjData`).
pub struct Data {
    ptr: NonNull<ffi::MjData>,
    view: ffi::DataView,
    model: Arc<Model>,
}

// SAFETY: an mjData is plain memory owned by this value; MuJoCo keeps no
// thread-local state tied to it, so moving it to another thread is sound.
// It is not Sync: stepping needs &mut.
unsafe impl Send for Data {}

impl Data {
    /// Allocates simulation data for `model`, in its reference state.
    pub fn new(model: Arc<Model>) -> Result<Data, MakeDataError> {
        // SAFETY: the model is valid for as long as the Arc is held.
        let raw = unsafe { (model.api.mj_make_data)(model.ptr.as_ptr()) };
        let ptr = NonNull::new(raw).ok_or(MakeDataError)?;
        let mut view = std::mem::MaybeUninit::<ffi::DataView>::uninit();
        // SAFETY: ptr is a valid mjData and the shim fills every field.
        let view = unsafe {
            ffi::anf_data_view_get(ptr.as_ptr(), view.as_mut_ptr());
            view.assume_init()
        };
        Ok(Data { ptr, view, model })
    }

    /// The model this data simulates.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// `mj_resetData`: reference state, zero velocities, cleared warm start.
    pub fn reset(&mut self) {
        // SAFETY: model and data are valid and belong together.
        unsafe { (self.model.api.mj_reset_data)(self.model.ptr.as_ptr(), self.ptr.as_ptr()) }
    }

    /// `mj_forward`: recomputes every derived quantity for the current state.
    pub fn forward(&mut self) {
        // SAFETY: model and data are valid and belong together.
        unsafe { (self.model.api.mj_forward)(self.model.ptr.as_ptr(), self.ptr.as_ptr()) }
    }

    /// `mj_step`: advances the simulation by one time step.
    pub fn step(&mut self) {
        // SAFETY: model and data are valid and belong together.
        unsafe { (self.model.api.mj_step)(self.model.ptr.as_ptr(), self.ptr.as_ptr()) }
    }

    /// `mj_rnePostConstraint`: computes `cacc`, `cfrc_int` and `cfrc_ext`.
    pub fn rne_post_constraint(&mut self) {
        // SAFETY: model and data are valid and belong together.
        unsafe { (self.model.api.mj_rne_post_constraint)(self.model.ptr.as_ptr(), self.ptr.as_ptr()) }
    }

    /// The pointer and length of one state array, both from this data's own view and model, so
    /// no caller can hand in another pointer.
    fn array(&self, field: Field) -> (*mut f64, usize) {
        let (view, model) = (&self.view, &self.model);
        match field {
            Field::Qpos => (view.qpos, model.nq()),
            Field::Qvel => (view.qvel, model.nv()),
            Field::Ctrl => (view.ctrl, model.nu()),
            Field::Xipos => (view.xipos, model.nbody() * 3),
            Field::Cinert => (view.cinert, model.nbody() * 10),
            Field::Cvel => (view.cvel, model.nbody() * 6),
            Field::QfrcActuator => (view.qfrc_actuator, model.nv()),
            Field::CfrcExt => (view.cfrc_ext, model.nbody() * 6),
            Field::Time => (view.time, 1),
            Field::QaccWarmstart => (view.qacc_warmstart, model.nv()),
        }
    }

    fn slice(&self, field: Field) -> &[f64] {
        let (ptr, len) = self.array(field);
        // SAFETY: every view pointer addresses `len` doubles of this data's
        // arena (sizes from the model, as mjData allocates them), valid while
        // &self lives.
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }

    fn slice_mut(&mut self, field: Field) -> &mut [f64] {
        let (ptr, len) = self.array(field);
        // SAFETY: as in `slice`; &mut self guarantees exclusive access, and
        // the fields never overlap.
        unsafe { std::slice::from_raw_parts_mut(ptr, len) }
    }

    /// Generalised positions (nq).
    pub fn qpos(&self) -> &[f64] {
        self.slice(Field::Qpos)
    }

    /// Generalised positions (nq), writable.
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        self.slice_mut(Field::Qpos)
    }

    /// Generalised velocities (nv).
    pub fn qvel(&self) -> &[f64] {
        self.slice(Field::Qvel)
    }

    /// Generalised velocities (nv), writable.
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        self.slice_mut(Field::Qvel)
    }

    /// Actuator controls (nu).
    pub fn ctrl(&self) -> &[f64] {
        self.slice(Field::Ctrl)
    }

    /// Actuator controls (nu), writable.
    pub fn ctrl_mut(&mut self) -> &mut [f64] {
        self.slice_mut(Field::Ctrl)
    }

    /// Body centres of mass in world frame (nbody x 3).
    pub fn xipos(&self) -> &[f64] {
        self.slice(Field::Xipos)
    }

    /// Body centres of mass (nbody x 3), writable: restoring a saved state puts back the
    /// values a task reads before its next `mj_step` recomputes them.
    pub fn xipos_mut(&mut self) -> &mut [f64] {
        self.slice_mut(Field::Xipos)
    }

    /// Simulation time.
    pub fn time(&self) -> f64 {
        self.slice(Field::Time)[0]
    }

    /// Sets the simulation time.
    pub fn set_time(&mut self, time: f64) {
        self.slice_mut(Field::Time)[0] = time;
    }

    /// The constraint solver's warm start (nv): `mj_step` leaves the accelerations it found
    /// here and starts from them next time, so a state restored without it steps differently.
    pub fn qacc_warmstart(&self) -> &[f64] {
        self.slice(Field::QaccWarmstart)
    }

    /// The warm start (nv), writable.
    pub fn qacc_warmstart_mut(&mut self) -> &mut [f64] {
        self.slice_mut(Field::QaccWarmstart)
    }

    /// Body inertias in the centre-of-mass frame (nbody x 10).
    pub fn cinert(&self) -> &[f64] {
        self.slice(Field::Cinert)
    }

    /// Body velocities in the centre-of-mass frame (nbody x 6).
    pub fn cvel(&self) -> &[f64] {
        self.slice(Field::Cvel)
    }

    /// Actuator forces in joint space (nv).
    pub fn qfrc_actuator(&self) -> &[f64] {
        self.slice(Field::QfrcActuator)
    }

    /// External (contact) forces per body (nbody x 6); only filled by
    /// [`Data::rne_post_constraint`].
    pub fn cfrc_ext(&self) -> &[f64] {
        self.slice(Field::CfrcExt)
    }
}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: the data came from mj_makeData and is dropped once.
        unsafe { (self.model.api.mj_delete_data)(self.ptr.as_ptr()) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PENDULUM: &str = r#"<mujoco>
  <option timestep="0.01"/>
  <worldbody>
    <body name="arm" pos="0 0 1">
      <joint name="hinge" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.05" mass="1"/>
    </body>
  </worldbody>
  <actuator><motor name="torque" joint="hinge" ctrlrange="-2 2" ctrllimited="true"/></actuator>
</mujoco>"#;

    /// A fresh file per call: tests run in parallel threads.
    fn temp_path(name: &str) -> PathBuf {
        static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        std::env::temp_dir().join(format!("anf-mujoco-test-{}-{call}-{name}", std::process::id()))
    }

    fn pendulum() -> Arc<Model> {
        let path = temp_path("pendulum.xml");
        std::fs::write(&path, PENDULUM).unwrap();
        Arc::new(Model::from_xml(&path).unwrap())
    }

    #[test]
    fn library_is_2_2_2() {
        assert_eq!(check_version(), Ok(()));
    }

    #[test]
    fn model_dimensions_and_names() {
        let model = pendulum();
        assert_eq!((model.nq(), model.nv(), model.nu(), model.nbody()), (1, 1, 1, 2));
        assert_eq!(model.timestep(), 0.01);
        assert_eq!(model.actuator_ctrlrange(), &[[-2.0, 2.0]]);
        assert_eq!(model.name_to_id(ObjectKind::Body, "arm"), Some(1));
        assert_eq!(model.name_to_id(ObjectKind::Joint, "hinge"), Some(0));
        assert_eq!(model.name_to_id(ObjectKind::Body, "missing"), None);
        assert!((model.body_mass()[1] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn stepping_is_deterministic_and_reset_restores() {
        let model = pendulum();
        let mut a = Data::new(model.clone()).unwrap();
        let mut b = Data::new(model).unwrap();
        for data in [&mut a, &mut b] {
            data.qpos_mut()[0] = 0.3;
            data.forward();
            for _ in 0..100 {
                data.ctrl_mut()[0] = 0.5;
                data.step();
            }
        }
        assert_eq!(a.qpos(), b.qpos());
        assert_eq!(a.qvel(), b.qvel());
        assert!(a.qvel()[0] != 0.0);
        a.reset();
        assert_eq!(a.qpos(), &[0.0]);
        assert_eq!(a.qvel(), &[0.0]);
    }

    #[test]
    fn missing_and_malformed_files_are_errors() {
        let missing = Model::from_xml(Path::new("/nonexistent/model.xml")).unwrap_err();
        assert!(matches!(missing, LoadError::NotFound { .. }));
        let path = temp_path("bad.xml");
        std::fs::write(&path, "<mujoco><worldbody><body><joint type=\"bogus\"/></body></worldbody></mujoco>").unwrap();
        let err = Model::from_xml(&path).unwrap_err();
        match err {
            LoadError::Compile { message, .. } => assert!(!message.is_empty()),
            other => panic!("expected a compile error, got {other:?}"),
        }
    }
}
