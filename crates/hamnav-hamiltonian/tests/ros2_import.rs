//! ROS 2 bags (MCAP, CDR) into the importer: bags written here with the mcap writer (schema
//! encoding `ros2msg`, message encoding `cdr`) at the real format's rates (odometry 50 Hz,
//! motors 200 Hz) come back as the states written, in ENU/FLU and from NED/FRD frames alike,
//! with the input held; malformed messages are errors naming the topic and field, never panics.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use hamnav_hamiltonian::{
    ACTUATOR_MOTORS, ImportFormat, ImportOptions, ODOMETRY, POSE_STAMPED, Ros2Header, Ros2Message,
    Ros2Options, TWIST_STAMPED, WRENCH_STAMPED, WindowControl, Windowing, decode_message, encode_message,
    enu_flu_from_ned_frd, enu_from_ned, flu_from_frd, import_files, read_ros2_samples,
};
use hamnav_lie::coords_from_pose;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hamnav-ros2-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The flown truth in hamnav's frames: position (ENU), `R = world_from_body` (ENU from FLU),
/// body velocities (FLU).
fn truth(t: f64) -> (Vector3<f64>, Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
    let p = Vector3::new(2.0 * t, 0.5 * t.sin(), 1.0 + 0.1 * t);
    let dp = Vector3::new(2.0, 0.5 * t.cos(), 0.1);
    let (yaw, roll) = (0.3 * t, 0.1 * (2.0 * t).sin());
    let r = *(Rotation3::from_euler_angles(roll, 0.0, yaw)).matrix();
    // R' = R [w]x with R = Rz(yaw) Rx(roll): w = Rx^T (0, 0, yaw') + (roll', 0, 0).
    let rx = *Rotation3::from_euler_angles(roll, 0.0, 0.0).matrix();
    let w = rx.transpose() * Vector3::new(0.0, 0.0, 0.3) + Vector3::new(0.2 * (2.0 * t).cos(), 0.0, 0.0);
    (p, r, r.transpose() * dp, w)
}

fn motors(t: f64) -> Vec<f64> {
    (0..4).map(|k| 0.5 + 0.1 * (3.0 * t + k as f64).sin()).collect()
}

fn wxyz(r: &Matrix3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    [q.w, q.i, q.j, q.k]
}

/// A header stamped `t` seconds after the bag's first stamp [`T0_NS`].
fn header(t: f64, frame: &str) -> Ros2Header {
    Ros2Header { stamp_ns: i128::from(T0_NS) + (t * 1e9).round() as i128, frame_id: frame.into() }
}

/// The bag's stamps start here (a ROS time, ns), as a real bag's do.
const T0_NS: u64 = 1_700_000_000_000_000_000;

#[derive(Clone, Copy, PartialEq)]
enum Layout {
    /// nav_msgs/Odometry in `odom` / `base_link` (ENU / FLU).
    OdometryEnu,
    /// nav_msgs/Odometry in `odom_ned` / `base_link_frd` (NED / FRD).
    OdometryNed,
    /// PoseStamped in `map` and TwistStamped in `map` (world-frame velocities).
    PoseTwistWorld,
}

