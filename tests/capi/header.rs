//! `include/dsnet.h` is generated from src/capi by cbindgen (the version pinned in Cargo.toml) and
//! committed. These tests regenerate it and fail if the committed file differs; they also check the
//! header's version macros against Cargo.toml and that every declaration is documented.
//!
//! Regenerate the header with `DSNET_BLESS=1 cargo test --test capi header`.

use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The `[package]` version of Cargo.toml, read from the file itself.
fn cargo_toml_version() -> String {
    let text = std::fs::read_to_string(root().join("Cargo.toml")).expect("read Cargo.toml");
    let mut in_package = false;
    for line in text.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_package = line == "[package]";
        } else if in_package {
            if let Some(rest) = line.strip_prefix("version") {
                let value = rest.trim_start().strip_prefix('=').expect("version = \"...\"").trim();
                return value.trim_matches('"').to_owned();
            }
        }
    }
    panic!("Cargo.toml has no [package] version");
}

/// `(major, minor, patch)` of a `x.y.z` version.
fn components(version: &str) -> (u32, u32, u32) {
    let core = version.split(['-', '+']).next().unwrap();
    let parts: Vec<u32> =
        core.split('.').map(|p| p.parse().expect("numeric version component")).collect();
    assert_eq!(parts.len(), 3, "version {version} is not x.y.z");
    (parts[0], parts[1], parts[2])
}

/// The version macros appended after the includes; Cargo.toml is their one source.
fn version_block(version: &str) -> String {
    let (major, minor, patch) = components(version);
    format!(
        "\n/** Major version of this header (the library's Cargo.toml version). */\n\
         #define DSNET_VERSION_MAJOR {major}\n\
         /** Minor version of this header. */\n\
         #define DSNET_VERSION_MINOR {minor}\n\
         /** Patch version of this header. */\n\
         #define DSNET_VERSION_PATCH {patch}\n\
         /** Version of this header as a string; compare with dsnet_version() at run time. */\n\
         #define DSNET_VERSION_STRING \"{version}\"\n\
         /** Version of this header as major * 10000 + minor * 100 + patch, as dsnet_version_number(). */\n\
         #define DSNET_VERSION_NUMBER {}",
        major * 10000 + minor * 100 + patch
    )
}

/// The header as cbindgen generates it now from cbindgen.toml and src/.
fn generate() -> String {
    let mut config =
        cbindgen::Config::from_file(root().join("cbindgen.toml")).expect("parse cbindgen.toml");
    let version = version_block(&cargo_toml_version());
    config.after_includes = Some(match config.after_includes.take() {
        Some(text) => format!("{version}\n\n{text}"),
        None => version,
    });
    // with_src parses the module tree from lib.rs without running `cargo metadata`.
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(root().join("src/lib.rs"))
        .generate()
        .expect("cbindgen failed to generate the header");
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).expect("header is UTF-8")
}

fn header_path() -> PathBuf {
    root().join("include/dsnet.h")
}

/// The committed header (when blessing, the one being written, so that the tests agree).
fn committed_header() -> String {
    if blessing() {
        return generate();
    }
    std::fs::read_to_string(header_path())
        .expect("read include/dsnet.h (generate it with DSNET_BLESS=1)")
}

fn blessing() -> bool {
    std::env::var("DSNET_BLESS").is_ok_and(|v| !v.is_empty() && v != "0")
}

#[test]
fn committed_header_matches_generated() {
    let generated = generate();
    let path = header_path();
    if blessing() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &generated).expect("write include/dsnet.h");
        eprintln!("wrote {}", path.display());
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    if committed != generated {
        let line = committed.lines().zip(generated.lines()).position(|(a, b)| a != b).map_or_else(
            || committed.lines().count().min(generated.lines().count()) + 1,
            |i| i + 1,
        );
        let show = |text: &str| text.lines().nth(line - 1).unwrap_or("<end of file>").to_owned();
        panic!(
            "include/dsnet.h differs from what cbindgen generates from src/capi (first at line {line}:\n  \
             committed: {}\n  generated: {})\n\
             Regenerate it with `DSNET_BLESS=1 cargo test --test capi header` and commit it.",
            show(&committed),
            show(&generated)
        );
    }
}

/// `#define NAME VALUE` of the committed header.
fn define(header: &str, name: &str) -> String {
    let prefix = format!("#define {name} ");
    header
        .lines()
        .find_map(|l| l.strip_prefix(&prefix))
        .unwrap_or_else(|| panic!("include/dsnet.h has no {name}"))
        .trim()
        .to_owned()
}

