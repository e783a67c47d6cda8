//! Links the MuJoCo backend chosen by the crate's features and, with `regenerate-bindings`,
//! regenerates the FFI bindings.
//!
//! - Default: Debian's `libmujoco-dev` 2.2.2 (`-lmujoco` from the multiarch lib dir), with the
//!   committed bindings `src/sim/bindings_2_2_2.rs`.
//! - `--features mujoco-3`: MuJoCo 3.3.7 from the `mujoco==3.3.7` wheel on PyPI, unpacked by
//!   `scripts/setup.sh --mujoco 3.3.7` into `third_party/mujoco-3.3.7/{lib,include}`, with the
//!   committed bindings `src/sim/bindings_3_3_7.rs`. The library is linked by its file name
//!   (`libmujoco.so.3.3.7`, so Debian's `libmujoco.so` can never be picked instead) and its folder
//!   is written into the binary's run path, so no `LD_LIBRARY_PATH` is needed.
//!   `MUJOCO_LIB_DIR` names another folder holding `libmujoco.so.3.3.7`.
//!
//! Neither build needs libclang. Struct layouts differ between MuJoCo releases, so pointing the
//! crate at another release means regenerating the bindings (`scripts/regenerate-bindings.sh`):
//!
//! ```text
//! MUJOCO_INCLUDE_DIR=/opt/mujoco/include MUJOCO_LIB_DIR=/opt/mujoco/lib \
//!     cargo build --release --features regenerate-bindings
//! ```

use std::path::PathBuf;

/// The 3.x release the `mujoco-3` feature builds against (its committed bindings' version).
const MUJOCO_3: &str = "3.3.7";

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");
    println!("cargo:rerun-if-env-changed=MUJOCO_INCLUDE_DIR");
    if cfg!(feature = "mujoco-3") {
        link_mujoco_3();
    } else {
        if let Ok(dir) = std::env::var("MUJOCO_LIB_DIR") {
            println!("cargo:rustc-link-search=native={dir}");
            // A MuJoCo outside the loader's default paths must still be found at run time.
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        }
        // Debian ships no pkg-config file for libmujoco; the library sits in the multiarch dir.
        println!("cargo:rustc-link-lib=dylib=mujoco");
    }

    #[cfg(feature = "regenerate-bindings")]
    regenerate_bindings();

    build_onednn_shim();
    build_render_shim();

    embed_git_commit();
}

/// The C face of oneDNN's matmul (`src/onednn/shim.c`), compiled against the installed headers
/// (Debian's `libdnnl-dev`), and the library itself with its OpenMP runtime.
fn build_onednn_shim() {
    println!("cargo:rerun-if-changed=src/onednn/shim.c");
    println!("cargo:rerun-if-env-changed=DNNL_INCLUDE_DIR");
    if !std::path::Path::new("/usr/include/dnnl.h").exists() && std::env::var_os("DNNL_INCLUDE_DIR").is_none() {
        panic!("oneDNN's headers are missing (/usr/include/dnnl.h): run scripts/setup.sh, which installs Debian's libdnnl-dev");
    }
    let mut build = cc::Build::new();
    build.file("src/onednn/shim.c").flag("-fopenmp").opt_level(2);
    if let Some(dir) = std::env::var_os("DNNL_INCLUDE_DIR") {
        build.include(dir);
    }
    build.compile("kitchen_sac_onednn_shim");
    println!("cargo:rustc-link-lib=dylib=dnnl");
    println!("cargo:rustc-link-lib=dylib=gomp");
}

/// MuJoCo's offscreen renderer on EGL (`src/sim/render_shim.c`), compiled against the headers
/// of the backend being built (the renderer's structs differ between releases) and EGL's
/// (Debian's libegl-dev).
fn build_render_shim() {
    println!("cargo:rerun-if-changed=src/sim/render_shim.c");
    if !std::path::Path::new("/usr/include/EGL/egl.h").exists() {
        panic!("EGL's headers are missing (/usr/include/EGL/egl.h): run scripts/setup.sh, which installs Debian's libegl-dev");
    }
    let include = match std::env::var("MUJOCO_INCLUDE_DIR") {
        Ok(dir) => PathBuf::from(dir),
        Err(_) if cfg!(feature = "mujoco-3") => mujoco_3_dir().join("include"),
        Err(_) => PathBuf::from("/usr/include"),
    };
    cc::Build::new().file("src/sim/render_shim.c").include(&include).opt_level(2).compile("kitchen_sac_render_shim");
    println!("cargo:rustc-link-lib=dylib=EGL");
}

