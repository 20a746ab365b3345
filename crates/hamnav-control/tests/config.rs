//! Gains from TOML: the shipped `configs/control.toml` is the paper's, every form of a matrix
//! gain parses, and every bad value is rejected with a message naming the file, field and value.

use std::path::Path;

use hamnav_control::{ControlConfig, ControlError, Gains, paper_hexarotor_inertia_kg_m2};
use hamnav_lie::nalgebra::{Matrix3, Vector3};

fn parse(text: &str) -> Result<ControlConfig, ControlError> {
    ControlConfig::from_toml_str(text, "test.toml")
}

#[test]
fn shipped_config_is_the_papers() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/control.toml");
    let config = ControlConfig::from_toml_file(&path).unwrap();
    assert_eq!(config, ControlConfig::paper_hexarotor());
    let j = paper_hexarotor_inertia_kg_m2();
    let gains = &config.gains;
    assert_eq!(gains.k_p(), 0.25);
    assert_eq!(gains.k_v(), 0.125);
    assert!((gains.k_r() - j * 125.0).amax() < 1e-18);
    assert!((gains.k_w() - j * 10.0).amax() < 1e-18);
}

#[test]
fn empty_config_is_the_papers() {
    assert_eq!(parse("").unwrap(), ControlConfig::paper_hexarotor());
    assert_eq!(ControlConfig::default(), ControlConfig::paper_hexarotor());
    assert_eq!(Gains::default(), Gains::paper_hexarotor());
}

#[test]
fn every_matrix_form_parses() {
    let cases = [
        ("k_r = 0.003", Matrix3::identity() * 0.003),
        ("k_r = 2", Matrix3::identity() * 2.0),
        ("k_r = [1e-3, 2e-3, 3e-3]", Matrix3::from_diagonal(&Vector3::new(1e-3, 2e-3, 3e-3))),
        (
            "k_r = [[2.0, 0.5, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 1.0]]",
            Matrix3::new(2.0, 0.5, 0.0, 0.5, 2.0, 0.0, 0.0, 0.0, 1.0),
        ),
        (
            "k_r = { scale = 125.0, inertia_kg_m2 = [2.4e-5, 2.4e-5, 3.2e-5] }",
            paper_hexarotor_inertia_kg_m2() * 125.0,
        ),
        (
            "k_r = { scale = 2, inertia_kg_m2 = [[1.0, 0.1, 0.0], [0.1, 1.0, 0.0], [0.0, 0.0, 1.0]] }",
            Matrix3::new(1.0, 0.1, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0, 1.0) * 2.0,
        ),
    ];
    for (line, expected) in cases {
        let config = parse(&format!("[gains]\n{line}\n")).unwrap_or_else(|e| panic!("{line}: {e}"));
        assert!((config.gains.k_r() - expected).amax() < 1e-15, "{line}");
        // The same forms for k_w.
        let config = parse(&format!("[gains]\n{}\n", line.replace("k_r", "k_w"))).unwrap();
        assert!((config.gains.k_w() - expected).amax() < 1e-15, "{line}");
    }
    let config = parse("[gains]\nk_p = 2\nk_v = 0.5\n[input_matrix]\nmax_condition_number = 1e3\n").unwrap();
    assert_eq!(config.gains.k_p(), 2.0);
    assert_eq!(config.gains.k_v(), 0.5);
    assert_eq!(config.max_condition_number(), 1e3);
}

#[test]
fn round_trips_through_toml() {
    let config =
        parse("[gains]\nk_p = 0.7\nk_r = [[2.0, 0.5, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 1.0]]\n").unwrap();
    let text = config.to_toml_string();
    assert_eq!(parse(&text).unwrap(), config, "{text}");
    let text = ControlConfig::paper_hexarotor().to_toml_string();
    assert_eq!(parse(&text).unwrap(), ControlConfig::paper_hexarotor(), "{text}");
}

