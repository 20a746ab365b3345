//! The learned SE(3) Hamiltonian model of section 3.1: `M_theta^-1(q)`, `B_theta(q)` and
//! `U_theta(q)` as networks, each part learned or fixed to a known value.
//!
//! Translation equivariance by construction: every network reads only the nine rotation
//! entries `r = [r1, r2, r3]` of `q`. The inverse mass is block diagonal,
//! `M^-1 = diag(A_v(r), A_w(r))`, each block either known or `A = s (L L^T + eps I)` from a
//! network's lower-triangular output `L` (positive definite for any weights). A learned
//! potential is `U = w^T p + s V(r)`, the most general potential whose dynamics do not
//! depend on the position (its gradient must not depend on `p`), and `B = s B_net(r)`.
//!
//! The hexarotor default is the paper's (section 3.2): known mass and `U = m g z`, learned
//! `J^-1(q)` and `B(q)`.

// Some helpers serve only the training engine (feature `training`).
#![cfg_attr(not(feature = "training"), allow(dead_code))]

use hamnav_lie::Vector12;
use nalgebra::{Dyn, Matrix3, Matrix6, OMatrix, U6, Vector3, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::cell::RefCell;

use crate::error::ModelError;
use crate::mlp::{MlpLayout, SingleActs};
use crate::model::{HamiltonianModel, ModelTerms};
use crate::rigid_body::STANDARD_GRAVITY_M_S2;
use crate::train_error::TrainError;

fn default_epsilon() -> f64 {
    0.01
}
fn default_output_gain() -> f64 {
    0.01
}
fn default_scale() -> f64 {
    1.0
}
fn default_true() -> bool {
    true
}
fn default_gravity() -> f64 {
    STANDARD_GRAVITY_M_S2
}

/// One 3 x 3 block of `M^-1` (linear or angular).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum MassBlockConfig {
    /// Known isotropic mass: the block is `I / mass_kg`.
    KnownMass {
        /// Mass in kg.
        mass_kg: f64,
    },
    /// Known inertia: the block is `inertia_kg_m2^-1` (rows of a symmetric positive definite
    /// matrix).
    KnownInertia {
        /// Body-frame inertia in kg m^2, row by row.
        inertia_kg_m2: [[f64; 3]; 3],
    },
    /// `s (L L^T + eps I)` with `L` lower triangular from a tanh MLP of `r`.
    Learned {
        /// Hidden layer widths (the network has `hidden.len() + 1` linear layers).
        hidden: Vec<usize>,
        /// The output scale `s` (the units of the block: an order of magnitude of the
        /// expected inverse mass or inertia); the network itself works with O(1) numbers.
        #[serde(default = "default_scale")]
        scale: f64,
        /// The floor `eps` of the eigenvalues of `L L^T + eps I`.
        #[serde(default = "default_epsilon")]
        epsilon: f64,
        /// Initial scale of the output layer's weights (the output bias starts at `L = I`).
        #[serde(default = "default_output_gain")]
        init_output_gain: f64,
    },
}

/// The potential energy `U(q)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PotentialConfig {
    /// `U = 0`.
    Zero,
    /// Known gravity: `U = m g z`.
    Gravity {
        /// Mass in kg.
        mass_kg: f64,
        /// Gravity in m/s^2 along `-z` of the world.
        #[serde(default = "default_gravity")]
        gravity_m_s2: f64,
    },
    /// `U = w^T p + s V(r)` with a learned vector `w` and a tanh MLP `V`.
    Learned {
        /// Hidden layer widths of `V`.
        hidden: Vec<usize>,
        /// Output scale `s` of `V`, in joules.
        #[serde(default = "default_scale")]
        scale: f64,
        /// Initial scale of the output layer's weights.
        #[serde(default = "default_output_gain")]
        init_output_gain: f64,
    },
}

