//! The PID pose controller: flights from random poses converge to random targets, the
//! control law's terms (gravity feed-forward, gyroscopic compensation, saturation), gain
//! validation, and the zero-order-hold flight recorder.

use hamnav_hamiltonian::{Integrator, RigidBody, STANDARD_GRAVITY_M_S2, VelocityState};
use hamnav_lie::{Pose, so3_exp, so3_log};
use hamnav_sim::{HoldSchedule, PidController, PidError, PidGains, Simulator, SimulatorConfig, fly_holds};
use nalgebra::{Matrix3, Vector3, Vector6};
use rand::{Rng, SeedableRng};

fn random_vec<R: Rng>(rng: &mut R, half: f64) -> Vector3<f64> {
    Vector3::from_fn(|_, _| (2.0 * rng.random::<f64>() - 1.0) * half)
}

fn attitude_error_deg(r: &Matrix3<f64>, r_star: &Matrix3<f64>) -> f64 {
    so3_log(&(r_star.transpose() * r)).norm().to_degrees()
}

#[test]
fn flights_from_random_poses_converge_to_random_targets() {
    let body = RigidBody::paper_hexarotor();
    let schedule = HoldSchedule::from_rates(24.0, 120.0, 4).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut examples = 0;
    for _ in 0..12 {
        let start = VelocityState::from_pose(
            &random_vec(&mut rng, 0.25),
            &so3_exp(&random_vec(&mut rng, 0.3)),
            &random_vec(&mut rng, 0.3),
            &random_vec(&mut rng, 1.5),
        );
        let target = Pose::new(so3_exp(&random_vec(&mut rng, 0.6)), random_vec(&mut rng, 0.5));
        let mut sim =
            Simulator::new(body.clone(), &schedule.simulator_config(Integrator::LieRk4), &start).unwrap();
        let mut pid = PidController::new(PidGains::default(), &body).unwrap();
        pid.set_target(&target).unwrap();
        // Ten seconds: 240 holds.
        let flight = fly_holds(&mut sim, &schedule, 240, |x| pid.update(x, schedule.hold_s())).unwrap();
        let err_p = |k: usize| (flight.states[k].position() - target.translation).norm();
        let err_r = |k: usize| attitude_error_deg(&flight.states[k].rotation(), &target.rotation);
        let (p0, r0) = (err_p(0), err_r(0));
        let last = flight.states.len() - 1;
        // Converged: within 1 cm and 0.1 degree, at rest.
        assert!(err_p(last) < 0.01, "position error {} m (start {p0} m)", err_p(last));
        assert!(err_r(last) < 0.1, "attitude error {} deg (start {r0} deg)", err_r(last));
        assert!(flight.states[last].zeta.norm() < 0.01);
        // And getting closer along the way: the error at every second is below the start's.
        for s in 1..=10 {
            assert!(err_p(s * 120) < p0.max(0.02), "t = {s} s: {} m > start {p0} m", err_p(s * 120));
        }
        // The attitude loop is the faster one: under a degree after 2 s.
        assert!(err_r(240) < 1.0, "attitude error {} deg after 2 s", err_r(240));
        examples += 1;
    }
    assert!(examples >= 3);
}

#[test]
fn at_the_target_the_output_is_the_hover_wrench() {
    let body = RigidBody::paper_hexarotor();
    let rd = so3_exp(&Vector3::new(0.3, -0.2, 1.0));
    let target = Pose::new(rd, Vector3::new(1.0, 2.0, 3.0));
    let mut pid = PidController::new(PidGains::default(), &body).unwrap();
    pid.set_target(&target).unwrap();
    let x = VelocityState::from_pose(&target.translation, &rd, &Vector3::zeros(), &Vector3::zeros());
    let u = pid.update(&x, 1.0 / 24.0);
    let f = rd.transpose() * Vector3::new(0.0, 0.0, body.mass_kg() * STANDARD_GRAVITY_M_S2);
    assert!((u - Vector6::new(f.x, f.y, f.z, 0.0, 0.0, 0.0)).amax() < 1e-15, "{u}");
    assert!(!pid.saturated());
}

