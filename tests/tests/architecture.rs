//! The dependency invariants of `docs/architecture.md`, checked on the manifests:
//! lie <- hamiltonian <- {control, sim}; lie <- governor; {control, governor, sim} <-
//! navigation; app <- all; xtask -> app; no library depends on the app; control and governor
//! never depend on sim (normal, dev and build dependencies alike); the navigation crate builds
//! none of the CLI's crates (clap, indicatif, plotters, ctrlc). Also checks the documentation conventions:
//! every library crate has a README used as its crate docs, and every module starts with `//!`;
//! and the module graph of every crate (files, `mod` declarations, imports): no import circle
//! and no upward import (but the ones listed as known, not fixed yet), the app's commands
//! imported only by its dispatcher, and `process::exit` only in a binary's main file.

use std::collections::{BTreeMap, BTreeSet};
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
        "hamnav-runs" => &["hamnav-lie", "hamnav-hamiltonian", "hamnav-sim", "hamnav-navigation"],
        "hamnav" => &[
            "hamnav-lie",
            "hamnav-hamiltonian",
            "hamnav-control",
            "hamnav-governor",
            "hamnav-sim",
            "hamnav-navigation",
            "hamnav-runs",
        ],
        _ => &[],
    }
}

#[test]
fn dependencies_point_one_way() {
    let mut checked = 0;
    for krate in LIBRARIES.iter().copied().chain(["hamnav-runs", "hamnav"]) {
        let deps = internal_deps(&root().join("crates").join(krate).join("Cargo.toml"));
        for dep in &deps {
            assert!(allowed(krate).contains(&dep.as_str()), "{krate} must not depend on {dep}");
        }
        checked += 1;
    }
    assert_eq!(checked, 8);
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
    for krate in LIBRARIES.iter().copied().chain(["hamnav-runs", "hamnav"]) {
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
    // python/ (hamnav-python) uses the libraries and the run folders (hamnav-runs), never the
    // app; nothing uses it.
    let python = internal_deps(&root().join("python/Cargo.toml"));
    let mut expected: BTreeSet<String> = LIBRARIES.iter().map(|s| s.to_string()).collect();
    expected.insert("hamnav-runs".into());
    assert!(python.is_subset(&expected), "hamnav-python depends on {python:?}");
    // Nor anything the app alone needs: the command line, progress bars, Ctrl-C.
    let manifest = std::fs::read_to_string(root().join("python/Cargo.toml")).expect("python/Cargo.toml");
    let doc: toml::Table = manifest.parse().expect("python/Cargo.toml parses");
    let direct: Vec<String> = doc
        .get("dependencies")
        .and_then(|t| t.as_table())
        .map(|t| t.keys().cloned().collect())
        .unwrap_or_default();
    let mut closure: BTreeSet<String> = direct.iter().cloned().collect();
    for dep in &direct {
        if dep.starts_with("hamnav") {
            closure.extend(locked_closure(dep));
        }
    }
    for cli in ["hamnav", "clap", "indicatif", "ctrlc"] {
        assert!(!closure.contains(cli), "hamnav-python pulls in {cli}");
    }
    for krate in LIBRARIES.iter().copied().chain(["hamnav-runs", "hamnav"]) {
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

// ---------------------------------------------------------------------------------------------
// The module graph: no import circle, no upward import (docs/architecture.md, *Invariants*).
// ---------------------------------------------------------------------------------------------

/// `text` with comments, string and char literals blanked out (newlines kept), so that only
/// code is left to scan for paths.
fn code_only(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let blank = |out: &mut Vec<u8>, c: u8| out.push(if c == b'\n' { b'\n' } else { b' ' });
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let prev_ident = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if c == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                out.push(b' ');
                i += 1;
            }
        } else if c == b'/' && b.get(i + 1) == Some(&b'*') {
            // Block comments nest in Rust.
            let mut depth = 0;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    out.extend(b"  ");
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    out.extend(b"  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    blank(&mut out, b[i]);
                    i += 1;
                }
            }
        } else if !prev_ident && (c == b'r' || (c == b'b' && b.get(i + 1) == Some(&b'r'))) && {
            let j = if c == b'b' { i + 2 } else { i + 1 };
            let hashes = b[j..].iter().take_while(|&&h| h == b'#').count();
            b.get(j + hashes) == Some(&b'"')
        } {
            // A raw string: r"..", r#".."#, br"..".
            let j = if c == b'b' { i + 2 } else { i + 1 };
            let hashes = b[j..].iter().take_while(|&&h| h == b'#').count();
            let close: Vec<u8> = std::iter::once(b'"').chain(std::iter::repeat_n(b'#', hashes)).collect();
            let body = j + hashes + 1;
            let end = b[body..]
                .windows(close.len())
                .position(|w| w == close.as_slice())
                .map_or(b.len(), |p| body + p + close.len());
            for &x in &b[i..end] {
                blank(&mut out, x);
            }
            i = end;
        } else if c == b'"' {
            blank(&mut out, c);
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    blank(&mut out, b[i]);
                    i += 1;
                }
                if i < b.len() {
                    blank(&mut out, b[i]);
                    i += 1;
                }
            }
            if i < b.len() {
                blank(&mut out, b[i]);
                i += 1;
            }
        } else if c == b'\'' {
            // A char literal ('a', '\n', '\u{1F600}', '\''), or a lifetime ('a), kept.
            let len = if b.get(i + 1) == Some(&b'\\') {
                b[i + 2..].iter().position(|&x| x == b'\'').map(|p| p + 3)
            } else if b.get(i + 2) == Some(&b'\'') {
                Some(3)
            } else {
                // A multi-byte char: up to four bytes then the quote.
                (2..=5)
                    .find(|&k| {
                        b.get(i + k) == Some(&b'\'')
                            && std::str::from_utf8(&b[i + 1..i + k]).is_ok_and(|s| s.chars().count() == 1)
                    })
                    .map(|k| k + 1)
            };
            match len {
                Some(n) => {
                    for &x in &b[i..i + n] {
                        blank(&mut out, x);
                    }
                    i += n;
                }
                None => {
                    out.push(c);
                    i += 1;
                }
            }
        } else {
            out.push(c);
            i += 1;
        }
    }
    String::from_utf8(out).expect("only ASCII was replaced")
}

