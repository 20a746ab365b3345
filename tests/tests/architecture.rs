//! The dependency invariants of `docs/architecture.md`, checked on the manifests:
//! lie <- hamiltonian <- {control, sim}; lie <- governor; app <- all; xtask -> app;
//! no library depends on the app; control and governor never depend on sim
//! (normal, dev and build dependencies alike). Also checks the documentation conventions:
//! every library crate has a README used as its crate docs, and every module starts with `//!`.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// The workspace crates a manifest depends on, over all dependency kinds.
fn internal_deps(manifest: &Path) -> BTreeSet<String> {
    let text = std::fs::read_to_string(manifest).unwrap_or_else(|e| panic!("{}: {e}", manifest.display()));
    let doc: toml::Table = text.parse().unwrap_or_else(|e| panic!("{}: {e}", manifest.display()));
    // A crate's dev-dependency on itself (to turn its own features on in its tests) is not an edge.
    let own = doc.get("package").and_then(|p| p.get("name")).and_then(|n| n.as_str()).unwrap_or("");
    let mut deps = BTreeSet::new();
    for kind in ["dependencies", "dev-dependencies", "build-dependencies"] {
        if let Some(table) = doc.get(kind).and_then(|t| t.as_table()) {
            for name in table.keys() {
                if name.starts_with("hamnav") && name != own {
                    deps.insert(name.clone());
                }
            }
        }
    }
    deps
}

const LIBRARIES: [&str; 5] =
    ["hamnav-lie", "hamnav-hamiltonian", "hamnav-control", "hamnav-governor", "hamnav-sim"];

fn allowed(krate: &str) -> &'static [&'static str] {
    match krate {
        "hamnav-lie" => &[],
        "hamnav-hamiltonian" => &["hamnav-lie"],
        "hamnav-control" => &["hamnav-lie", "hamnav-hamiltonian"],
        "hamnav-sim" => &["hamnav-lie", "hamnav-hamiltonian"],
        "hamnav-governor" => &["hamnav-lie"],
        "hamnav" => &["hamnav-lie", "hamnav-hamiltonian", "hamnav-control", "hamnav-governor", "hamnav-sim"],
        _ => &[],
    }
}

#[test]
fn dependencies_point_one_way() {
    let mut checked = 0;
    for krate in LIBRARIES.iter().copied().chain(["hamnav"]) {
        let deps = internal_deps(&root().join("crates").join(krate).join("Cargo.toml"));
        for dep in &deps {
            assert!(allowed(krate).contains(&dep.as_str()), "{krate} must not depend on {dep}");
        }
        checked += 1;
    }
    assert_eq!(checked, 6);
    // The app depends on every library; xtask only on nothing internal but runs the app.
    let app = internal_deps(&root().join("crates/hamnav/Cargo.toml"));
    for lib in LIBRARIES {
        assert!(app.contains(lib), "the app should use {lib}");
    }
    let xtask = internal_deps(&root().join("xtask/Cargo.toml"));
    assert!(xtask.iter().all(|d| d == "hamnav"), "xtask depends on {xtask:?}");
}

#[test]
fn control_and_governor_never_depend_on_sim() {
    for krate in ["hamnav-control", "hamnav-governor"] {
        let deps = internal_deps(&root().join("crates").join(krate).join("Cargo.toml"));
        assert!(!deps.contains("hamnav-sim"), "{krate} depends on hamnav-sim");
        assert!(!deps.contains("hamnav"), "{krate} depends on the app");
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.expect("readable dir entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn libraries_are_documented() {
    for krate in LIBRARIES.iter().copied().chain(["hamnav"]) {
        let dir = root().join("crates").join(krate);
        let readme = std::fs::read_to_string(dir.join("README.md")).unwrap_or_default();
        assert!(readme.contains("```rust"), "{krate}/README.md needs a doc-tested example");
        let lib = std::fs::read_to_string(dir.join("src/lib.rs")).unwrap_or_default();
        assert!(
            lib.starts_with("#![doc = include_str!(\"../README.md\")]"),
            "{krate}/src/lib.rs must use its README as crate docs"
        );
        let mut files = Vec::new();
        rust_files(&dir.join("src"), &mut files);
        for file in files.iter().filter(|f| !f.ends_with("lib.rs")) {
            let text = std::fs::read_to_string(file).unwrap_or_default();
            assert!(
                text.trim_start().starts_with("//!"),
                "{} must start with a //! module doc",
                file.display()
            );
        }
    }
}

#[test]
fn the_python_package_sits_on_top() {
    // python/ (hamnav-python) uses the libraries and the app; nothing uses it.
    let python = internal_deps(&root().join("python/Cargo.toml"));
    let mut expected: BTreeSet<String> = LIBRARIES.iter().map(|s| s.to_string()).collect();
    expected.insert("hamnav".into());
    assert!(python.is_subset(&expected), "hamnav-python depends on {python:?}");
    for krate in LIBRARIES.iter().copied().chain(["hamnav"]) {
        let deps = internal_deps(&root().join("crates").join(krate).join("Cargo.toml"));
        assert!(!deps.contains("hamnav-python"), "{krate} depends on hamnav-python");
    }
    let xtask = internal_deps(&root().join("xtask/Cargo.toml"));
    assert!(!xtask.contains("hamnav-python"), "xtask depends on hamnav-python");
    // Every module of the extension says what it is.
    let mut files = Vec::new();
    rust_files(&root().join("python/src"), &mut files);
    assert!(!files.is_empty());
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap_or_default();
        assert!(text.trim_start().starts_with("//!"), "{} must start with a //! module doc", file.display());
    }
}
