//! The closed navigation loop on small worlds with the true model: a small forest and a small
//! cluttered room are crossed with the robot's sphere clear of the true world at every physics
//! step and `Delta E >= 0` at every control step; runs are deterministic for a seed (with LiDAR
//! noise); the run folder holds a Foxglove MCAP log, the plots and `summary.json`; bad input (a
//! world file that does not parse, bad values, a start inside an obstacle or with
//! `Delta E(x0) <= 0`, a goal inside an obstacle or behind a wall) ends with an error naming
//! the file and field, or with a clear status, never a panic or a collision.

mod common;

use common::temp_dir;

use std::path::Path;

use hamnav::navigate::{
    ACTUATION_TOLERANCE_N, BoundsSource, ControlSample, DistanceSource, MethodChoice, NavigationResult,
    NavigationStatus, RunOptions, ScenarioConfig, StepStatus, run_and_write, run_scenario,
};
use hamnav_hamiltonian::RigidBody;

fn urdf() -> String {
    common::hexarotor_urdf().display().to_string()
}

fn truth() -> RigidBody {
    hamnav_sim::Multirotor::from_urdf_file(urdf()).unwrap().rigid_body().clone()
}

/// The common part of the small scenarios: a reduced LiDAR (8 x 120 over +-20 degrees) so that
/// the debug-profile test stays fast, the paper's gains and governor.
fn common(start: [f64; 3], goal: [f64; 3], extra: &str) -> String {
    format!(
        r#"
name = "small"
robot = "{urdf}"
[start]
position_m = {start:?}
[goal]
position_m = {goal:?}
[rates]
physics_hz = 480.0
control_hz = 120.0
planning_hz = 1.0
{sensor}[safety]
distance = "scan_and_map"
[run]
timeout_s = 60.0
no_path_timeout_s = 3.0
{extra}
"#,
        urdf = urdf(),
        sensor = common::SMALL_SENSOR
    )
}

const SMALL_FOREST: &str = r#"
[world]
kind = "custom"
ground_z_m = 0.0
bounds = { min_m = [-2.0, -4.0, -0.5], max_m = [10.0, 4.0, 3.0] }
[[world.primitive]]
shape = "cylinder"
position_m = [2.5, 0.3, 2.0]
radius_m = 0.25
length_m = 4.0
[[world.primitive]]
shape = "cylinder"
position_m = [4.5, -0.9, 2.0]
radius_m = 0.2
length_m = 4.0
[[world.primitive]]
shape = "cylinder"
position_m = [5.5, 1.0, 2.0]
radius_m = 0.3
length_m = 4.0
[[world.primitive]]
shape = "cylinder"
position_m = [7.0, -0.2, 2.0]
radius_m = 0.15
length_m = 4.0
"#;

/// A room 10 m x 6 m x 3 m with a cross wall at x = 4 whose only opening is a 1.6 m door, and a
/// pillar behind it.
const SMALL_ROOM: &str = r#"
[world]
kind = "custom"
ground_z_m = 0.0
bounds = { min_m = [-1.0, -3.0, -0.2], max_m = [9.0, 3.0, 3.2] }
[[world.primitive]]
shape = "box"
position_m = [4.0, -1.9, 1.5]
size_m = [0.2, 2.2, 3.0]
[[world.primitive]]
shape = "box"
position_m = [4.0, 2.2, 1.5]
size_m = [0.2, 1.6, 3.0]
[[world.primitive]]
shape = "box"
position_m = [4.0, 0.6, 2.7]
size_m = [0.2, 1.6, 0.6]
[[world.primitive]]
shape = "box"
position_m = [4.0, 0.0, 3.1]
size_m = [12.0, 8.0, 0.2]
[[world.primitive]]
shape = "cylinder"
position_m = [6.0, 0.6, 1.5]
radius_m = 0.3
length_m = 3.0
"#;

fn scenario(dir: &Path, text: &str) -> ScenarioConfig {
    let file = dir.join("scenario.toml");
    std::fs::write(&file, text).unwrap();
    ScenarioConfig::from_file(&file).unwrap()
}

fn options(model_label: &str) -> RunOptions {
    RunOptions { model_label: model_label.into(), ..Default::default() }
}

fn run(config: &ScenarioConfig) -> NavigationResult {
    run_scenario(config, truth(), &options("true")).unwrap()
}

/// The invariants of every run that flew: the robot's sphere clear at every physics step
/// (the per-control-interval minimum covers them all) and `Delta E >= 0` at every control step.
fn assert_safe(res: &NavigationResult) {
    let s = &res.summary;
    assert!(s.physics_steps > 0);
    // Four physics steps follow every control step but the last.
    assert_eq!(s.physics_steps, (s.control_steps - 1) * 4);
    for smp in &res.samples[..res.samples.len() - 1] {
        assert!(
            smp.min_true_distance_next_m > s.robot_radius_m,
            "t = {}: d(p, O) = {} <= r = {}",
            smp.t_s,
            smp.min_true_distance_next_m,
            s.robot_radius_m
        );
        assert!(smp.delta_e_m2 >= 0.0, "t = {}: Delta E = {}", smp.t_s, smp.delta_e_m2);
    }
    assert!(s.min_clearance_m > 0.0);
    assert!(s.min_delta_e >= 0.0);
    assert_eq!(s.negative_delta_e_steps, 0);
    // The step statistics count what happened: every step once, and a move the step guard
    // rejected as holding, never as tracking.
    assert_eq!(
        s.reference_status_steps.values().sum::<u64>(),
        s.control_steps,
        "{:?}",
        s.reference_status_steps
    );
    let guard = s.reference_status_steps.get("holding_step_guard").copied().unwrap_or(0);
    assert_eq!(guard, s.governor_moves_rejected);
    for smp in &res.samples[..res.samples.len() - 1] {
        assert_eq!(
            smp.move_accepted,
            !matches!(smp.status, StepStatus::HoldingStepGuard | StepStatus::HoldingSaturated),
            "t = {}",
            smp.t_s
        );
    }
    assert_eq!(res.samples.last().map(|x| x.status), Some(StepStatus::Ended));
    assert_premises_counted(res);
}

/// The premise monitors of `summary.json` count exactly the samples that violated each
/// premise, with the worst of them.
fn assert_premises_counted(res: &NavigationResult) {
    let p = &res.summary.premises;
    // One observation per control step, each with its sample (the ending step's too).
    let excess: Vec<f64> =
        res.samples.iter().map(|s| s.premise_sensed_m - s.premise_true_m).filter(|e| *e > 0.0).collect();
    assert_eq!(p.distance.violations, excess.len() as u64, "{p:?}");
    assert_eq!(p.distance.worst, excess.iter().copied().fold(0.0, f64::max));
    // A period's rise against the bound charged for it at the step that applied its input.
    let rises =
        res.samples.windows(2).filter(|w| w[1].hold_rise_m2.is_some_and(|r| r > w[0].hold_bound_m2)).count()
            as u64;
    assert_eq!(p.hold.violations, rises);
    assert_eq!(
        p.held,
        p.distance.violations == 0
            && p.hold.violations == 0
            && p.actuation.violations == 0
            && p.start_ball.held
    );
    // The governor's premise is checked at g, the baselines' at the robot.
    assert_eq!(p.point, if res.summary.method == "governor" { "governor" } else { "robot" });
}