#[derive(Clone, Debug, PartialEq)]
enum Token {
    Ident(String),
    /// `::`
    Path,
    Punct(char),
}

fn tokens(code: &str) -> Vec<(Token, usize)> {
    let b = code.as_bytes();
    let (mut out, mut i, mut line) = (Vec::new(), 0, 1);
    while i < b.len() {
        let c = b[i];
        if c == b'\n' {
            line += 1;
            i += 1;
        } else if c.is_ascii_whitespace() {
            i += 1;
        } else if c.is_ascii_alphabetic() || c == b'_' || c >= 0x80 {
            let start = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_' || b[i] >= 0x80) {
                i += 1;
            }
            // `r#type` is the identifier `type`.
            let word = &code[start..i];
            out.push((Token::Ident(word.to_string()), line));
        } else if c.is_ascii_digit() {
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
        } else if c == b':' && b.get(i + 1) == Some(&b':') {
            out.push((Token::Path, line));
            i += 2;
        } else {
            out.push((Token::Punct(c as char), line));
            i += 1;
        }
    }
    out
}

/// One path a file names: `use` trees expanded, and every `crate::`/`super::`/`self::` path in
/// code. `module` is the (inline) module it is written in, relative to the file's module.
#[derive(Clone, Debug)]
struct Named {
    inline: Vec<String>,
    segments: Vec<String>,
    /// For a `use`: the name it binds (`None` for a glob).
    binds: Option<String>,
    is_use: bool,
    line: usize,
}

/// What a file declares and names.
#[derive(Debug, Default)]
struct Scanned {
    /// `mod x;` declarations (file modules), by the inline module they are declared in.
    mods: Vec<(Vec<String>, String)>,
    named: Vec<Named>,
}

fn ident(t: Option<&(Token, usize)>) -> Option<&str> {
    match t {
        Some((Token::Ident(s), _)) => Some(s.as_str()),
        _ => None,
    }
}

