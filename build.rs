//! Links libmujoco and, with the `regenerate-bindings` feature, regenerates the FFI bindings.
//!
//! By default the crate uses the committed bindings for Debian's MuJoCo 2.2.2
//! (`src/sim/bindings_2_2_2.rs`), so a build needs no libclang. Struct layouts differ between
//! MuJoCo releases, so pointing the crate at another release means regenerating:
//!
//! ```text
//! MUJOCO_INCLUDE_DIR=/opt/mujoco-3.3.7/include MUJOCO_LIB_DIR=/opt/mujoco-3.3.7/lib \
//!     cargo build --release --features regenerate-bindings
//! ```

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");
    println!("cargo:rerun-if-env-changed=MUJOCO_INCLUDE_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_LIB_DIR") {
        println!("cargo:rustc-link-search=native={dir}");
        // A MuJoCo outside the loader's default paths must still be found at run time.
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
    // Debian ships no pkg-config file for libmujoco; the library sits in the multiarch dir.
    println!("cargo:rustc-link-lib=dylib=mujoco");

    #[cfg(feature = "regenerate-bindings")]
    regenerate_bindings();

    build_onednn_shim();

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
    let include_dir = std::env::var("MUJOCO_INCLUDE_DIR").unwrap_or_else(|_| "/usr/include".into());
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