/// Writes a bag of `seconds` of flight: the state at 50 Hz, motors at 200 Hz 3 ms after the
/// state's clock (px4_msgs have no header: they are timed by the log time, 1 ms after), and an
/// input topic with no messages.
fn write_bag(path: &Path, layout: Layout, seconds: f64) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().profile("ros2").create(file).unwrap();
    let channel = |w: &mut mcap::Writer<_>, schema: &str, topic: &str| {
        let s = w.add_schema(schema, "ros2msg", b"# definition omitted").unwrap();
        w.add_channel(s, topic, "cdr", &BTreeMap::new()).unwrap()
    };
    let odom = channel(&mut w, ODOMETRY, "/odom");
    let pose = channel(&mut w, POSE_STAMPED, "/pose");
    let twist = channel(&mut w, TWIST_STAMPED, "/twist");
    let motor = channel(&mut w, ACTUATOR_MOTORS, "/fmu/out/actuator_motors");
    // An input topic with no messages: not a candidate when no input topic is named.
    channel(&mut w, WRENCH_STAMPED, "/wrench_with_no_messages");
    let mut seq = 0;
    let mut put = |w: &mut mcap::Writer<_>, ch: u16, t: f64, schema: &str, m: &Ros2Message| {
        seq += 1;
        let ns = T0_NS + (t * 1e9).round() as u64 + 1_000_000;
        let data = encode_message(schema, m).unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader { channel_id: ch, sequence: seq, log_time: ns, publish_time: ns },
            &data,
        )
        .unwrap();
    };
    let n_state = (seconds * 50.0) as usize;
    let n_motor = (seconds * 200.0) as usize;
    let (t_ned, f) = (enu_from_ned(), flu_from_frd());
    let mut events: Vec<(f64, bool, usize)> = (0..n_state).map(|k| (k as f64 / 50.0, true, k)).collect();
    events.extend((0..n_motor).map(|k| (k as f64 / 200.0 + 0.003, false, k)));
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (t, is_state, _) in events {
        if !is_state {
            let m = Ros2Message::Input { header: Some(header(t, "")), channels: motors(t) };
            put(&mut w, motor, t, ACTUATOR_MOTORS, &m);
            continue;
        }
        let (p, r, v, om) = truth(t);
        match layout {
            Layout::OdometryEnu => {
                let m = Ros2Message::Odometry {
                    header: header(t, "odom"),
                    child_frame_id: "base_link".into(),
                    position: p,
                    orientation_wxyz: wxyz(&r),
                    linear: v,
                    angular: om,
                };
                put(&mut w, odom, t, ODOMETRY, &m);
            }
            Layout::OdometryNed => {
                // R_ned_frd = T R_enu_flu F; body velocities in FRD.
                let m = Ros2Message::Odometry {
                    header: header(t, "odom_ned"),
                    child_frame_id: "base_link_frd".into(),
                    position: t_ned * p,
                    orientation_wxyz: wxyz(&(t_ned * r * f)),
                    linear: f * v,
                    angular: f * om,
                };
                put(&mut w, odom, t, ODOMETRY, &m);
            }
            Layout::PoseTwistWorld => {
                let m =
                    Ros2Message::Pose { header: header(t, "map"), position: p, orientation_wxyz: wxyz(&r) };
                put(&mut w, pose, t, POSE_STAMPED, &m);
                let m = Ros2Message::Twist { header: header(t, "map"), linear: r * v, angular: r * om };
                put(&mut w, twist, t, TWIST_STAMPED, &m);
            }
        }
    }
    w.finish().unwrap();
}

fn options() -> Ros2Options {
    Ros2Options { input_topic: Some("/fmu/out/actuator_motors".into()), ..Ros2Options::default() }
}