/// Expands the use tree starting at `toks[*i]` (after `use` and a leading `::`), up to its end.
fn use_tree(
    toks: &[(Token, usize)],
    i: &mut usize,
    prefix: Vec<String>,
    out: &mut Vec<(Vec<String>, Option<String>)>,
) {
    let mut path = prefix;
    loop {
        match toks.get(*i) {
            Some((Token::Ident(s), _)) => {
                let s = s.strip_prefix("r#").unwrap_or(s).to_string();
                *i += 1;
                if toks.get(*i).map(|t| &t.0) == Some(&Token::Path) {
                    *i += 1;
                    path.push(s);
                    continue;
                }
                // The last segment: `x`, `x as y`, `self`.
                let bind = if ident(toks.get(*i)) == Some("as") {
                    *i += 1;
                    let b = ident(toks.get(*i)).unwrap_or("_").to_string();
                    *i += 1;
                    b
                } else if s == "self" {
                    path.last().cloned().unwrap_or_default()
                } else {
                    s.clone()
                };
                if s != "self" {
                    path.push(s);
                }
                out.push((path, Some(bind)));
                return;
            }
            Some((Token::Punct('*'), _)) => {
                *i += 1;
                out.push((path, None));
                return;
            }
            Some((Token::Punct('{'), _)) => {
                *i += 1;
                loop {
                    match toks.get(*i) {
                        Some((Token::Punct('}'), _)) => {
                            *i += 1;
                            return;
                        }
                        Some((Token::Punct(','), _)) => *i += 1,
                        None => return,
                        _ => use_tree(toks, i, path.clone(), out),
                    }
                }
            }
            _ => return,
        }
    }
}

fn scan_file(text: &str) -> Scanned {
    let code = code_only(text);
    let toks = tokens(&code);
    let mut scanned = Scanned::default();
    // The inline modules open at this point: (name, brace depth inside them).
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut depth = 0usize;
    let mut i = 0;
    let names = |inline: &[(String, usize)]| inline.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    while i < toks.len() {
        let (tok, line) = (&toks[i].0, toks[i].1);
        match tok {
            Token::Punct('{') => {
                depth += 1;
                i += 1;
            }
            Token::Punct('}') => {
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
                depth = depth.saturating_sub(1);
                i += 1;
            }
            Token::Ident(w) if w == "mod" && i + 1 < toks.len() => {
                let Some(name) = ident(toks.get(i + 1)) else {
                    i += 1;
                    continue;
                };
                match toks.get(i + 2).map(|t| &t.0) {
                    Some(Token::Punct(';')) => scanned.mods.push((names(&inline), name.to_string())),
                    Some(Token::Punct('{')) => {
                        depth += 1;
                        inline.push((name.to_string(), depth));
                        i += 3;
                        continue;
                    }
                    _ => {}
                }
                i += 2;
            }
            Token::Ident(w) if w == "use" => {
                i += 1;
                if toks.get(i).map(|t| &t.0) == Some(&Token::Path) {
                    i += 1;
                }
                let mut trees = Vec::new();
                use_tree(&toks, &mut i, Vec::new(), &mut trees);
                for (segments, binds) in trees {
                    scanned.named.push(Named { inline: names(&inline), segments, binds, is_use: true, line });
                }
            }
            Token::Ident(w)
                if matches!(w.as_str(), "crate" | "super" | "self")
                    && toks.get(i + 1).map(|t| &t.0) == Some(&Token::Path)
                    && !(i > 0 && toks[i - 1].0 == Token::Path) =>
            {
                let mut segments = vec![w.clone()];
                i += 1;
                while toks.get(i).map(|t| &t.0) == Some(&Token::Path) {
                    match ident(toks.get(i + 1)) {
                        Some(s) => {
                            segments.push(s.to_string());
                            i += 2;
                        }
                        None => break,
                    }
                }
                scanned.named.push(Named {
                    inline: names(&inline),
                    segments,
                    binds: None,
                    is_use: false,
                    line,
                });
            }
            _ => i += 1,
        }
    }
    scanned
}

/// A crate's module tree: every file module by its path from the crate root.
struct CrateGraph {
    /// Module path -> file.
    files: BTreeMap<Vec<String>, PathBuf>,
    scanned: BTreeMap<Vec<String>, Scanned>,
}

