//! The IDA-PBC gains of section 4.1 and their TOML form: the stiffnesses `k_p` and `K_R` of the
//! desired Hamiltonian, eq. (desired_hamiltonian), and the damping `K_d = diag(k_v I, K_w)` of
//! the control law, eq. (stab_ctrl_law), with the paper's defaults (section 5: `k_p = 0.25`,
//! `K_R = 125 J`, `k_v = 0.125`, `K_w = 10 J`, `J` the hexarotor inertia), plus the largest
//! condition number of `B(q)` the pseudo-inverse accepts.
//!
//! Every gain must be positive and finite and every matrix gain symmetric positive definite
//! (the conditions of Lemma 1 and Proposition 1); anything else is rejected with an error that
//! names the field and its value.
//!
//! A matrix gain (`k_r`, `k_w`) is written in TOML in one of four forms:
//!
//! ```toml
//! k_r = 0.003                                   # a multiple of the identity
//! k_r = [3e-3, 3e-3, 4e-3]                      # a diagonal matrix
//! k_r = [[3e-3, 0, 0], [0, 3e-3, 0], [0, 0, 4e-3]]   # a full (symmetric) matrix
//! k_r = { scale = 125.0, inertia_kg_m2 = [2.4e-5, 2.4e-5, 3.2e-5] }  # scale * J
//! ```
//!
//! where `inertia_kg_m2` is itself a diagonal (3 numbers) or a full 3 x 3 matrix.

use std::fmt;
use std::path::Path;

use nalgebra::{Matrix3, Matrix6, Vector3};
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};

use crate::error::ControlError;

/// The default largest condition number `sigma_max / sigma_min` of `B(q)`.
pub const DEFAULT_MAX_CONDITION_NUMBER: f64 = 1e6;

/// Relative tolerance on `|K - K^T|` for a matrix gain to count as symmetric.
const SYMMETRY_TOLERANCE: f64 = 1e-12;

/// The paper's hexarotor inertia `J = 1e-5 diag(2.4, 2.4, 3.2) kg m^2` (section 3.2).
pub fn paper_hexarotor_inertia_kg_m2() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(2.4e-5, 2.4e-5, 3.2e-5))
}

/// The gains of the energy-shaping controller.
///
/// - `k_p` (N/m): position stiffness, `k_p |p - p*|^2 / 2` in `H_d`;
/// - `K_R` (N m, 3 x 3 SPD): attitude stiffness, `tr(K_R (I - R*^T R)) / 2` in `H_d` (the paper's
///   `k_R tr(I - R*^T R) / 2` for `K_R = k_R I`; see the crate docs for this generalization);
/// - `k_v` (N s/m): linear damping;
/// - `K_w` (N m s, 3 x 3 SPD): angular damping; `K_d = diag(k_v I, K_w)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Gains {
    k_p: f64,
    k_r: Matrix3<f64>,
    k_v: f64,
    k_w: Matrix3<f64>,
}

impl Gains {
    /// Validated gains. Errors, naming the field and value, when a scalar gain is not positive
    /// and finite or a matrix gain is not symmetric positive definite.
    pub fn new(k_p: f64, k_r: Matrix3<f64>, k_v: f64, k_w: Matrix3<f64>) -> Result<Self, ControlError> {
        let k_p = positive_finite("gains.k_p", k_p)?;
        let k_v = positive_finite("gains.k_v", k_v)?;
        let k_r = symmetric_positive_definite("gains.k_r", &k_r)?;
        let k_w = symmetric_positive_definite("gains.k_w", &k_w)?;
        Ok(Self { k_p, k_r, k_v, k_w })
    }

    /// The paper's gains (section 5): `k_p = 0.25`, `K_R = 125 J`, `k_v = 0.125`, `K_w = 10 J`
    /// with `J = 1e-5 diag(2.4, 2.4, 3.2)`.
    pub fn paper_hexarotor() -> Self {
        let j = paper_hexarotor_inertia_kg_m2();
        Self { k_p: 0.25, k_r: j * 125.0, k_v: 0.125, k_w: j * 10.0 }
    }

