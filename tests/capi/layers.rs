//! The crate's dependencies run one way: each top-level module of `src/` may use only modules of
//! a lower layer (or itself). This test reads every `src/**/*.rs` file and checks each
//! `crate::<module>` path outside comments against the table below, so a new import against the
//! grain fails here with the file and line. The layers, bottom first (README "Layout"):
//!
//! 0. `error` — the error type and the input checks every layer uses;
//! 1. `kernels`, `pool` — numeric kernels and the worker pool (std only);
//! 2. `body`, `network` — the SMPL body and its forward pass; the network's layers;
//! 3. `features`, `decoder` — input features (use body rotations); the CoMA decoder (uses
//!    network layers);
//! 4. `dynamics` — a dynamics model: features, network, decoder, (de)normalization;
//! 5. `format` — the file codecs (body, dynamics, state blob) above the types they read;
//! 6. `demo` — the embedded demo builders (they write dynamics files);
//! 7. `model` — a body plus optional dynamics, shared by characters;
//! 8. `character`, `runner` — per-character streaming state; a network run on given inputs;
//! 9. `batch`, `bake`, `views`, `engine_mesh` — batch steps over many characters; a motion baked
//!    through one character (frames decoded and posed in parallel); ndarray views of a character;
//!    a character's outputs in an engine's mesh layout and frame;
//! 10. `capi` — the C ABI on top.
//!
//! Also: no source file is longer than [`MAX_FILE_LINES`] lines.

use std::path::{Path, PathBuf};

/// Layer of each top-level module.
const LAYERS: &[(&str, usize)] = &[
    ("error", 0),
    ("kernels", 1),
    ("pool", 1),
    ("body", 2),
    ("network", 2),
    ("features", 3),
    ("decoder", 3),
    ("dynamics", 4),
    ("format", 5),
    ("demo", 6),
    ("model", 7),
    ("character", 8),
    ("runner", 8),
    ("batch", 9),
    ("bake", 9),
    ("views", 9),
    ("engine_mesh", 9),
    ("capi", 10),
];

/// Longest source file allowed (the structure issue's "no file over ~900 lines").
const MAX_FILE_LINES: usize = 950;

fn layer(module: &str) -> Option<usize> {
    // `crate::Error` and `crate::Result` are the error module's re-exports.
    let module = if module == "Error" || module == "Result" { "error" } else { module };
    LAYERS.iter().find(|(m, _)| *m == module).map(|&(_, l)| l)
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The top-level module a file under `src/` belongs to (`None` for `lib.rs`).
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).unwrap();
    let first = rel.components().next()?.as_os_str().to_str()?.to_string();
    let name = first.strip_suffix(".rs").unwrap_or(&first).to_string();
    (name != "lib").then_some(name)
}

/// The modules named by `crate::<module>` in a line of code.
fn crate_paths(line: &str) -> Vec<String> {
    let mut found = Vec::new();
    let mut rest = line;
    while let Some(at) = rest.find("crate::") {
        let tail = &rest[at + "crate::".len()..];
        let name: String =
            tail.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
        if !name.is_empty() {
            found.push(name);
        }
        rest = tail;
    }
    found
}

#[test]
fn modules_use_only_lower_layers() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    let mut problems = Vec::new();
    for file in &files {
        let Some(module) = module_of(&src, file) else { continue };
        let Some(own) = layer(&module) else {
            problems.push(format!("{}: module `{module}` has no layer in LAYERS", file.display()));
            continue;
        };
        let text = std::fs::read_to_string(file).unwrap();
        for (n, line) in text.lines().enumerate() {
            let code = line.trim_start();
            if code.starts_with("//") {
                continue;
            }
            let code = code.split(" //").next().unwrap_or(code);
            for used in crate_paths(code) {
                match layer(&used) {
                    Some(l) if used == module || l < own => {}
                    Some(l) => problems.push(format!(
                        "{}:{}: `{module}` (layer {own}) uses `{used}` (layer {l})",
                        file.display(),
                        n + 1
                    )),
                    None => problems.push(format!(
                        "{}:{}: `crate::{used}` is not a module in LAYERS",
                        file.display(),
                        n + 1
                    )),
                }
            }
        }
    }
    assert!(problems.is_empty(), "imports against the layer order:\n{}", problems.join("\n"));
}

#[test]
fn no_source_file_is_too_long() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let long: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let n = std::fs::read_to_string(f).unwrap().lines().count();
            (n > MAX_FILE_LINES).then(|| format!("{}: {n} lines", f.display()))
        })
        .collect();
    assert!(long.is_empty(), "files over {MAX_FILE_LINES} lines:\n{}", long.join("\n"));
}

#[test]
fn the_checker_sees_paths() {
    assert_eq!(crate_paths("use crate::body::{a, b}; x = crate::Error::Io"), ["body", "Error"]);
    assert_eq!(layer("Result"), Some(0));
    assert!(layer("capi") > layer("batch"));
}