fn module_file(dir: &Path, name: &str) -> Option<PathBuf> {
    [dir.join(format!("{name}.rs")), dir.join(name).join("mod.rs")].into_iter().find(|p| p.is_file())
}

fn crate_graph(root: &Path) -> CrateGraph {
    let mut graph = CrateGraph { files: BTreeMap::new(), scanned: BTreeMap::new() };
    let mut todo = vec![(Vec::<String>::new(), root.to_path_buf())];
    while let Some((path, file)) = todo.pop() {
        let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let scanned = scan_file(&text);
        // A root or `mod.rs` holds its children in its own folder; `a.rs`, in `a/`.
        let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        let dir = if path.is_empty() || stem == "mod" {
            file.parent().expect("a file has a folder").to_path_buf()
        } else {
            file.with_extension("")
        };
        for (inline, child) in &scanned.mods {
            let child_dir = inline.iter().fold(dir.clone(), |d, m| d.join(m));
            let child_file = module_file(&child_dir, child)
                .unwrap_or_else(|| panic!("{}: `mod {child};` has no file", file.display()));
            let mut child_path = path.clone();
            child_path.extend(inline.iter().cloned());
            child_path.push(child.clone());
            todo.push((child_path, child_file));
        }
        graph.files.insert(path.clone(), file);
        graph.scanned.insert(path, scanned);
    }
    graph
}

/// An edge of the module graph.
#[derive(Clone, Debug)]
struct Edge {
    from: Vec<String>,
    to: Vec<String>,
    /// `mod x;` (parent to child) or an import (`use` or a path in code).
    declaration: bool,
    what: String,
}

impl CrateGraph {
    /// The file module holding module path `path` (the longest prefix that is a file).
    fn file_of(&self, path: &[String]) -> (Vec<String>, usize) {
        (0..=path.len())
            .rev()
            .find(|&k| self.files.contains_key(&path[..k]))
            .map(|k| (path[..k].to_vec(), k))
            .expect("the root is a file")
    }

    /// The absolute module path of `segments` named in module `from` (`None`: another crate).
    fn absolute(&self, from: &[String], segments: &[String]) -> Option<Vec<String>> {
        let mut path: Vec<String>;
        let mut rest = segments;
        match segments.first().map(String::as_str) {
            Some("crate") => {
                path = Vec::new();
                rest = &segments[1..];
            }
            Some("super") | Some("self") => {
                path = from.to_vec();
                while let Some(s) = rest.first().map(String::as_str) {
                    match s {
                        "super" => {
                            path.pop()?;
                        }
                        "self" => {}
                        _ => break,
                    }
                    rest = &rest[1..];
                }
            }
            // A path relative to this module (`use child::Item;`): a file module declared
            // in it. Anything else is another crate.
            Some(first) => {
                let mut child = from.to_vec();
                child.push(first.to_string());
                if !self.files.contains_key(&child) {
                    return None;
                }
                path = from.to_vec();
            }
            None => return None,
        }
        path.extend(rest.iter().cloned());
        Some(path)
    }

    /// The file that defines what `segments` (named in module `from`) names, following the
    /// imports (re-exports) of the files it passes through.
    fn defining_file(&self, from: &[String], segments: &[String], hops: usize) -> Option<Vec<String>> {
        let abs = self.absolute(from, segments)?;
        let (file, k) = self.file_of(&abs);
        if k == abs.len() || hops > 16 {
            return Some(file);
        }
        // `abs[k]` is an item of `file` (or of one of its inline modules): defined there, or
        // imported into it.
        let name = &abs[k];
        let scanned = &self.scanned[&file];
        let import = scanned
            .named
            .iter()
            .find(|n| n.is_use && n.inline.is_empty() && n.binds.as_deref() == Some(name));
        match import {
            Some(n) => {
                let mut target = n.segments.clone();
                target.extend(abs[k + 1..].iter().cloned());
                // An item imported from another crate and re-exported: this file is where it
                // comes from.
                Some(self.defining_file(&file, &target, hops + 1).unwrap_or(file))
            }
            None => Some(file),
        }
    }

