//! The dependency invariants of `docs/architecture.md`, checked on the manifests:
//! lie <- hamiltonian <- {control, sim}; lie <- governor; {control, governor, sim} <-
//! navigation; app <- all; xtask -> app; no library depends on the app; control and governor
//! never depend on sim (normal, dev and build dependencies alike); the navigation crate builds
//! none of the CLI's crates (clap, indicatif, plotters, ctrlc). Also checks the documentation conventions:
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

const LIBRARIES: [&str; 6] = [
    "hamnav-lie",
    "hamnav-hamiltonian",
    "hamnav-control",
    "hamnav-governor",
    "hamnav-sim",
    "hamnav-navigation",
];

fn allowed(krate: &str) -> &'static [&'static str] {
    match krate {
        "hamnav-lie" => &[],
        "hamnav-hamiltonian" => &["hamnav-lie"],
        "hamnav-control" => &["hamnav-lie", "hamnav-hamiltonian"],
        "hamnav-sim" => &["hamnav-lie", "hamnav-hamiltonian"],
        "hamnav-governor" => &["hamnav-lie"],
        "hamnav-navigation" => {
            &["hamnav-lie", "hamnav-hamiltonian", "hamnav-control", "hamnav-governor", "hamnav-sim"]
        }
        "hamnav" => &[
            "hamnav-lie",
            "hamnav-hamiltonian",
            "hamnav-control",
            "hamnav-governor",
            "hamnav-sim",
            "hamnav-navigation",
        ],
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
    assert_eq!(checked, 7);
    // The app depends on every library; xtask only on nothing internal but runs the app.
    let app = internal_deps(&root().join("crates/hamnav/Cargo.toml"));
    for lib in LIBRARIES {
        assert!(app.contains(lib), "the app should use {lib}");
    }
    let xtask = internal_deps(&root().join("xtask/Cargo.toml"));
    assert!(xtask.iter().all(|d| d == "hamnav"), "xtask depends on {xtask:?}");
}

/// The packages `krate` builds as a dependency of another project: the normal dependencies of
/// workspace crates (their manifests' `[dependencies]`; the lock file also lists their
/// dev-dependencies) and, below them, what `Cargo.lock` resolved for each registry package
/// (over the features some workspace member enables, so an over-estimate).
fn locked_closure(krate: &str) -> BTreeSet<String> {
    let text = std::fs::read_to_string(root().join("Cargo.lock")).expect("Cargo.lock");
    let lock: toml::Table = text.parse().expect("Cargo.lock parses");
    let packages = lock.get("package").and_then(|p| p.as_array()).expect("[[package]]");
    let deps_of = |name: &str| -> Vec<String> {
        if name.starts_with("hamnav") {
            let manifest = root().join("crates").join(name).join("Cargo.toml");
            let text =
                std::fs::read_to_string(&manifest).unwrap_or_else(|e| panic!("{}: {e}", manifest.display()));
            let doc: toml::Table = text.parse().unwrap_or_else(|e| panic!("{}: {e}", manifest.display()));
            return doc
                .get("dependencies")
                .and_then(|t| t.as_table())
                .map(|t| t.keys().cloned().collect())
                .unwrap_or_default();
        }
        packages
            .iter()
            .filter(|p| p.get("name").and_then(|n| n.as_str()) == Some(name))
            .flat_map(|p| p.get("dependencies").and_then(|d| d.as_array()).cloned().unwrap_or_default())
            // "name" or "name version" when the lock holds several versions.
            .filter_map(|d| d.as_str().and_then(|s| s.split(' ').next()).map(str::to_string))
            .collect()
    };
    let mut seen = BTreeSet::new();
    let mut todo = vec![krate.to_string()];
    while let Some(name) = todo.pop() {
        for dep in deps_of(&name) {
            if seen.insert(dep.clone()) {
                todo.push(dep);
            }
        }
    }
    seen
}

#[test]
fn the_navigation_crate_builds_no_cli_crate() {
    let closure = locked_closure("hamnav-navigation");
    assert!(closure.contains("hamnav-governor") && closure.contains("nalgebra"), "{closure:?}");
    for cli in ["clap", "indicatif", "plotters", "ctrlc", "hamnav"] {
        assert!(!closure.contains(cli), "hamnav-navigation pulls in {cli}");
    }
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
