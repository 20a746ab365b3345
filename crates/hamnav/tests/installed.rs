//! The `hamnav` binary outside a checkout: built-in configurations, `hamnav configs`, `--set`
//! and the documented exit codes, run from an empty folder with no `configs/` above it.

use std::path::{Path, PathBuf};
use std::process::Command;

fn hamnav() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hamnav"))
}

/// An empty folder in the temporary directory (no `configs/` in it or its parents, unless the
/// temporary directory sits inside a checkout, which the test refuses).
fn empty_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hamnav-installed-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    assert!(
        dir.ancestors().all(|a| !a.join("configs/train.toml").exists()),
        "the temporary directory {} has a configs/ above it",
        dir.display()
    );
    dir
}

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(rel)
}

#[test]
fn configs_writes_the_repository_files_and_never_overwrites_edits() {
    let dir = empty_dir("configs");
    let out = hamnav().current_dir(&dir).args(["configs", "--out", "configs"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Every built-in file is the repository's, byte for byte, and every repository config is built in.
    for (name, bytes) in hamnav_runs::BUILTIN_FILES {
        assert_eq!(&std::fs::read(dir.join("configs").join(name)).unwrap(), bytes, "{name}");
        assert_eq!(&std::fs::read(repo("configs").join(name)).unwrap(), bytes, "{name}");
    }
    let mut in_repo = Vec::new();
    let mut stack = vec![repo("configs")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                in_repo.push(p.strip_prefix(repo("configs")).unwrap().to_string_lossy().replace('\\', "/"));
            }
        }
    }
    in_repo.sort();
    let built_in: Vec<String> = hamnav_runs::BUILTIN_FILES.iter().map(|(n, _)| n.to_string()).collect();
    assert_eq!(in_repo, built_in, "configs/ and hamnav_runs::BUILTIN_FILES differ");

    // An edited copy is kept unless --force.
    let edited = dir.join("configs/train.toml");
    std::fs::write(&edited, "seed = 7\n").unwrap();
    let out = hamnav().current_dir(&dir).args(["configs", "--out", "configs"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("train.toml") && err.contains("--force"), "{err}");
    assert_eq!(std::fs::read_to_string(&edited).unwrap(), "seed = 7\n");
    let out = hamnav().current_dir(&dir).args(["configs", "--out", "configs", "--force"]).output().unwrap();
    assert!(out.status.success());
    assert_eq!(std::fs::read(&edited).unwrap(), hamnav_runs::builtin_file("train.toml").unwrap());

    let out = hamnav().args(["configs", "--show", "navigate-forest.toml"]).output().unwrap();
    assert_eq!(out.stdout, hamnav_runs::builtin_file("navigate-forest.toml").unwrap());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_empty_folder_runs_on_the_built_in_defaults_with_set_overrides() {
    let dir = empty_dir("generate");
    // Two short flights instead of 18: the built-in generate-data.toml with overrides.
    let out = hamnav()
        .current_dir(&dir)
        .args(["generate-data", "--out", "data", "--set", "flights=2", "--set", "train_windows_per_flight=2"])
        .args(["--set", "test_windows_per_flight=2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("using the built-in generate-data.toml"), "{err}");
    let data = hamnav_hamiltonian::Dataset::read(dir.join("data/hexarotor-train.mcap")).unwrap();
    assert_eq!(data.windows.len(), 2 * 2, "the overrides were not applied");

    // A misspelt key is refused by the configuration's own check, naming file and field.
    let out = hamnav()
        .current_dir(&dir)
        .args(["generate-data", "--out", "x", "--set", "flihgts=2"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("generate-data.toml") && err.contains("flihgts"), "{err}");
    assert!(!dir.join("x").exists());
    // A malformed --set is a command-line error.
    let out = hamnav().current_dir(&dir).args(["train", "--set", "no-equals-sign"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn help_documents_the_exit_codes() {
    let out = hamnav().arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for code in ["0 ", "1 ", "2 ", "3 ", "130 "] {
        assert!(help.contains(&format!("\n  {code}")), "exit code {code} missing from --help:\n{help}");
    }
    let readme = std::fs::read_to_string(repo("README.md")).unwrap();
    for code in ["`0`", "`1`", "`2`", "`3`", "`130`"] {
        assert!(readme.contains(code), "exit code {code} missing from the README");
    }
}
