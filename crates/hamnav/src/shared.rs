//! What the commands share, under all of them: the Ctrl-C flag their long loops poll, the exit
//! codes and the [`Exit`] a command returns instead of exiting (the binary's `main` alone
//! exits), the range check of numbers given on the command line, and where a default
//! configuration file is found (`configs/` in the working directory or a parent, else the
//! built-in copy of [`hamnav_runs::BUILTIN_FILES`]). It imports nothing of the app but the built-in files.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::{Result, bail};

/// The exit codes of every command (`hamnav --help`, also in the README).
pub const EXIT_CODES: &str = "Exit codes:
  0    success (navigate: the goal was reached)
  1    error: bad input (the message names the file, field and value) or a failed step
  2    bad command line (unknown option, missing value)
  3    navigate: the flight ended without reaching the goal (collision, timeout, no path, ...);
       its outputs are written and summary.json says why
  130  interrupted (Ctrl-C): long commands stop at a safe point and keep their checkpoints";

/// The exit status of a flight that ended without reaching the goal.
pub const NOT_REACHED_EXIT_CODE: u8 = 3;

/// The exit status of a command stopped by Ctrl-C (128 + SIGINT, as shells report it).
pub const INTERRUPTED_EXIT_CODE: u8 = 130;

/// How a command ends when it is neither a success nor an error (exit status 1): the status
/// the binary exits with and the line it prints on stderr first (none when empty). Commands
/// return it as their error, through any `context`; `main` finds it and exits with `code`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct Exit {
    /// The exit status.
    pub code: u8,
    /// What to print on stderr (nothing when empty).
    pub message: String,
}

impl Exit {
    /// A command stopped by Ctrl-C ([`INTERRUPTED_EXIT_CODE`]), saying so.
    pub fn interrupted(message: impl std::fmt::Display) -> Self {
        Self { code: INTERRUPTED_EXIT_CODE, message: message.to_string() }
    }

    /// A flight that did not reach its goal ([`NOT_REACHED_EXIT_CODE`]).
    pub fn not_reached(message: impl std::fmt::Display) -> Self {
        Self { code: NOT_REACHED_EXIT_CODE, message: message.to_string() }
    }

    /// The [`Exit`] inside `error` (under any context), if it carries one.
    pub fn of(error: &anyhow::Error) -> Option<&Self> {
        error.downcast_ref::<Self>()
    }
}

static STOP: AtomicBool = AtomicBool::new(false);

/// The Ctrl-C flag the long loops of every long command poll (`train`, `generate-data`,
/// `navigate`, `eval`, `bench`, `experiment`). The binary's `main` makes Ctrl-C set it for
/// those commands; library callers that install no handler keep Ctrl-C's default effect.
pub fn stop_flag() -> &'static AtomicBool {
    &STOP
}

/// Checks a number given on the command line: finite and within `[min, max]`, or an error
/// naming the option, its value and the range.
pub fn check_range(option: &str, value: f64, min: f64, max: f64) -> Result<()> {
    if !(value.is_finite() && value >= min && value <= max) {
        bail!("{option} = {value}: must be finite and in [{min}, {max}]");
    }
    Ok(())
}

/// Looks `rel` up in the working directory and its parents.
pub fn find_upwards(rel: &str) -> Option<PathBuf> {
    let mut dir = std::env::current_dir().ok()?;
    loop {
        let p = dir.join(rel);
        if p.exists() {
            return Some(p);
        }
        if !dir.pop() {
            return None;
        }
    }
}

/// The default file `rel` (e.g. "configs/train.toml"): `rel` in the working directory or its
/// nearest parent that has it, else the built-in copy (with a note on stderr saying so).
pub fn default_config(rel: &str) -> Result<PathBuf> {
    if let Some(p) = find_upwards(rel) {
        return Ok(p);
    }
    let name = rel.strip_prefix("configs/").unwrap_or(rel);
    if hamnav_runs::builtin_file(name).is_none() {
        bail!(
            "{rel} not found in the working directory or its parents, and it is not a built-in configuration"
        );
    }
    let path = hamnav_runs::builtin_dir()?.join(name);
    eprintln!(
        "hamnav: no {rel} in the working directory or its parents: using the built-in {name} \
         (`hamnav configs --out configs` writes copies to edit)"
    );
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn an_exit_is_found_under_any_context() {
        let e: anyhow::Error = Exit::interrupted("stopped").into();
        let e = Err::<(), _>(e).context("inner").context("outer").unwrap_err();
        assert_eq!(Exit::of(&e), Some(&Exit { code: INTERRUPTED_EXIT_CODE, message: "stopped".into() }));
        assert_eq!(Exit::of(&anyhow::anyhow!("plain")), None);
    }

    #[test]
    fn ranges_name_the_option() {
        assert!(check_range("--x", 1.0, 0.0, 2.0).is_ok());
        let e = check_range("--x", f64::NAN, 0.0, 2.0).unwrap_err().to_string();
        assert_eq!(e, "--x = NaN: must be finite and in [0, 2]");
    }
}