/// A 1 m x 1 m slab 0.65 m above the start (its edge closer than where the +-20 degree LiDAR's
/// top beam reaches its height).
const UNSEEN_SLAB: &str = r#"
[world]
kind = "custom"
ground_z_m = 0.0
bounds = { min_m = [-2.0, -3.0, -0.5], max_m = [6.0, 3.0, 3.0] }
[[world.primitive]]
shape = "box"
position_m = [0.0, 0.0, 2.2]
size_m = [1.0, 1.0, 0.1]
"#;

/// A slab over the start that the +-20 degree LiDAR cannot see (its edge lies closer than where
/// the top beam reaches its height): the sensed `dbar(g, O)` counts only the ground, far beyond
/// the true distance to the slab, so Proposition 1's premise `dbar <= d` fails from the first
/// step, and the monitor says so, apart from the outcome.
#[test]
fn an_unseen_slab_breaks_the_distance_premise_and_the_monitor_reports_it() {
    let dir = temp_dir("unseen-slab");
    let world = UNSEEN_SLAB;
    let config = scenario(&dir, &format!("{}{world}", common([0.0, 0.0, 1.5], [3.0, 0.0, 1.5], "")));
    let res = run(&config);
    let s = &res.summary;
    assert_ne!(s.status, NavigationStatus::Collision, "{}", s.message);
    let p = &s.premises;
    assert!(!p.held);
    assert!(p.distance.violations > 0);
    assert_eq!(p.distance.first_time_s, Some(0.0));
    // The true distance from the start to the slab is 0.65 m; the sensed bound is set by the
    // ground, seen from about 4 m away.
    let first = &res.samples[0];
    assert!((first.premise_true_m - 0.65).abs() < 1e-9, "{}", first.premise_true_m);
    assert!(first.premise_sensed_m > 1.0, "{}", first.premise_sensed_m);
    assert!(p.distance.worst > 0.35, "{:?}", p.distance);
    assert_premises_counted(&res);
}

/// The same slab with the `known_free` bound: the space above the start that the LiDAR never
/// sees stays unknown, so `dbar(g, O)` is at most the distance to it, and the distance premise
/// holds on every step; the start ball (0.5 m, inside the slab's 0.65 m) is a premise the
/// monitor checks too, and a ball reaching into the slab is reported as violated.
#[test]
fn the_known_free_bound_counts_the_unseen_slab() {
    let dir = temp_dir("unseen-slab-known-free");
    let world = UNSEEN_SLAB;
    let text = format!("{}{world}", common([0.0, 0.0, 1.5], [3.0, 0.0, 1.5], ""))
        .replace("distance = \"scan_and_map\"", "distance = \"known_free\"")
        .replace("[start]\n", "[start]\nfree_radius_m = 0.5\n");
    let config = scenario(&dir, &text);
    assert_eq!(config.safety.distance, DistanceSource::KnownFree);
    let res = run(&config);
    let s = &res.summary;
    assert_eq!(s.status, NavigationStatus::Reached, "{}", s.message);
    assert_safe(&res);
    let p = &s.premises;
    assert!(p.distance.held(), "{:?}", p.distance);
    assert_eq!((p.start_ball.radius_m, p.start_ball.held), (0.5, true));
    assert!((p.start_ball.clearance_m - 0.65).abs() < 1e-9, "{:?}", p.start_ball);
    // At the start the bound is the ball's unknown rim, below the slab's 0.65 m.
    let first = &res.samples[0];
    assert!(first.premise_sensed_m <= 0.5 && first.premise_sensed_m > 0.1, "{}", first.premise_sensed_m);
    assert_premises_counted(&res);

    // A start ball reaching into the slab: the flight is what it is, the premise is reported.
    let text = text
        .replace("free_radius_m = 0.5", "free_radius_m = 1.0")
        .replace("timeout_s = 60.0", "timeout_s = 0.5");
    let res = run(&scenario(&dir, &text));
    let p = &res.summary.premises;
    assert!(!p.start_ball.held && !p.held, "{p:?}");
    assert_premises_counted(&res);
}

