//! The default configurations built into the binary: the repository's `configs/` folder (the
//! paper's scenarios of section 5, the hexarotor URDF, the controller gains of section 4.1, the
//! worlds, training, data generation and evaluation settings), so that an installed `hamnav`
//! runs from any folder.
//!
//! A command that is not given `--config` looks for `configs/<file>` in the working directory
//! and its parents first (a checkout, or copies a user edits; the app's `default_config`);
//! when there is none it uses the built-in file, written once into a folder of the temporary
//! directory named after the content, so that the files' relative paths (`robot =
//! "hexarotor.urdf"`) resolve as in the repository. `hamnav configs --out DIR` writes copies to
//! edit. This module imports nothing of the app.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// `(path relative to configs/, content)` of every built-in file, sorted by path.
pub const FILES: &[(&str, &[u8])] = &[
    ("control-quadrotor.toml", include_bytes!("../../../configs/control-quadrotor.toml")),
    ("control.toml", include_bytes!("../../../configs/control.toml")),
    ("eval.toml", include_bytes!("../../../configs/eval.toml")),
    ("generate-data-quadrotor.toml", include_bytes!("../../../configs/generate-data-quadrotor.toml")),
    ("generate-data.toml", include_bytes!("../../../configs/generate-data.toml")),
    ("governor.toml", include_bytes!("../../../configs/governor.toml")),
    ("hexarotor.urdf", include_bytes!("../../../configs/hexarotor.urdf")),
    ("mapping.toml", include_bytes!("../../../configs/mapping.toml")),
    ("navigate-cluttered.toml", include_bytes!("../../../configs/navigate-cluttered.toml")),
    ("navigate-forest.toml", include_bytes!("../../../configs/navigate-forest.toml")),
    ("quadrotor.urdf", include_bytes!("../../../configs/quadrotor.urdf")),
    ("sweep.toml", include_bytes!("../../../configs/sweep.toml")),
    ("train-paper.toml", include_bytes!("../../../configs/train-paper.toml")),
    ("train-px4.toml", include_bytes!("../../../configs/train-px4.toml")),
    ("train-quadrotor.toml", include_bytes!("../../../configs/train-quadrotor.toml")),
    ("train.toml", include_bytes!("../../../configs/train.toml")),
    ("worlds/cluttered.toml", include_bytes!("../../../configs/worlds/cluttered.toml")),
    ("worlds/example-primitives.toml", include_bytes!("../../../configs/worlds/example-primitives.toml")),
    ("worlds/forest.toml", include_bytes!("../../../configs/worlds/forest.toml")),
    ("worlds/meshes/pyramid.obj", include_bytes!("../../../configs/worlds/meshes/pyramid.obj")),
    ("worlds/meshes/pyramid.stl", include_bytes!("../../../configs/worlds/meshes/pyramid.stl")),
];

/// The built-in text of `name` (a path relative to `configs/`, e.g. "train.toml").
pub fn file(name: &str) -> Option<&'static [u8]> {
    FILES.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

fn content_hash() -> u64 {
    // FNV-1a over names and contents: the folder changes whenever a file does.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for (name, text) in FILES {
        for b in name.bytes().chain(text.iter().copied()) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Writes every built-in file under `dir` (creating folders); a file that already holds the
/// same bytes is left alone. With `overwrite` false, a file that differs is an error, so a
/// user's edits are never replaced. Each file is written under a temporary name and renamed,
/// so a reader never sees half a file. Returns the paths written, sorted.
pub fn write_all(dir: &Path, overwrite: bool) -> Result<Vec<PathBuf>> {
    if !overwrite {
        let differing: Vec<String> = FILES
            .iter()
            .filter(|(name, text)| std::fs::read(dir.join(name)).is_ok_and(|t| t != *text))
            .map(|(name, _)| dir.join(name).display().to_string())
            .collect();
        if !differing.is_empty() {
            bail!(
                "{} file(s) already there differ from the built-in defaults and would be replaced \
                 (pass --force to overwrite them): {}",
                differing.len(),
                differing.join(", ")
            );
        }
    }
    let mut written = Vec::new();
    for (name, text) in FILES {
        let path = dir.join(name);
        if std::fs::read(&path).is_ok_and(|t| t == *text) {
            continue;
        }
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
        }
        let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
        std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &path)
            .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
        written.push(path);
    }
    Ok(written)
}

/// The folder holding the built-in configurations, written on first use into the temporary
/// directory (one folder per hamnav version and content).
pub fn dir() -> Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!(
        "hamnav-configs-{}-{:016x}",
        env!("CARGO_PKG_VERSION"),
        content_hash()
    ));
    write_all(&dir, true)
        .with_context(|| format!("writing the built-in configurations into {}", dir.display()))?;
    Ok(dir)
}
