//! The geometric controller flies the Crazyflie-class quadrotor of `configs/quadrotor.urdf`
//! (its 6 x 4 rotor map as the input matrix) from tilted, moving starts to a hover at the
//! target with the target's heading, every rotor thrust within its limits; and it refuses a
//! robot that is not a quadrotor.

use hamnav_hamiltonian::{Integrator, VelocityState};
use hamnav_lie::{Pose, so3_exp};
use hamnav_sim::{GeometricController, GeometricGains, Multirotor, Simulator, SimulatorConfig};
use nalgebra::Vector3;

fn config_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs").join(name)
}

fn gains() -> GeometricGains {
    GeometricGains {
        kx_n_per_m: [0.108; 3],
        kv_n_s_per_m: [0.0864; 3],
        kr_n_m_per_rad: [8.96e-4, 8.96e-4, 3.472e-4],
        kw_n_m_s_per_rad: [1.792e-4, 1.792e-4, 1.389e-4],
        thrust_min_n: 0.0,
        thrust_max_n: 0.1489,
        max_tilt_deg: 35.0,
    }
}

#[test]
fn the_quadrotor_is_regulated_to_hover_at_the_target() {
    let robot = Multirotor::from_urdf_file(config_path("quadrotor.urdf")).unwrap();
    let body = robot.rigid_body().clone();
    let mut ctrl = GeometricController::new(gains(), &body).unwrap();
    let config = SimulatorConfig { physics_rate_hz: 480.0, integrator: Integrator::LieRk4 };
    for (k, (tilt, yaw_d)) in [(0.0, 0.0), (0.4, 1.2), (-0.5, -2.5)].into_iter().enumerate() {
        let x0 = VelocityState::from_pose(
            &Vector3::new(0.2 * k as f64, -0.1, 0.3),
            &so3_exp(&Vector3::new(tilt, 0.5 * tilt, 0.3)),
            &Vector3::new(0.2, -0.3, 0.1),
            &Vector3::new(1.0, -1.0, 0.5),
        );
        let target = Pose::new(so3_exp(&(Vector3::z() * yaw_d)), Vector3::new(0.5, 0.4, -0.2));
        ctrl.set_target(&target).unwrap();
        let mut sim = Simulator::new(body.clone(), &config, &x0).unwrap();
        // 8 s at a 24 Hz zero-order hold.
        for _ in 0..(8 * 24) {
            let u = ctrl.update(sim.state());
            assert!(u.iter().all(|t| (0.0..=0.1489).contains(t)), "{u}");
            sim.set_input(u.as_slice()).unwrap();
            sim.step_n(20);
        }
        let x = sim.state();
        assert!((x.position() - target.translation).norm() < 0.01, "case {k}: {}", x.position());
        assert!(x.zeta.norm() < 0.02, "case {k}: {}", x.zeta);
        // Level, with the target's heading.
        let r = x.rotation();
        assert!((r.column(2) - Vector3::z()).norm() < 0.01, "case {k}");
        assert!((r.column(0) - target.rotation.column(0)).norm() < 0.02, "case {k}");
    }
}

#[test]
fn the_hexarotor_is_not_a_quadrotor() {
    let hex = Multirotor::from_urdf_file(config_path("hexarotor.urdf")).unwrap();
    let e = GeometricController::new(gains(), hex.rigid_body()).unwrap_err().to_string();
    assert!(e.contains("4 rotor inputs"), "{e}");
    let bad = GeometricGains { thrust_max_n: 0.0, ..gains() };
    let quad = Multirotor::from_urdf_file(config_path("quadrotor.urdf")).unwrap();
    let e = GeometricController::new(bad, quad.rigid_body()).unwrap_err().to_string();
    assert!(e.contains("thrust_max_n"), "{e}");
}
