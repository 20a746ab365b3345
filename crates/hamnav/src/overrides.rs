//! `--set section.key=value`: override any field of a command's configuration file from the
//! command line, without editing the file (`hamnav navigate --set governor.k_g=2 --set
//! rates.control_hz=240`).
//!
//! The value is read as a TOML value (`2`, `0.5`, `true`, `[1.0, 2.0]`, `"text"`, `{ a = 1 }`);
//! a bare word that is not TOML (`--set world.kind=file`) is taken as a string. The override is
//! applied to the file's TOML before it is parsed, so a misspelt key or a wrong type is reported
//! by the configuration's own checks, naming the file and field. Overrides apply in order.

use std::path::Path;

use anyhow::{Context, Result, bail};

/// One `--set KEY=VALUE`.
#[derive(Clone, Debug, PartialEq)]
pub struct Override {
    /// The dotted path of the field, e.g. `["governor", "k_g"]`.
    pub key: Vec<String>,
    /// Its new value.
    pub value: toml::Value,
}

impl std::fmt::Display for Override {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}={}", self.key.join("."), self.value)
    }
}

/// Parses `section.key=value`.
pub fn parse(text: &str) -> Result<Override> {
    let Some((key, value)) = text.split_once('=') else {
        bail!("--set {text}: expected SECTION.KEY=VALUE (e.g. --set governor.k_g=2)");
    };
    let key: Vec<String> = key.trim().split('.').map(|k| k.trim().to_string()).collect();
    if key
        .iter()
        .any(|k| k.is_empty() || !k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-'))
    {
        bail!(
            "--set {text}: the key must be dotted names of letters, digits, `_` or `-` (e.g. rates.control_hz)"
        );
    }
    let value = value.trim();
    let parsed = toml::from_str::<toml::Table>(&format!("v = {value}")).ok().and_then(|mut t| t.remove("v"));
    let value = match parsed {
        Some(v) => v,
        None if !value.is_empty() && !value.contains(['"', '\'', '[', ']', '{', '}', '=']) => {
            toml::Value::String(value.to_string())
        }
        None => {
            bail!("--set {text}: `{value}` is not a TOML value (quote strings: --set name='\"forest 2\"')")
        }
    };
    Ok(Override { key, value })
}

/// Applies `overrides` to the TOML `text` of `file` and returns the new text.
pub fn apply(text: &str, file: &Path, overrides: &[Override]) -> Result<String> {
    if overrides.is_empty() {
        return Ok(text.to_string());
    }
    let mut table: toml::Table =
        toml::from_str(text).with_context(|| format!("{}: not valid TOML", file.display()))?;
    for o in overrides {
        let mut node = &mut table;
        let (last, parents) = o.key.split_last().context("empty --set key")?;
        for (i, k) in parents.iter().enumerate() {
            let entry = node.entry(k.clone()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
            node = match entry {
                toml::Value::Table(t) => t,
                other => bail!(
                    "--set {o}: `{}` in {} holds a value ({}), not a section",
                    o.key[..=i].join("."),
                    file.display(),
                    other.type_str()
                ),
            };
        }
        node.insert(last.clone(), o.value.clone());
    }
    toml::to_string(&table)
        .with_context(|| format!("{}: cannot write the overridden configuration", file.display()))
}

/// The `--set` option of the commands that read a configuration file (generate-data, train,
/// navigate, eval): flatten it into their `Args`.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct SetArgs {
    /// Override a field of the configuration file, e.g. `--set governor.k_g=2 --set
    /// rates.control_hz=240` (a TOML value; a bare word is a string); repeatable, applied in order.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE", value_parser = parse_arg)]
    pub set: Vec<Override>,
}

fn parse_arg(text: &str) -> Result<Override, String> {
    parse(text).map_err(|e| format!("{e:#}"))
}

impl SetArgs {
    /// Reads the configuration `file` with these overrides applied.
    pub fn read(&self, file: &Path) -> Result<String> {
        read(file, &self.set)
    }
}

/// Reads the configuration `file` with `overrides` applied.
pub fn read(file: &Path, overrides: &[Override]) -> Result<String> {
    let text = std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    apply(&text, file, overrides)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_toml_or_bare_strings() {
        let o = parse("governor.k_g=2").unwrap();
        assert_eq!(o.key, ["governor", "k_g"]);
        assert_eq!(o.value, toml::Value::Integer(2));
        assert_eq!(parse("a=0.5").unwrap().value, toml::Value::Float(0.5));
        assert_eq!(parse("world.kind=file").unwrap().value, toml::Value::String("file".into()));
        assert_eq!(parse("name=\"a b\"").unwrap().value, toml::Value::String("a b".into()));
        assert!(matches!(parse("p=[1.0, 2.0]").unwrap().value, toml::Value::Array(a) if a.len() == 2));
        for bad in ["nokey", "=1", "a..b=1", "a=[1,", "a b=1"] {
            assert!(parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn overrides_replace_add_and_refuse_non_sections() {
        let text = "seed = 1\n[rates]\ncontrol_hz = 120.0\n";
        let file = Path::new("x.toml");
        let out = apply(
            text,
            file,
            &[parse("rates.control_hz=240.0").unwrap(), parse("map.voxel_size_m=0.1").unwrap()],
        )
        .unwrap();
        let t: toml::Table = toml::from_str(&out).unwrap();
        assert_eq!(t["rates"]["control_hz"].as_float(), Some(240.0));
        assert_eq!(t["map"]["voxel_size_m"].as_float(), Some(0.1));
        assert_eq!(t["seed"].as_integer(), Some(1));
        let err = apply(text, file, &[parse("seed.x=1").unwrap()]).unwrap_err().to_string();
        assert!(err.contains("`seed` in x.toml holds a value (integer), not a section"), "{err}");
    }
}
