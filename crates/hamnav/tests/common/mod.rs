//! What the app's tests share: small simulated datasets and training configurations, the small
//! scenarios' sensor, fresh folders.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use hamnav_hamiltonian::{Dataset, DatasetMeta, Dynamics, Integrator, RigidBody, VelocityState, Window};
use hamnav_lie::{coords_from_pose, so3_exp};
use nalgebra::{Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A fresh, empty folder for test `name` of this test binary's process.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "hamnav-{}-test-{}-{name}",
        env!("CARGO_CRATE_NAME"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Cuts a flight of the true hexarotor into contiguous 5-step windows at 120 Hz (4 physics
/// steps per sample), window `i` under control `control(i, state at its start)`, each
/// window shifted to start at position 0; the controls are truncated to `inputs` entries.
pub fn fly(
    flight: u32,
    start: VelocityState,
    windows: u32,
    inputs: usize,
    mut control: impl FnMut(u32, &VelocityState) -> Vec<f64>,
) -> Vec<Window> {
    let body = RigidBody::paper_hexarotor();
    let mut dynamics = Dynamics::new(&body);
    let mut x = start;
    let mut t = 0.0;
    let mut out = Vec::new();
    for i in 0..windows {
        let mut u = control(i, &x);
        let (mut ts, mut qs, mut zs) = (vec![t], vec![x.q], vec![x.zeta]);
        for _ in 0..5 {
            for _ in 0..4 {
                x = dynamics.step_velocity(&x, &u, 1.0 / 480.0, Integrator::LieRk4).unwrap();
            }
            t += 1.0 / 120.0;
            ts.push(t);
            qs.push(x.q);
            zs.push(x.zeta);
        }
        u.truncate(inputs);
        let offset = Vector3::new(qs[0][0], qs[0][1], qs[0][2]);
        let q = qs
            .iter()
            .map(|q| {
                let mut q = *q;
                for j in 0..3 {
                    q[j] -= offset[j];
                }
                q
            })
            .collect();
        out.push(Window { flight, index: i, t_s: ts, q, zeta: zs, u, position_offset_m: offset });
    }
    out
}

/// The body-frame force that cancels gravity at the state's attitude.
pub fn hover_force(x: &VelocityState) -> Vector3<f64> {
    let (_, rot) = hamnav_lie::pose_from_coords(&x.q);
    rot.transpose() * Vector3::new(0.0, 0.0, 0.027 * 9.80665)
}

/// Flights of contiguous 5-step windows at 120 Hz under constant near-hover controls.
pub fn flights(n_flights: u32, windows: u32, inputs: usize, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for f in 0..n_flights {
        let mut r = || 2.0 * rng.random::<f64>() - 1.0;
        let rot = so3_exp(&(Vector3::new(r(), r(), r()) * 0.3));
        let start = VelocityState {
            q: coords_from_pose(&Vector3::new(r(), r(), r()), &rot),
            zeta: Vector6::new(0.2 * r(), 0.2 * r(), 0.2 * r(), r(), r(), r()),
        };
        out.extend(fly(f, start, windows, inputs, |_, x| {
            let hover = hover_force(x);
            vec![
                hover.x + 0.02 * r(),
                hover.y + 0.02 * r(),
                hover.z + 0.02 * r(),
                1e-5 * r(),
                1e-5 * r(),
                1e-5 * r(),
            ]
        }));
    }
    Dataset { windows: out }
}

/// A small training configuration (6-wide networks); `ITERATIONS` and `LR` are placeholders.
pub const CONFIG: &str = r#"
seed = 3
[model]
inputs = 6
[model.linear_mass]
kind = "known-mass"
mass_kg = 0.027
[model.angular_mass]
kind = "learned"
hidden = [6]
scale = 1e4
[model.potential]
kind = "gravity"
mass_kg = 0.027
[model.input_matrix]
kind = "learned"
hidden = [6]
[training]
iterations = ITERATIONS
learning_rate = LR
schedule = "cosine"
final_learning_rate = 1e-4
threads = 2
chunk_windows = 3
eval_every = 2
checkpoint_every = 2
[evaluation]
rollout_s = 0.1
rollout = { kind = "lie-rk4", substeps = 2 }
"#;

/// `CONFIG` with `iterations` Adam iterations at learning rate `lr`.
pub fn config(iterations: u64, lr: f64) -> String {
    CONFIG.replace("ITERATIONS", &iterations.to_string()).replace("LR", &format!("{lr:e}"))
}

/// Writes `train` and `test` as `dir/sim-train.mcap` and `dir/sim-test.mcap`.
pub fn write_datasets(dir: &Path, train: &Dataset, test: &Dataset) {
    let meta = DatasetMeta::default();
    train.write(dir.join("sim-train.mcap"), &meta).unwrap();
    test.write(dir.join("sim-test.mcap"), &meta).unwrap();
}

/// The repository's hexarotor URDF, absolute.
pub fn hexarotor_urdf() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/hexarotor.urdf").canonicalize().unwrap()
}

/// The small scenarios' sensor and map: a reduced LiDAR (8 x 120 over +-20 degrees at 10 Hz,
/// 15 m) so that the debug-profile tests stay fast, 0.2 m voxels.
pub const SMALL_SENSOR: &str = "[lidar]\n\
beams = 8\n\
azimuths = 120\n\
elevation_min_rad = -0.35\n\
elevation_max_rad = 0.35\n\
rate_hz = 10.0\n\
range_m = 15.0\n\
[map]\n\
voxel_size_m = 0.2\n\
inflation_margin_m = 0.3\n\
max_hit_range_m = 8.0\n\
";