/// The input matrix `B(q)` (6 x inputs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum InputMatrixConfig {
    /// `B = I` (needs 6 inputs).
    Identity,
    /// A known constant matrix, six rows of `inputs` entries.
    Known {
        /// The rows of `B`.
        rows: Vec<Vec<f64>>,
    },
    /// `B_ij = s r_i c_j B_net(r)_ij` from a tanh MLP with `6 x inputs` outputs.
    ///
    /// Nondimensionalized (`normalized = true`, default): the row scale `r_i` is the inverse of
    /// the scale of the row's block of `M^-1` (`m` for known mass, `1/scale` of a learned
    /// block, the mean diagonal of a known inertia) and the column scale `c_j = 1 / sigma_j`
    /// with `sigma_j` the RMS of control `j`, so that every entry of the network moves the
    /// accelerations `M^-1 B u` by O(1): without it the sensitivities of the entries of `B`
    /// span six orders of magnitude for the hexarotor (torque rows x force columns vs force
    /// rows x torque columns) and gradient descent crawls.
    Learned {
        /// Hidden layer widths.
        hidden: Vec<usize>,
        /// Output scale `s`.
        #[serde(default = "default_scale")]
        scale: f64,
        /// Initial scale of the output layer's weights (the output bias starts at 0).
        #[serde(default = "default_output_gain")]
        init_output_gain: f64,
        /// Scale rows and columns as described above.
        #[serde(default = "default_true")]
        normalized: bool,
        /// `sigma_j` per control; when absent, training fills in the training data's RMS.
        #[serde(default)]
        control_rms: Option<Vec<f64>>,
    },
}

/// The structure of a learned model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Number of control inputs (columns of `B`).
    pub inputs: usize,
    /// The linear (top-left) block of `M^-1`.
    pub linear_mass: MassBlockConfig,
    /// The angular (bottom-right) block of `M^-1`.
    pub angular_mass: MassBlockConfig,
    /// The potential energy.
    pub potential: PotentialConfig,
    /// The input matrix.
    pub input_matrix: InputMatrixConfig,
}

impl ModelConfig {
    /// This config with a learned, normalized `B`'s missing `control_rms` filled in from the
    /// controls of `windows` (RMS per input; 1 for an input that is always 0).
    pub fn with_control_rms_from(&self, controls: &[&[f64]]) -> Self {
        let mut c = self.clone();
        if let InputMatrixConfig::Learned { normalized: true, control_rms: rms @ None, .. } =
            &mut c.input_matrix
        {
            let m = self.inputs;
            let mut sum = vec![0.0; m];
            for u in controls {
                for j in 0..m.min(u.len()) {
                    sum[j] += u[j] * u[j];
                }
            }
            let n = controls.len().max(1) as f64;
            *rms = Some(sum.iter().map(|s| if *s > 0.0 { (s / n).sqrt() } else { 1.0 }).collect());
        }
        c
    }

    /// The paper's hexarotor model (section 3.2): known mass `mass_kg` and `U = m g z`,
    /// learned inverse inertia (hidden widths `inertia_hidden`, output scale
    /// `inertia_scale`) and learned `B` (hidden widths `input_hidden`) for 6 inputs.
    pub fn hexarotor(
        mass_kg: f64,
        inertia_hidden: Vec<usize>,
        inertia_scale: f64,
        input_hidden: Vec<usize>,
    ) -> Self {
        Self {
            inputs: 6,
            linear_mass: MassBlockConfig::KnownMass { mass_kg },
            angular_mass: MassBlockConfig::Learned {
                hidden: inertia_hidden,
                scale: inertia_scale,
                epsilon: default_epsilon(),
                init_output_gain: default_output_gain(),
            },
            potential: PotentialConfig::Gravity { mass_kg, gravity_m_s2: STANDARD_GRAVITY_M_S2 },
            input_matrix: InputMatrixConfig::Learned {
                hidden: input_hidden,
                scale: 1.0,
                init_output_gain: default_output_gain(),
                normalized: true,
                control_rms: None,
            },
        }
    }
}

/// Input width of every network: the nine entries of `R` in `q`.
pub(crate) const NET_INPUT: usize = 9;

/// A resolved block of `M^-1`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum MassHead {
    Known { a: Matrix3<f64>, a_inv: Matrix3<f64> },
    Learned { net: MlpLayout, scale: f64, eps: f64 },
}

/// The resolved potential.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum PotHead {
    /// `U = g^T p` with a constant `g` (zero or `m g e3`).
    Linear { grad_p: Vector3<f64> },
    /// `U = w^T p + s V(r)`, `w` at `w_offset` in the parameters.
    Learned { net: MlpLayout, w_offset: usize, scale: f64 },
}

