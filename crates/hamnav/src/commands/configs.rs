//! `hamnav configs`: lists the built-in configurations ([`hamnav_runs::BUILTIN_FILES`]), writes copies to
//! edit (`--out configs`) or prints one (`--show NAME`).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use hamnav_runs::{BUILTIN_FILES, builtin_file, write_builtin_files};

/// Options of `hamnav configs`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Write the built-in configurations into this folder (e.g. `configs`, then edit them: the
    /// commands find `configs/` in the working directory or its parents).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replace files in --out that differ from the built-in ones.
    #[arg(long)]
    pub force: bool,
    /// Print one built-in file (e.g. `--show train.toml`) instead.
    #[arg(long, value_name = "NAME", conflicts_with = "out")]
    pub show: Option<String>,
}

/// Runs `hamnav configs`: lists the built-in files, writes them out, or prints one.
pub fn run(args: Args) -> Result<()> {
    if let Some(name) = &args.show {
        let Some(text) = builtin_file(name) else {
            let names: Vec<&str> = BUILTIN_FILES.iter().map(|(n, _)| *n).collect();
            bail!("--show {name}: no such built-in configuration (there are: {})", names.join(", "));
        };
        use std::io::Write;
        std::io::stdout().write_all(text).context("writing to stdout")?;
        return Ok(());
    }
    match &args.out {
        Some(out) => {
            let written = write_builtin_files(out, args.force)?;
            println!(
                "configs: {} of {} built-in files written into {} (the others were already there)",
                written.len(),
                BUILTIN_FILES.len(),
                out.display()
            );
        }
        None => {
            println!(
                "built-in configurations (`hamnav configs --out DIR` writes them, `--show NAME` prints one):"
            );
            for (name, text) in BUILTIN_FILES {
                println!("  {name:<34} {:>7} bytes", text.len());
            }
        }
    }
    Ok(())
}
