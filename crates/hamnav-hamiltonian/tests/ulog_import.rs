//! PX4 ULog import: the frame conversion as math (NED/FRD to ENU/FLU), synthetic logs
//! written by `ulog_writer` (exact values after resampling, the held input, gaps, dropouts,
//! segment selection, windows of a varying input), and a real PX4 SITL log (
//! pyulog's `sample_px4_events.ulg` with only the topics read, see `tests/data/README.md`) checked for consistency
//! of its own topics in hamnav's frames.

mod ulog_writer;

use std::path::{Path, PathBuf};

use hamnav_hamiltonian::{
    ImportError, ImportFormat, ImportOptions, UlogInput, UlogOptions, WindowControl, Windowing,
    body_velocity_flu, enu_flu_from_ned_frd, enu_from_ned, import_files, ned_frd_from_enu_flu, read_ulog,
    read_ulog_samples,
};
use hamnav_lie::{orthonormality_error, pose_from_coords, rotation_from_uniform, so3_log};
use nalgebra::{Matrix3, Vector3};
use ulog_writer::{Flight, command, yaw_ned};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hamnav-ulog-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir(name).join(format!("{name}.ulg"));
    std::fs::write(&p, bytes).unwrap();
    p
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/px4_events_filtered.ulg")
}

// ---------------------------------------------------------------------------------------
// Frames

#[test]
fn level_nose_north_is_yaw_plus_90_degrees_in_enu() {
    let r = enu_flu_from_ned_frd(&Matrix3::identity());
    // ENU yaw +90 deg: body x (forward) points north (ENU y), body y (left) west, z up.
    let rz90 = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    assert_eq!(r, rz90);
    // Nose east in PX4 (yaw +90 deg about down) is ENU yaw 0.
    let east = enu_flu_from_ned_frd(&yaw_ned(std::f64::consts::FRAC_PI_2));
    assert!((east - Matrix3::identity()).amax() < 1e-15, "{east}");
    // PX4 yaw rotates clockwise seen from above, ENU yaw anticlockwise: psi_enu = 90 deg - psi_ned.
    for psi in [-2.0, -0.3, 0.0, 0.7, 3.0] {
        let r = enu_flu_from_ned_frd(&yaw_ned(psi));
        let yaw_enu = r[(1, 0)].atan2(r[(0, 0)]);
        let want = std::f64::consts::FRAC_PI_2 - psi;
        let d = (yaw_enu - want + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        assert!(d.abs() < 1e-12, "psi {psi}: ENU yaw {yaw_enu}, want {want}");
        assert!((r[(2, 2)] - 1.0).abs() < 1e-15);
    }
}

#[test]
fn nose_up_pitch_stays_nose_up_and_positions_swap() {
    // PX4 pitch +0.3 rad about FRD y (right wing): the nose rises.
    let (s, c) = 0.3f64.sin_cos();
    let pitch_ned = Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c);
    assert!(pitch_ned[(2, 0)] < 0.0, "the nose is up: its down component is negative");
    let r = enu_flu_from_ned_frd(&pitch_ned);
    assert!((r[(2, 0)] - s).abs() < 1e-15, "the nose's up component in ENU is sin(pitch): {r}");
    assert_eq!(enu_from_ned() * Vector3::new(1.0, 2.0, 3.0), Vector3::new(2.0, 1.0, -3.0));
}