#[test]
fn small_forest_reaches_the_goal_safely_and_writes_the_outputs() {
    let dir = temp_dir("forest");
    let config = scenario(&dir, &format!("{}{SMALL_FOREST}", common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], "")));
    let out = dir.join("run");
    let res = run_and_write(&config, truth(), options("true"), &out, false, false).unwrap();
    let s = &res.summary;
    assert_eq!(s.status, NavigationStatus::Reached, "{}", s.message);
    assert_safe(&res);
    let t = s.time_to_goal_s.unwrap();
    assert!(t > 5.0 && t < 60.0, "{t}");
    // The scenario leaves the map bounds unset: they come from the world's declared bounds
    // (min [-2, -4, -0.5], max [10, 4, 3]) grown by map.bounds_margin_m = 1 m and floored at
    // their bottom, not from anything else of the true world.
    assert_eq!(s.map_bounds_source, BoundsSource::WorldBounds);
    assert_eq!(s.map_bounds_m, [[-3.0, -5.0, -0.5], [11.0, 5.0, 4.0]]);
    assert!(s.path_length_m >= 9.0 - 0.1 && s.path_length_m < 15.0, "{}", s.path_length_m);
    // Every stage was timed.
    let st = &s.stage_seconds;
    for (name, v) in [
        ("lidar", st.lidar_s),
        ("mapping", st.mapping_s),
        ("distance", st.distance_s),
        ("planning", st.planning_s),
        ("governor", st.governor_s),
        ("control", st.control_s),
        ("physics", st.physics_s),
        ("logging", st.logging_s),
    ] {
        assert!(v > 0.0, "{name} = {v}");
    }
    // summary.json has the documented fields.
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["status"], "reached");
    for key in [
        "time_to_goal_s",
        "path_length_m",
        "min_clearance_m",
        "min_delta_e",
        "real_time_factor",
        "stage_seconds",
    ] {
        assert!(!json[key].is_null(), "{key}");
    }
    for stem in ["top_view", "side_view", "safety", "heading"] {
        for ext in ["png", "svg"] {
            let p = out.join(format!("{stem}.{ext}"));
            assert!(std::fs::metadata(&p).map(|m| m.len() > 1000).unwrap_or(false), "{}", p.display());
        }
    }
    // The MCAP log reads back: its summary section, every topic Foxglove shows with its
    // schema, message counts that match the run, and JSON payloads.
    check_mcap(&out.join("navigation.mcap"), s);
    check_run_record(&out, &config, &res);
    assert!(s.output_errors.is_empty(), "{:?}", s.output_errors);
    // Every legend entry of every plot has its own glyph and colour, and the obstacles are
    // drawn as filled shapes (issue 24).
    let (_, _, world) = hamnav::navigate::load_scenario_assets(&config).unwrap();
    let figures = hamnav::navigate::figures(&world, &res, &config.start_m(), &config.goal_m());
    let names: Vec<&str> = figures.iter().map(|(n, _)| *n).collect();
    assert_eq!(names, ["top_view", "side_view", "safety", "heading"]);
    for (name, figure) in &figures {
        assert!(figure.legend_clashes().is_empty(), "{name}: {:?}", figure.legend_clashes());
    }
    let top = &figures[0].1.panels[0];
    let trees = top.series.iter().find(|s| s.label.starts_with("obstacles at z")).unwrap();
    assert_eq!(trees.style, hamnav_runs::Style::Filled);
    assert!(
        !trees.shapes.is_empty() && trees.shapes.iter().all(|p| p.len() >= 3),
        "{} shapes",
        trees.shapes.len()
    );
    // The first tree (radius 0.25 m at x = 2.5, y = 0.3) is a disc of its true radius: every
    // vertex of its section within the inscribed polygon's tolerance of the circle.
    let disc = trees
        .shapes
        .iter()
        .find(|p| p.iter().all(|(x, y)| (x - 2.5).hypot(y - 0.3) < 0.3))
        .expect("the first tree's section");
    for (x, y) in disc {
        let r = (x - 2.5).hypot(y - 0.3);
        assert!(r <= 0.25 + 1e-9 && r >= 0.25 * (std::f64::consts::PI / 48.0).cos() - 1e-9, "r = {r}");
    }
    // A plot that cannot be written (here its file name is taken by a folder) loses none of
    // the others, and the error names it.
    let blocked = dir.join("blocked");
    std::fs::create_dir_all(blocked.join("top_view.png")).unwrap();
    let (_, _, world) = hamnav::navigate::load_scenario_assets(&config).unwrap();
    let err = hamnav::navigate::write_plots(&blocked, &world, &res, &config.start_m(), &config.goal_m())
        .unwrap_err();
    assert!(format!("{err:#}").contains("top_view"), "{err:#}");
    for stem in ["side_view", "safety", "heading"] {
        assert!(blocked.join(format!("{stem}.png")).is_file(), "{stem}");
    }
    // A second run into the same folder without the log replaces every output of the first:
    // no log or plot of the first run is left beside the new summary.
    let again = run_and_write(&config, truth(), options("true"), &out, true, false).unwrap();
    assert_eq!(again.summary.status, NavigationStatus::Reached);
    let mut left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, ["config.resolved.toml", "provenance.json", "summary.json", "trajectory.csv"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The run folder's reproducibility record: `trajectory.csv` with a line per control step,
/// `config.resolved.toml` that reads back as the same scenario (its files by absolute path),
/// and `provenance.json` with the code version, the seeds and the URDF's SHA-256.
fn check_run_record(out: &Path, config: &ScenarioConfig, res: &NavigationResult) {
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines.next().unwrap().starts_with("t_s,x_m,y_m,z_m,qx,qy,qz,qw,"));
    let rows: Vec<Vec<f64>> =
        lines.map(|l| l.split(',').map(|x| x.parse::<f64>().unwrap()).collect()).collect();
    assert_eq!(rows.len(), res.samples.len());
    let last = (rows.last().unwrap(), res.samples.last().unwrap());
    assert_eq!((last.0[0], last.0[1], last.0[12]), (last.1.t_s, last.1.position_m.x, last.1.delta_e_m2));
    let resolved = ScenarioConfig::from_file(&out.join("config.resolved.toml")).unwrap();
    assert!(resolved.robot.is_absolute(), "{}", resolved.robot.display());
    assert_eq!(resolved.robot, std::path::absolute(config.resolve(&config.robot)).unwrap());
    let same = ScenarioConfig {
        robot: config.robot.clone(),
        base_dir: config.base_dir.clone(),
        source: config.source.clone(),
        ..resolved
    };
    assert_eq!(&same, config, "config.resolved.toml is not the scenario that ran");
    let record: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("provenance.json")).unwrap()).unwrap();
    assert_eq!(record["schema"], "hamnav.provenance/1");
    assert_eq!(record["command"], "navigate");
    assert_eq!(record["config_file"], "config.resolved.toml");
    assert_eq!(record["code"]["hamnav_version"], env!("CARGO_PKG_VERSION"));
    let commit = record["code"]["git_commit"].as_str().unwrap();
    assert!(commit == "unknown" || commit.len() == 40, "{commit}");
    // The LiDAR's noise seed is a seed of the scenario.
    assert!(record["seeds"].as_object().unwrap().keys().any(|k| k.ends_with("seed")), "{}", record["seeds"]);
    let robot = &record["inputs"][0];
    assert_eq!(robot["role"], "robot");
    let urdf = std::fs::read(config.resolve(&config.robot)).unwrap();
    assert_eq!(robot["bytes"], urdf.len() as u64);
    use sha2::Digest as _;
    let hex: String = sha2::Sha256::digest(&urdf).iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(robot["sha256"], hex);
}

/// Reads an MCAP log back with the mcap crate's readers and checks it against the run's summary.
fn check_mcap(path: &Path, s: &hamnav::navigate::Summary) {
    let bytes = std::fs::read(path).unwrap();
    // The summary section: statistics and channels agree with the message stream.
    let summary = mcap::read::Summary::read(&bytes).unwrap().expect("a summary section");
    let stats = summary.stats.as_ref().expect("statistics");
    let mut topics = std::collections::BTreeMap::<String, (String, u64)>::new();
    let mut last_time = std::collections::BTreeMap::<String, u64>::new();
    let mut total = 0u64;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        total += 1;
        let schema = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        assert_eq!(m.channel.message_encoding, "json", "{}", m.channel.topic);
        let json: serde_json::Value = serde_json::from_slice(&m.data)
            .unwrap_or_else(|e| panic!("{}: message does not parse as JSON: {e}", m.channel.topic));
        assert!(json.is_object(), "{}: {json}", m.channel.topic);
        // Log times never go back on a channel.
        let last = last_time.entry(m.channel.topic.clone()).or_insert(0);
        assert!(m.log_time >= *last, "{}: log time {} after {}", m.channel.topic, m.log_time, *last);
        *last = m.log_time;
        match m.channel.topic.as_str() {
            "/safety" => {
                for key in ["delta_e_m2", "energy_m2", "sensed_distance_m", "true_distance_m", "speed_m_s"] {
                    assert!(json[key].is_number(), "/safety {key}: {json}");
                }
                assert!(json["delta_e_m2"].as_f64().unwrap() >= 0.0, "{json}");
            }
            "/robot/pose" | "/governor/reference" => {
                assert!(json["pose"]["position"]["x"].is_number(), "{json}");
                assert!(json["pose"]["orientation"]["w"].is_number(), "{json}");
            }
            "/lidar/points" => {
                assert!(json["point_stride"].as_u64().unwrap_or(0) > 0, "{json}");
                assert!(json["fields"].as_array().is_some_and(|f| !f.is_empty()), "{json}");
            }
            "/map/occupied" | "/map/occupied_local" => {
                assert!(json["entities"][0]["cubes"].is_array(), "{json}");
            }
            _ => {}
        }
        topics.entry(m.channel.topic.clone()).or_insert((schema, 0)).1 += 1;
    }
    assert_eq!(stats.message_count, total);
    let mut by_topic = std::collections::BTreeMap::new();
    for (id, n) in &stats.channel_message_counts {
        by_topic.insert(summary.channels[id].topic.clone(), *n);
    }
    for (topic, (_, n)) in &topics {
        assert_eq!(by_topic.get(topic), Some(n), "{topic}");
    }
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransform"),
        ("/robot/pose", "foxglove.PoseInFrame"),
        ("/governor/reference", "foxglove.PoseInFrame"),
        ("/governor/scene", "foxglove.SceneUpdate"),
        ("/path", "foxglove.SceneUpdate"),
        ("/lidar/points", "foxglove.PointCloud"),
        ("/map/occupied_local", "foxglove.SceneUpdate"),
        ("/map/occupied", "foxglove.SceneUpdate"),
        ("/world/ground_truth", "foxglove.SceneUpdate"),
        ("/robot/model", "foxglove.SceneUpdate"),
        ("/safety", "hamnav.Safety"),
        ("/premises", "hamnav.Premises"),
    ] {
        let (sn, n) = topics.get(topic).unwrap_or_else(|| panic!("no {topic} in {topics:?}"));
        assert_eq!(sn, schema, "{topic}");
        assert!(*n > 0, "{topic}");
    }
    // One control log every 1/30 s of the 120 Hz loop, one scan in five, the final map once.
    let control_logs = s.control_steps.div_ceil(4);
    for topic in ["/tf", "/robot/pose", "/governor/reference", "/governor/scene", "/safety", "/premises"] {
        let n = topics[topic].1;
        assert!(
            n + 1 >= control_logs && n <= control_logs + 1,
            "{topic}: {n} messages, {control_logs} expected"
        );
    }
    let scans = topics["/lidar/points"].1;
    assert!(scans + 1 >= s.scans / 5 && scans <= s.scans / 5 + 2, "{scans} scans logged of {}", s.scans);
    assert_eq!(topics["/map/occupied"].1, 1);
}

