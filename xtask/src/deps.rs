//! `cargo xtask check-deps`: every declared dependency is used.
//!
//! For each workspace member, every `[dependencies]` entry must be named in the crate's
//! `src/` (as `name::`, `use name`, `name!` or `extern crate name`, with `-` read as `_`), and
//! every `[dev-dependencies]` entry in `src/`, `tests/`, `benches/` or `examples/`. Every
//! `[workspace.dependencies]` entry must be used by some member. A dependency that is declared
//! only to set features of another (no code names it) is listed in the crate's
//! `[package.metadata.check-deps] ignored = [...]` with a comment saying why.
//!
//! The check reads the manifests line by line (the workspace's own, simple TOML), so xtask
//! stays free of dependencies.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// The dependency names of each `[section]` of a manifest.
#[derive(Debug, Default)]
struct Manifest {
    name: String,
    normal: Vec<String>,
    dev: Vec<String>,
    build: Vec<String>,
    workspace: Vec<String>,
    members: Vec<String>,
    ignored: Vec<String>,
}

fn parse(text: &str) -> Manifest {
    let mut m = Manifest::default();
    let mut section = String::new();
    let mut in_members = false;
    for raw in text.lines() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if in_members {
            for part in line.split(',') {
                let p = part.trim().trim_matches(|c| c == '"' || c == ']' || c == '[').trim();
                if !p.is_empty() {
                    m.members.push(p.to_string());
                }
            }
            if line.contains(']') {
                in_members = false;
            }
            continue;
        }
        if line.starts_with('[') {
            section = line.trim_matches(|c| c == '[' || c == ']').to_string();
            continue;
        }
        let Some((key, value)) = line.split_once('=') else { continue };
        let key = key.trim();
        // `name.workspace = true` and `name = ...` both declare `name`.
        let dep = key.split('.').next().unwrap_or(key).trim().to_string();
        // A renamed dependency is named in code by its key, which is what we want.
        match section.as_str() {
            "package" if key == "name" => m.name = value.trim().trim_matches('"').to_string(),
            "workspace" if key == "members" => {
                in_members = !value.contains(']');
                for part in value.split(',') {
                    let p = part.trim().trim_matches(|c| c == '"' || c == ']' || c == '[').trim();
                    if !p.is_empty() {
                        m.members.push(p.to_string());
                    }
                }
            }
            "dependencies" => m.normal.push(dep),
            "dev-dependencies" => m.dev.push(dep),
            "build-dependencies" => m.build.push(dep),
            "workspace.dependencies" => m.workspace.push(dep),
            "package.metadata.check-deps" if key == "ignored" => {
                m.ignored = value
                    .trim()
                    .trim_matches(|c| c == '[' || c == ']')
                    .split(',')
                    .map(|s| s.trim().trim_matches('"').to_string())
                    .filter(|s| !s.is_empty())
                    .collect();
            }
            _ => {}
        }
    }
    m
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let mut entries: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

fn names_crate(source: &str, ident: &str) -> bool {
    let bytes = source.as_bytes();
    let mut start = 0;
    while let Some(i) = source[start..].find(ident) {
        let at = start + i;
        let end = at + ident.len();
        start = end;
        let before_ok = at == 0 || !(bytes[at - 1].is_ascii_alphanumeric() || bytes[at - 1] == b'_');
        if !before_ok {
            continue;
        }
        let rest = &source[end..];
        if rest.starts_with("::") || rest.starts_with('!') {
            return true;
        }
        let line_start = source[..at].rfind('\n').map_or(0, |n| n + 1);
        let prefix = source[line_start..at].trim();
        if prefix.ends_with("use") || prefix.ends_with("extern crate") {
            return true;
        }
    }
    false
}

fn used_in(crate_dir: &Path, dirs: &[&str], dep: &str) -> bool {
    let ident = dep.replace('-', "_");
    let mut files = Vec::new();
    for d in dirs {
        rust_files(&crate_dir.join(d), &mut files);
    }
    files.iter().any(|f| std::fs::read_to_string(f).is_ok_and(|s| names_crate(&s, &ident)))
}

/// Runs the check from the workspace root; returns the problems found (empty: all used).
pub fn check(root: &Path) -> Result<Vec<String>> {
    let read = |p: &Path| std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()));
    let workspace = parse(&read(&root.join("Cargo.toml"))?);
    if workspace.members.is_empty() {
        bail!("{}: no [workspace] members found", root.join("Cargo.toml").display());
    }
    let mut problems = Vec::new();
    let mut used_by_members = BTreeSet::new();
    for member in &workspace.members {
        let dir = root.join(member);
        let manifest_path = dir.join("Cargo.toml");
        let m = parse(&read(&manifest_path)?);
        let ignored: BTreeSet<&str> = m.ignored.iter().map(String::as_str).collect();
        let mut check_list = |deps: &[String], dirs: &[&str], kind: &str| {
            for dep in deps {
                used_by_members.insert(dep.clone());
                if *dep == m.name || ignored.contains(dep.as_str()) {
                    continue;
                }
                if !used_in(&dir, dirs, dep) {
                    problems.push(format!(
                        "{}: {kind} `{dep}` is declared but no code in {} names it",
                        manifest_path.display(),
                        dirs.join(", ")
                    ));
                }
            }
        };
        check_list(&m.normal, &["src"], "dependency");
        check_list(&m.build, &["build.rs"], "build-dependency");
        check_list(&m.dev, &["src", "tests", "benches", "examples"], "dev-dependency");
    }
    for dep in &workspace.workspace {
        if !used_by_members.contains(dep) {
            problems.push(format!(
                "{}: [workspace.dependencies] `{dep}` is used by no member",
                root.join("Cargo.toml").display()
            ));
        }
    }
    Ok(problems)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_forms_the_workspace_uses() {
        let m = parse(
            "[package]\nname = \"a-b\"\n[dependencies]\nfoo.workspace = true\nbar-baz = { version = \"1\" } # x\n\
             [dev-dependencies]\nqux = \"1\"\n[package.metadata.check-deps]\nignored = [\"bar-baz\"]\n\
             [workspace]\nmembers = [\n  \"crates/x\",\n  \"y\",\n]\n[workspace.dependencies]\nz = \"1\"\n",
        );
        assert_eq!(m.name, "a-b");
        assert_eq!(m.normal, ["foo", "bar-baz"]);
        assert_eq!(m.dev, ["qux"]);
        assert_eq!(m.ignored, ["bar-baz"]);
        assert_eq!(m.members, ["crates/x", "y"]);
        assert_eq!(m.workspace, ["z"]);
    }

    #[test]
    fn finds_a_crate_named_in_code_only() {
        assert!(names_crate("use rand::Rng;", "rand"));
        assert!(names_crate("let x = faer::Mat::zeros(1, 1);", "faer"));
        assert!(names_crate("    use serde_json;\n", "serde_json"));
        assert!(!names_crate("let rand_chacha = 1; // rand", "rand"));
        assert!(!names_crate("operand::x", "rand"));
    }

    #[test]
    fn the_workspace_declares_only_used_dependencies() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let problems = check(&root).unwrap();
        assert!(problems.is_empty(), "{}", problems.join("\n"));
    }
}
