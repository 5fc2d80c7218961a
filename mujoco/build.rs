//! Compiles the small C field-access shim against MuJoCo's own headers.
//! `libmujoco` itself is opened at run time (see `src/ffi.rs`).

use std::path::PathBuf;

const SETUP_HINT: &str = "run `bash scripts/setup.sh` (it installs Debian's libmujoco-dev 2.2.2)";

fn main() {
    let include_dir =
        std::env::var_os("MUJOCO_INCLUDE_DIR").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("/usr/include"));
    let header = include_dir.join("mujoco").join("mujoco.h");
    if !header.exists() {
        panic!("MuJoCo headers not found at {}: {SETUP_HINT}, or set MUJOCO_INCLUDE_DIR", header.display());
    }
    cc::Build::new().file("shim/anf_mujoco_shim.c").include(&include_dir).warnings(true).compile("anf_mujoco_shim");
    println!("cargo:rerun-if-changed=shim/anf_mujoco_shim.c");
    println!("cargo:rerun-if-env-changed=MUJOCO_INCLUDE_DIR");
}