    fn edges(&self) -> Vec<Edge> {
        let mut edges = Vec::new();
        for (path, scanned) in &self.scanned {
            for (inline, child) in &scanned.mods {
                let mut to = path.clone();
                to.extend(inline.iter().cloned());
                to.push(child.clone());
                edges.push(Edge { from: path.clone(), to, declaration: true, what: format!("mod {child};") });
            }
            for n in &scanned.named {
                let mut from = path.clone();
                from.extend(n.inline.iter().cloned());
                if let Some(to) = self.defining_file(&from, &n.segments, 0)
                    && to != *path
                {
                    let what = format!("line {}: {}", n.line, n.segments.join("::"));
                    edges.push(Edge { from: path.clone(), to, declaration: false, what });
                }
            }
        }
        edges
    }

    fn display(&self, path: &[String]) -> String {
        let file = &self.files[path];
        file.strip_prefix(root()).unwrap_or(file).display().to_string()
    }
}

/// The strongly connected components of more than one node (Tarjan's algorithm).
fn circles(nodes: &[Vec<String>], edges: &[Edge]) -> Vec<Vec<Vec<String>>> {
    let index: BTreeMap<&Vec<String>, usize> = nodes.iter().enumerate().map(|(i, n)| (n, i)).collect();
    let mut adj = vec![Vec::new(); nodes.len()];
    // Imports only: a `mod x;` declaration contains its child, it does not depend on it (a
    // child's import of its parent is counted as an upward import).
    for e in edges.iter().filter(|e| !e.declaration) {
        adj[index[&e.from]].push(index[&e.to]);
    }
    struct State {
        next: usize,
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        stack: Vec<usize>,
        on_stack: Vec<bool>,
        out: Vec<Vec<usize>>,
    }
    fn visit(v: usize, adj: &[Vec<usize>], s: &mut State) {
        s.index[v] = Some(s.next);
        s.low[v] = s.next;
        s.next += 1;
        s.stack.push(v);
        s.on_stack[v] = true;
        for &w in &adj[v] {
            match s.index[w] {
                None => {
                    visit(w, adj, s);
                    s.low[v] = s.low[v].min(s.low[w]);
                }
                Some(iw) if s.on_stack[w] => s.low[v] = s.low[v].min(iw),
                _ => {}
            }
        }
        if Some(s.low[v]) == s.index[v] {
            let mut scc = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack[w] = false;
                scc.push(w);
                if w == v {
                    break;
                }
            }
            s.out.push(scc);
        }
    }
    let n = nodes.len();
    let mut s = State {
        next: 0,
        index: vec![None; n],
        low: vec![0; n],
        stack: Vec::new(),
        on_stack: vec![false; n],
        out: Vec::new(),
    };
    for v in 0..n {
        if s.index[v].is_none() {
            visit(v, &adj, &mut s);
        }
    }
    s.out
        .into_iter()
        .filter(|c| c.len() > 1)
        .map(|c| c.into_iter().map(|i| nodes[i].clone()).collect())
        .collect()
}

/// Every crate root of the workspace: libraries, binaries, the Python extension, xtask.
fn crate_roots() -> Vec<(String, PathBuf)> {
    let mut roots = Vec::new();
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(root().join("crates"))
        .expect("crates/")
        .map(|e| e.expect("a dir entry").path())
        .filter(|p| p.join("src").is_dir())
        .collect();
    dirs.extend([root().join("python"), root().join("xtask")]);
    dirs.sort();
    for dir in dirs {
        let name = dir.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string();
        let src = dir.join("src");
        for main in ["lib.rs", "main.rs"] {
            if src.join(main).is_file() {
                roots.push((format!("{name} ({main})"), src.join(main)));
            }
        }
        if let Ok(bins) = std::fs::read_dir(src.join("bin")) {
            for bin in bins.map(|e| e.expect("a dir entry").path()) {
                roots.push((
                    format!("{name} (bin/{})", bin.file_name().and_then(|n| n.to_str()).unwrap_or("")),
                    bin,
                ));
            }
        }
    }
    roots.sort();
    roots
}

