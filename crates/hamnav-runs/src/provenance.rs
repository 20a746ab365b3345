//! What made a run folder: every command that writes one (`navigate`, `train`,
//! `generate-data`, `experiment`, `eval`) writes `provenance.json` (schema
//! [`PROVENANCE_SCHEMA`], documented in `docs/architecture.md`, *Run folders*) and the resolved
//! configuration it ran, every default filled in, as TOML (`config.resolved.toml`, or the
//! command's own copy that `config_file` names). The record holds the hamnav version and the
//! git commit the binary was built from (with a dirty flag; `build.rs`), the command line, the
//! seeds found in the resolved configuration, and the SHA-256 of every input file (datasets,
//! checkpoints, the URDF), with the content hash of a dataset (`hamnav_hamiltonian::dataset_hash`)
//! where there is one. Nothing here is part of the method: it only says what produced a result.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::Serialize;
use sha2::{Digest, Sha256};

/// The `schema` field of `provenance.json`: bumped when a field changes meaning or goes away.
pub const PROVENANCE_SCHEMA: &str = "hamnav.provenance/1";
/// The record's file name in a run folder.
pub const PROVENANCE_FILE: &str = "provenance.json";
/// The resolved configuration's file name, for commands without a copy of their own.
pub const RESOLVED_CONFIG_FILE: &str = "config.resolved.toml";

/// The code a binary was built from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct CodeVersion {
    /// The `hamnav` crate's version.
    pub hamnav_version: &'static str,
    /// `git rev-parse HEAD` at build time, or "unknown" outside a git checkout.
    pub git_commit: &'static str,
    /// Whether tracked files differed from `git_commit` at build time (`None`: unknown).
    pub git_dirty: Option<bool>,
}

/// The version of this build.
pub fn code_version() -> CodeVersion {
    CodeVersion {
        hamnav_version: env!("CARGO_PKG_VERSION"),
        git_commit: env!("HAMNAV_GIT_COMMIT"),
        git_dirty: match env!("HAMNAV_GIT_DIRTY") {
            "true" => Some(true),
            "false" => Some(false),
            _ => None,
        },
    }
}

/// One input file of a run, hashed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct InputFile {
    /// What it is to the run: `train_data`, `test_data`, `checkpoint`, `model`, `robot`, ...
    pub role: String,
    /// The path as given (resolved against the config file where relative).
    pub path: PathBuf,
    /// SHA-256 of the file's bytes, lowercase hex.
    pub sha256: String,
    /// Its size, bytes.
    pub bytes: u64,
    /// The content hash of a dataset (`hamnav_hamiltonian::dataset_hash`: the flights, not the
    /// file's bytes), when the input is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dataset_hash: Option<String>,
}

/// SHA-256 of a file's bytes (lowercase hex) and its size.
pub fn sha256_file(path: &Path) -> Result<(String, u64)> {
    let mut file = std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut total = 0u64;
    loop {
        let n = file.read(&mut buf).with_context(|| format!("cannot read {}", path.display()))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
        total += n as u64;
    }
    Ok((hasher.finalize().iter().map(|b| format!("{b:02x}")).collect(), total))
}

impl InputFile {
    /// Hashes `path` for the record.
    pub fn hash(role: &str, path: &Path) -> Result<Self> {
        let (sha256, bytes) = sha256_file(path)?;
        Ok(Self { role: role.to_string(), path: path.to_path_buf(), sha256, bytes, dataset_hash: None })
    }

    /// With the dataset's content hash.
    pub fn with_dataset_hash(mut self, hash: String) -> Self {
        self.dataset_hash = Some(hash);
        self
    }
}

/// `provenance.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Provenance {
    /// [`PROVENANCE_SCHEMA`].
    pub schema: &'static str,
    /// The command: `navigate`, `train`, `generate-data`, `experiment learned-control`, `eval`.
    pub command: String,
    /// The code version.
    pub code: CodeVersion,
    /// The process's command line.
    pub argv: Vec<String>,
    /// When the record was written, seconds since the Unix epoch.
    pub written_unix_s: u64,
    /// The resolved configuration's file, in the run folder.
    pub config_file: String,
    /// The configuration files read (before defaults), if any.
    pub config_sources: Vec<PathBuf>,
    /// Every seed of the resolved configuration, by its dotted TOML path (a key named `seed` or
    /// ending in `_seed`), plus seeds given on the command line.
    pub seeds: BTreeMap<String, i64>,
    /// The input files, hashed.
    pub inputs: Vec<InputFile>,
    /// Output files hashed when the run finished (e.g. a training run's final checkpoint, the
    /// datasets `generate-data` wrote); empty while it runs and for commands that list none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub outputs: Vec<InputFile>,
}

/// Every integer whose key is `seed` or ends in `_seed`, by dotted path (array items by index).
pub fn seeds_of(config: &toml::Value) -> BTreeMap<String, i64> {
    fn walk(v: &toml::Value, path: &str, out: &mut BTreeMap<String, i64>) {
        match v {
            toml::Value::Table(t) => {
                for (k, x) in t {
                    let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                    if let (true, Some(i)) = (k == "seed" || k.ends_with("_seed"), x.as_integer()) {
                        out.insert(p.clone(), i);
                    }
                    walk(x, &p, out);
                }
            }
            toml::Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    walk(x, &format!("{path}[{i}]"), out);
                }
            }
            _ => {}
        }
    }
    let mut out = BTreeMap::new();
    walk(config, "", &mut out);
    out
}