/// The folder `scripts/setup.sh --mujoco 3.3.7` unpacks MuJoCo 3.3.7 into.
fn mujoco_3_dir() -> PathBuf {
    PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap()).join("third_party").join(format!("mujoco-{MUJOCO_3}"))
}

fn link_mujoco_3() {
    let lib_dir = std::env::var("MUJOCO_LIB_DIR").map(PathBuf::from).unwrap_or_else(|_| mujoco_3_dir().join("lib"));
    let file = format!("libmujoco.so.{MUJOCO_3}");
    let library = lib_dir.join(&file);
    println!("cargo:rerun-if-changed={}", library.display());
    if !library.is_file() {
        panic!(
            "\n\nthe `mujoco-3` feature builds against MuJoCo {MUJOCO_3}, but {} does not exist.\n\
             Run `scripts/setup.sh --mujoco {MUJOCO_3}` (it unpacks the mujoco=={MUJOCO_3} wheel from PyPI into \
             third_party/mujoco-{MUJOCO_3}), or set MUJOCO_LIB_DIR to a folder holding {file}.\n\n",
            library.display()
        );
    }
    // Absolute, so the binary finds the library wherever it is run from.
    let lib_dir = lib_dir.canonicalize().unwrap_or(lib_dir);
    println!("cargo:rustc-link-search=native={}", lib_dir.display());
    // `-l:libmujoco.so.3.3.7`: the exact file, never another release's `libmujoco.so` that a
    // dependency's search path (e.g. the multiarch lib dir) might put first.
    println!("cargo:rustc-link-lib=dylib:+verbatim={file}");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib_dir.display());
}

/// The commit the binary is built from, for run manifests (`unknown` outside a git checkout).
fn embed_git_commit() {
    println!("cargo:rerun-if-changed=.git/HEAD");
    println!("cargo:rerun-if-changed=.git/index");
    let output = std::process::Command::new("git").args(["rev-parse", "HEAD"]).output();
    let commit = match output {
        Ok(out) if out.status.success() => String::from_utf8_lossy(&out.stdout).trim().to_string(),
        _ => "unknown".to_string(),
    };
    let dirty = std::process::Command::new("git")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .output()
        .map(|out| out.status.success() && !out.stdout.is_empty())
        .unwrap_or(false);
    println!("cargo:rustc-env=KITCHEN_SAC_GIT_COMMIT={commit}{}", if dirty { "-dirty" } else { "" });
}

#[cfg(feature = "regenerate-bindings")]
fn regenerate_bindings() {
    let default_include = if cfg!(feature = "mujoco-3") { mujoco_3_dir().join("include").display().to_string() } else { "/usr/include".into() };
    let include_dir = std::env::var("MUJOCO_INCLUDE_DIR").unwrap_or(default_include);
    let header = std::path::Path::new(&include_dir).join("mujoco").join("mujoco.h");
    assert!(
        header.is_file(),
        "MUJOCO_INCLUDE_DIR={include_dir}: expected the header {} (the folder that holds mujoco/)",
        header.display()
    );
    println!("cargo:rerun-if-changed={}", header.display());
    let bindings = bindgen::Builder::default()
        .header(header.to_string_lossy())
        .clang_arg(format!("-I{include_dir}"))
        .allowlist_function("mj_.*")
        .allowlist_type("mj.*")
        .allowlist_var("mj.*")
        .default_enum_style(bindgen::EnumVariation::Consts)
        .prepend_enum_name(false)
        .derive_default(false)
        .layout_tests(false)
        .generate_comments(false)
        .generate()
        .expect("bindgen could not parse the MuJoCo headers");
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").unwrap()).join("bindings.rs");
    bindings.write_to_file(&out).expect("cannot write the generated bindings");
}