#[test]
fn frame_conversion_round_trips_keeps_rotations_and_velocities() {
    for i in 0..200 {
        let a =
            [(i as f64 * 0.618_034) % 1.0, (i as f64 * 0.414_214 + 0.1) % 1.0, (i as f64 * 0.732_051) % 1.0];
        let r_ned = rotation_from_uniform(a);
        let r = enu_flu_from_ned_frd(&r_ned);
        assert!(orthonormality_error(&r) < 1e-14 && (r.determinant() - 1.0).abs() < 1e-14);
        assert!((ned_frd_from_enu_flu(&r) - r_ned).amax() < 1e-15);
        // The same world-frame velocity either way: R_enu_flu v_flu = T v_ned, and the body
        // rate's world vector likewise.
        let v_ned = Vector3::new(1.0 - a[0], 2.0 * a[1], -a[2]);
        let w_frd = Vector3::new(a[2] - 0.5, 0.3, -1.0 + a[0]);
        let z = body_velocity_flu(&r_ned, &v_ned, &w_frd);
        let (v, w) = (Vector3::new(z[0], z[1], z[2]), Vector3::new(z[3], z[4], z[5]));
        assert!((r * v - enu_from_ned() * v_ned).norm() < 1e-14);
        assert!((r * w - enu_from_ned() * (r_ned * w_frd)).norm() < 1e-14);
        // Rotating with a body rate: R(t + h) = R exp(h w^) holds in both conventions.
        let h = 1e-3;
        let next_ned = r_ned * hamnav_lie::so3_exp(&(w_frd * h));
        let w_from_enu = so3_log(&(r.transpose() * enu_flu_from_ned_frd(&next_ned))) / h;
        assert!((w_from_enu - w).norm() < 1e-9, "{w_from_enu} vs {w}");
    }
}

// ---------------------------------------------------------------------------------------
// Synthetic logs

fn opts() -> ImportOptions {
    ImportOptions { format: Some(ImportFormat::Ulog), ..ImportOptions::default() }
}

#[test]
fn synthetic_flight_resamples_to_the_exact_values_with_the_input_held() {
    let f = Flight::default();
    let p = write("exact", &f.write());
    let (table, report) = read_ulog_samples(&p, &UlogOptions::default()).unwrap();
    assert_eq!(report.input_channels, vec![0, 1, 2, 3], "the 4 finite channels of 12");
    assert_eq!(report.body_rates, "vehicle_angular_velocity.xyz");
    let rate = |topic: &str| report.topics.iter().find(|t| t.topic == topic).unwrap().rate_hz;
    assert!((rate("vehicle_attitude") - 100.0).abs() < 1e-6);
    assert!((rate("vehicle_local_position") - 50.0).abs() < 1e-6);
    assert!((rate("actuator_motors") - 25.0).abs() < 1e-6);
    assert!(report.topics.iter().all(|t| t.gaps == 0));
    // Landed for t < 0.5 s: those 50 samples go; the rest (t = 0.5 .. 3.0) is one segment.
    assert_eq!(report.dropped.get("landed"), Some(&50), "{:?}", report.dropped);
    assert_eq!(report.segments.len(), 1);
    assert_eq!(table.t_s.len(), 251);
    assert!((table.t_s[0] - 0.5).abs() < 1e-9);
    for (k, &t) in table.t_s.iter().enumerate() {
        let (p_ned, r_ned) = f.pose(t);
        let (p, r) = pose_from_coords(&table.q[k]);
        assert!((p - enu_from_ned() * p_ned).norm() < 1e-4, "t {t}: p {p}");
        // f32 quaternions: about 1e-7.
        assert!((r - enu_flu_from_ned_frd(&r_ned)).amax() < 1e-6, "t {t}");
        let z = body_velocity_flu(&r_ned, &f.v_ned, &Vector3::new(0.0, 0.0, f.yaw_rate));
        assert!((table.zeta[k] - z).amax() < 1e-5, "t {t}: {} vs {z}", table.zeta[k]);
        assert!((table.zeta[k][5] + f.yaw_rate).abs() < 1e-6, "yaw right in FRD is negative about FLU z");
        // The input held: the last command at or before t (published at k / 25 s).
        let last = ((t * 25.0) + 1e-9).floor() as u64;
        let want: Vec<f64> = command(last).iter().map(|&x| f64::from(x)).collect();
        assert_eq!(table.u[k], want, "t {t}");
    }
}

#[test]
fn body_rates_from_the_attitude_when_no_angular_velocity_is_logged() {
    // The same flight without vehicle_angular_velocity: its messages are left out.
    let f = Flight::default();
    let bytes = f.write();
    let stripped = strip_topic(&bytes, 2);
    let p = write("norates", &stripped);
    let (table, report) = read_ulog_samples(&p, &UlogOptions::default()).unwrap();
    assert!(report.body_rates.contains("derivative"), "{}", report.body_rates);
    for z in &table.zeta {
        assert!((z[5] + f.yaw_rate).abs() < 1e-4, "{z}");
        assert!(z[3].abs() < 1e-4 && z[4].abs() < 1e-4);
    }
}