/// The resolved input matrix.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum BHead {
    /// Column-major 6 x inputs.
    Known(Vec<f64>),
    /// `B_ij = entry_scale[i + 6 j] * o_ij`.
    Learned { net: MlpLayout, entry_scale: Vec<f64> },
}

/// The resolved structure: where every parameter lives.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Heads {
    pub inputs: usize,
    pub mass: [MassHead; 2],
    pub pot: PotHead,
    pub b: BHead,
    pub num_params: usize,
}

fn bad(field: &'static str, value: String, reason: &'static str) -> ModelError {
    ModelError::InvalidParameter { field, value, reason }
}

fn check_hidden(field: &'static str, hidden: &[usize]) -> Result<(), ModelError> {
    if hidden.contains(&0) {
        return Err(bad(field, format!("{hidden:?}"), "hidden widths must be positive"));
    }
    Ok(())
}

fn check_positive(field: &'static str, x: f64) -> Result<(), ModelError> {
    if !(x.is_finite() && x > 0.0) {
        return Err(bad(field, format!("{x}"), "must be positive and finite"));
    }
    Ok(())
}

fn mlp_sizes(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    let mut s = vec![input];
    s.extend_from_slice(hidden);
    s.push(output);
    s
}

impl Heads {
    pub(crate) fn resolve(config: &ModelConfig) -> Result<Self, ModelError> {
        if config.inputs == 0 {
            return Err(bad("model.inputs", "0".into(), "must be at least 1"));
        }
        let mut offset = 0;
        let mass_head =
            |field: &'static str, c: &MassBlockConfig, offset: &mut usize| -> Result<MassHead, ModelError> {
                Ok(match c {
                    MassBlockConfig::KnownMass { mass_kg } => {
                        check_positive(field, *mass_kg)?;
                        MassHead::Known {
                            a: Matrix3::identity() / *mass_kg,
                            a_inv: Matrix3::identity() * *mass_kg,
                        }
                    }
                    MassBlockConfig::KnownInertia { inertia_kg_m2 } => {
                        let j = Matrix3::from_fn(|i, k| inertia_kg_m2[i][k]);
                        let sym = (j - j.transpose()).amax() <= 1e-12 * j.amax();
                        let chol = j.cholesky().filter(|_| sym && j.iter().all(|x| x.is_finite()));
                        let Some(chol) = chol else {
                            return Err(bad(
                                field,
                                format!("{inertia_kg_m2:?}"),
                                "inertia must be symmetric positive definite",
                            ));
                        };
                        MassHead::Known { a: chol.inverse(), a_inv: j }
                    }
                    MassBlockConfig::Learned { hidden, scale, epsilon, .. } => {
                        check_hidden(field, hidden)?;
                        check_positive(field, *scale)?;
                        check_positive(field, *epsilon)?;
                        let net = MlpLayout { sizes: mlp_sizes(NET_INPUT, hidden, 6), offset: *offset };
                        *offset += net.num_params();
                        MassHead::Learned { net, scale: *scale, eps: *epsilon }
                    }
                })
            };
        let lin = mass_head("model.linear_mass", &config.linear_mass, &mut offset)?;
        let ang = mass_head("model.angular_mass", &config.angular_mass, &mut offset)?;
        let pot = match &config.potential {
            PotentialConfig::Zero => PotHead::Linear { grad_p: Vector3::zeros() },
            PotentialConfig::Gravity { mass_kg, gravity_m_s2 } => {
                check_positive("model.potential.mass_kg", *mass_kg)?;
                if !gravity_m_s2.is_finite() {
                    return Err(bad(
                        "model.potential.gravity_m_s2",
                        format!("{gravity_m_s2}"),
                        "must be finite",
                    ));
                }
                PotHead::Linear { grad_p: Vector3::new(0.0, 0.0, mass_kg * gravity_m_s2) }
            }
            PotentialConfig::Learned { hidden, scale, .. } => {
                check_hidden("model.potential.hidden", hidden)?;
                check_positive("model.potential.scale", *scale)?;
                let w_offset = offset;
                offset += 3;
                let net = MlpLayout { sizes: mlp_sizes(NET_INPUT, hidden, 1), offset };
                offset += net.num_params();
                PotHead::Learned { net, w_offset, scale: *scale }
            }
        };
        let m = config.inputs;
        let b = match &config.input_matrix {
            InputMatrixConfig::Identity => {
                if m != 6 {
                    return Err(bad(
                        "model.input_matrix",
                        format!("identity with {m} inputs"),
                        "identity needs 6 inputs",
                    ));
                }
                let mut v = vec![0.0; 36];
                for i in 0..6 {
                    v[i + 6 * i] = 1.0;
                }
                BHead::Known(v)
            }
            InputMatrixConfig::Known { rows } => {
                if rows.len() != 6
                    || rows.iter().any(|r| r.len() != m)
                    || rows.iter().flatten().any(|x| !x.is_finite())
                {
                    return Err(bad(
                        "model.input_matrix.rows",
                        format!("{rows:?}"),
                        "must be 6 rows of `inputs` finite numbers",
                    ));
                }
                let mut v = vec![0.0; 6 * m];
                for i in 0..6 {
                    for j in 0..m {
                        v[i + 6 * j] = rows[i][j];
                    }
                }
                BHead::Known(v)
            }
            InputMatrixConfig::Learned { hidden, scale, normalized, control_rms, .. } => {
                check_hidden("model.input_matrix.hidden", hidden)?;
                check_positive("model.input_matrix.scale", *scale)?;
                let net = MlpLayout { sizes: mlp_sizes(NET_INPUT, hidden, 6 * m), offset };
                offset += net.num_params();
                let mut entry_scale = vec![*scale; 6 * m];
                if *normalized {
                    let block_scale = |h: &MassHead| match h {
                        MassHead::Known { a, .. } => a.trace() / 3.0,
                        MassHead::Learned { scale, .. } => *scale,
                    };
                    let rows = [block_scale(&lin), block_scale(&ang)];
                    let rms = match control_rms {
                        Some(v) => {
                            if v.len() != m || v.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
                                return Err(bad(
                                    "model.input_matrix.control_rms",
                                    format!("{v:?}"),
                                    "must be one positive number per input",
                                ));
                            }
                            v.clone()
                        }
                        None => vec![1.0; m],
                    };
                    for j in 0..m {
                        for i in 0..6 {
                            entry_scale[i + 6 * j] /= rows[i / 3] * rms[j];
                        }
                    }
                }
                BHead::Learned { net, entry_scale }
            }
        };
        Ok(Self { inputs: m, mass: [lin, ang], pot, b, num_params: offset })
    }

    /// Every network with its name (for checkpoints and FLOP counts).
    pub(crate) fn nets(&self) -> Vec<(&'static str, &MlpLayout)> {
        let mut v = Vec::new();
        if let MassHead::Learned { net, .. } = &self.mass[0] {
            v.push(("linear_mass", net));
        }
        if let MassHead::Learned { net, .. } = &self.mass[1] {
            v.push(("angular_mass", net));
        }
        if let PotHead::Learned { net, .. } = &self.pot {
            v.push(("potential", net));
        }
        if let BHead::Learned { net, .. } = &self.b {
            v.push(("input_matrix", net));
        }
        v
    }
}

