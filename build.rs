//! Gives the shared library a SONAME carrying the major version (`libdsnet.so.0`), so engines can
//! link against an ABI rather than a file, and makes that name exist in the build tree.
//!
//! A program linked with `-L target/release -ldsnet` records `libdsnet.so.0` (the SONAME) and the
//! loader looks for that file, but cargo writes only `libdsnet.so`. So this script also makes the
//! relative symlink `target/<profile>/libdsnet.so.0 -> libdsnet.so` next to where cargo puts the
//! library (it dangles until the library is linked, which happens after this script runs): with
//! it, such a program runs from the build tree with only `LD_LIBRARY_PATH=target/release`.
//!
//! The profile directory is the one `OUT_DIR` (`<target-dir>/[<triple>/]<profile>/build/<pkg>/out`)
//! sits in. Build scripts normally write only into `OUT_DIR`; this one writes that one link and
//! nothing else, and only when `OUT_DIR` has the layout above (a failure is a warning, never an
//! error). The link is made when the build script runs (first build of a profile, or after
//! build.rs changes); `.ci/test` checks it exists.
use std::path::{Path, PathBuf};

fn main() {
    let major = std::env::var("CARGO_PKG_VERSION_MAJOR").unwrap_or_else(|_| "0".into());
    let target_os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    if target_os == "linux" {
        let soname = format!("libdsnet.so.{major}");
        println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,{soname}");
        if let Some(dir) = profile_dir() {
            if let Err(e) = link(&dir.join(&soname), Path::new("libdsnet.so")) {
                println!("cargo:warning=could not make {}: {e}", dir.join(&soname).display());
            }
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}

/// `<target-dir>/[<triple>/]<profile>`, where cargo writes the library: three levels above
/// `OUT_DIR`, if `OUT_DIR` is `.../build/<pkg>-<hash>/out`.
fn profile_dir() -> Option<PathBuf> {
    let out = PathBuf::from(std::env::var_os("OUT_DIR")?);
    let pkg = out.parent()?;
    let build = pkg.parent()?;
    let looks_right = out.file_name()? == "out"
        && pkg.file_name()?.to_str()?.starts_with("dsnet-")
        && build.file_name()? == "build";
    if looks_right {
        build.parent().map(Path::to_path_buf)
    } else {
        None
    }
}

/// Makes `link` a symlink to `target`, replacing whatever `link` was (a stale link, a copy).
fn link(link: &Path, target: &Path) -> std::io::Result<()> {
    if std::fs::read_link(link).is_ok_and(|t| t == target) {
        return Ok(());
    }
    match std::fs::remove_file(link) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    symlink(target, link)
}

#[cfg(unix)]
fn symlink(target: &Path, link: &Path) -> std::io::Result<()> {
    std::os::unix::fs::symlink(target, link)
}

/// A Linux target built on a non-Unix host: no link (make it when installing).
#[cfg(not(unix))]
fn symlink(_target: &Path, _link: &Path) -> std::io::Result<()> {
    Ok(())
}
