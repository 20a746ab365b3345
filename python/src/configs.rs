//! The shipped configurations (`configs/` of the repository, embedded in the extension): the
//! paper's two scenarios, the hexarotor URDF, the controller gains, the worlds, the default
//! training and data-generation settings. They are written once into a folder of the temporary
//! directory named after their content, so that their relative paths (`robot =
//! "hexarotor.urdf"`) resolve as in the repository.

use std::path::{Path, PathBuf};

use pyo3::prelude::*;

use crate::convert::err;

/// `(relative path, content)` of every embedded file.
pub const FILES: [(&str, &str); 9] = [
    ("navigate-forest.toml", include_str!("../../configs/navigate-forest.toml")),
    ("navigate-cluttered.toml", include_str!("../../configs/navigate-cluttered.toml")),
    ("hexarotor.urdf", include_str!("../../configs/hexarotor.urdf")),
    ("control.toml", include_str!("../../configs/control.toml")),
    ("train.toml", include_str!("../../configs/train.toml")),
    ("generate-data.toml", include_str!("../../configs/generate-data.toml")),
    ("governor.toml", include_str!("../../configs/governor.toml")),
    ("worlds/forest.toml", include_str!("../../configs/worlds/forest.toml")),
    ("worlds/cluttered.toml", include_str!("../../configs/worlds/cluttered.toml")),
];

fn content_hash() -> u64 {
    // FNV-1a over names and contents: the folder changes whenever a file does.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for (name, text) in FILES {
        for b in name.bytes().chain(text.bytes()) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

fn write_all(dir: &Path) -> std::io::Result<()> {
    for (name, text) in FILES {
        let path = dir.join(name);
        if std::fs::read_to_string(&path).is_ok_and(|t| t == text) {
            continue;
        }
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        // Written under a temporary name and renamed: another process may read it meanwhile.
        let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
        std::fs::write(&tmp, text)?;
        std::fs::rename(&tmp, &path)?;
    }
    Ok(())
}

/// The folder holding the shipped configurations (written on first use).
pub fn config_dir() -> PyResult<PathBuf> {
    let dir = std::env::temp_dir().join(format!(
        "hamnav-configs-{}-{:016x}",
        env!("CARGO_PKG_VERSION"),
        content_hash()
    ));
    write_all(&dir)
        .map_err(|e| err(format!("cannot write the shipped configurations into {}: {e}", dir.display())))?;
    Ok(dir)
}

/// The folder holding the shipped configurations (the repository's `configs/`): the scenarios
/// `navigate-forest.toml` and `navigate-cluttered.toml`, `hexarotor.urdf`, `control.toml`,
/// `train.toml`, `generate-data.toml` and `worlds/`.
#[pyfunction]
#[pyo3(name = "config_dir")]
pub fn py_config_dir() -> PyResult<PathBuf> {
    config_dir()
}

/// The text of a shipped configuration file (e.g. "train.toml", "navigate-forest.toml").
#[pyfunction]
pub fn config_text(name: &str) -> PyResult<String> {
    FILES.iter().find(|(n, _)| *n == name).map(|(_, t)| (*t).to_string()).ok_or_else(|| {
        let names: Vec<&str> = FILES.iter().map(|(n, _)| *n).collect();
        pyo3::exceptions::PyValueError::new_err(format!(
            "no shipped configuration {name:?}; there are {names:?}"
        ))
    })
}
