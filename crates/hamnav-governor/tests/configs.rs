//! The default parameter files in `configs/` parse into this crate's configs, validate, and
//! agree with the `Default` values (so that neither drifts from the other).

use hamnav_governor::{GovernorConfig, MapConfig, PlannerConfig};

fn read(name: &str) -> String {
    let path = format!("{}/../../configs/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Mapping {
    map: MapConfig,
    planner: PlannerConfig,
}

#[test]
fn governor_toml_is_the_default() {
    let cfg: GovernorConfig = toml::from_str(&read("governor.toml")).unwrap();
    cfg.validate().unwrap();
    assert_eq!(cfg, GovernorConfig::default());
}

#[test]
fn mapping_toml_is_the_default() {
    let cfg: Mapping = toml::from_str(&read("mapping.toml")).unwrap();
    cfg.map.validate().unwrap();
    cfg.planner.validate().unwrap();
    assert_eq!(cfg.map, MapConfig::default());
    assert_eq!(cfg.planner, PlannerConfig::default());
}

#[test]
fn unknown_fields_are_rejected() {
    let e = toml::from_str::<GovernorConfig>("k_gain = 2.0").unwrap_err();
    assert!(e.to_string().contains("k_gain"), "{e}");
}
