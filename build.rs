//! Build script: links MuJoCo 2.2.2 (the AVX build of `scripts/build_mujoco.sh` when
//! `MUJOCO_LIB_DIR` names it, else Debian's), compiles the headless GL context code and the
//! guarded MuJoCo calls in `vendor/`, and (only with the `regen-bindings` feature) regenerates `bindings/mujoco.rs`.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=vendor/glctx.c");
    println!("cargo:rerun-if-changed=vendor/mjguard.c");
    println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");

    // Debian ships no pkg-config file for MuJoCo; its library lives in the multiarch dir.
    // MUJOCO_LIB_DIR (set by scripts/setup.sh's env.sh when the AVX build exists) is linked
    // instead, and recorded as the run path of every binary, test, bench and the Python
    // extension, so they load that library without LD_LIBRARY_PATH. Same SONAME and headers:
    // the committed bindings hold for both.
    if let Ok(dir) = std::env::var("MUJOCO_LIB_DIR") {
        if !std::path::Path::new(&dir)
            .join("libmujoco.so.2.2.2")
            .is_file()
        {
            panic!(
                "MUJOCO_LIB_DIR={dir} holds no libmujoco.so.2.2.2: rerun scripts/build_mujoco.sh, or unset MUJOCO_LIB_DIR to link Debian's"
            );
        }
        println!("cargo:rustc-link-search=native={dir}");
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
    println!("cargo:rustc-link-lib=dylib=mujoco");

    // EGL and OSMesa are loaded with dlopen at run time (one GL platform per process),
    // so only libdl is linked here.
    cc::Build::new()
        .file("vendor/glctx.c")
        .warnings(true)
        .extra_warnings(true)
        .compile("rmi_glctx");
    // MuJoCo calls behind setjmp, so its error handler never returns into MuJoCo.
    cc::Build::new()
        .file("vendor/mjguard.c")
        .warnings(true)
        .extra_warnings(true)
        .compile("rmi_mjguard");
    println!("cargo:rustc-link-lib=dylib=dl");

    #[cfg(feature = "regen-bindings")]
    regen::bindings();
}

#[cfg(feature = "regen-bindings")]
mod regen {
    pub fn bindings() {
        let out = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("bindings/mujoco.rs");
        let b = bindgen::Builder::default()
            .header("/usr/include/mujoco/mujoco.h")
            .allowlist_function("mj.*")
            .allowlist_type("mj.*")
            .allowlist_var("mj.*")
            .derive_default(true)
            .layout_tests(false)
            .generate_comments(false)
            .generate()
            .expect("bindgen failed on /usr/include/mujoco/mujoco.h (is libclang-dev installed?)");
        b.write_to_file(&out)
            .expect("cannot write bindings/mujoco.rs");
    }
}