#[test]
fn attitude_loop_is_pd_on_the_rotation_error_plus_gyroscopic_compensation() {
    let body = RigidBody::paper_hexarotor();
    let gains = PidGains::default();
    let mut pid = PidController::new(gains.clone(), &body).unwrap();
    let r = so3_exp(&Vector3::new(0.2, 0.1, -0.3));
    let w = Vector3::new(2.0, -1.0, 3.0);
    pid.set_target(&Pose::new(Matrix3::identity(), Vector3::zeros())).unwrap();
    let x = VelocityState::from_pose(&Vector3::zeros(), &r, &Vector3::zeros(), &w);
    let u = pid.update(&x, 1.0 / 24.0);
    let e_r = hamnav_lie::rotation_error(&r, &Matrix3::identity());
    let j = body.inertia_kg_m2();
    let want = w.cross(&(j * w))
        - Vector3::from_fn(|i, _| gains.kr_n_m_per_rad[i] * e_r[i] + gains.kw_n_m_s_per_rad[i] * w[i]);
    assert!((u.fixed_rows::<3>(3) - want).amax() < 1e-18, "{} vs {want}", u.fixed_rows::<3>(3));
}

#[test]
fn saturation_keeps_the_direction_and_the_limits() {
    let body = RigidBody::paper_hexarotor();
    let gains = PidGains::default();
    let mut pid = PidController::new(gains.clone(), &body).unwrap();
    pid.set_target(&Pose::new(Matrix3::identity(), Vector3::new(30.0, -20.0, 10.0))).unwrap();
    let x = VelocityState::from_pose(
        &Vector3::zeros(),
        &Matrix3::identity(),
        &Vector3::zeros(),
        &Vector3::new(0.0, 0.0, 90.0),
    );
    let u = pid.update(&x, 1.0 / 24.0);
    assert!(pid.saturated());
    for i in 0..3 {
        assert!(u[i].abs() <= gains.max_force_n[i] * (1.0 + 1e-15));
        assert!(u[3 + i].abs() <= gains.max_torque_n_m[i] * (1.0 + 1e-15));
    }
    // One component sits at its limit and the direction is the unsaturated one's.
    let f = u.fixed_rows::<3>(0).into_owned();
    let unsat = Vector3::new(0.0, 0.0, body.mass_kg() * STANDARD_GRAVITY_M_S2)
        + Vector3::from_fn(|i, _| {
            let e = [30.0, -20.0, 10.0][i];
            gains.kp_n_per_m[i] * e - gains.ki_n_per_m_s[i] * (-e / 24.0).clamp(-0.05, 0.05)
        });
    assert!((f.normalize() - unsat.normalize()).amax() < 1e-12, "{f} vs {unsat}");
    assert!((0..3).any(|i| (f[i].abs() - gains.max_force_n[i]).abs() < 1e-15));
}

#[test]
fn integral_is_clamped() {
    let body = RigidBody::paper_hexarotor();
    let mut pid = PidController::new(PidGains::default(), &body).unwrap();
    pid.set_target(&Pose::new(Matrix3::identity(), Vector3::new(5.0, 0.0, 0.0))).unwrap();
    let x = VelocityState::from_pose(
        &Vector3::zeros(),
        &Matrix3::identity(),
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    for _ in 0..1000 {
        pid.update(&x, 1.0 / 24.0);
    }
    assert_eq!(pid.integral_m_s(), &Vector3::new(-0.05, 0.0, 0.0));
    pid.reset();
    assert_eq!(pid.integral_m_s(), &Vector3::zeros());
}

#[test]
fn gains_are_validated_with_the_field_and_value() {
    assert!(PidGains::default().validate().is_ok());
    type Mutation = Box<dyn Fn(&mut PidGains)>;
    let cases: Vec<(Mutation, &str)> = vec![
        (Box::new(|g| g.kp_n_per_m[2] = -1.0), "kp_n_per_m[2] = -1"),
        (Box::new(|g| g.kd_n_s_per_m[0] = 0.0), "kd_n_s_per_m[0] = 0"),
        (Box::new(|g| g.ki_n_per_m_s[1] = f64::NAN), "ki_n_per_m_s[1] = NaN"),
        (Box::new(|g| g.integral_limit_m_s = -0.1), "integral_limit_m_s = -0.1"),
        (Box::new(|g| g.kr_n_m_per_rad[1] = f64::INFINITY), "kr_n_m_per_rad[1] = inf"),
        (Box::new(|g| g.kw_n_m_s_per_rad[2] = -2e-4), "kw_n_m_s_per_rad[2] = -0.0002"),
        (Box::new(|g| g.max_force_n[0] = 0.0), "max_force_n[0] = 0"),
        (Box::new(|g| g.max_torque_n_m[2] = -1.0), "max_torque_n_m[2] = -1"),
    ];
    for (mutate, want) in cases {
        let mut g = PidGains::default();
        mutate(&mut g);
        let e = g.validate().unwrap_err();
        assert!(e.to_string().contains(want), "{e} does not contain {want}");
        assert!(PidController::new(g, &RigidBody::paper_hexarotor()).is_err());
    }
    // A zero integral gain is allowed: it disables the integral.
    let g = PidGains { ki_n_per_m_s: [0.0; 3], ..PidGains::default() };
    assert!(g.validate().is_ok());
}

#[test]
fn gains_from_toml_and_the_generate_data_config_agree_with_the_defaults() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/generate-data.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let table: toml::Table = toml::from_str(&text).unwrap();
    let pid = toml::to_string(&table["pid"]).unwrap();
    let gains = PidGains::from_toml_str(&pid, "generate-data.toml [pid]").unwrap();
    assert_eq!(gains, PidGains::default(), "the documented defaults and the shipped config differ");

    let e = PidGains::from_toml_str(
        &pid.replace("integral_limit_m_s = 0.05", "integral_limit_m_s = -3.0"),
        "g.toml",
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("g.toml: invalid integral_limit_m_s = -3"), "{e}");
    let e = PidGains::from_toml_str(&format!("{pid}\nkq = 1.0\n"), "g.toml").unwrap_err();
    assert!(matches!(e, PidError::File { .. }) && e.to_string().contains("kq"), "{e}");
    let e = PidGains::from_toml_file("/nonexistent/pid.toml").unwrap_err();
    assert!(e.to_string().starts_with("/nonexistent/pid.toml: "), "{e}");
}