/// The file without the data messages of `msg_id` (walking its messages).
fn strip_topic(bytes: &[u8], msg_id: u16) -> Vec<u8> {
    let mut out = bytes[..16].to_vec();
    let mut off = 16;
    while off + 3 <= bytes.len() {
        let size = u16::from_le_bytes([bytes[off], bytes[off + 1]]) as usize;
        let end = off + 3 + size;
        let is_it = bytes[off + 2] == b'D' && u16::from_le_bytes([bytes[off + 3], bytes[off + 4]]) == msg_id;
        if !is_it {
            out.extend_from_slice(&bytes[off..end]);
        }
        off = end;
    }
    out
}

#[test]
fn gaps_split_segments_and_are_reported() {
    let f = Flight { gap: Some((1.2, 1.8)), ..Flight::default() };
    let p = write("gap", &f.write());
    let (ds, report) = import_files(std::slice::from_ref(&p), &opts()).unwrap();
    let u = &report.ulog[0];
    let lp = u.topics.iter().find(|t| t.topic == "vehicle_local_position").unwrap();
    assert_eq!(lp.gaps, 1);
    assert!((lp.max_interval_s - 0.6).abs() < 1e-6, "{}", lp.max_interval_s);
    // Samples inside the gap between the messages at 1.2 and 1.8 s (1.21 .. 1.79 s) go.
    assert_eq!(u.dropped.get("gap in vehicle_local_position"), Some(&59), "{:?}", u.dropped);
    assert_eq!(u.segments.len(), 2);
    assert_eq!(report.flights, 2);
    assert_eq!(ds.flight_ids(), vec![0, 1]);
    for w in &ds.windows {
        assert!(w.t_s.iter().all(|&t| !(t > 1.2 + 1e-9 && t < 1.8 - 1e-9)), "{:?}", w.t_s);
    }
}

#[test]
fn time_range_min_speed_and_ground_selection() {
    let f = Flight::default();
    let p = write("select", &f.write());
    let ranged = UlogOptions { time_range_s: Some((1.0, 2.0)), ..UlogOptions::default() };
    let (t, r) = read_ulog_samples(&p, &ranged).unwrap();
    assert_eq!(t.t_s.len(), 101);
    assert!(t.t_s.iter().all(|&x| (1.0..=2.0).contains(&x)));
    assert_eq!(r.dropped.get("outside the time range"), Some(&(301 - 101)));
    let with_ground = UlogOptions { airborne_only: false, ..UlogOptions::default() };
    assert_eq!(read_ulog_samples(&p, &with_ground).unwrap().0.t_s.len(), 301);
    let speed = f.v_ned.norm();
    let too_fast = UlogOptions { min_speed_m_s: speed + 0.01, ..UlogOptions::default() };
    let e = read_ulog_samples(&p, &too_fast).unwrap_err().to_string();
    assert!(e.contains("select.ulg") && e.contains("below the minimum speed"), "{e}");
    assert_eq!(
        read_ulog_samples(&p, &UlogOptions { min_speed_m_s: speed - 0.01, ..ranged }).unwrap().0.t_s.len(),
        101
    );
}

#[test]
fn a_uniform_clock_interpolates_and_holds() {
    let f = Flight::default();
    let p = write("uniform", &f.write());
    let (table, report) =
        read_ulog_samples(&p, &UlogOptions { rate_hz: Some(40.0), ..UlogOptions::default() }).unwrap();
    assert_eq!(report.clock, "uniform 40 Hz");
    for (k, &t) in table.t_s.iter().enumerate() {
        let (p_ned, r_ned) = f.pose(t);
        let (p, r) = pose_from_coords(&table.q[k]);
        assert!((p - enu_from_ned() * p_ned).norm() < 1e-4);
        // Slerp between 100 Hz samples of a constant-rate yaw is exact.
        assert!((r - enu_flu_from_ned_frd(&r_ned)).amax() < 1e-6);
        let last = ((t * 25.0) + 1e-9).floor() as u64;
        assert_eq!(table.u[k], command(last).iter().map(|&x| f64::from(x)).collect::<Vec<_>>(), "t {t}");
    }
}

