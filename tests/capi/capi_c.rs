//! Builds the C test programs (tests/c/test_dsnet.c, tests/c/test_skinning.c,
//! tests/c/test_engine_mesh.c) with the system C
//! compiler and the C++ header check (tests/c/test_cxx.cpp) with the system C++ compiler, against
//! include/dsnet.h and the built shared library, runs them and asserts they pass.
//!
//! The shared library is the one cargo built for this test run (`target/<profile>/deps/libdsnet.so`,
//! emitted together with the rlib the tests link), else `target/<profile>/libdsnet.so`; if neither
//! exists it is built with `cargo build --lib` (same profile) into a private target directory, so
//! that this test never waits on the lock of the cargo that runs it. The compilers are `$CC` / `$CXX`,
//! else `cc` / `c++`.
//!
//! `.ci/sanitize` reuses these tests: `DSNET_C_EXTRA_FLAGS` adds compiler flags (the sanitizers)
//! and `DSNET_C_RUNNER` runs each program under a command (valgrind), both split on whitespace.
#![cfg(target_os = "linux")]

use crate::dyn_support;

use dyn_support::Fixture as Cases;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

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
        write_research(&dir.join("research_small.bin"));
        write_keras(&dir.join("keras_small.bin"));
        dir
    })
}

/// A flattened file: a 4-byte tag, u32 header fields, then f32 arrays.
fn write_flat(path: &Path, tag: &[u8; 4], header: &[usize], arrays: &[&[f32]]) {
    let mut out = tag.to_vec();
    for &x in header {
        out.extend_from_slice(&u32::try_from(x).unwrap().to_le_bytes());
    }
    for a in arrays {
        for x in *a {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    std::fs::write(path, out).unwrap();
}

/// The golden body_small cases (smplx, float64): "DSNC", u32 n V J B, then per case betas pose
/// transl vertices joints.
fn write_cases(path: &Path) {
    let cases = Cases::open("body_small.cases.safetensors");
    let (betas, bs) = cases.f32_with_shape("betas");
    let (poses, ps) = cases.f32_with_shape("poses");
    let (transl, _) = cases.f32_with_shape("transl");
    let (vertices, vs) = cases.f32_with_shape("vertices");
    let (joints, js) = cases.f32_with_shape("joints");
    let (n, b, v, j) = (bs[0], bs[1], vs[1], js[1]);
    assert_eq!(ps[1], 3 * j);
    let mut parts: Vec<&[f32]> = Vec::new();
    for c in 0..n {
        parts.extend([
            &betas[c * b..(c + 1) * b],
            &poses[c * 3 * j..(c + 1) * 3 * j],
            &transl[c * 3..(c + 1) * 3],
            &vertices[c * 3 * v..(c + 1) * 3 * v],
            &joints[c * 3 * j..(c + 1) * 3 * j],
        ]);
    }
    write_flat(path, b"DSNC", &[n, v, j, b], &parts);
}

/// The research_small sequence (research code + smplx, float64): "DSNR", u32 frames V J B Z first,
/// then betas, poses, transl, then per reference frame vertices and latents.
fn write_research(path: &Path) {
    let cases = Cases::open("research_small.cases.safetensors");
    let (betas, _) = cases.f32_with_shape("betas");
    let (poses, ps) = cases.f32_with_shape("poses");
    let (transl, _) = cases.f32_with_shape("transl");
    let (vertices, vs) = cases.f32_with_shape("vertices");
    let (latents, zs) = cases.f32_with_shape("latents");
    let (frames, j3, refs, v, z) = (ps[0], ps[1], vs[0], vs[1], zs[1]);
    let first = frames - refs;
    write_flat(
        path,
        b"DSNR",
        &[frames, v, j3 / 3, betas.len(), z, first],
        &[&betas, &poses, &transl, &vertices, &latents],
    );
}

/// The keras_small sequences (Keras, float32): "DSNK", u32 sequences frames in out, inputs, outputs.
fn write_keras(path: &Path) {
    let cases = Cases::open("keras_small.cases.safetensors");
    let (inputs, is) = cases.f32_with_shape("inputs");
    let (outputs, os) = cases.f32_with_shape("outputs");
    write_flat(path, b"DSNK", &[is[0], is[1], is[2], os[2]], &[&inputs, &outputs]);
}

/// Compiles `source` with `compiler` and `flags` against the header and the library in the workdir.
fn compile(compiler_var: &str, default: &str, source: &str, flags: &[&str], exe: &str) -> PathBuf {
    let dir = workdir();
    let compiler = std::env::var(compiler_var).unwrap_or_else(|_| default.into());
    let out = dir.join(exe);
    let extra = std::env::var("DSNET_C_EXTRA_FLAGS").unwrap_or_default();
    let output = Command::new(&compiler)
        .args(flags)
        .args(extra.split_whitespace())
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
///
/// `LD_LIBRARY_PATH` is removed: cargo sets it to `target/<profile>` (and `deps/`), where
/// build.rs's `libdsnet.so.0` link names whatever `cargo build --lib` last left there, and it
/// outranks the programs' RUNPATH, so a program would load a stale library instead of the
/// workdir's copy of the one under test.
fn run(exe: &Path, args: &[&Path]) -> String {
    let runner = std::env::var("DSNET_C_RUNNER").unwrap_or_default();
    let mut words = runner.split_whitespace();
    let mut cmd = match words.next() {
        Some(program) => {
            let mut c = Command::new(program);
            c.args(words).arg(exe);
            c
        }
        None => Command::new(exe),
    };
    let output = cmd.args(args).env_remove("LD_LIBRARY_PATH").output().unwrap();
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
    let stdout = run(&exe, &[&root().join("tests/fixtures"), workdir()]);
    assert!(stdout.contains(" 0 failed"), "unexpected summary:\n{stdout}");
    let passed: usize = stdout
        .lines()
        .find_map(|l| l.strip_prefix("C API test: "))
        .and_then(|l| l.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("summary line");
    assert!(passed > 100, "only {passed} checks ran");
}

/// The game-loop calls of docs/C_API.md ("The game loop") through the C API
/// (tests/c/test_playback.c): advance, teleport, gain, weights, level of detail, batch advance,
/// pose interpolation, and their error paths.
#[test]
fn c_playback_calls_behave_as_documented() {
    let exe = compile(
        "CC",
        "cc",
        "tests/c/test_playback.c",
        &["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1", "-g"],
        "test_playback",
    );
    let stdout = run(&exe, &[]);
    assert!(stdout.contains(" 0 failed"), "unexpected summary:\n{stdout}");
    let passed: usize = stdout
        .lines()
        .find_map(|l| l.strip_prefix("C playback test: "))
        .and_then(|l| l.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("summary line");
    assert!(passed > 40, "only {passed} checks ran");
}

/// The GPU skinning recipe of docs/C_API.md ("GPU skinning"), in C: the demo character with
/// the demo dynamics skinned again from the model's skinning weights (padded and sparse) and the
/// character's rest shape and skinning transforms matches `dsnet_character_step()` to 1e-6 m;
/// plus the weights' error paths (tests/c/test_skinning.c).
#[test]
fn c_skinning_recipe_matches_the_step() {
    let exe = compile(
        "CC",
        "cc",
        "tests/c/test_skinning.c",
        &["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1", "-g"],
        "test_skinning",
    );
    let stdout = run(&exe, &[]);
    assert!(stdout.contains(" 0 failed"), "unexpected summary:\n{stdout}");
    assert!(stdout.contains("GPU skinning recipe vs dsnet_character_step"), "{stdout}");
    let passed: usize = stdout
        .lines()
        .find_map(|l| l.strip_prefix("C skinning test: "))
        .and_then(|l| l.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("summary line");
    assert!(passed > 40, "only {passed} checks ran");
}

/// The engine-mesh calls in C (tests/c/test_engine_mesh.c): a vertex remap and the remapped
/// getters, an interleaved Unreal vertex buffer against the converted plain outputs, the frame
/// helpers, the root helpers and the error paths.
#[test]
fn c_engine_mesh_calls_match_the_plain_outputs() {
    let exe = compile(
        "CC",
        "cc",
        "tests/c/test_engine_mesh.c",
        &["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1", "-g"],
        "test_engine_mesh",
    );
    let stdout = run(&exe, &[]);
    assert!(stdout.contains(" 0 failed"), "unexpected summary:\n{stdout}");
    let passed: usize = stdout
        .lines()
        .find_map(|l| l.strip_prefix("C engine mesh test: "))
        .and_then(|l| l.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("summary line");
    assert!(passed > 50, "only {passed} checks ran");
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

/// The SONAME policy of docs/C_API.md ("Versions"): `libdsnet.so.<major>`, so `libdsnet.so.0`
/// for the whole 0.x series; read from the built library with `readelf -d` (skipped, saying so,
/// only when readelf is not installed: `apt-get install binutils`).
#[test]
fn library_has_the_documented_soname() {
    let lib = built_library();
    let output = match Command::new("readelf").arg("-d").arg(&lib).output() {
        Ok(output) => output,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            eprintln!("SKIPPED: readelf is not installed (binutils), so the SONAME is not checked");
            return;
        }
        Err(e) => panic!("cannot run readelf: {e}"),
    };
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "readelf -d {} failed:\n{text}", lib.display());
    let sonames: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("(SONAME)"))
        .filter_map(|l| l.split_once("Library soname: [").and_then(|(_, r)| r.strip_suffix(']')))
        .collect();
    let major = env!("CARGO_PKG_VERSION_MAJOR");
    let expected = format!("libdsnet.so.{major}");
    assert_eq!(sonames, [expected.as_str()], "SONAME of {}:\n{text}", lib.display());
    if major == "0" {
        assert_eq!(expected, "libdsnet.so.0");
    }
    let guide = std::fs::read_to_string(root().join("docs/C_API.md")).unwrap();
    let guide = guide.split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(
        guide.contains("SONAME is `libdsnet.so.<major>`: `libdsnet.so.0` for the whole 0.x series"),
        "docs/C_API.md states another SONAME policy"
    );
}

/// The C program of docs/C_API.md ("A complete example", between the `example:begin` and
/// `example:end` markers), so the guide's example keeps compiling against the header and working.
fn doc_example_source() -> String {
    let doc = std::fs::read_to_string(root().join("docs/C_API.md")).expect("read docs/C_API.md");
    let begin = doc.find("<!-- example:begin -->").expect("docs/C_API.md lacks example:begin");
    let end = doc.find("<!-- example:end -->").expect("docs/C_API.md lacks example:end");
    let block = &doc[begin..end];
    let code = block.split_once("```c\n").expect("a ```c block after example:begin").1;
    code.rsplit_once("```").expect("the block's closing fence").0.to_owned()
}

#[test]
fn doc_example_compiles_and_runs() {
    let source = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("c_api_doc_example.c");
    std::fs::write(&source, doc_example_source()).unwrap();
    let exe = compile(
        "CC",
        "cc",
        source.to_str().unwrap(),
        &["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1"],
        "c_api_doc_example",
    );
    let stdout = run(&exe, &[]);
    assert!(stdout.contains("dynamics 1 at 60 fps"), "{stdout}");
    assert!(stdout.contains("refused: pose"), "{stdout}");
    assert!(stdout.contains("replay after restore is identical"), "{stdout}");
}
