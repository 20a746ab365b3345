#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod builtin;
mod generate;
mod outputs;
mod plot;
mod provenance;
mod run;

pub use builtin::{
    FILES as BUILTIN_FILES, dir as builtin_dir, file as builtin_file, write_all as write_builtin_files,
};
pub use generate::{
    ControllerKind, DEFAULT_CONFIG as DEFAULT_GENERATE_CONFIG, GenerateConfig, Generated, InitialRanges,
    TargetRanges, flight_setup, generate, generate_until, metadata,
};
pub use outputs::{figures, write_plots, write_summary};
pub use plot::{Figure, LegendKey, Marker, Panel, Series, Style, cycled_style, cycled_style_except, palette};
pub use provenance::{
    CodeVersion, InputFile, PROVENANCE_FILE, PROVENANCE_SCHEMA, Provenance, RESOLVED_CONFIG_FILE,
    checkpoint_files, code_version, seeds_of, sha256_file, write_resolved_config,
};
pub use run::{RUN_OUTPUTS, run_and_write, write_trajectory};