impl Provenance {
    /// A record for `command` run with the resolved `config` (serialized to find its seeds).
    pub fn new<C: Serialize>(command: &str, config: &C, config_file: &str) -> Result<Self> {
        let value = toml::Value::try_from(config).context("serializing the resolved configuration")?;
        Ok(Self {
            schema: PROVENANCE_SCHEMA,
            command: command.to_string(),
            code: code_version(),
            argv: std::env::args().collect(),
            written_unix_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
            config_file: config_file.to_string(),
            config_sources: Vec::new(),
            seeds: seeds_of(&value),
            inputs: Vec::new(),
            outputs: Vec::new(),
        })
    }

    /// Adds a configuration file that was read.
    pub fn source(mut self, path: &Path) -> Self {
        self.config_sources.push(path.to_path_buf());
        self
    }

    /// Adds a seed given outside the configuration (e.g. on the command line).
    pub fn seed(mut self, name: &str, seed: i64) -> Self {
        self.seeds.insert(name.to_string(), seed);
        self
    }

    /// Adds a hashed input.
    pub fn input(mut self, input: InputFile) -> Self {
        self.inputs.push(input);
        self
    }

    /// Hashes and adds an input file.
    pub fn input_file(self, role: &str, path: &Path) -> Result<Self> {
        Ok(self.input(InputFile::hash(role, path)?))
    }

    /// Adds a hashed output.
    pub fn output(mut self, output: InputFile) -> Self {
        self.outputs.push(output);
        self
    }

    /// Writes `provenance.json` into `dir` (atomically).
    pub fn write(&self, dir: &Path) -> Result<PathBuf> {
        let path = dir.join(PROVENANCE_FILE);
        self.write_as(&path)?;
        Ok(path)
    }

    /// Writes the record to `path` (atomically).
    pub fn write_as(&self, path: &Path) -> Result<()> {
        write_atomic(path, &serde_json::to_vec_pretty(self)?)
    }
}

/// The files of a training run's committed checkpoint, hashed: `checkpoint.json` (with the
/// `dataset_hash` it records, the data the model was trained on) and the model's tensors.
/// `run` is the run folder or its `checkpoint.json`.
pub fn checkpoint_files(run: &Path) -> Result<Vec<InputFile>> {
    let json_path =
        if run.is_dir() { run.join(hamnav_hamiltonian::CHECKPOINT_JSON) } else { run.to_path_buf() };
    let dir = json_path.parent().unwrap_or(Path::new("."));
    let text = std::fs::read_to_string(&json_path)
        .with_context(|| format!("cannot read {}", json_path.display()))?;
    let meta: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", json_path.display()))?;
    let mut checkpoint = InputFile::hash("checkpoint", &json_path)?;
    checkpoint.dataset_hash = meta["dataset_hash"].as_str().map(str::to_string);
    // Format 2 keeps the tensors in the folder `files` names, format 1 beside the JSON.
    let tensors = match meta["files"].as_str() {
        Some(folder) => dir.join(folder),
        None => dir.to_path_buf(),
    };
    let model = InputFile::hash("model", &tensors.join(hamnav_hamiltonian::MODEL_SAFETENSORS))?;
    Ok(vec![checkpoint, model])
}

/// Writes the resolved configuration as TOML into `dir/name` (atomically), with a header
/// naming the command and the code version.
pub fn write_resolved_config<C: Serialize>(
    dir: &Path,
    name: &str,
    command: &str,
    config: &C,
) -> Result<PathBuf> {
    let v = code_version();
    let mut text = format!(
        "# The configuration `hamnav {command}` ran, every default filled in (hamnav {}, git {}{}).\n",
        v.hamnav_version,
        v.git_commit,
        if v.git_dirty == Some(true) { ", dirty" } else { "" }
    );
    text.push_str(&toml::to_string(config).context("serializing the resolved configuration")?);
    let path = dir.join(name);
    write_atomic(&path, text.as_bytes())?;
    Ok(path)
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    let tmp = path.with_file_name(name);
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_matches_the_standard_vectors() {
        let dir = std::env::temp_dir().join(format!("hamnav-provenance-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (text, hex) in [
            ("", "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"),
            ("abc", "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"),
        ] {
            let p = dir.join("f");
            std::fs::write(&p, text).unwrap();
            assert_eq!(sha256_file(&p).unwrap(), (hex.to_string(), text.len() as u64));
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn seeds_are_found_by_their_dotted_paths() {
        let v: toml::Value = toml::from_str(
            "seed = 1\n[world]\nseed = 2\n[lidar]\nnoise_seed = 3\nname = \"x\"\n[[families]]\nseed = 4\n",
        )
        .unwrap();
        let s = seeds_of(&v);
        assert_eq!(s.len(), 4);
        assert_eq!((s["seed"], s["world.seed"], s["lidar.noise_seed"], s["families[0].seed"]), (1, 2, 3, 4));
    }

    #[test]
    fn the_code_version_is_recorded() {
        let v = code_version();
        assert_eq!(v.hamnav_version, env!("CARGO_PKG_VERSION"));
        assert!(
            v.git_commit == "unknown"
                || (v.git_commit.len() == 40 && v.git_commit.chars().all(|c| c.is_ascii_hexdigit()))
        );
    }
}