    /// Position stiffness `k_p` in N/m.
    pub fn k_p(&self) -> f64 {
        self.k_p
    }

    /// Attitude stiffness `K_R` (symmetric positive definite) in N m.
    pub fn k_r(&self) -> &Matrix3<f64> {
        &self.k_r
    }

    /// Linear damping `k_v` in N s/m.
    pub fn k_v(&self) -> f64 {
        self.k_v
    }

    /// Angular damping `K_w` (symmetric positive definite) in N m s.
    pub fn k_w(&self) -> &Matrix3<f64> {
        &self.k_w
    }

    /// The damping matrix `K_d = diag(k_v I, K_w)` of eq. (stab_ctrl_law).
    pub fn damping(&self) -> Matrix6<f64> {
        let mut k = Matrix6::zeros();
        k.fixed_view_mut::<3, 3>(0, 0).fill_diagonal(self.k_v);
        k.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.k_w);
        k
    }
}

impl Default for Gains {
    fn default() -> Self {
        Self::paper_hexarotor()
    }
}

/// Everything the controller is configured with: its gains and the largest condition number
/// of `B(q)` at which the pseudo-inverse is still used (above it the controller returns
/// [`ControlError::IllConditionedInput`]).
///
/// Read it from TOML with [`ControlConfig::from_toml_str`] / [`ControlConfig::from_toml_file`],
/// or embed it in a larger serde configuration (deserializing validates it). Missing fields take
/// the paper's values; unknown fields are rejected. `configs/control.toml` lists every field.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlConfig {
    /// The gains.
    pub gains: Gains,
    max_condition_number: f64,
}

impl ControlConfig {
    /// A validated configuration. `max_condition_number` must be at least 1 (infinity disables
    /// the check; a rank-deficient `B` is still rejected).
    pub fn new(gains: Gains, max_condition_number: f64) -> Result<Self, ControlError> {
        if max_condition_number.is_nan() || max_condition_number < 1.0 {
            return Err(ControlError::InvalidParameter {
                field: "input_matrix.max_condition_number".into(),
                value: format!("{max_condition_number}"),
                reason: "must be a number >= 1 (a condition number is at least 1)".into(),
            });
        }
        Ok(Self { gains, max_condition_number })
    }

    /// The paper's gains with the default condition-number limit
    /// ([`DEFAULT_MAX_CONDITION_NUMBER`]).
    pub fn paper_hexarotor() -> Self {
        Self { gains: Gains::paper_hexarotor(), max_condition_number: DEFAULT_MAX_CONDITION_NUMBER }
    }

    /// The largest accepted condition number of `B(q)`.
    pub fn max_condition_number(&self) -> f64 {
        self.max_condition_number
    }

    /// Parses and validates a configuration; `file` names the source in error messages.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ControlError> {
        let raw: RawConfig = toml::from_str(text)
            .map_err(|e| ControlError::Config { file: file.into(), message: e.to_string() })?;
        raw.validate().map_err(|e| ControlError::Config { file: file.into(), message: e.to_string() })
    }

    /// Reads, parses and validates a configuration file.
    pub fn from_toml_file(path: &Path) -> Result<Self, ControlError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ControlError::Io { file: file.clone(), message: e.to_string() })?;
        Self::from_toml_str(&text, &file)
    }

    /// The configuration as TOML with explicit matrices (it parses back to the same value).
    pub fn to_toml_string(&self) -> String {
        // Serializing plain numbers and arrays cannot fail.
        toml::to_string(self).unwrap_or_default()
    }
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self::paper_hexarotor()
    }
}

impl<'de> Deserialize<'de> for ControlConfig {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        RawConfig::deserialize(deserializer)?.validate().map_err(de::Error::custom)
    }
}

