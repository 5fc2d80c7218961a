//! Raw declarations: MuJoCo 2.2.2's C API (loaded at run time) and the
//! field-access shim in `shim/anf_mujoco_shim.c`. Nothing outside this crate
//! sees them.

use std::ffi::{c_char, c_int, c_void};

/// Opaque `mjModel`; its fields are read through [`ModelView`].
#[repr(C)]
pub struct MjModel {
    _opaque: [u8; 0],
}

/// Opaque `mjData`; its fields are read through [`DataView`].
#[repr(C)]
pub struct MjData {
    _opaque: [u8; 0],
}

/// `anf_model_view` in the shim: sizes and pointers into an `mjModel`.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct ModelView {
    pub nq: c_int,
    pub nv: c_int,
    pub nu: c_int,
    pub nbody: c_int,
    pub timestep: f64,
    pub qpos0: *const f64,
    pub body_mass: *const f64,
    pub actuator_ctrlrange: *const f64,
}

/// `anf_data_view` in the shim: pointers into an `mjData`'s arena. MuJoCo
/// allocates them once in `mj_makeData`, so they stay valid until
/// `mj_deleteData`.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct DataView {
    pub qpos: *mut f64,
    pub qvel: *mut f64,
    pub ctrl: *mut f64,
    pub xipos: *mut f64,
    pub cinert: *mut f64,
    pub cvel: *mut f64,
    pub qfrc_actuator: *mut f64,
    pub cfrc_ext: *mut f64,
    /// `&d->time`: one double.
    pub time: *mut f64,
    pub qacc_warmstart: *mut f64,
}

unsafe extern "C" {
    pub fn anf_model_view_get(m: *const MjModel, out: *mut ModelView);
    pub fn anf_data_view_get(d: *mut MjData, out: *mut DataView);
    pub fn anf_header_version() -> c_int;
}

/// The MuJoCo functions anf calls, resolved from `libmujoco.so.2.2.2` at run
/// time. Loading it with dlopen instead of linking lets a machine without
/// MuJoCo get an error naming the setup command instead of the dynamic
/// loader's "cannot open shared object file" before `main`, and lets
/// binaries that never step a task run without the library.
pub struct Api {
    pub mj_version: unsafe extern "C" fn() -> c_int,
    pub mj_load_xml: unsafe extern "C" fn(*const c_char, *const c_void, *mut c_char, c_int) -> *mut MjModel,
    pub mj_delete_model: unsafe extern "C" fn(*mut MjModel),
    pub mj_make_data: unsafe extern "C" fn(*const MjModel) -> *mut MjData,
    pub mj_delete_data: unsafe extern "C" fn(*mut MjData),
    pub mj_reset_data: unsafe extern "C" fn(*const MjModel, *mut MjData),
    pub mj_step: unsafe extern "C" fn(*const MjModel, *mut MjData),
    pub mj_forward: unsafe extern "C" fn(*const MjModel, *mut MjData),
    pub mj_rne_post_constraint: unsafe extern "C" fn(*const MjModel, *mut MjData),
    pub mj_name2id: unsafe extern "C" fn(*const MjModel, c_int, *const c_char) -> c_int,
    /// Keeps the library mapped for as long as the function pointers live.
    _library: libloading::Library,
}

/// MuJoCo's warning and error handler type.
pub type MessageHandler = unsafe extern "C" fn(*const c_char);

/// Library names tried in order: the versioned soname first.
const LIBRARY_NAMES: [&str; 2] = ["libmujoco.so.2.2.2", "libmujoco.so"];

impl Api {
    /// Opens the library and resolves every function, or says what failed.
    pub fn load() -> Result<Api, String> {
        let mut failures = Vec::new();
        for name in LIBRARY_NAMES {
            // SAFETY: loading MuJoCo runs no initialisation code with
            // preconditions; the library is a plain C shared object.
            match unsafe { libloading::Library::new(name) } {
                Ok(library) => return Api::resolve(library).map_err(|e| format!("{name}: {e}")),
                Err(e) => {
                    let cause = std::error::Error::source(&e).map(|c| format!(": {c}")).unwrap_or_default();
                    failures.push(format!("{e}{cause}"));
                }
            }
        }
        Err(failures.join("; "))
    }

    fn resolve(library: libloading::Library) -> Result<Api, libloading::Error> {
        macro_rules! function {
            ($name:literal) => {
                // SAFETY: the symbol is MuJoCo 2.2.2's function of that name,
                // and the field it is stored in has its C signature (mujoco.h);
                // the pointer is only used while `_library` keeps it mapped.
                *unsafe { library.get($name)? }
            };
        }
        // SAFETY: `mju_user_warning` and `mju_user_error` are MuJoCo 2.2.2's global handler
        // pointers (mujoco.h: `extern void (*mju_user_warning)(const char*)`): the symbols'
        // addresses are the variables', each of that C type. They are set once, here, before
        // any model or data exists, and the library stays mapped while `_library` lives.
        unsafe {
            let warning: libloading::Symbol<'_, *mut Option<MessageHandler>> = library.get(b"mju_user_warning")?;
            **warning = Some(crate::messages::on_warning);
            let error: libloading::Symbol<'_, *mut Option<MessageHandler>> = library.get(b"mju_user_error")?;
            **error = Some(crate::messages::on_error);
        }
        Ok(Api {
            mj_version: function!(b"mj_version"),
            mj_load_xml: function!(b"mj_loadXML"),
            mj_delete_model: function!(b"mj_deleteModel"),
            mj_make_data: function!(b"mj_makeData"),
            mj_delete_data: function!(b"mj_deleteData"),
            mj_reset_data: function!(b"mj_resetData"),
            mj_step: function!(b"mj_step"),
            mj_forward: function!(b"mj_forward"),
            mj_rne_post_constraint: function!(b"mj_rnePostConstraint"),
            mj_name2id: function!(b"mj_name2id"),
            _library: library,
        })
    }
}
