//! Build script: links MuJoCo (4.1 from the PyPI wheel's folder with the default `mujoco4`
//! feature; 2.2.2 without it: the AVX build of `scripts/build_mujoco.sh` when
//! `MUJOCO_LIB_DIR` names it, else Debian's), compiles the headless GL context code and the
//! guarded MuJoCo calls in `vendor/` against the same headers, and (only with the
//! `regen-bindings` feature) regenerates the bindings of the linked version.

use std::path::{Path, PathBuf};

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=vendor/glctx.c");
    println!("cargo:rerun-if-changed=vendor/mjguard.c");
    println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");
    println!("cargo:rerun-if-env-changed=MUJOCO4_DIR");

    let include = if std::env::var_os("CARGO_FEATURE_MUJOCO4").is_some() {
        link_mujoco4()
    } else {
        link_mujoco2()
    };

    // EGL and OSMesa are loaded with dlopen at run time (one GL platform per process),
    // so only libdl is linked here.
    cc::Build::new()
        .file("vendor/glctx.c")
        .warnings(true)
        .extra_warnings(true)
        .compile("rmi_glctx");
    // MuJoCo calls behind setjmp, so its error handler never returns into MuJoCo.
    let mut guard = cc::Build::new();
    guard.file("vendor/mjguard.c");
    if let Some(dir) = &include {
        guard.include(dir);
    }
    guard
        .warnings(true)
        .extra_warnings(true)
        .compile("rmi_mjguard");
    println!("cargo:rustc-link-lib=dylib=dl");

    #[cfg(feature = "regen-bindings")]
    regen::bindings(include.as_deref().unwrap_or(Path::new("/usr/include")));
}

/// MuJoCo 2.2.2: Debian ships no pkg-config file; its library lives in the multiarch dir.
/// MUJOCO_LIB_DIR (set by scripts/setup.sh's env.sh when the AVX build exists) is linked
/// instead, and recorded as the run path of every binary, test, bench and the Python
/// extension, so they load that library without LD_LIBRARY_PATH. Same SONAME and headers:
/// the committed bindings hold for both. Its headers are in the system include path.
fn link_mujoco2() -> Option<PathBuf> {
    if let Ok(dir) = std::env::var("MUJOCO_LIB_DIR") {
        if !Path::new(&dir).join("libmujoco.so.2.2.2").is_file() {
            panic!(
                "MUJOCO_LIB_DIR={dir} holds no libmujoco.so.2.2.2: rerun scripts/build_mujoco.sh, or unset MUJOCO_LIB_DIR to link Debian's"
            );
        }
        println!("cargo:rustc-link-search=native={dir}");
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
    println!("cargo:rustc-link-lib=dylib=mujoco");
    None
}

/// MuJoCo 4.1 (feature `mujoco4`, the default): the shared library and headers the PyPI
/// wheel ships (`site-packages/mujoco`): the folder MUJOCO4_DIR names (scripts/setup.sh
/// writes it to env.sh), else the one in the set-up's venv (`$RMI_CACHE`, default
/// `~/.cache/rmi`). The wheel has no unversioned `libmujoco.so`, so the file is linked by
/// its full name; its folder becomes the run path. Returns the header folder.
fn link_mujoco4() -> Option<PathBuf> {
    const LIB: &str = "libmujoco.so.4.1.0";
    println!("cargo:rerun-if-env-changed=RMI_CACHE");
    let dir = match std::env::var_os("MUJOCO4_DIR") {
        Some(d) => PathBuf::from(d),
        None => venv_mujoco(LIB).unwrap_or_else(|| {
            panic!(
                "MuJoCo 4.1 not found: run scripts/setup.sh (it installs PyPI mujoco==4.1.0 into ~/.cache/rmi/venv), or set MUJOCO4_DIR to a mujoco 4.1.0 package folder (site-packages/mujoco); `--no-default-features` builds on Debian's MuJoCo 2.2.2 instead"
            )
        }),
    };
    let include = dir.join("include");
    if !dir.join(LIB).is_file() || !include.join("mujoco/mujoco.h").is_file() {
        panic!(
            "MUJOCO4_DIR={} holds no {LIB} with include/mujoco/mujoco.h: install PyPI mujoco==4.1.0 (scripts/setup.sh does) and point MUJOCO4_DIR at its package folder",
            dir.display()
        );
    }
    println!("cargo:rustc-link-search=native={}", dir.display());
    println!("cargo:rustc-link-lib=dylib:+verbatim={LIB}");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", dir.display());
    // The folder linked, for the crate's tests (`env!("RMI_MUJOCO4_DIR")`).
    println!("cargo:rustc-env=RMI_MUJOCO4_DIR={}", dir.display());
    Some(include)
}

/// The PyPI mujoco package folder in the set-up's venv that holds `lib`, if any.
fn venv_mujoco(lib: &str) -> Option<PathBuf> {
    let cache = std::env::var_os("RMI_CACHE")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".cache/rmi")))?;
    let libs = std::fs::read_dir(cache.join("venv/lib")).ok()?;
    let mut found: Vec<PathBuf> = libs
        .flatten()
        .map(|e| e.path().join("site-packages/mujoco"))
        .filter(|d| d.join(lib).is_file())
        .collect();
    found.sort();
    found.pop()
}

#[cfg(feature = "regen-bindings")]
mod regen {
    /// Regenerates the committed bindings of the linked MuJoCo from `include`'s headers.
    pub fn bindings(include: &std::path::Path) {
        let name = if std::env::var_os("CARGO_FEATURE_MUJOCO4").is_some() {
            "mujoco_4_1.rs"
        } else {
            "mujoco.rs"
        };
        let out = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("bindings")
            .join(name);
        let header = include.join("mujoco/mujoco.h");
        let b = bindgen::Builder::default()
            .header(header.to_string_lossy())
            .clang_arg(format!("-I{}", include.display()))
            .allowlist_function("mj.*")
            .allowlist_type("mj.*")
            .allowlist_var("mj.*")
            .derive_default(true)
            .layout_tests(false)
            .generate_comments(false)
            .generate()
            .unwrap_or_else(|e| {
                panic!(
                    "bindgen failed on {} (is libclang-dev installed?): {e}",
                    header.display()
                )
            });
        b.write_to_file(&out)
            .unwrap_or_else(|e| panic!("cannot write {}: {e}", out.display()));
    }
}