impl Serialize for ControlConfig {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let rows = |m: &Matrix3<f64>| -> [[f64; 3]; 3] {
            [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ]
        };
        #[derive(Serialize)]
        struct OutGains {
            k_p: f64,
            k_v: f64,
            k_r: [[f64; 3]; 3],
            k_w: [[f64; 3]; 3],
        }
        #[derive(Serialize)]
        struct OutInput {
            max_condition_number: f64,
        }
        #[derive(Serialize)]
        struct Out {
            gains: OutGains,
            input_matrix: OutInput,
        }
        Out {
            gains: OutGains {
                k_p: self.gains.k_p,
                k_v: self.gains.k_v,
                k_r: rows(&self.gains.k_r),
                k_w: rows(&self.gains.k_w),
            },
            input_matrix: OutInput { max_condition_number: self.max_condition_number },
        }
        .serialize(serializer)
    }
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    #[serde(default)]
    gains: RawGains,
    #[serde(default)]
    input_matrix: RawInputMatrix,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawGains {
    k_p: Option<f64>,
    k_v: Option<f64>,
    k_r: Option<MatrixSpec>,
    k_w: Option<MatrixSpec>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawInputMatrix {
    max_condition_number: Option<f64>,
}

impl RawConfig {
    fn validate(self) -> Result<ControlConfig, ControlError> {
        let paper = Gains::paper_hexarotor();
        let k_r = match self.gains.k_r {
            Some(spec) => spec.matrix("gains.k_r")?,
            None => paper.k_r,
        };
        let k_w = match self.gains.k_w {
            Some(spec) => spec.matrix("gains.k_w")?,
            None => paper.k_w,
        };
        let gains =
            Gains::new(self.gains.k_p.unwrap_or(paper.k_p), k_r, self.gains.k_v.unwrap_or(paper.k_v), k_w)?;
        ControlConfig::new(
            gains,
            self.input_matrix.max_condition_number.unwrap_or(DEFAULT_MAX_CONDITION_NUMBER),
        )
    }
}

/// A matrix gain as written in TOML (see the module docs).
#[derive(Clone, Debug, PartialEq)]
enum MatrixSpec {
    /// `k I`.
    Scalar(f64),
    /// A list of numbers (a diagonal) or a list of rows, shape checked on validation.
    Array(Vec<Entry>),
    /// `scale * inertia`.
    ScaledInertia { scale: f64, inertia: Box<MatrixSpec> },
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(untagged)]
enum Entry {
    Number(f64),
    Row(Vec<f64>),
}

impl MatrixSpec {
    fn matrix(&self, field: &str) -> Result<Matrix3<f64>, ControlError> {
        match self {
            MatrixSpec::Scalar(k) => Ok(Matrix3::from_diagonal_element(*k)),
            MatrixSpec::Array(entries) => array_matrix(field, entries),
            MatrixSpec::ScaledInertia { scale, inertia } => {
                let scale = positive_finite(&format!("{field}.scale"), *scale)?;
                let inertia_field = format!("{field}.inertia_kg_m2");
                let inertia = match inertia.as_ref() {
                    MatrixSpec::Array(entries) => array_matrix(&inertia_field, entries)?,
                    other => {
                        let value = match other {
                            MatrixSpec::Scalar(x) => format!("{x}"),
                            _ => "a table".to_string(),
                        };
                        return Err(ControlError::InvalidParameter {
                            field: inertia_field,
                            value,
                            reason: "must be 3 numbers (a diagonal) or a 3 x 3 array".into(),
                        });
                    }
                };
                let inertia = symmetric_positive_definite(&inertia_field, &inertia)?;
                Ok(inertia * scale)
            }
        }
    }
}

fn array_matrix(field: &str, entries: &[Entry]) -> Result<Matrix3<f64>, ControlError> {
    let shape_error = || ControlError::InvalidParameter {
        field: field.into(),
        value: format_entries(entries),
        reason:
            "must be a number, 3 numbers (a diagonal), a 3 x 3 array of rows, or { scale, inertia_kg_m2 }"
                .into(),
    };
    if entries.len() != 3 {
        return Err(shape_error());
    }
    let mut m = Matrix3::zeros();
    for (i, entry) in entries.iter().enumerate() {
        match entry {
            Entry::Number(x) => {
                if entries.iter().any(|e| matches!(e, Entry::Row(_))) {
                    return Err(shape_error());
                }
                m[(i, i)] = *x;
            }
            Entry::Row(row) => {
                if row.len() != 3 {
                    return Err(shape_error());
                }
                for j in 0..3 {
                    m[(i, j)] = row[j];
                }
            }
        }
    }
    if entries.iter().any(|e| matches!(e, Entry::Number(_)))
        && entries.iter().any(|e| matches!(e, Entry::Row(_)))
    {
        return Err(shape_error());
    }
    Ok(m)
}

fn format_entries(entries: &[Entry]) -> String {
    let parts: Vec<String> = entries
        .iter()
        .map(|e| match e {
            Entry::Number(x) => format!("{x}"),
            Entry::Row(r) => format!("{r:?}"),
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

impl<'de> Deserialize<'de> for MatrixSpec {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct SpecVisitor;
        impl<'de> Visitor<'de> for SpecVisitor {
            type Value = MatrixSpec;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(
                    "a matrix gain: a number, 3 numbers (a diagonal), a 3 x 3 array of rows, or a table { scale, inertia_kg_m2 }",
                )
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<MatrixSpec, E> {
                Ok(MatrixSpec::Scalar(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<MatrixSpec, E> {
                Ok(MatrixSpec::Scalar(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<MatrixSpec, E> {
                Ok(MatrixSpec::Scalar(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<MatrixSpec, A::Error> {
                let mut entries = Vec::new();
                while let Some(e) = seq.next_element::<Entry>()? {
                    entries.push(e);
                }
                Ok(MatrixSpec::Array(entries))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<MatrixSpec, A::Error> {
                let mut scale = None;
                let mut inertia = None;
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        "scale" => scale = Some(map.next_value::<f64>()?),
                        "inertia_kg_m2" => inertia = Some(map.next_value::<MatrixSpec>()?),
                        other => {
                            return Err(de::Error::unknown_field(other, &["scale", "inertia_kg_m2"]));
                        }
                    }
                }
                let scale = scale.ok_or_else(|| de::Error::missing_field("scale"))?;
                let inertia = inertia.ok_or_else(|| de::Error::missing_field("inertia_kg_m2"))?;
                Ok(MatrixSpec::ScaledInertia { scale, inertia: Box::new(inertia) })
            }
        }
        deserializer.deserialize_any(SpecVisitor)
    }
}

fn positive_finite(field: &str, value: f64) -> Result<f64, ControlError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ControlError::InvalidParameter {
            field: field.into(),
            value: format!("{value}"),
            reason: "must be positive and finite".into(),
        })
    }
}

fn format_matrix(m: &Matrix3<f64>) -> String {
    format!(
        "[[{}, {}, {}], [{}, {}, {}], [{}, {}, {}]]",
        m[(0, 0)],
        m[(0, 1)],
        m[(0, 2)],
        m[(1, 0)],
        m[(1, 1)],
        m[(1, 2)],
        m[(2, 0)],
        m[(2, 1)],
        m[(2, 2)]
    )
}

/// Checks that `m` is finite, symmetric (to a relative 1e-12) and positive definite, and
/// returns its symmetric part.
fn symmetric_positive_definite(field: &str, m: &Matrix3<f64>) -> Result<Matrix3<f64>, ControlError> {
    let fail = |reason: String| ControlError::InvalidParameter {
        field: field.into(),
        value: format_matrix(m),
        reason,
    };
    if !m.iter().all(|x| x.is_finite()) {
        return Err(fail("must have finite entries".into()));
    }
    let asym = (m - m.transpose()).amax();
    if asym > SYMMETRY_TOLERANCE * m.amax() {
        return Err(fail(format!("must be symmetric (max |K - K^T| = {asym:e})")));
    }
    let sym = (m + m.transpose()) * 0.5;
    let eig = sym.symmetric_eigenvalues();
    let min = eig.min();
    if min.is_nan() || min <= 0.0 || sym.cholesky().is_none() {
        return Err(fail(format!(
            "must be positive definite (eigenvalues {:e}, {:e}, {:e})",
            eig[0], eig[1], eig[2]
        )));
    }
    Ok(sym)
}
