//! `cargo xtask`: the user commands of the workspace.
//!
//! xtask stays light: it builds the `hamnav` app in release mode and forwards the command to
//! it, so that heavy work (data generation, training, navigation, benchmarks) always runs
//! optimised with no extra flags.
//!
//! ```text
//! cargo xtask generate-data [--out DIR] [--config FILE]
//! cargo xtask import-data ...
//! cargo xtask train [--config FILE] [--data FILE] [--out DIR] [--resume]
//! cargo xtask navigate [--scenario forest|cluttered] [--model learned|true] [--method governor|direct|cbf-qp]
//! cargo xtask eval [--worlds N] [--methods LIST] [--out DIR] [--shard K/N] [--merge DIR...]
//! cargo xtask evaluate-model --run DIR --data FILE...
//! cargo xtask report
//! cargo xtask bench train
//! cargo xtask check-deps        (runs here, not in the app: every declared dependency is used)
//! ```

mod deps;

use std::path::PathBuf;
use std::process::{Command, ExitCode};

use anyhow::{Context, Result};

const COMMANDS: &[(&str, &str)] = &[
    ("generate-data", "simulate PID flights and write the train/test MCAP datasets"),
    ("import-data", "import flight logs from CSV or NPY/NPZ arrays into the MCAP dataset format"),
    ("train", "train the SE(3) Hamiltonian neural ODE on a dataset"),
    ("navigate", "fly the hexarotor safely through an unknown world (the main job)"),
    ("eval", "the Monte Carlo evaluation: every method on the same seeded worlds (configs/eval.toml)"),
    ("evaluate-model", "score a trained model on datasets (e.g. held-out flights of another seed)"),
    ("report", "regenerate docs/results.md from the evaluation and training outputs"),
    ("bench", "performance experiments (e.g. `bench train`)"),
    ("experiment", "experiments behind the issues' claims (e.g. `experiment learned-control`)"),
    ("configs", "list the built-in configurations or write copies to edit (`configs --out DIR`)"),
    ("check-deps", "check that every dependency declared in the workspace's manifests is used"),
];

fn usage() -> String {
    let mut s = String::from("usage: cargo xtask <command> [args...]\n\ncommands:\n");
    for (name, help) in COMMANDS {
        s.push_str(&format!("  {name:<14} {help}\n"));
    }
    s.push_str("\n`cargo xtask <command> --help` shows the options of a command.\n");
    s
}

fn workspace_root() -> PathBuf {
    // xtask lives in <root>/xtask.
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map(PathBuf::from).unwrap_or(manifest)
}

fn main() -> Result<ExitCode> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(command) = args.first() else {
        eprint!("{}", usage());
        return Ok(ExitCode::from(2));
    };
    if command == "-h" || command == "--help" || command == "help" {
        print!("{}", usage());
        return Ok(ExitCode::SUCCESS);
    }
    if !COMMANDS.iter().any(|(name, _)| name == command) {
        eprint!("unknown command `{command}`\n\n{}", usage());
        return Ok(ExitCode::from(2));
    }
    if command == "check-deps" {
        let problems = deps::check(&workspace_root())?;
        for p in &problems {
            eprintln!("{p}");
        }
        return Ok(if problems.is_empty() {
            println!("check-deps: every declared dependency is used");
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        });
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
    // The user's working directory is kept, so relative paths in arguments mean what they say.
    let manifest = workspace_root().join("Cargo.toml");
    // Not `--quiet`: a fresh clone's first command builds the app for several minutes, and
    // cargo's progress (a bar on a terminal) says so; once built it prints two lines.
    let status = Command::new(cargo)
        .arg("run")
        .arg("--manifest-path")
        .arg(&manifest)
        .args(["--release", "--package", "hamnav", "--bin", "hamnav", "--"])
        .args(&args)
        .status()
        .context("failed to run cargo")?;
    Ok(match status.code() {
        Some(0) => ExitCode::SUCCESS,
        Some(code) => ExitCode::from(u8::try_from(code).unwrap_or(1)),
        None => ExitCode::from(130),
    })
}