/// Each bad case, with the field and the value its message must name.
#[test]
fn bad_gains_are_rejected_naming_field_and_value() {
    let cases: &[(&str, &str, &str)] = &[
        ("[gains]\nk_p = 0.0", "gains.k_p", "0"),
        ("[gains]\nk_p = -0.25", "gains.k_p", "-0.25"),
        ("[gains]\nk_p = nan", "gains.k_p", "NaN"),
        ("[gains]\nk_p = inf", "gains.k_p", "inf"),
        ("[gains]\nk_v = 0", "gains.k_v", "0"),
        ("[gains]\nk_v = -1e-3", "gains.k_v", "-0.001"),
        ("[gains]\nk_v = -inf", "gains.k_v", "-inf"),
        ("[gains]\nk_r = 0", "gains.k_r", "[[0, 0, 0]"),
        ("[gains]\nk_r = -2.0", "gains.k_r", "[[-2, 0, 0]"),
        ("[gains]\nk_r = [1.0, -1.0, 1.0]", "gains.k_r", "[[1, 0, 0], [0, -1, 0]"),
        ("[gains]\nk_r = [1.0, 0.0, 1.0]", "gains.k_r", "[[1, 0, 0], [0, 0, 0]"),
        ("[gains]\nk_r = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]", "gains.k_r", "[[1, 0.5, 0]"),
        (
            "[gains]\nk_r = [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
            "gains.k_r",
            "[[1, 2, 0], [2, 1, 0]",
        ),
        ("[gains]\nk_r = [[1.0, 0.0, 0.0], [0.0, nan, 0.0], [0.0, 0.0, 1.0]]", "gains.k_r", "NaN"),
        ("[gains]\nk_r = [1.0, 2.0]", "gains.k_r", "[1, 2]"),
        ("[gains]\nk_r = [[1.0, 0.0], [0.0, 1.0]]", "gains.k_r", "[[1.0, 0.0], [0.0, 1.0]]"),
        (
            "[gains]\nk_r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 1.0]",
            "gains.k_r",
            "[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 1]",
        ),
        ("[gains]\nk_r = { scale = 0.0, inertia_kg_m2 = [1.0, 1.0, 1.0] }", "gains.k_r.scale", "0"),
        ("[gains]\nk_r = { scale = -125.0, inertia_kg_m2 = [1.0, 1.0, 1.0] }", "gains.k_r.scale", "-125"),
        (
            "[gains]\nk_r = { scale = 125.0, inertia_kg_m2 = [2.4e-5, -2.4e-5, 3.2e-5] }",
            "gains.k_r.inertia_kg_m2",
            "-0.000024",
        ),
        ("[gains]\nk_r = { scale = 125.0, inertia_kg_m2 = 7.5 }", "gains.k_r.inertia_kg_m2", "= 7.5"),
        ("[gains]\nk_w = 0", "gains.k_w", "[[0, 0, 0]"),
        ("[gains]\nk_w = [1.0, 1.0, -1e-9]", "gains.k_w", "-0.000000001"),
        ("[gains]\nk_w = [[1.0, 0.0, 0.3], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]", "gains.k_w", "[[1, 0, 0.3]"),
        ("[gains]\nk_w = { scale = nan, inertia_kg_m2 = [1.0, 1.0, 1.0] }", "gains.k_w.scale", "NaN"),
        ("[input_matrix]\nmax_condition_number = 0.5", "input_matrix.max_condition_number", "0.5"),
        ("[input_matrix]\nmax_condition_number = nan", "input_matrix.max_condition_number", "NaN"),
    ];
    for (text, field, value) in cases {
        let err = parse(text).expect_err(text);
        let msg = err.to_string();
        assert!(msg.contains("test.toml"), "{text}: {msg}");
        assert!(msg.contains(field), "{text}: message does not name {field}: {msg}");
        assert!(msg.contains(value), "{text}: message does not name the value {value}: {msg}");
    }
}

/// Misspelled fields, wrong types and bad table contents are rejected by the schema, with the
/// TOML parser's message naming the key.
#[test]
fn schema_errors_name_the_key() {
    let cases: &[(&str, &str)] = &[
        ("[gains]\nkp = 0.25", "kp"),
        ("[gainz]\nk_p = 0.25", "gainz"),
        ("[gains]\nk_p = \"fast\"", "k_p"),
        ("[gains]\nk_r = \"125 J\"", "k_r"),
        ("[gains]\nk_r = { scale = 125.0 }", "inertia_kg_m2"),
        ("[gains]\nk_r = { inertia_kg_m2 = [1.0, 1.0, 1.0] }", "scale"),
        ("[gains]\nk_r = { scale = 1.0, inertia = [1.0, 1.0, 1.0] }", "inertia"),
        ("[input_matrix]\nmax_cond = 10", "max_cond"),
    ];
    for (text, key) in cases {
        let err = parse(text).expect_err(text);
        let msg = err.to_string();
        assert!(msg.contains("test.toml") && msg.contains(key), "{text}: {msg}");
    }
}

#[test]
fn gains_new_validates_like_the_file() {
    let j = paper_hexarotor_inertia_kg_m2();
    assert!(Gains::new(0.25, j * 125.0, 0.125, j * 10.0).is_ok());
    let err = Gains::new(0.25, j * 125.0, 0.125, -j).unwrap_err();
    assert!(matches!(err, ControlError::InvalidParameter { ref field, .. } if field == "gains.k_w"), "{err}");
    let err = Gains::new(f64::NAN, j, 0.125, j).unwrap_err();
    assert!(err.to_string().contains("gains.k_p") && err.to_string().contains("NaN"), "{err}");
    assert!(ControlConfig::new(Gains::paper_hexarotor(), f64::INFINITY).is_ok());
    assert!(ControlConfig::new(Gains::paper_hexarotor(), 0.0).is_err());
}

#[test]
fn missing_file_names_the_file() {
    let err = ControlConfig::from_toml_file(Path::new("/nonexistent/control.toml")).unwrap_err();
    assert!(err.to_string().contains("/nonexistent/control.toml"), "{err}");
}
