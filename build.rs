//! Generates the MuJoCo 2.2.2 bindings with bindgen and links Debian's `libmujoco`.

use std::path::{Path, PathBuf};

const HEADER: &str = "/usr/include/mujoco/mujoco.h";
const SETUP_HINT: &str = "install Debian's libmujoco-dev (run `make setup`, or `apt-get install -y libmujoco-dev libclang-dev`)";

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed={HEADER}");

    if !Path::new(HEADER).exists() {
        fail(&format!("MuJoCo header {HEADER} not found: {SETUP_HINT}"));
    }
    if !mujoco_library_present() {
        fail(&format!(
            "libmujoco.so not found in the system library paths: {SETUP_HINT}"
        ));
    }
    // Debian ships no pkg-config file for MuJoCo; the library sits in the default multiarch path.
    println!("cargo:rustc-link-lib=dylib=mujoco");

    let bindings = bindgen::Builder::default()
        .header(HEADER)
        .allowlist_function("mj_.*")
        .allowlist_function("mju_.*")
        .allowlist_type("mj.*")
        .allowlist_var("mj.*")
        .prepend_enum_name(false)
        .layout_tests(false)
        .derive_default(true)
        .generate()
        .unwrap_or_else(|e| {
            fail(&format!(
                "bindgen could not parse {HEADER} ({e}); it needs libclang: install libclang-dev (`make setup`)"
            ))
        });
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    bindings
        .write_to_file(out.join("mujoco_bindings.rs"))
        .unwrap_or_else(|e| fail(&format!("cannot write the MuJoCo bindings: {e}")));
}

fn mujoco_library_present() -> bool {
    [
        "/usr/lib/x86_64-linux-gnu",
        "/usr/lib/aarch64-linux-gnu",
        "/usr/lib",
        "/usr/local/lib",
    ]
    .iter()
    .any(|dir| Path::new(dir).join("libmujoco.so").exists())
}

fn fail(message: &str) -> ! {
    eprintln!("error: {message}");
    std::process::exit(1);
}