#[test]
fn small_cluttered_room_is_crossed_through_the_door_safely() {
    let dir = temp_dir("room");
    let config = scenario(&dir, &format!("{}{SMALL_ROOM}", common([1.0, 0.0, 1.5], [8.0, 0.0, 1.5], "")));
    let res = run(&config);
    assert_eq!(res.summary.status, NavigationStatus::Reached, "{}", res.summary.message);
    assert_safe(&res);
    // It went through the door (y in [-0.8, 0.6] at the wall, below the lintel at 2.4 m).
    let at_wall = res
        .samples
        .iter()
        .min_by(|a, b| (a.position_m.x - 4.0).abs().total_cmp(&(b.position_m.x - 4.0).abs()))
        .unwrap();
    assert!(
        at_wall.position_m.y > -0.8 && at_wall.position_m.y < 1.4 && at_wall.position_m.z < 2.4,
        "{:?}",
        at_wall.position_m
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn runs_are_deterministic_for_a_seed_with_lidar_noise() {
    let dir = temp_dir("determinism");
    let text = format!("{}{SMALL_FOREST}", common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], ""))
        .replace("range_m = 15.0", "range_m = 15.0\nrange_noise_std_m = 0.01\nseed = 7");
    let config = scenario(&dir, &text);
    let a = run(&config);
    let b = run(&config);
    assert_eq!(a.summary.status, NavigationStatus::Reached, "{}", a.summary.message);
    assert_safe(&a);
    assert_eq!(a.samples, b.samples);
    assert_eq!(a.summary.min_delta_e, b.summary.min_delta_e);
    assert_eq!(a.summary.time_to_goal_s, b.summary.time_to_goal_s);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_world_file_that_does_not_parse_is_an_error_naming_it() {
    let dir = temp_dir("bad-world");
    std::fs::write(dir.join("broken.toml"), "kind = \"forest\"\nseed = [1, 2\n").unwrap();
    let text = common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], "[world]\nkind = \"file\"\npath = \"broken.toml\"\n");
    let config = scenario(&dir, &text);
    let err = run_scenario(&config, truth(), &RunOptions::default()).unwrap_err();
    let msg = format!("{err:#}");
    assert!(msg.contains("broken.toml") && msg.contains("[world]"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_config_values_name_the_file_field_and_value() {
    let dir = temp_dir("bad-values");
    let file = dir.join("scenario.toml");
    let base = format!("{}{SMALL_FOREST}", common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], ""));
    for (from, to, field, value) in [
        ("control_hz = 120.0", "control_hz = 70.0", "rates.physics_hz", "480"),
        ("planning_hz = 1.0", "planning_hz = -1.0", "rates.planning_hz", "-1"),
        ("timeout_s = 60.0", "timeout_s = 0.0", "run.timeout_s", "0"),
        ("[safety]", "[safety]\naccept_margin_m2 = -1.0", "safety.accept_margin_m2", "-1"),
        ("beams = 8", "beams = 0", "beams", "0"),
        ("[run]", "[governor]\nk_g = -2.0\n[run]", "k_g", "-2"),
        ("voxel_size_m = 0.2", "voxel_size_m = 0.0", "voxel_size_m", "0"),
        ("voxel_size_m = 0.2", "voxel_size_m = 0.0001", "voxel_size_m", "an inflation kernel of about"),
        ("timeout_s = 60.0", "timeout_s = 900000.0", "run.timeout_s", "control steps"),
        ("control_hz = 120.0", "control_hz = 1e5", "rates.control_hz", "at most 10000"),
        ("position_m = [9.0, 0.0, 1.5]", "position_m = [9.0, 0.0, nan]", "goal.position_m", "NaN"),
        ("[run]", "[run]\nbogus = 1", "bogus", "unknown field"),
        // `[map]` flattens the map's tuning: the error still lists the keys.
        ("voxel_size_m = 0.2", "voxel_size_m = 0.2\nvoxel_sise_m = 0.3", "voxel_sise_m", "`ground_z_m`"),
        (
            "[run]",
            "[actuation]\nrotor_limits = true\nthrust_max_n = -0.1\n[run]",
            "actuation.thrust_max_n",
            "-0.1",
        ),
        (
            "[run]",
            "[disturbance.wind]\ngust_time_constant_s = 0.0\n[run]",
            "disturbance.wind.gust_time_constant_s",
            "0",
        ),
        (
            "[run]",
            "[disturbance.state_noise]\nposition_std_m = -1.0\n[run]",
            "disturbance.state_noise.position_std_m",
            "-1",
        ),
        ("[run]", "[disturbance.payload]\nmass_kg = inf\n[run]", "disturbance.payload.mass_kg", "inf"),
        (
            "[safety]",
            "[safety]\nmargin = { robust = { force_bound_n = -0.01 } }",
            "safety.margin.robust.force_bound_n",
            "-0.01",
        ),
        ("[run]", "[disturbance.wind]\nmax_force_n = -1.0\n[run]", "disturbance.wind.max_force_n", "-1"),
    ] {
        let text = base.replacen(from, to, 1);
        assert_ne!(text, base, "{from}");
        std::fs::write(&file, &text).unwrap();
        let err = ScenarioConfig::from_file(&file).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("scenario.toml") && msg.contains(field) && msg.contains(value),
            "{field}: {msg}"
        );
    }
    // A start or goal outside the map bounds is bad input too.
    let text = base.replacen("position_m = [9.0, 0.0, 1.5]", "position_m = [30.0, 0.0, 1.5]", 1);
    let config = scenario(&dir, &text);
    let msg = format!("{:#}", run_scenario(&config, truth(), &RunOptions::default()).unwrap_err());
    assert!(msg.contains("goal.position_m") && msg.contains("30") && msg.contains("bounds"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_start_inside_an_obstacle_is_refused() {
    let dir = temp_dir("start-inside");
    // Inside the first trunk, and within the robot radius of it.
    for start in [[2.5, 0.3, 1.5], [2.5, 0.3 + 0.25 + 0.02, 1.5]] {
        let config = scenario(&dir, &format!("{}{SMALL_FOREST}", common(start, [9.0, 0.0, 1.5], "")));
        let res = run(&config);
        assert_eq!(res.summary.status, NavigationStatus::UnsafeStart);
        assert!(res.summary.message.contains("refused"), "{}", res.summary.message);
        assert_eq!(res.summary.physics_steps, 0);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_start_with_no_safety_margin_is_refused() {
    let dir = temp_dir("start-fast");
    // 0.6 m in front of a trunk at 3 m/s towards it: 2 H_d / k_p = m v^2 / k_p = 0.97 m^2 > dbar^2.
    let text = format!("{}{SMALL_FOREST}", common([1.65, 0.3, 1.5], [9.0, 0.0, 1.5], ""))
        .replace("[goal]", "velocity_m_s = [3.0, 0.0, 0.0]\n[goal]");
    let config = scenario(&dir, &text);
    let res = run(&config);
    assert_eq!(res.summary.status, NavigationStatus::UnsafeStart, "{}", res.summary.message);
    assert!(res.summary.message.contains("Delta E(x0)"), "{}", res.summary.message);
    assert!(res.summary.min_delta_e <= 0.0);
    assert_eq!(res.summary.physics_steps, 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_goal_inside_an_obstacle_ends_with_no_path_and_the_robot_safe() {
    let dir = temp_dir("goal-inside");
    // The goal is on the axis of the last trunk (radius 0.15 m).
    let config = scenario(&dir, &format!("{}{SMALL_FOREST}", common([0.0, 0.0, 1.5], [7.0, -0.2, 1.5], "")));
    let res = run(&config);
    assert_eq!(
        res.summary.status,
        NavigationStatus::NoPath,
        "{} ({} plans, {} failed, last at {:?})",
        res.summary.message,
        res.summary.plans,
        res.summary.plan_failures,
        res.plans.last().map(|p| (p.0, p.1.clone()))
    );
    assert!(res.summary.message.contains("no path"), "{}", res.summary.message);
    assert_safe(&res);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unreachable_goal_ends_with_no_path_and_the_robot_safe() {
    let dir = temp_dir("goal-unreachable");
    // A wall across the whole map (and beyond its bounds) between start and goal.
    let world = r#"
[world]
kind = "custom"
ground_z_m = 0.0
bounds = { min_m = [-2.0, -3.0, 0.0], max_m = [8.0, 3.0, 3.0] }
[[world.primitive]]
shape = "box"
position_m = [3.0, 0.0, 2.0]
size_m = [0.3, 10.0, 6.0]
"#;
    let text = common([0.0, 0.0, 1.5], [6.0, 0.0, 1.5], world)
        .replace("elevation_min_rad = -0.35", "elevation_min_rad = -0.8")
        .replace("elevation_max_rad = 0.35", "elevation_max_rad = 0.8")
        .replace("beams = 8", "beams = 16");
    let config = scenario(&dir, &text);
    let res = run(&config);
    assert_eq!(
        res.summary.status,
        NavigationStatus::NoPath,
        "{} ({} plans, {} failed, last at {:?})",
        res.summary.message,
        res.summary.plans,
        res.summary.plan_failures,
        res.plans.last().map(|p| (p.0, p.1.clone()))
    );
    assert_safe(&res);
    assert!(res.samples.iter().all(|s| s.position_m.x < 3.0 - 0.15));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_shipped_scenarios_parse_and_their_start_and_goal_are_free() {
    for name in ["forest", "cluttered"] {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../configs/navigate-{name}.toml"));
        let config = ScenarioConfig::from_file(&file).unwrap();
        assert_eq!(config.name, name);
        let (robot, _, world) = hamnav::navigate::load_scenario_assets(&config).unwrap();
        let (bounds, _) = hamnav::navigate::map_bounds(&config, &world);
        for p in [config.start_m(), config.goal_m()] {
            assert!(bounds.contains(&p), "{name}: {p:?}");
            assert!(world.distance(&p) > robot.collision_radius_m() + 0.5, "{name}: {p:?}");
        }
        // The default sensor: 32 x 360 over +-45 degrees, 10 Hz, 30 m (docs/premises.md), with
        // the known_free bound and a start ball clear of the true world.
        assert_eq!((config.lidar.beams, config.lidar.azimuths), (32, 360));
        assert!((config.lidar.elevation_max_rad - 45f64.to_radians()).abs() < 1e-12);
        assert!((config.lidar.elevation_min_rad + 45f64.to_radians()).abs() < 1e-12);
        assert_eq!(config.safety.distance, DistanceSource::KnownFree);
        assert!(world.distance(&config.start_m()) > config.start.free_radius_m, "{name}");
        assert_eq!((config.lidar.rate_hz, config.lidar.range_m), (10.0, 30.0));
        if name == "cluttered" {
            // Planning stays inside the room: above the ceiling (z = 5 m) nothing is ever seen,
            // and with unknown space free A* would route over it.
            assert!(bounds.max_m.z <= 5.0 && bounds.min_m.x >= 0.0 && bounds.max_m.x <= 30.0, "{bounds:?}");
        }
        // Neither experiment can be flown in a straight line: the robot must weave and replan.
        let (a, b) = (config.start_m(), config.goal_m());
        let blocked = (0..=2000)
            .map(|i| a + (b - a) * (i as f64 / 2000.0))
            .filter(|p| world.distance(p) <= robot.collision_radius_m())
            .count();
        assert!(blocked > 0, "{name}: the straight line from start to goal is free");
        if name == "forest" {
            // Trees block the straight line at several places along it, not just once.
            let mut hits = 0;
            let mut inside = false;
            for i in 0..=2000 {
                let p = a + (b - a) * (i as f64 / 2000.0);
                let now = world.distance(&p) <= robot.collision_radius_m() + 0.3;
                hits += usize::from(now && !inside);
                inside = now;
            }
            assert!(hits >= 4, "{name}: the straight line meets only {hits} trees");
        }
    }
}

/// The true model, except that past `x = fail_beyond_x_m` its input matrix `B(q)` is badly
/// conditioned (as a badly trained model's might be, far from its data): the controller
/// refuses to invert it.
struct FailsBeyond {
    inner: RigidBody,
    fail_beyond_x_m: f64,
}

impl hamnav_hamiltonian::HamiltonianModel for FailsBeyond {
    fn input_dim(&self) -> usize {
        self.inner.input_dim()
    }
    fn evaluate(&self, q: &hamnav_lie::Vector12, out: &mut hamnav_hamiltonian::ModelTerms) {
        self.inner.evaluate(q, out);
        if q[0] > self.fail_beyond_x_m {
            // One input direction all but lost: cond(B) ~ 1e9.
            out.b.column_mut(0).scale_mut(1e-9);
        }
    }
    fn kinetic_gradient(&self, q: &hamnav_lie::Vector12, p: &nalgebra::Vector6<f64>) -> hamnav_lie::Vector12 {
        self.inner.kinetic_gradient(q, p)
    }
    fn m_inv_rate(&self, q: &hamnav_lie::Vector12, q_dot: &hamnav_lie::Vector12) -> nalgebra::Matrix6<f64> {
        self.inner.m_inv_rate(q, q_dot)
    }
}

#[test]
fn a_controller_failure_mid_flight_ends_the_run_with_a_status_and_its_outputs() {
    let dir = temp_dir("controller-error");
    let config = scenario(&dir, &format!("{}{SMALL_FOREST}", common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], "")));
    let out = dir.join("run");
    let model = FailsBeyond { inner: truth(), fail_beyond_x_m: 1.0 };
    let res = run_and_write(&config, model, options("failing"), &out, false, false).unwrap();
    let s = &res.summary;
    assert_eq!(s.status, NavigationStatus::ControllerError, "{}", s.message);
    assert!(s.message.contains("controller failed"), "{}", s.message);
    assert!(s.time_to_goal_s.is_none());
    // It flew until the failure, safely, and stopped where B(q) collapsed.
    assert!(s.sim_time_s > 0.5, "{}", s.sim_time_s);
    let last = res.samples.last().unwrap();
    assert!(last.position_m.x > 0.9 && last.position_m.x < 1.2, "{:?}", last.position_m);
    assert!(s.min_clearance_m > 0.0);
    assert!(res.samples.iter().all(|smp| smp.delta_e_m2 >= 0.0));
    // The outputs are there: summary.json with the status, the plots, a readable MCAP log.
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["status"], "controller_error");
    assert!(out.join("top_view.png").exists());
    let bytes = std::fs::read(out.join("navigation.mcap")).unwrap();
    assert!(mcap::read::Summary::read(&bytes).unwrap().is_some());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A failed rotor allocation is an outcome, not an error: wrench weights so large that the
/// allocation QP's matrix overflows (1e200 passes the validation, but clarabel then reports a
/// numerical error) end the run with `actuator_error`, the time and the wanted wrench in the
/// message, and the outputs written as for any other ending.
#[test]
fn a_rotor_allocation_failure_ends_the_run_with_a_status_and_its_outputs() {
    let dir = temp_dir("actuator-error");
    let config = scenario(
        &dir,
        &open_flight(
            "[actuation]\nrotor_limits = true\nthrust_min_n = 0.03\nthrust_max_n = 0.06\n\
             wrench_weights = [1e200, 1e200, 1e200, 1e200, 1e200, 1e200]\n",
        ),
    );
    let out = dir.join("run");
    let res = run_and_write(&config, truth(), options("true"), &out, false, false).unwrap();
    let s = &res.summary;
    assert_eq!(s.status, NavigationStatus::ActuatorError, "{}", s.message);
    assert!(s.message.contains("rotor allocation failed at t = "), "{}", s.message);
    assert!(
        s.message.contains("wanted body wrench [") && s.message.contains("NumericalError"),
        "{}",
        s.message
    );
    assert!(s.time_to_goal_s.is_none());
    assert!(s.min_clearance_m > 0.0);
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["status"], "actuator_error");
    assert!(out.join("trajectory.csv").exists());
    assert!(out.join("top_view.png").exists());
    let bytes = std::fs::read(out.join("navigation.mcap")).unwrap();
    assert!(mcap::read::Summary::read(&bytes).unwrap().is_some());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_steep_climb_in_open_space_reaches_the_goal() {
    // The goal 1.5 m above the start and 0.4 m ahead: the path is one steep segment, whose lifted
    // heading R* (eq. rotRg, c1 along gbar - g) pitches the reference up by 75 degrees; with the
    // margin of open space the sampled-time guard lets the governor climb.
    let dir = temp_dir("climb");
    let config = scenario(&dir, &format!("{}{SMALL_FOREST}", common([0.0, 0.0, 1.0], [0.4, 0.0, 2.5], "")));
    let res = run(&config);
    assert_eq!(res.summary.status, NavigationStatus::Reached, "{}", res.summary.message);
    assert_safe(&res);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The same climb with rotor limits (0 to 0.15 N a rotor): the paper's lifted `R*` pitches the
/// thrust axis, whose horizontal part the fixed-tilt rotors cannot cancel (they make at most
/// 0.056 N along body x at hover), so the allocation falls short; the level lifting
/// (`[governor] lifting = "level"`, the same heading without the pitch) asks for an attitude
/// the rotors can hold, and so does a pitch limited to 0.1 rad (`max_pitch_rad`).
#[test]
fn a_steep_climb_with_rotor_limits_is_within_reach_with_the_level_lifting() {
    let dir = temp_dir("climb-rotors");
    let text = |extra: &str| {
        format!(
            "{}{SMALL_FOREST}[actuation]\nrotor_limits = true\n{extra}",
            common([0.0, 0.0, 1.0], [0.4, 0.0, 2.5], "")
        )
    };
    let paper = run(&scenario(&dir, &text("")));
    let level = run(&scenario(&dir, &text("[governor]\nlifting = \"level\"\n")));
    let (a, b) = (&paper.summary.actuation, &level.summary.actuation);
    // Measured: the paper's lifting collides at 0.6 s (61 saturated steps, force deficit
    // 1.36 N); the level one reaches the goal in 3.9 s without a saturated step.
    assert!(a.saturated_steps > 0 && a.max_force_deficit_n > 0.1, "paper {a:?}");
    assert_eq!(level.summary.status, NavigationStatus::Reached, "{}", level.summary.message);
    assert_safe(&level);
    // The level reference stays level.
    assert!(level.samples.iter().all(|s| (s.reference_rotation[(2, 2)] - 1.0).abs() < 1e-9));
    assert_eq!(b.saturated_steps, 0, "level {b:?}");
    // The paper's R* with its pitch limited to 0.1 rad (`max_pitch_rad`) also reaches it, safely.
    let limited = run(&scenario(&dir, &text("[governor]\nmax_pitch_rad = 0.1\n")));
    assert_eq!(limited.summary.status, NavigationStatus::Reached, "{}", limited.summary.message);
    assert_safe(&limited);
    assert!(limited.samples.iter().all(|s| s.reference_rotation[(2, 0)].abs() <= 0.1f64.sin() + 1e-9));
    assert_eq!(limited.summary.actuation.saturated_steps, 0, "{:?}", limited.summary.actuation);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The learned model in the loop, and the README's default-training figures: the default
/// pipeline (`generate-data`: the paper's 18 PID flights; `train`: configs/train.toml, 200 Adam
/// iterations then 45 Levenberg-Marquardt steps) identifies `J^-1` and `B` (README: within
/// 0.025 % and 0.08 %; held here within 0.1 % and 0.5 %) and predicts 1-s rollouts (README:
/// 0.06 mm; held within 0.5 mm); the governor then flies the small forest on that model with
/// the true hexarotor as the plant, the safety invariants holding on every step.
#[test]
fn a_model_trained_in_the_test_flies_the_small_forest_safely() {
    let dir = temp_dir("learned");
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let generate = std::fs::read_to_string(configs.join("generate-data.toml")).unwrap().replacen(
        "robot = \"hexarotor.urdf\"",
        &format!("robot = {:?}", urdf()),
        1,
    );
    assert!(generate.contains(&urdf()));
    std::fs::write(dir.join("generate.toml"), generate).unwrap();
    let no_stop = std::sync::atomic::AtomicBool::new(false);
    hamnav::generate::generate_datasets(&dir.join("generate.toml"), &[], None, &dir.join("data"), &no_stop)
        .unwrap();
    let args = hamnav::train::TrainRun {
        overrides: Default::default(),
        config: Some(configs.join("train.toml")),
        data: dir.join("data/hexarotor-train.mcap"),
        test_data: None,
        out: dir.join("model"),
        resume: false,
        stop_after: None,
        quiet: true,
    };
    let outcome = hamnav::train::run_training(&args, &std::sync::atomic::AtomicBool::new(false)).unwrap();
    let hamnav::train::RunOutcome::Finished(m) = outcome else { panic!("{outcome:?}") };
    assert_eq!((m.train_windows, m.test_windows, m.iterations), (432, 432, 245));
    assert!(m.errors.j_inv_rel_err < 1e-3, "scaled J^-1 error {}", m.errors.j_inv_rel_err);
    let b = m.errors.b_rel_err.unwrap();
    assert!(b < 5e-3, "B error {b}");
    assert!(m.errors.rollout_pos_err_m < 5e-4, "1-s rollout error {} m", m.errors.rollout_pos_err_m);
    let model = hamnav_hamiltonian::NeuralHamiltonian::load(dir.join("model")).unwrap();
    let config = scenario(&dir, &format!("{}{SMALL_FOREST}", common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], "")));
    let res = run_scenario(&config, &model, &options("learned")).unwrap();
    assert_eq!(res.summary.status, NavigationStatus::Reached, "{}", res.summary.message);
    assert_eq!(res.summary.model, "learned");
    assert_safe(&res);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The baselines run through the same loop: `direct` and `cbf-qp` cross the small forest (the
/// path keeps its inflation margin from the trunks), with the same sensing and truth check; the
/// summary names the method, and the barrier filter's work is counted.
#[test]
fn the_baselines_fly_through_the_same_loop() {
    let dir = temp_dir("baselines");
    let config = scenario(&dir, &format!("{}{SMALL_FOREST}", common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], "")));
    for method in [MethodChoice::Direct, MethodChoice::CbfQp] {
        let opts = RunOptions { method, ..options("true") };
        let res = run_scenario(&config, truth(), &opts).unwrap();
        let s = &res.summary;
        assert_eq!(s.method, method.name());
        assert_eq!(s.status, NavigationStatus::Reached, "{}: {}", s.method, s.message);
        assert!(s.min_clearance_m > 0.0, "{}: {}", s.method, s.min_clearance_m);
        // The carrot moves at [direct] speed_m_s = 0.5 m/s along a path of at least 9 m.
        assert!(s.time_to_goal_s.unwrap() >= 9.0 / 0.5, "{:?}", s.time_to_goal_s);
        assert_eq!(s.reference_status_steps.values().sum::<u64>(), s.control_steps);
        if method == MethodChoice::Direct {
            assert_eq!(s.filtered_steps, 0);
        }
        assert_eq!(s.filtered_steps, res.samples.iter().filter(|x| x.input_correction > 0.0).count() as u64);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A short flight in the open corner of the small forest (2 m sideways, trees 2 m away and more).
fn open_flight(extra: &str) -> String {
    format!("{}{SMALL_FOREST}{extra}", common([0.0, 0.0, 1.5], [0.0, -2.0, 1.5], ""))
}

#[test]
fn disturbances_are_off_by_default_seeded_and_zero_sized_ones_change_nothing() {
    let dir = temp_dir("disturbance-seeded");
    let plain = run(&scenario(&dir, &open_flight("")));
    assert_eq!(plain.summary.status, NavigationStatus::Reached, "{}", plain.summary.message);
    assert_safe(&plain);
    let s = &plain.summary;
    assert!(!s.disturbance.any && !s.actuation.rotor_limits, "{:?} {:?}", s.disturbance, s.actuation);
    assert!(plain.samples.iter().all(|x| x.saturated_rotors == 0 && x.force_deficit_n == 0.0));
    assert!(s.robot_radius_source.contains("rotor disc"), "{}", s.robot_radius_source);
    // Zero-sized wind and state noise run through the same code and change nothing, bit for bit.
    let zero = open_flight(
        "[disturbance]\nseed = 3\n[disturbance.wind]\nforce_n = [0.0, 0.0, 0.0]\ngust_std_n = 0.0\n\
         [disturbance.state_noise]\nposition_std_m = 0.0\n",
    );
    let z = run(&scenario(&dir, &zero));
    assert!(z.summary.disturbance.any);
    assert_eq!(z.samples, plain.samples);
    // Gusts and state noise: one seed gives one run, another seed another.
    let noisy = |seed: u64| {
        open_flight(&format!(
            "[disturbance]\nseed = {seed}\n[disturbance.wind]\ngust_std_n = 0.01\ngust_time_constant_s = 0.5\n\
             [disturbance.state_noise]\nposition_std_m = 0.002\nvelocity_std_m_s = 0.005\n"
        ))
    };
    let a = run(&scenario(&dir, &noisy(1)));
    let b = run(&scenario(&dir, &noisy(1)));
    let c = run(&scenario(&dir, &noisy(2)));
    assert_eq!(a.samples, b.samples);
    assert_ne!(a.samples, c.samples);
    for r in [&a, &c] {
        let d = &r.summary.disturbance;
        assert!(d.max_wind_force_n > 0.0 && d.max_position_error_m > 0.0, "{d:?}");
        // The truth is checked at every physics step; the nearest obstacle is 1.5 m away.
        assert_ne!(r.summary.status, NavigationStatus::Collision, "{}", r.summary.message);
        assert!(r.summary.min_clearance_m > 0.5, "{}", r.summary.min_clearance_m);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn constant_wind_and_a_payload_push_the_robot_and_are_recorded() {
    let dir = temp_dir("disturbance-wind");
    let plain = run(&scenario(&dir, &open_flight("")));
    // 0.02 N of wind along +x (7.5 % of the weight) and a 5 g payload attached at 1 s.
    let pushed = run(&scenario(
        &dir,
        &open_flight(
            "[disturbance.wind]\nforce_n = [0.02, 0.0, 0.0]\n\
             [disturbance.payload]\ntime_s = 1.0\nmass_kg = 0.005\ninertia_kg_m2 = [1e-6, 1e-6, 2e-6]\n",
        ),
    ));
    let d = &pushed.summary.disturbance;
    assert!((d.max_wind_force_n - 0.02).abs() < 1e-15, "{d:?}");
    assert_eq!(d.payload_attached_s, Some(1.0));
    assert_ne!(pushed.summary.status, NavigationStatus::Collision, "{}", pushed.summary.message);
    // Downwind and below the undisturbed flight on average after the payload is on.
    let mean = |r: &NavigationResult, k: usize| {
        let xs: Vec<f64> = r.samples.iter().filter(|s| s.t_s > 2.0).map(|s| s.position_m[k]).collect();
        xs.iter().sum::<f64>() / xs.len().max(1) as f64
    };
    assert!(mean(&pushed, 0) > mean(&plain, 0) + 0.01, "x {} vs {}", mean(&pushed, 0), mean(&plain, 0));
    assert!(mean(&pushed, 2) < mean(&plain, 2) - 0.01, "z {} vs {}", mean(&pushed, 2), mean(&plain, 2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rotor_limits_keep_the_small_forest_safe_and_record_saturation() {
    let dir = temp_dir("rotor-limits");
    // Crazyflie-class limits (0 to 0.15 N per rotor): the flight stays safe.
    let text = format!(
        "{}{SMALL_FOREST}[actuation]\nrotor_limits = true\n",
        common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], "")
    );
    let res = run(&scenario(&dir, &text));
    assert_eq!(res.summary.status, NavigationStatus::Reached, "{}", res.summary.message);
    assert_safe(&res);
    let check = |res: &NavigationResult| {
        let a = &res.summary.actuation;
        assert!(a.rotor_limits);
        assert!(a.max_thrust_n > 0.0 && a.max_thrust_n <= a.thrust_max_n, "{a:?}");
        let saturated = res.samples.iter().filter(|s| s.saturated_rotors > 0).count() as u64;
        assert_eq!(a.saturated_steps, saturated);
        let worst = res.samples.iter().map(|s| s.force_deficit_n).fold(0.0, f64::max);
        assert_eq!(a.max_force_deficit_n, worst);
        let worst = res.samples.iter().map(|s| s.torque_deficit_n_m).fold(0.0, f64::max);
        assert_eq!(a.max_torque_deficit_n_m, worst);
        assert_eq!(a.first_saturated_s, res.samples.iter().find(|s| s.saturated_rotors > 0).map(|s| s.t_s));
        // The governor never moves on a margin that a deficit voids: every step whose input
        // fell short of the law's held the reference (the input is the held reference's).
        let short = |s: &&ControlSample| {
            s.force_deficit_n > ACTUATION_TOLERANCE_N || s.torque_deficit_n_m > ACTUATION_TOLERANCE_N
        };
        for s in res.samples.iter().filter(short) {
            assert!(s.status.is_holding(), "t = {}: moved ({:?}) with a deficit", s.t_s, s.status);
        }
        assert_eq!(
            res.summary.premises.actuation.violations,
            res.samples.iter().filter(short).count() as u64
        );
    };
    check(&res);
    // Tight limits (0.03 to 0.06 N; hovering takes 0.048 N a rotor): saturation is recorded
    // with its deficit.
    let tight = open_flight("[actuation]\nrotor_limits = true\nthrust_min_n = 0.03\nthrust_max_n = 0.06\n");
    let t = run(&scenario(&dir, &tight));
    check(&t);
    let a = &t.summary.actuation;
    assert!(a.saturated_steps > 0 && a.max_force_deficit_n + a.max_torque_deficit_n_m > 0.0, "{a:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The robust margin (`[safety] margin = { robust = ... }`) under wind up to its design bound,
/// 0.01 N: a constant push across the flight plus gusts, the force clipped to the bound. The
/// truth is checked at every physics step and the robust `Delta E` at every control step; the
/// governor is slower than with the nominal margin. (Designed for 0.02 N it holds for good
/// near the first tree: the sensed `dbar - r` there is below its 0.19 m rest radius.)
#[test]
fn the_robust_margin_keeps_the_small_forest_safe_under_wind_up_to_its_bound() {
    let dir = temp_dir("robust-margin");
    let robust = "[disturbance]\nseed = 5\n[disturbance.wind]\nforce_n = [0.0, -0.0075, 0.0]\ngust_std_n = 0.005\n\
                  gust_time_constant_s = 0.5\nmax_force_n = 0.01\n";
    let with_margin = |margin: &str| {
        let text = format!("{}{SMALL_FOREST}{robust}", common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], ""));
        text.replace(
            "distance = \"scan_and_map\"",
            &format!("distance = \"scan_and_map\"\nmargin = {margin}"),
        )
    };
    let res = run(&scenario(&dir, &with_margin("{ robust = { force_bound_n = 0.01 } }")));
    assert_eq!(res.summary.status, NavigationStatus::Reached, "{}", res.summary.message);
    assert_safe(&res);
    assert!((res.summary.disturbance.max_wind_force_n - 0.01).abs() < 1e-12, "{:?}", res.summary.disturbance);
    // The same flight with the nominal margin gets there sooner.
    let nominal = run(&scenario(&dir, &with_margin("\"nominal\"")));
    assert_eq!(nominal.summary.status, NavigationStatus::Reached, "{}", nominal.summary.message);
    let (t_r, t_n) = (res.summary.time_to_goal_s.unwrap(), nominal.summary.time_to_goal_s.unwrap());
    assert!(t_r > t_n, "robust {t_r} s, nominal {t_n} s");
    // A zero bound is the nominal margin, bit for bit.
    let zero = run(&scenario(&dir, &with_margin("{ robust = { force_bound_n = 0.0 } }")));
    assert_eq!(zero.samples, nominal.samples);
    let _ = std::fs::remove_dir_all(&dir);
}

fn quadrotor_files() -> (String, String) {
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs").canonicalize().unwrap();
    (
        configs.join("quadrotor.urdf").display().to_string(),
        configs.join("control-quadrotor.toml").display().to_string(),
    )
}

/// The quadrotor (issue 14): the same loop with the under-actuated energy-based law and its
/// certified margin (docs/quadrotor.md), the true model, the small forest: every physics step
/// clear of the trees, `Delta E >= 0` at every control step, the goal reached.
#[test]
fn the_quadrotor_crosses_the_small_forest_safely() {
    let dir = temp_dir("quadrotor");
    let (urdf_q, control_q) = quadrotor_files();
    // Its position loop is half as fast as the hexarotor's (1.5 rad/s, configs/control-quadrotor.toml),
    // and it pays for its tilt in the margin: it needs more time.
    let text = format!("{}{SMALL_FOREST}", common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], ""))
        .replace(
            &format!("robot = \"{}\"", urdf()),
            &format!("robot = \"{urdf_q}\"\ncontrol = \"{control_q}\""),
        )
        .replace("timeout_s = 60.0", "timeout_s = 120.0");
    let config = scenario(&dir, &text);
    let body = hamnav_sim::Multirotor::from_urdf_file(&urdf_q).unwrap().rigid_body().clone();
    let res = run_scenario(&config, body, &options("true")).unwrap();
    let s = &res.summary;
    println!(
        "{}: {} in {:.1} s, clearance {:.3} m, least Delta E {:.4}, steps {:?}, rejected {}, mean speed {:.2}",
        s.controller,
        s.status.as_str(),
        s.sim_time_s,
        s.min_clearance_m,
        s.min_delta_e,
        s.reference_status_steps,
        s.governor_moves_rejected,
        s.mean_speed_m_s
    );
    assert_eq!(s.controller, "underactuated-energy");
    assert_eq!(s.status, NavigationStatus::Reached, "{}", s.message);
    assert_safe(&res);
}

/// What rests on a wrench (`B = I`) is refused up front for the quadrotor, naming the field.
#[test]
fn wrench_only_settings_are_refused_for_the_quadrotor() {
    let dir = temp_dir("quadrotor-refused");
    let (urdf_q, control_q) = quadrotor_files();
    let base = format!("{}{SMALL_FOREST}", common([0.0, 0.0, 1.5], [9.0, 0.0, 1.5], "")).replace(
        &format!("robot = \"{}\"", urdf()),
        &format!("robot = \"{urdf_q}\"\ncontrol = \"{control_q}\""),
    );
    let distance = "distance = \"scan_and_map\"";
    for (text, field) in [
        (format!("{base}[actuation]\nrotor_limits = true\n"), "rotor_limits"),
        (format!("{base}[disturbance.wind]\nforce_n = [0.0, 0.01, 0.0]\n"), "[disturbance.wind]"),
        (
            base.replace(
                distance,
                &format!("{distance}\nmargin = {{ robust = {{ force_bound_n = 0.01 }} }}"),
            ),
            "[safety] margin",
        ),
    ] {
        let config = scenario(&dir, &text);
        let body = hamnav_sim::Multirotor::from_urdf_file(&urdf_q).unwrap().rigid_body().clone();
        let err = format!("{:#}", run_scenario(&config, body, &options("true")).unwrap_err());
        assert!(err.contains(field) && err.contains("under-actuated"), "{field}: {err}");
    }
}