#[test]
fn windows_of_a_varying_input_hold_its_first_or_mean_value() {
    let f = Flight::default();
    let p = write("windows", &f.write());
    // Holds: the input changes every 4 samples at 100 Hz, so N = 4 and nothing varies.
    let (ds, report) = import_files(std::slice::from_ref(&p), &opts()).unwrap();
    assert_eq!(report.steps, 4);
    assert_eq!(report.varying_control_windows, 0);
    assert_eq!(report.held_control_residual, Some(0.0));
    assert!(ds.len() >= 60);
    // Fixed windows of 8 steps hold two commands each.
    let fixed =
        |c| ImportOptions { windowing: Windowing::Fixed, steps: Some(8), window_control: c, ..opts() };
    let e = import_files(std::slice::from_ref(&p), &fixed(WindowControl::Constant)).unwrap_err().to_string();
    assert!(e.contains("the control changes inside window"), "{e}");
    let (first, rf) = import_files(std::slice::from_ref(&p), &fixed(WindowControl::First)).unwrap();
    let (mean, rm) = import_files(std::slice::from_ref(&p), &fixed(WindowControl::Mean)).unwrap();
    assert_eq!(rf.varying_control_windows, first.len());
    assert_eq!(first.len(), mean.len());
    // The command held at each of a window's 8 intervals: the last published at or before.
    let held = |t: f64| command(((t * 25.0) + 1e-9).floor() as u64).map(f64::from);
    for (wf, wm) in first.windows.iter().zip(&mean.windows) {
        let acting: Vec<[f64; 4]> = wf.t_s[..8].iter().map(|&t| held(t)).collect();
        for m in 0..4 {
            assert_eq!(wf.u[m], acting[0][m]);
            let want = acting.iter().map(|c| c[m]).sum::<f64>() / 8.0;
            assert!((wm.u[m] - want).abs() < 1e-12, "{} vs {want}", wm.u[m]);
        }
    }
    let (res_first, res_mean) = (rf.held_control_residual.unwrap(), rm.held_control_residual.unwrap());
    assert!(res_mean > 0.0 && res_mean < res_first, "mean {res_mean}, first {res_first}");
}

#[test]
fn dropouts_truncation_and_bad_files_are_reported() {
    let f = Flight { dropout_ms: Some(120), ..Flight::default() };
    let bytes = f.write();
    let p = write("dropout", &bytes);
    let (_, report) = import_files(std::slice::from_ref(&p), &opts()).unwrap();
    assert_eq!((report.ulog[0].dropouts, report.ulog[0].dropout_total_ms), (1, 120));
    assert!(
        report.warnings.iter().any(|w| w.contains("dropped data 1 times (120 ms")),
        "{:?}",
        report.warnings
    );
    // Cut inside the last message: the messages before it import, with a warning.
    let p = write("truncated", &bytes[..bytes.len() - 5]);
    let (_, report) = import_files(std::slice::from_ref(&p), &opts()).unwrap();
    assert!(report.ulog[0].incomplete.as_deref().is_some_and(|s| s.contains("truncated")));
    assert!(report.warnings.iter().any(|w| w.contains("truncated.ulg") && w.contains("incomplete")));
    // Not a ULog at all, and a ULog without the input topic.
    let p = write("notulog", b"t,px,py\n1,2,3\n");
    let e = import_files(std::slice::from_ref(&p), &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("notulog.ulg") && e.contains("not a ULog file: offset 0"), "{e}");
    let p = write("noinput", &bytes);
    let o = ImportOptions {
        ulog: UlogOptions { input: UlogInput::Controls, ..UlogOptions::default() },
        ..opts()
    };
    let e = import_files(std::slice::from_ref(&p), &o).unwrap_err();
    assert!(
        matches!(&e, ImportError::MissingColumn { column, .. } if column == "actuator_controls_0"),
        "{e}"
    );
    assert!(e.to_string().contains("actuator_motors"), "the topics found are listed: {e}");
}

