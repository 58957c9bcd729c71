//! Builds the C test program (tests/c/test_dsnet.c) with the system C compiler and the C++ header
//! check (tests/c/test_cxx.cpp) with the system C++ compiler, against include/dsnet.h and the
//! built shared library, runs them and asserts they pass.
//!
//! The shared library is the one cargo built for this test run (`target/<profile>/deps/libdsnet.so`,
//! emitted together with the rlib the tests link), else `target/<profile>/libdsnet.so`; if neither
//! exists it is built with `cargo build --lib` (same profile) into a private target directory, so
//! that this test never waits on the lock of the cargo that runs it. The compilers are `$CC` / `$CXX`,
//! else `cc` / `c++`.
#![cfg(target_os = "linux")]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use safetensors::tensor::Dtype;
use safetensors::SafeTensors;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `target/<profile>`: the test executable lives in `target/<profile>/deps/`.
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    exe.parent().and_then(Path::parent).expect("target/<profile>/deps/<test>").to_path_buf()
}

/// The built `libdsnet.so`, building it if this cargo run did not.
fn built_library() -> PathBuf {
    let dir = profile_dir();
    for candidate in [dir.join("deps/libdsnet.so"), dir.join("libdsnet.so")] {
        if candidate.is_file() {
            return candidate;
        }
    }
    let profile = dir.file_name().and_then(|n| n.to_str()).unwrap_or("debug").to_owned();
    let target_dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("capi-cdylib");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.args(["build", "--lib", "--manifest-path"]).arg(root().join("Cargo.toml"));
    cmd.arg("--target-dir").arg(&target_dir);
    if profile != "debug" {
        cmd.args(["--profile", if profile == "release" { "release" } else { &profile }]);
    }
    let status = cmd.status().expect("run cargo build --lib");
    assert!(status.success(), "cargo build --lib failed");
    let lib = target_dir.join(&profile).join("libdsnet.so");
    assert!(lib.is_file(), "cargo build --lib did not produce {}", lib.display());
    lib
}

/// A directory holding a private copy of the library under its file name and its SONAME
/// (`libdsnet.so.0`, what the linked programs ask for), the flattened cases file, and the programs.
fn workdir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let profile = profile_dir().file_name().unwrap().to_owned();
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("capi_c").join(profile);
        std::fs::create_dir_all(&dir).unwrap();
        let lib = built_library();
        let copy = dir.join("libdsnet.so");
        std::fs::copy(&lib, &copy).unwrap_or_else(|e| panic!("copy {}: {e}", lib.display()));
        let soname = dir.join(format!("libdsnet.so.{}", env!("CARGO_PKG_VERSION_MAJOR")));
        let _ = std::fs::remove_file(&soname);
        std::os::unix::fs::symlink("libdsnet.so", &soname).unwrap();
        write_cases(&dir.join("body_small.cases.bin"));
        dir
    })
}

/// Flattens the golden body_small cases (float64 safetensors) into the simple f32 layout the C
/// program reads: "DSNC", u32 n V J B, then per case betas pose transl vertices joints.
fn write_cases(path: &Path) {
    let bytes = std::fs::read(root().join("tests/fixtures/body_small.cases.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let array = |name: &str| {
        let t = st.tensor(name).unwrap();
        assert_eq!(t.dtype(), Dtype::F64, "{name}");
        let values: Vec<f32> = t
            .data()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()) as f32)
            .collect();
        (values, t.shape().to_vec())
    };
    let (betas, bs) = array("betas");
    let (poses, ps) = array("poses");
    let (transl, _) = array("transl");
    let (vertices, vs) = array("vertices");
    let (joints, js) = array("joints");
    let (n, b, v, j) = (bs[0], bs[1], vs[1], js[1]);
    assert_eq!(ps[1], 3 * j);
    let mut out = b"DSNC".to_vec();
    for x in [n, v, j, b] {
        out.extend_from_slice(&(x as u32).to_le_bytes());
    }
    for c in 0..n {
        for part in [
            &betas[c * b..(c + 1) * b],
            &poses[c * 3 * j..(c + 1) * 3 * j],
            &transl[c * 3..(c + 1) * 3],
            &vertices[c * 3 * v..(c + 1) * 3 * v],
            &joints[c * 3 * j..(c + 1) * 3 * j],
        ] {
            for x in part {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
    }
    std::fs::write(path, out).unwrap();
}

/// Compiles `source` with `compiler` and `flags` against the header and the library in the workdir.
fn compile(compiler_var: &str, default: &str, source: &str, flags: &[&str], exe: &str) -> PathBuf {
    let dir = workdir();
    let compiler = std::env::var(compiler_var).unwrap_or_else(|_| default.into());
    let out = dir.join(exe);
    let output = Command::new(&compiler)
        .args(flags)
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join(source))
        .arg("-o")
        .arg(&out)
        .arg("-L")
        .arg(dir)
        .arg("-ldsnet")
        .arg(format!("-Wl,-rpath,{}", dir.display()))
        .args(["-lm", "-pthread"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {compiler} (set ${compiler_var}): {e}"));
    assert!(
        output.status.success(),
        "{compiler} failed on {source}:\n{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    out
}

/// Runs a test program; returns its stdout after asserting it exited 0.
fn run(exe: &Path, args: &[&Path]) -> String {
    let output = Command::new(exe).args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&output.stderr);
    println!("{stdout}{stderr}");
    assert!(
        output.status.success(),
        "{} failed ({}):\n{stdout}{stderr}",
        exe.display(),
        output.status
    );
    stdout
}

#[test]
fn c_test_program_passes() {
    let exe = compile(
        "CC",
        "cc",
        "tests/c/test_dsnet.c",
        &["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1", "-g"],
        "test_dsnet",
    );
    let body = root().join("tests/fixtures/body_small.body.safetensors");
    let cases = workdir().join("body_small.cases.bin");
    let stdout = run(&exe, &[&body, &cases]);
    assert!(stdout.contains(" 0 failed"), "unexpected summary:\n{stdout}");
    let passed: usize = stdout
        .lines()
        .find_map(|l| l.strip_prefix("C API test: "))
        .and_then(|l| l.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("summary line");
    assert!(passed > 100, "only {passed} checks ran");
}

#[test]
fn header_compiles_as_cxx() {
    let exe = compile(
        "CXX",
        "c++",
        "tests/c/test_cxx.cpp",
        &["-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic"],
        "test_cxx",
    );
    let stdout = run(&exe, &[]);
    assert!(stdout.contains("C++ header test: passed"));
}

#[test]
fn library_has_versioned_soname() {
    let lib = built_library();
    let output = Command::new("readelf").arg("-d").arg(&lib).output();
    let Ok(output) = output else {
        eprintln!("readelf not available; SONAME not checked");
        return;
    };
    let text = String::from_utf8_lossy(&output.stdout);
    let expected = format!("[libdsnet.so.{}]", env!("CARGO_PKG_VERSION_MAJOR"));
    assert!(text.contains(&expected), "SONAME {expected} missing:\n{text}");
}