/// The output index of entry `(i, j)`, `i >= j`, of the lower-triangular `L`: the diagonal
/// first, then `(1,0), (2,0), (2,1)`.
pub(crate) const TRIL: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (1, 0), (2, 0), (2, 1)];

/// `L` from the six network outputs.
#[inline]
pub(crate) fn lower_from(o: &[f64]) -> Matrix3<f64> {
    let mut l = Matrix3::zeros();
    for (k, &(i, j)) in TRIL.iter().enumerate() {
        l[(i, j)] = o[k];
    }
    l
}

/// The adjoint of the six outputs from the adjoint of `L` (its lower triangle).
#[inline]
pub(crate) fn lower_adjoint(l_hat: &Matrix3<f64>, out: &mut [f64]) {
    for (k, &(i, j)) in TRIL.iter().enumerate() {
        out[k] = l_hat[(i, j)];
    }
}

/// `A = s (L L^T + eps I)`.
#[inline]
pub(crate) fn psd_block(l: &Matrix3<f64>, scale: f64, eps: f64) -> Matrix3<f64> {
    (l * l.transpose() + Matrix3::identity() * eps) * scale
}

/// The inverse of a symmetric positive definite 3 x 3 block.
#[inline]
pub(crate) fn spd_inverse(a: &Matrix3<f64>) -> Matrix3<f64> {
    match a.cholesky() {
        Some(c) => c.inverse(),
        None => Matrix3::from_element(f64::NAN),
    }
}