#[test]
fn target_is_validated() {
    let mut pid = PidController::new(PidGains::default(), &RigidBody::paper_hexarotor()).unwrap();
    let e = pid.set_target(&Pose::new(Matrix3::identity() * 1.1, Vector3::zeros())).unwrap_err();
    assert!(e.to_string().contains("rotation"), "{e}");
    let e = pid.set_target(&Pose::new(Matrix3::identity(), Vector3::new(f64::NAN, 0.0, 0.0))).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
}

#[test]
fn hold_schedule_and_recorder() {
    let s = HoldSchedule::from_rates(24.0, 120.0, 4).unwrap();
    assert_eq!((s.samples_per_hold(), s.sample_rate_hz(), s.physics_rate_hz()), (5, 120.0, 480.0));
    assert!(HoldSchedule::from_rates(24.0, 100.0, 4).unwrap_err().to_string().contains("whole multiple"));
    assert!(HoldSchedule::from_rates(0.0, 120.0, 4).unwrap_err().to_string().contains("control_rate_hz = 0"));
    assert!(
        HoldSchedule::from_rates(24.0, 120.0, 0)
            .unwrap_err()
            .to_string()
            .contains("physics_steps_per_sample")
    );

    let body = RigidBody::paper_hexarotor();
    let start = VelocityState::from_pose(
        &Vector3::zeros(),
        &Matrix3::identity(),
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    let mut wrong = Simulator::new(body.clone(), &SimulatorConfig::default(), &start).unwrap();
    let s3 = HoldSchedule::from_rates(24.0, 120.0, 3).unwrap();
    assert!(fly_holds(&mut wrong, &s3, 1, |_| Vector6::zeros()).is_err());

    let mut sim = Simulator::new(body.clone(), &s.simulator_config(Integrator::LieRk4), &start).unwrap();
    let mut calls = 0;
    let flight = fly_holds(&mut sim, &s, 3, |_| {
        calls += 1;
        Vector6::new(0.0, 0.0, 0.3 + 0.01 * calls as f64, 0.0, 0.0, 0.0)
    })
    .unwrap();
    assert_eq!(calls, 3);
    assert_eq!(flight.states.len(), 16);
    assert_eq!(flight.hold_samples(1), 5..=10);
    assert_eq!(flight.t_s[5], 5.0 / 120.0);
    assert_eq!(flight.t_s[15], 15.0 / 120.0);
    assert_eq!(flight.controls[2][2], 0.3 + 0.01 * 3.0);
    // A policy returning NaN is refused by the simulator.
    let mut sim = Simulator::new(body, &s.simulator_config(Integrator::LieRk4), &start).unwrap();
    assert!(fly_holds(&mut sim, &s, 1, |_| Vector6::repeat(f64::NAN)).is_err());
}