/// The circles of crates this test found already there and that are not fixed yet (files
/// others were changing when it was written): each is one strongly connected set of files. A
/// circle found must lie inside one of these; one listed and no longer found is reported, to
/// be removed from the list. Every other crate has none.
const KNOWN_CIRCLES: &[&[&str]] = &[];

/// The upward imports (importing file, the ancestor file it imports from) found already there
/// and not fixed yet, as [`KNOWN_CIRCLES`].
const KNOWN_UPWARD: &[(&str, &str)] = &[];

/// The module graph of every crate of the workspace (libraries, the app and its binary, the
/// Python extension, xtask): its files, their `mod` declarations, and their imports (every
/// `use` and every `crate::`/`super::`/`self::` path in code, resolved through re-exports to
/// the file that defines what it names). An import circle is a set of files that import each
/// other round; an upward import is a file importing from its parent or another ancestor (an
/// item defined in the ancestor's own file). The counts are printed (`--nocapture`).
#[test]
fn the_module_graph_has_no_circle_and_no_upward_import() {
    let (mut files, mut declarations, mut imports) = (0, 0, 0);
    let (mut circles_found, mut upward_found) = (Vec::new(), Vec::new());
    for (name, root_file) in crate_roots() {
        let graph = crate_graph(&root_file);
        let edges = graph.edges();
        let nodes: Vec<Vec<String>> = graph.files.keys().cloned().collect();
        let pairs: BTreeSet<(&Vec<String>, &Vec<String>)> =
            edges.iter().filter(|e| !e.declaration).map(|e| (&e.from, &e.to)).collect();
        let found = circles(&nodes, &edges);
        let upward: Vec<&Edge> = edges
            .iter()
            .filter(|e| !e.declaration && e.to.len() < e.from.len() && e.from.starts_with(&e.to))
            .collect();
        let upward_pairs: BTreeSet<(String, String)> =
            upward.iter().map(|e| (graph.display(&e.from), graph.display(&e.to))).collect();
        let mod_count = edges.iter().filter(|e| e.declaration).count();
        println!(
            "{name}: {} files, {mod_count} mod declarations, {} imports between files, {} circles, \
             {} upward imports ({} file pairs)",
            nodes.len(),
            pairs.len(),
            found.len(),
            upward.len(),
            upward_pairs.len()
        );
        for c in &found {
            let mut files: Vec<String> = c.iter().map(|p| graph.display(p)).collect();
            files.sort();
            println!("  circle of {} files: {}", files.len(), files.join(", "));
            circles_found.push(files);
        }
        for e in &upward {
            println!("  upward: {} imports {} from {}", graph.display(&e.from), e.what, graph.display(&e.to));
        }
        upward_found.extend(upward_pairs);
        files += nodes.len();
        declarations += mod_count;
        imports += pairs.len();
    }
    println!(
        "module graph: {files} files, {declarations} mod declarations, {imports} imports between files, {} circles, \
         {} upward imports between file pairs ({} circles and {} pairs known, listed in this test)",
        circles_found.len(),
        upward_found.len(),
        circles_found.iter().filter(|c| known_circle(c)).count(),
        upward_found.iter().filter(|(a, b)| KNOWN_UPWARD.contains(&(a.as_str(), b.as_str()))).count(),
    );
    let new_circles: Vec<String> =
        circles_found.iter().filter(|c| !known_circle(c)).map(|c| c.join(" <-> ")).collect();
    assert!(new_circles.is_empty(), "import circles:\n{}", new_circles.join("\n"));
    let new_upward: Vec<String> = upward_found
        .iter()
        .filter(|(a, b)| !KNOWN_UPWARD.contains(&(a.as_str(), b.as_str())))
        .map(|(a, b)| format!("{a} imports from its ancestor {b}"))
        .collect();
    assert!(new_upward.is_empty(), "upward imports:\n{}", new_upward.join("\n"));
    for known in KNOWN_CIRCLES {
        if !circles_found.iter().any(|c| c.iter().any(|f| known.contains(&f.as_str()))) {
            println!("fixed: the known circle of {} is gone; remove it from KNOWN_CIRCLES", known.join(", "));
        }
    }
    for (a, b) in KNOWN_UPWARD {
        if !upward_found.contains(&(a.to_string(), b.to_string())) {
            println!("fixed: {a} no longer imports from {b}; remove it from KNOWN_UPWARD");
        }
    }
}

