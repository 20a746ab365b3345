//! `hamnav generate-data`: the datasets of a generation ([`hamnav_runs::generate_until`], the
//! simulated PID flights of paper section 3.2) written into a folder with their resolved
//! configuration and provenance, with a progress bar and Ctrl-C.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
pub use hamnav_runs::{
    ControllerKind, DEFAULT_GENERATE_CONFIG as DEFAULT_CONFIG, GenerateConfig, Generated, InitialRanges,
    TargetRanges, flight_setup, generate, generate_until, metadata,
};
use hamnav_sim::Multirotor;

use crate::overrides::Override;
use crate::shared::Exit;

/// The configuration file of a generation: `config` if given, else the default of `robot`
/// (`configs/generate-data.toml` for the hexarotor or none, `configs/generate-data-<robot>.toml`
/// otherwise), looked up as [`crate::shared::default_config`] does.
pub fn config_path(config: Option<&Path>, robot: Option<&str>) -> Result<PathBuf> {
    Ok(match (config, robot) {
        (Some(p), _) => p.to_path_buf(),
        (None, None | Some("hexarotor")) => crate::shared::default_config(DEFAULT_CONFIG)?,
        (None, Some(name)) => {
            if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
                bail!("--robot {name:?}: expected a robot name such as hexarotor or quadrotor");
            }
            let rel = format!("configs/generate-data-{name}.toml");
            crate::shared::default_config(&rel)
                .with_context(|| format!("--robot {name}: no configuration for this robot (pass --config)"))?
        }
    })
}

/// Generates the train/test datasets of the configuration file `config_path` (with
/// `overrides` applied, and `seed` instead of its own when given) into `out`, with their
/// resolved configuration and provenance, and prints what it wrote: what `generate-data`
/// does. `stop` (Ctrl-C) stops it before the next flight with [`Exit::interrupted`] and
/// nothing written; each split is written to a temporary file and both are renamed into
/// place only when both are complete.
pub fn generate_datasets(
    config_path: &Path,
    overrides: &[Override],
    seed: Option<u64>,
    out: &Path,
    stop: &AtomicBool,
) -> Result<()> {
    let mut config =
        GenerateConfig::from_toml_str(&crate::overrides::read(config_path, overrides)?, config_path)?;
    if let Some(seed) = seed {
        config.seed = seed;
    }
    let robot_path = config_path.parent().unwrap_or(Path::new(".")).join(&config.robot);
    let robot = Multirotor::from_urdf_file(&robot_path)
        .with_context(|| format!("{}: robot = {:?}", config_path.display(), config.robot))?;

    let bar = indicatif::ProgressBar::with_draw_target(
        Some(u64::from(config.flights)),
        if std::io::stderr().is_terminal() {
            indicatif::ProgressDrawTarget::stderr()
        } else {
            indicatif::ProgressDrawTarget::hidden()
        },
    );
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} flights {elapsed_precise}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix("generate-data");
    let Some(generated) = generate_until(&config, &robot, stop, |_| bar.inc(1))? else {
        bar.abandon();
        return Err(Exit::interrupted(format!(
            "generate-data: interrupted (Ctrl-C) before all {} flights were flown; nothing written",
            config.flights
        ))
        .into());
    };
    bar.finish_and_clear();

    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let splits = [("train", &generated.train), ("test", &generated.test)];
    let path = |split: &str| out.join(format!("{}-{split}.mcap", config.name));
    let partial = |split: &str| out.join(format!(".{}-{split}.mcap.partial", config.name));
    // Both splits complete under temporary names first (Ctrl-C is not checked from here on:
    // the writes are short), then renamed one right after the other.
    for (split, ds) in splits {
        ds.write(partial(split), &metadata(&config, &robot, split)?)?;
    }
    for (split, _) in splits {
        std::fs::rename(partial(split), path(split))
            .with_context(|| format!("cannot write {}", path(split).display()))?;
    }
    // What made the datasets: `<name>.config.toml` (the resolved configuration, the seed
    // applied) and `<name>.provenance.json`, with the datasets' hashes.
    let config_name = format!("{}.config.toml", config.name);
    hamnav_runs::write_resolved_config(out, &config_name, "generate-data", &config)?;
    let mut record = hamnav_runs::Provenance::new("generate-data", &config, &config_name)?
        .source(config_path)
        .input_file("robot", &robot_path)?;
    for (split, ds) in splits {
        let hash = hamnav_hamiltonian::dataset_hash(&[ds]);
        record = record.output(hamnav_runs::InputFile::hash(split, &path(split))?.with_dataset_hash(hash));
    }
    record.write_as(&out.join(format!("{}.provenance.json", config.name)))?;
    for (split, ds) in splits {
        let path = path(split);
        let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        println!(
            "wrote {}: {} {split} windows ({} flights x {}, N = {}, {} inputs, {:.1} KiB)",
            path.display(),
            ds.len(),
            config.flights,
            ds.len() / config.flights as usize,
            ds.steps(),
            ds.input_dim(),
            bytes as f64 / 1024.0
        );
    }
    Ok(())
}
