//! Raw declarations: MuJoCo 2.2.2's C API and the field-access shim in
//! `shim/anf_mujoco_shim.c`. Nothing outside this crate sees them.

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
}

unsafe extern "C" {
    pub fn mj_version() -> c_int;
    pub fn mj_loadXML(filename: *const c_char, vfs: *const c_void, error: *mut c_char, error_sz: c_int)
    -> *mut MjModel;
    pub fn mj_deleteModel(m: *mut MjModel);
    pub fn mj_makeData(m: *const MjModel) -> *mut MjData;
    pub fn mj_deleteData(d: *mut MjData);
    pub fn mj_resetData(m: *const MjModel, d: *mut MjData);
    pub fn mj_step(m: *const MjModel, d: *mut MjData);
    pub fn mj_forward(m: *const MjModel, d: *mut MjData);
    pub fn mj_rnePostConstraint(m: *const MjModel, d: *mut MjData);
    pub fn mj_name2id(m: *const MjModel, kind: c_int, name: *const c_char) -> c_int;

    pub fn anf_model_view_get(m: *const MjModel, out: *mut ModelView);
    pub fn anf_data_view_get(d: *mut MjData, out: *mut DataView);
    pub fn anf_header_version() -> c_int;
}