#[test]
fn an_odometry_bag_gives_back_the_states_written_and_holds_the_motor_commands() {
    let dir = temp_dir("odometry");
    let path = dir.join("flight.mcap");
    write_bag(&path, Layout::OdometryEnu, 3.0);
    let (table, report) = read_ros2_samples(&path, &options()).unwrap();
    assert_eq!(report.source, "ROS 2 bag (MCAP, CDR)");
    assert_eq!(report.input_channels, vec![0, 1, 2, 3], "the 8 NaN channels are left out");
    let rates: Vec<(String, f64)> = report.topics.iter().map(|t| (t.topic.clone(), t.rate_hz)).collect();
    assert_eq!(rates.len(), 2, "{rates:?}");
    assert!((rates[0].1 - 50.0).abs() < 0.5 && (rates[1].1 - 200.0).abs() < 1.0, "{rates:?}");
    assert!(
        report.frames.contains("`odom` (ENU)") && report.frames.contains("`base_link` (FLU)"),
        "{}",
        report.frames
    );
    // The clock is the odometry's: every stamp but the ones before the first motor command.
    assert_eq!(table.t_s.len(), 149, "{:?}", report.dropped);
    assert_eq!(report.dropped.get("outside /fmu/out/actuator_motors's span"), Some(&1));
    for (k, &t) in table.t_s.iter().enumerate() {
        let (p, r, v, w) = truth(t);
        let q = coords_from_pose(&p, &r);
        assert!((table.q[k] - q).amax() < 1e-9, "t = {t}: q {:?} vs {:?}", table.q[k], q);
        let z = &table.zeta[k];
        assert!(
            (z.fixed_rows::<3>(0) - v).amax() < 1e-9 && (z.fixed_rows::<3>(3) - w).amax() < 1e-9,
            "t = {t}"
        );
        // Held: the last command logged at or before t (at 4 ms past each 5 ms; written with the
        // values of 3 ms past).
        let k_cmd = ((t - 0.004) * 200.0).floor();
        let want = motors(k_cmd / 200.0 + 0.003);
        for (a, b) in table.u[k].iter().zip(&want) {
            assert!((a - b).abs() < 1e-6, "t = {t}: u {:?} vs {want:?}", table.u[k]);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ned_frd_frames_named_by_the_headers_are_converted_to_enu_flu() {
    let dir = temp_dir("ned");
    let enu = dir.join("enu.mcap");
    let ned = dir.join("ned.mcap");
    write_bag(&enu, Layout::OdometryEnu, 2.0);
    write_bag(&ned, Layout::OdometryNed, 2.0);
    let (a, _) = read_ros2_samples(&enu, &options()).unwrap();
    let (b, report) = read_ros2_samples(&ned, &options()).unwrap();
    assert!(report.frames.contains("`odom_ned` (NED)") && report.frames.contains("`base_link_frd` (FRD)"));
    assert_eq!(a.t_s, b.t_s);
    for k in 0..a.t_s.len() {
        assert!((a.q[k] - b.q[k]).amax() < 1e-9, "q at {}", a.t_s[k]);
        assert!((a.zeta[k] - b.zeta[k]).amax() < 1e-9, "zeta at {}", a.t_s[k]);
    }
    // The conversion is the ULog one: R_enu_flu = T R_ned_frd F.
    let (_, r, _, _) = truth(0.5);
    assert!((enu_flu_from_ned_frd(&(enu_from_ned() * r * flu_from_frd())) - r).amax() < 1e-12);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_pose_and_a_world_frame_twist_give_body_velocities() {
    let dir = temp_dir("posetwist");
    let path = dir.join("pt.mcap");
    write_bag(&path, Layout::PoseTwistWorld, 2.0);
    let opts =
        Ros2Options { pose_topic: Some("/pose".into()), twist_topic: Some("/twist".into()), ..options() };
    let (table, report) = read_ros2_samples(&path, &opts).unwrap();
    assert!(report.frames.contains("twist in `map` (world)"), "{}", report.frames);
    assert!(table.t_s.len() > 90);
    for (k, &t) in table.t_s.iter().enumerate() {
        let (_, _, v, w) = truth(t);
        let z = &table.zeta[k];
        assert!(
            (z.fixed_rows::<3>(0) - v).amax() < 1e-9 && (z.fixed_rows::<3>(3) - w).amax() < 1e-9,
            "t = {t}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bag_imports_into_windows_with_its_report_and_time_range() {
    let dir = temp_dir("windows");
    let path = dir.join("flight.mcap");
    write_bag(&path, Layout::OdometryEnu, 4.0);
    let opts = ImportOptions {
        windowing: Windowing::Fixed,
        steps: Some(5),
        window_control: WindowControl::Mean,
        ros2: Ros2Options { rate_hz: Some(50.0), time_range_s: Some((0.5, 3.5)), ..options() },
        ..ImportOptions::default()
    };
    assert_eq!(ImportFormat::from_path(&path), Some(ImportFormat::Ros2));
    let (ds, report) = import_files(std::slice::from_ref(&path), &opts).unwrap();
    assert_eq!(report.input_dim, 4);
    assert_eq!(report.ulog.len(), 1);
    let u = &report.ulog[0];
    assert_eq!(u.segments.len(), 1);
    assert!(
        (u.segments[0].start_s - 0.5).abs() < 0.021 && (u.segments[0].end_s - 3.5).abs() < 0.021,
        "{:?}",
        u.segments
    );
    assert_eq!(report.windows, ds.windows.len());
    assert_eq!(ds.windows.len(), (u.kept_samples - 1) / 5);
    assert!(
        report.held_control_residual.is_some_and(|r| r > 0.0 && r < 0.25),
        "{:?}",
        report.held_control_residual
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_bags_and_topics_are_errors_naming_them() {
    let dir = temp_dir("bad");
    let path = dir.join("flight.mcap");
    write_bag(&path, Layout::OdometryEnu, 1.0);
    // A named topic that is not there, or of the wrong type.
    let e = read_ros2_samples(&path, &Ros2Options { odometry_topic: Some("/nope".into()), ..options() })
        .unwrap_err();
    assert!(
        e.to_string().contains("/nope") && e.to_string().contains("/odom (nav_msgs/msg/Odometry)"),
        "{e}"
    );
    let e = read_ros2_samples(&path, &Ros2Options { input_topic: Some("/odom".into()), ..options() })
        .unwrap_err();
    assert!(e.to_string().contains("topic /odom") && e.to_string().contains("input topic"), "{e}");
    // With no topic named: the bag's one odometry and its one input with messages.
    let (table, _) = read_ros2_samples(&path, &Ros2Options::default()).unwrap();
    assert!(table.t_s.len() > 40);
    // Not an MCAP file.
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not a bag").unwrap();
    let e = read_ros2_samples(&junk, &options()).unwrap_err();
    assert!(e.to_string().contains("junk.mcap") && e.to_string().contains("MCAP"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_truncated_message_names_its_topic_and_field() {
    let m = Ros2Message::Odometry {
        header: header(1.0, "odom"),
        child_frame_id: "base_link".into(),
        position: Vector3::new(1.0, 2.0, 3.0),
        orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        linear: Vector3::zeros(),
        angular: Vector3::zeros(),
    };
    let data = encode_message(ODOMETRY, &m).unwrap();
    assert_eq!(decode_message(ODOMETRY, &data).unwrap(), m);
    // Cut inside the position: the error names the field.
    // Body: stamp 0..8, frame_id 8..17, child_frame_id 20..34, position.x 40..48, y 48..56.
    let e = decode_message(ODOMETRY, &data[..4 + 52]).unwrap_err();
    assert!(e.contains("pose.pose.position.y"), "{e}");
    let e = decode_message(ODOMETRY, &[0, 2, 0, 0, 1]).unwrap_err();
    assert!(e.contains("encapsulation"), "{e}");
    // A string length beyond the message.
    let mut bad = data.clone();
    bad[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = decode_message(ODOMETRY, &bad).unwrap_err();
    assert!(e.contains("header.frame_id"), "{e}");
}

fn schemas() -> impl Strategy<Value = &'static str> {
    prop::sample::select(vec![
        ODOMETRY,
        POSE_STAMPED,
        TWIST_STAMPED,
        ACTUATOR_MOTORS,
        hamnav_hamiltonian::RC_OUT,
        WRENCH_STAMPED,
    ])
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// Arbitrary bytes: an error or a message, never a panic.
    #[test]
    fn arbitrary_bytes_never_panic(schema in schemas(), mut bytes in prop::collection::vec(any::<u8>(), 0..700), le in any::<bool>()) {
        if le && bytes.len() >= 2 {
            bytes[0] = 0;
            bytes[1] = 1;
        }
        let _ = decode_message(schema, &bytes);
    }

    /// A valid message cut or with a byte changed: an error naming a field, or a message.
    #[test]
    fn damaged_messages_are_errors_naming_a_field(schema in schemas(), cut in 0usize..600, flip in 0usize..600, byte in any::<u8>(), t in 0.0f64..1e6) {
        let m = match schema {
            ODOMETRY => Ros2Message::Odometry {
                header: header(t, "odom"), child_frame_id: "base_link".into(), position: Vector3::new(t, 1.0, 2.0),
                orientation_wxyz: [1.0, 0.0, 0.0, 0.0], linear: Vector3::zeros(), angular: Vector3::zeros(),
            },
            POSE_STAMPED => Ros2Message::Pose { header: header(t, "map"), position: Vector3::zeros(), orientation_wxyz: [1.0, 0.0, 0.0, 0.0] },
            TWIST_STAMPED => Ros2Message::Twist { header: header(t, "map"), linear: Vector3::zeros(), angular: Vector3::zeros() },
            WRENCH_STAMPED => Ros2Message::Input { header: Some(header(t, "base_link")), channels: vec![t; 6] },
            _ => Ros2Message::Input { header: Some(header(t, "")), channels: vec![1500.0; 8] },
        };
        let data = encode_message(schema, &m).unwrap();
        if cut < data.len() {
            let e = decode_message(schema, &data[..cut]);
            prop_assert!(e.is_err(), "{} of {} bytes decoded", cut, data.len());
            let e = e.unwrap_err();
            prop_assert!(e.contains("field `") || e.contains("encapsulation"), "{}", e);
        }
        let mut changed = data.clone();
        if flip < changed.len() {
            changed[flip] = byte;
            if let Err(e) = decode_message(schema, &changed) {
                prop_assert!(e.contains("field `") || e.contains("encapsulation"), "{}", e);
            }
        }
    }
}
