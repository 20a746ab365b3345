//! Records the code version a binary was built from, for every run folder's
//! `provenance.json`: `HAMNAV_GIT_COMMIT` (`git rev-parse HEAD`, or "unknown" outside a git
//! checkout, e.g. a crates.io package) and `HAMNAV_GIT_DIRTY` ("true" when tracked files
//! differed from that commit at build time, "false", or "unknown").

use std::path::Path;
use std::process::Command;

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git").arg("-C").arg(dir).args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let manifest = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".into());
    let dir = Path::new(&manifest);
    let commit = git(dir, &["rev-parse", "HEAD"]).filter(|c| c.len() == 40);
    let dirty = commit.as_ref().and_then(|_| {
        git(dir, &["status", "--porcelain", "--untracked-files=no"]).map(|s| (!s.is_empty()).to_string())
    });
    println!("cargo:rustc-env=HAMNAV_GIT_COMMIT={}", commit.as_deref().unwrap_or("unknown"));
    println!("cargo:rustc-env=HAMNAV_GIT_DIRTY={}", dirty.as_deref().unwrap_or("unknown"));
    // Re-run when the commit moves (HEAD, the branch it names, packed refs, the index) or a
    // source or config of the workspace changes (the dirty flag).
    for rel in ["HEAD", "index", "packed-refs"] {
        if let Some(p) = git(dir, &["rev-parse", "--git-path", rel]) {
            println!("cargo:rerun-if-changed={}", dir.join(p).display());
        }
    }
    if let Some(branch) = git(dir, &["symbolic-ref", "-q", "HEAD"])
        && let Some(p) = git(dir, &["rev-parse", "--git-path", &branch])
    {
        println!("cargo:rerun-if-changed={}", dir.join(p).display());
    }
    let root = dir.join("../..");
    if root.join("Cargo.toml").is_file() && commit.is_some() {
        for rel in ["Cargo.toml", "Cargo.lock", "configs", "xtask/src"] {
            println!("cargo:rerun-if-changed={}", root.join(rel).display());
        }
        if let Ok(entries) = std::fs::read_dir(root.join("crates")) {
            for e in entries.flatten() {
                println!("cargo:rerun-if-changed={}", e.path().join("src").display());
            }
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