// ---------------------------------------------------------------------------------------
// A real PX4 log

/// The relative RMS mismatch of `a` against `b`.
fn rel_rms(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).norm_squared()).sum();
    let den: f64 = b.iter().map(|y| y.norm_squared()).sum();
    (num / den).sqrt()
}

#[test]
fn real_px4_log_reads_and_its_topics_agree_in_hamnav_frames() {
    let path = fixture();
    let log = read_ulog(&path, &["actuator_motors"]).unwrap();
    assert!(log.incomplete.is_none(), "the fixture is cut at a message boundary: {:?}", log.incomplete);
    assert!(log.message_counts.contains_key("vehicle_attitude"));
    let (table, report) = read_ulog_samples(&path, &UlogOptions::default()).unwrap();
    assert_eq!(report.input_topic, "actuator_motors");
    assert_eq!(report.input_channels, vec![0, 1, 2, 3], "a quadrotor: 4 of the 12 motor channels");
    assert!(!report.segments.is_empty());
    // The flight is a vertical take-off, hover and landing (climbing and sinking at up to
    // 0.85 m/s; its body rates are sensor noise of a few mrad/s, too small to check frames
    // with). The ENU position's finite differences must match the body velocity rotated to
    // the world, `R v` (a frame error, e.g. FRD kept for FLU or NED for ENU, flips the
    // vertical component); the same with the body frame left FRD is the control.
    let f = hamnav_hamiltonian::flu_from_frd();
    let (mut dp, mut rv, mut rv_frd) = (vec![], vec![], vec![]);
    let flight = table.flight.as_ref().unwrap();
    for k in 0..table.t_s.len() - 1 {
        if flight[k] != flight[k + 1] {
            continue;
        }
        let dt = table.t_s[k + 1] - table.t_s[k];
        let (p0, r0) = pose_from_coords(&table.q[k]);
        let (p1, r1) = pose_from_coords(&table.q[k + 1]);
        let v = |k: usize| Vector3::new(table.zeta[k][0], table.zeta[k][1], table.zeta[k][2]);
        dp.push((p1 - p0) / dt);
        rv.push(0.5 * (r0 * v(k) + r1 * v(k + 1)));
        rv_frd.push(0.5 * (r0 * f * v(k) + r1 * f * v(k + 1)));
    }
    let (ev, ev_frd) = (rel_rms(&dp, &rv), rel_rms(&dp, &rv_frd));
    eprintln!("real log: {} samples, velocity mismatch {ev:.3} (FRD body: {ev_frd:.3})", table.t_s.len());
    assert!(ev < 0.5, "d/dt p_enu against R v_flu: relative RMS {ev}");
    assert!(ev_frd > 1.5, "the control (body frame left FRD) must not fit: {ev_frd}");
    let peak = table.zeta.iter().map(|z| z.fixed_rows::<3>(0).norm()).fold(0.0, f64::max);
    assert!(peak > 0.5, "the flight climbs and sinks: peak speed {peak} m/s");
}

/// The input the fuzzer found: an info message whose key length (219) runs past its 2 bytes,
/// which px4-ulog 0.6.1 slices unchecked (a panic). Refused before parsing, naming the offset.
#[test]
fn regression_info_message_with_a_key_past_its_end() {
    let mut bytes = ulog_writer::Writer::new(0).bytes;
    let offset = bytes.len();
    bytes.extend_from_slice(&[2, 0, b'I', 219, b'x']);
    let p = write("badinfo", &bytes);
    let e = read_ulog(&p, &[]).unwrap_err().to_string();
    assert!(e.contains("badinfo.ulg") && e.contains(&format!("offset {offset}: message 'I'")), "{e}");
    assert!(e.contains("key of 219 bytes runs past its end"), "{e}");
}