#[test]
fn version_macros_match_cargo_toml() {
    let header = committed_header();
    let version = cargo_toml_version();
    assert_eq!(version, env!("CARGO_PKG_VERSION"));
    let (major, minor, patch) = components(&version);
    assert_eq!(define(&header, "DSNET_VERSION_MAJOR"), major.to_string());
    assert_eq!(define(&header, "DSNET_VERSION_MINOR"), minor.to_string());
    assert_eq!(define(&header, "DSNET_VERSION_PATCH"), patch.to_string());
    assert_eq!(define(&header, "DSNET_VERSION_STRING"), format!("\"{version}\""));
    assert_eq!(
        define(&header, "DSNET_VERSION_NUMBER"),
        (major * 10000 + minor * 100 + patch).to_string()
    );
}

/// Every function, type and enumerator of the header comes with a doc comment.
#[test]
fn every_declaration_is_documented() {
    let header = committed_header();
    let lines: Vec<&str> = header.lines().collect();
    let mut undocumented = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let trimmed = line.trim_start();
        let declares = trimmed.contains("dsnet_") && trimmed.contains('(') && !line.starts_with(' ') // a function
            || trimmed.starts_with("typedef struct") && trimmed.ends_with(';') // an opaque handle
            || trimmed.starts_with("typedef enum") || trimmed.starts_with("typedef struct") && trimmed.ends_with('{')
            || trimmed.starts_with("DSNET_") && !trimmed.starts_with("DSNET_H"); // an enumerator
        if !declares
            || trimmed.starts_with('#')
            || trimmed.starts_with("/*")
            || trimmed.starts_with('*')
        {
            continue;
        }
        let previous =
            lines[..i].iter().rev().map(|l| l.trim()).find(|l| !l.is_empty()).unwrap_or("");
        if !previous.ends_with("*/") {
            undocumented.push(format!("line {}: {}", i + 1, line));
        }
    }
    assert!(
        undocumented.is_empty(),
        "undocumented declarations in include/dsnet.h:\n{}",
        undocumented.join("\n")
    );
}

/// `DSNET_MAX_THREADS` (written by cbindgen.toml's `after_includes`) is the crate's limit.
#[test]
fn max_threads_macro_matches_the_crate() {
    let header = committed_header();
    assert_eq!(define(&header, "DSNET_MAX_THREADS"), dsnet::model::MAX_THREADS.to_string());
}

/// The names `name(` of `text`: identifiers starting with `dsnet_` directly followed by `(`.
fn called_names(text: &str) -> Vec<String> {
    let mut names = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find("dsnet_") {
        let preceded =
            rest[..at].chars().next_back().is_some_and(|c| c.is_alphanumeric() || c == '_');
        let tail = &rest[at..];
        let len =
            tail.find(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).unwrap_or(tail.len());
        if !preceded && tail[len..].starts_with('(') {
            names.push(tail[..len].to_owned());
        }
        rest = &tail[len..];
    }
    names
}

/// Every function the header's comments and docs/C_API.md mention (`dsnet_x()`) is one the header
/// declares (a mention of a function that does not exist, such as `dsnet_model_step_batch()`,
/// fails); and the conventions are stated once, in the overview.
#[test]
fn every_function_mentioned_exists_and_the_conventions_are_stated_once() {
    let header = committed_header();
    let is_comment = |l: &str| {
        let t = l.trim_start();
        t.starts_with("/*") || t.starts_with('*')
    };
    let code: String = header.lines().filter(|l| !is_comment(l)).collect::<Vec<_>>().join("\n");
    let comments: String = header.lines().filter(|l| is_comment(l)).collect::<Vec<_>>().join("\n");
    let declared = called_names(&code);
    assert!(declared.len() > 50 && declared.iter().any(|n| n == "dsnet_batch_step"));
    let guide = std::fs::read_to_string(root().join("docs/C_API.md")).expect("read docs/C_API.md");
    for (what, text) in [("include/dsnet.h comments", &comments), ("docs/C_API.md", &guide)] {
        let unknown: Vec<_> =
            called_names(text).into_iter().filter(|n| !declared.contains(n)).collect();
        assert!(unknown.is_empty(), "{what} mentions functions the header lacks: {unknown:?}");
    }
    assert_eq!(header.matches("\n * Conventions\n").count(), 1, "one conventions overview");
    for (what, text) in [
        ("docs/C_API.md", guide.as_str()),
        ("src/capi/mod.rs", &std::fs::read_to_string(root().join("src/capi/mod.rs")).unwrap()),
    ] {
        assert!(
            !text.contains("Conventions, which the header repeats"),
            "{what} keeps its own copy of the conventions"
        );
        assert!(text.contains("overview"), "{what} does not refer to the header overview");
    }
}