/// The rows `r_i` of `R` in `q`.
#[inline]
pub(crate) fn rows_of(q: &[f64]) -> [Vector3<f64>; 3] {
    [Vector3::new(q[3], q[4], q[5]), Vector3::new(q[6], q[7], q[8]), Vector3::new(q[9], q[10], q[11])]
}

/// Scratch storage of the one-sample path, one per thread.
#[derive(Default)]
struct Scratch {
    acts: SingleActs,
    out: Vec<f64>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// The learned SE(3) Hamiltonian model: networks for the unknown parts of `M^-1(q)`, `U(q)`
/// and `B(q)` (section 3.1), with exact derivatives. Implements [`HamiltonianModel`].
#[derive(Clone, Debug, PartialEq)]
pub struct NeuralHamiltonian {
    config: ModelConfig,
    heads: Heads,
    params: Vec<f64>,
}

impl NeuralHamiltonian {
    /// A model with the structure `config` and parameters initialized from `seed`
    /// (Glorot-uniform hidden layers; each `L` starts at the identity, `B` and `V` at zero).
    pub fn new(config: &ModelConfig, seed: u64) -> Result<Self, ModelError> {
        let heads = Heads::resolve(config)?;
        let mut params = vec![0.0; heads.num_params];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let eye = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0];
        for (head, c) in heads.mass.iter().zip([&config.linear_mass, &config.angular_mass]) {
            if let (MassHead::Learned { net, .. }, MassBlockConfig::Learned { init_output_gain, .. }) =
                (head, c)
            {
                net.initialize(&mut params, *init_output_gain, Some(&eye), &mut rng);
            }
        }
        if let (PotHead::Learned { net, .. }, PotentialConfig::Learned { init_output_gain, .. }) =
            (&heads.pot, &config.potential)
        {
            net.initialize(&mut params, *init_output_gain, None, &mut rng);
        }
        if let (BHead::Learned { net, .. }, InputMatrixConfig::Learned { init_output_gain, .. }) =
            (&heads.b, &config.input_matrix)
        {
            net.initialize(&mut params, *init_output_gain, None, &mut rng);
        }
        Ok(Self { config: config.clone(), heads, params })
    }

    /// A model with the structure `config` and the given flat parameters.
    pub fn from_params(config: &ModelConfig, params: Vec<f64>) -> Result<Self, ModelError> {
        let heads = Heads::resolve(config)?;
        if params.len() != heads.num_params {
            return Err(ModelError::WrongLength {
                field: "params",
                actual: params.len(),
                expected: heads.num_params,
            });
        }
        Ok(Self { config: config.clone(), heads, params })
    }

    /// The structure.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The flat parameter vector.
    pub fn params(&self) -> &[f64] {
        &self.params
    }

    /// Mutable access to the flat parameters (for optimizers).
    pub fn params_mut(&mut self) -> &mut [f64] {
        &mut self.params
    }

    /// The number of learned parameters.
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// Which parameters are weight-matrix entries (decayed by weight decay); biases and the
    /// potential's `w` are not.
    pub fn weight_mask(&self) -> Vec<bool> {
        let mut mask = vec![false; self.params.len()];
        for (_, net) in self.heads.nets() {
            for l in 0..net.layers() {
                let w0 = net.weight_offset(l);
                mask[w0..w0 + net.sizes[l] * net.sizes[l + 1]].fill(true);
            }
        }
        mask
    }

    /// Which parameters belong to a network (weights and biases; not the potential's `w`).
    pub fn network_mask(&self) -> Vec<bool> {
        let mut mask = vec![false; self.params.len()];
        for (_, net) in self.heads.nets() {
            mask[net.offset..net.offset + net.num_params()].fill(true);
        }
        mask
    }

    pub(crate) fn heads(&self) -> &Heads {
        &self.heads
    }