/// Whether `circle` (its files, sorted) lies inside one of [`KNOWN_CIRCLES`].
fn known_circle(circle: &[String]) -> bool {
    KNOWN_CIRCLES.iter().any(|known| circle.iter().all(|f| known.contains(&f.as_str())))
}

/// The user commands are leaves: a file of `crates/hamnav/src/commands/` is imported by no
/// module but the dispatcher (`cli.rs`) and `commands/mod.rs`, which declares them; what two
/// commands share sits below them.
#[test]
fn the_commands_are_leaves() {
    let graph = crate_graph(&root().join("crates/hamnav/src/lib.rs"));
    let commands: Vec<&Vec<String>> =
        graph.files.keys().filter(|p| p.len() == 2 && p[0] == "commands").collect();
    assert!(commands.len() >= 10, "{commands:?}");
    let allowed = |from: &[String]| from == ["cli"] || from == ["commands"];
    let mut imports = Vec::new();
    for e in graph.edges() {
        if commands.contains(&&e.to) && !allowed(&e.from) {
            imports.push(format!("{} imports {} ({})", graph.display(&e.from), graph.display(&e.to), e.what));
        }
    }
    assert!(imports.is_empty(), "commands imported by other modules:\n{}", imports.join("\n"));
    // Every subcommand of the command line runs a command of `commands/`.
    let cli = std::fs::read_to_string(root().join("crates/hamnav/src/cli.rs")).expect("cli.rs");
    for c in &commands {
        assert!(cli.contains(&format!("commands::{}::run(args)", c[1])), "cli.rs does not run {}", c[1]);
    }
}

/// Only a binary's `main` ends the process: libraries, commands included, return (an error, or
/// the app's `shared::Exit` with the status to exit with).
#[test]
fn only_binaries_exit() {
    let mut exits = Vec::new();
    for (_, root_file) in crate_roots() {
        let binary = root_file.ends_with("main.rs") || root_file.parent().is_some_and(|p| p.ends_with("bin"));
        let graph = crate_graph(&root_file);
        for (path, file) in &graph.files {
            let code = code_only(&std::fs::read_to_string(file).unwrap_or_default());
            if code.contains("process::exit") && !(binary && path.is_empty()) {
                exits.push(graph.display(path));
            }
        }
    }
    assert!(exits.is_empty(), "process::exit outside a binary's main file: {exits:?}");
}

#[test]
fn the_scanner_reads_use_trees_and_paths_but_not_comments_or_strings() {
    let text = r##"
//! A module doc naming `crate::not_code`.
mod child;
pub mod other;
use std::path::Path;
pub use crate::a::{b, c::{d as e, self}, f::*};
use super::g;
/* a block /* nested */ crate::hidden::x */
fn f() {
    let s = "crate::in_a_string";
    let r = r#"super::in_a_raw_string"#;
    let c = '"';
    crate::h::call(self::child::item());
    let l: &'static str = "x";
}
#[cfg(test)]
mod tests {
    use super::*;
}
"##;
    let scanned = scan_file(text);
    let mods: Vec<&str> = scanned.mods.iter().map(|(_, m)| m.as_str()).collect();
    assert_eq!(mods, ["child", "other"]);
    let named: Vec<(String, Option<String>, Vec<String>)> =
        scanned.named.iter().map(|n| (n.segments.join("::"), n.binds.clone(), n.inline.clone())).collect();
    let s = |x: &str| x.to_string();
    assert_eq!(
        named,
        [
            (s("std::path::Path"), Some(s("Path")), vec![]),
            (s("crate::a::b"), Some(s("b")), vec![]),
            (s("crate::a::c::d"), Some(s("e")), vec![]),
            (s("crate::a::c"), Some(s("c")), vec![]),
            (s("crate::a::f"), None, vec![]),
            (s("super::g"), Some(s("g")), vec![]),
            (s("crate::h::call"), None, vec![]),
            (s("self::child::item"), None, vec![]),
            (s("super"), None, vec![s("tests")]),
        ]
    );
}