    /// The parameters as named tensors `(name, shape, values)`: weights as
    /// `[out, in]` row-major (the PyTorch `Linear` layout), biases `[out]`, and `potential.w`.
    pub fn tensors(&self) -> Vec<(String, Vec<usize>, Vec<f64>)> {
        let mut v = Vec::new();
        for (name, net) in self.heads.nets() {
            for l in 0..net.layers() {
                let (ni, no) = (net.sizes[l], net.sizes[l + 1]);
                let w = &self.params[net.weight_offset(l)..][..ni * no];
                let mut row_major = vec![0.0; ni * no];
                for i in 0..no {
                    for j in 0..ni {
                        row_major[i * ni + j] = w[i + j * no];
                    }
                }
                v.push((format!("{name}.{l}.weight"), vec![no, ni], row_major));
                v.push((
                    format!("{name}.{l}.bias"),
                    vec![no],
                    self.params[net.bias_offset(l)..][..no].to_vec(),
                ));
            }
        }
        if let PotHead::Learned { w_offset, .. } = &self.heads.pot {
            v.push(("potential.w".to_string(), vec![3], self.params[*w_offset..w_offset + 3].to_vec()));
        }
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    /// The inverse of [`Self::tensors`]: a model of structure `config` from named tensors.
    /// Errors name the missing or mis-shaped tensor.
    pub fn from_tensors(
        config: &ModelConfig,
        tensors: &[(String, Vec<usize>, Vec<f64>)],
    ) -> Result<Self, TrainError> {
        let heads = Heads::resolve(config)?;
        let mut params = vec![0.0; heads.num_params];
        let find = |name: &str, shape: &[usize]| -> Result<&Vec<f64>, TrainError> {
            let t = tensors
                .iter()
                .find(|t| t.0 == name)
                .ok_or(TrainError::MissingTensor { name: name.to_string() })?;
            if t.1 != shape || t.2.len() != shape.iter().product::<usize>() {
                return Err(TrainError::TensorShape {
                    name: name.to_string(),
                    actual: t.1.clone(),
                    expected: shape.to_vec(),
                });
            }
            Ok(&t.2)
        };
        for (name, net) in heads.nets() {
            for l in 0..net.layers() {
                let (ni, no) = (net.sizes[l], net.sizes[l + 1]);
                let w = find(&format!("{name}.{l}.weight"), &[no, ni])?;
                let off = net.weight_offset(l);
                for i in 0..no {
                    for j in 0..ni {
                        params[off + i + j * no] = w[i * ni + j];
                    }
                }
                let b = find(&format!("{name}.{l}.bias"), &[no])?;
                params[net.bias_offset(l)..][..no].copy_from_slice(b);
            }
        }
        if let PotHead::Learned { w_offset, .. } = &heads.pot {
            params[*w_offset..w_offset + 3].copy_from_slice(find("potential.w", &[3])?);
        }
        Ok(Self { config: config.clone(), heads, params })
    }

    /// Runs one network's forward pass on the rotation part of `q` into the scratch output.
    fn with_net<R>(&self, net: &MlpLayout, q: &Vector12, f: impl FnOnce(&mut Scratch) -> R) -> R {
        SCRATCH.with(|s| {
            let mut s = s.borrow_mut();
            let s = &mut *s;
            s.out.resize(net.output(), 0.0);
            net.forward_single(&self.params, &q.as_slice()[3..12], &mut s.acts, &mut s.out);
            f(s)
        })
    }

    /// The block `b` (0 linear, 1 angular) of `M^-1(q)` and, for learned blocks, `L`.
    fn mass_block(&self, b: usize, q: &Vector12) -> (Matrix3<f64>, Option<Matrix3<f64>>) {
        match &self.heads.mass[b] {
            MassHead::Known { a, .. } => (*a, None),
            MassHead::Learned { net, scale, eps } => self.with_net(net, q, |s| {
                let l = lower_from(&s.out);
                (psd_block(&l, *scale, *eps), Some(l))
            }),
        }
    }

    /// `B(q)` as a 6 x inputs matrix.
    pub fn input_matrix(&self, q: &Vector12) -> OMatrix<f64, U6, Dyn> {
        let mut b = OMatrix::<f64, U6, Dyn>::zeros(self.heads.inputs);
        self.input_matrix_into(q, &mut b);
        b
    }

    /// `B(q)` into `b` (6 x inputs, no allocation).
    fn input_matrix_into(&self, q: &Vector12, b: &mut OMatrix<f64, U6, Dyn>) {
        let dst = b.as_mut_slice();
        match &self.heads.b {
            BHead::Known(v) => dst.copy_from_slice(v),
            BHead::Learned { net, entry_scale } => self.with_net(net, q, |s| {
                for ((d, o), e) in dst.iter_mut().zip(&s.out).zip(entry_scale) {
                    *d = o * e;
                }
            }),
        }
    }

    /// `M^-1(q)` (6 x 6).
    pub fn inverse_mass(&self, q: &Vector12) -> Matrix6<f64> {
        let mut m = Matrix6::zeros();
        for b in 0..2 {
            let (a, _) = self.mass_block(b, q);
            m.fixed_view_mut::<3, 3>(3 * b, 3 * b).copy_from(&a);
        }
        m
    }
}

impl HamiltonianModel for NeuralHamiltonian {
    fn input_dim(&self) -> usize {
        self.heads.inputs
    }

    fn evaluate(&self, q: &Vector12, out: &mut ModelTerms) {
        out.m_inv = self.inverse_mass(q);
        if out.b.ncols() != self.heads.inputs {
            // Storage made for another model: the only allocating case.
            out.b = OMatrix::<f64, U6, Dyn>::zeros(self.heads.inputs);
        }
        self.input_matrix_into(q, &mut out.b);
        let p = Vector3::new(q[0], q[1], q[2]);
        out.grad_potential = Vector12::zeros();
        match &self.heads.pot {
            PotHead::Linear { grad_p } => {
                out.potential = grad_p.dot(&p);
                out.grad_potential.fixed_rows_mut::<3>(0).copy_from(grad_p);
            }
            PotHead::Learned { net, w_offset, scale } => {
                let w = Vector3::from_column_slice(&self.params[*w_offset..w_offset + 3]);
                let (v, grad) = self.with_net(net, q, |s| {
                    let v = s.out[0];
                    let mut g = [0.0; NET_INPUT];
                    net.cotangent_single(&self.params, &mut s.acts, &[1.0], &mut g);
                    (v, g)
                });
                out.potential = w.dot(&p) + scale * v;
                out.grad_potential.fixed_rows_mut::<3>(0).copy_from(&w);
                for k in 0..NET_INPUT {
                    out.grad_potential[3 + k] = scale * grad[k];
                }
            }
        }
    }

    fn kinetic_gradient(&self, q: &Vector12, p: &Vector6<f64>) -> Vector12 {
        let mut g = Vector12::zeros();
        for b in 0..2 {
            if let MassHead::Learned { net, scale, .. } = &self.heads.mass[b] {
                let pb = Vector3::new(p[3 * b], p[3 * b + 1], p[3 * b + 2]);
                let grad = self.with_net(net, q, |s| {
                    let l = lower_from(&s.out);
                    // T = s/2 |L^T p|^2, dT/dL = s p (L^T p)^T.
                    let gl = pb * (l.transpose() * pb).transpose() * *scale;
                    let mut ob = [0.0; 6];
                    lower_adjoint(&gl, &mut ob);
                    let mut xb = [0.0; NET_INPUT];
                    net.cotangent_single(&self.params, &mut s.acts, &ob, &mut xb);
                    xb
                });
                for k in 0..NET_INPUT {
                    g[3 + k] += grad[k];
                }
            }
        }
        g
    }

    fn m_inv_rate(&self, q: &Vector12, q_dot: &Vector12) -> Matrix6<f64> {
        let mut m = Matrix6::zeros();
        for b in 0..2 {
            if let MassHead::Learned { net, scale, .. } = &self.heads.mass[b] {
                let adot = self.with_net(net, q, |s| {
                    let l = lower_from(&s.out);
                    let mut od = [0.0; 6];
                    net.tangent_single(&self.params, &mut s.acts, &q_dot.as_slice()[3..12], &mut od);
                    let ld = lower_from(&od);
                    (ld * l.transpose() + l * ld.transpose()) * *scale
                });
                m.fixed_view_mut::<3, 3>(3 * b, 3 * b).copy_from(&adot);
            }
        }
        m
    }
}
