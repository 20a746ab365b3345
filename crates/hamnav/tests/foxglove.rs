//! The navigation log shows everything in Foxglove with no setup: a small flight's
//! `navigation.mcap` has the true world (`/world/ground_truth`), the robot model from the URDF
//! (`/robot/model`, moved by `/tf`), occupied voxels as cubes (the final map stamped at the end
//! of the flight), the path, the scans and the safety time series; every Foxglove channel
//! carries Foxglove's published JSON schema (vendored in `crates/hamnav-navigation/schemas/foxglove/`)
//! and every message of every channel validates against its channel's schema. The shipped
//! layout (`docs/foxglove/hamnav-layout.json`) names only topics and fields the log has.
//!
//! The validator is a small one for the subset of JSON Schema Foxglove's schemas use (`type`,
//! `properties`, `required`, `items`, `oneOf`, `const`, `enum`, `minimum`, `maximum`,
//! `additionalProperties`, `contentEncoding: base64`); a keyword outside it fails the test
//! rather than being skipped.

mod common;

use common::temp_dir;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use hamnav::navigate::{NavigationStatus, RunOptions, ScenarioConfig, run_and_write};
use serde_json::Value;

const ANNOTATIONS: [&str; 3] = ["title", "description", "$comment"];

fn is_base64(s: &str) -> bool {
    s.len().is_multiple_of(4)
        && s.trim_end_matches('=').bytes().all(|c| c.is_ascii_alphanumeric() || c == b'+' || c == b'/')
        && s.len() - s.trim_end_matches('=').len() <= 2
}

fn type_matches(ty: &str, v: &Value) -> bool {
    match ty {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        "number" => v.is_number(),
        "integer" => v.is_i64() || v.is_u64() || v.as_f64().is_some_and(|x| x.fract() == 0.0),
        other => panic!("unsupported JSON schema type {other:?}"),
    }
}

/// Appends to `errors` every way `v` breaks `schema` (at JSON pointer `at`).
fn validate(schema: &Value, v: &Value, at: &str, errors: &mut Vec<String>) {
    let Some(obj) = schema.as_object() else { panic!("schema at {at} is not an object: {schema}") };
    for (key, rule) in obj {
        match key.as_str() {
            k if ANNOTATIONS.contains(&k) => {}
            "type" => {
                let ok = match rule {
                    Value::String(t) => type_matches(t, v),
                    Value::Array(ts) => ts.iter().any(|t| type_matches(t.as_str().unwrap_or("?"), v)),
                    _ => panic!("bad `type` at {at}: {rule}"),
                };
                if !ok {
                    errors.push(format!("{at}: {v} is not of type {rule}"));
                }
            }
            "properties" => {
                if let (Some(props), Some(o)) = (rule.as_object(), v.as_object()) {
                    for (name, sub) in props {
                        if let Some(x) = o.get(name) {
                            validate(sub, x, &format!("{at}/{name}"), errors);
                        }
                    }
                }
            }
            "required" => {
                if let Some(o) = v.as_object() {
                    for name in rule.as_array().into_iter().flatten().filter_map(Value::as_str) {
                        if !o.contains_key(name) {
                            errors.push(format!("{at}: required field `{name}` missing"));
                        }
                    }
                }
            }
            "additionalProperties" => {
                if let Some(o) = v.as_object() {
                    let known: BTreeSet<&str> = obj
                        .get("properties")
                        .and_then(Value::as_object)
                        .map(|p| p.keys().map(String::as_str).collect())
                        .unwrap_or_default();
                    for (name, x) in o.iter().filter(|(n, _)| !known.contains(n.as_str())) {
                        match rule {
                            Value::Bool(false) => errors.push(format!("{at}: unexpected field `{name}`")),
                            Value::Bool(true) => {}
                            sub => validate(sub, x, &format!("{at}/{name}"), errors),
                        }
                    }
                }
            }
            "items" => {
                for (i, x) in v.as_array().into_iter().flatten().enumerate() {
                    validate(rule, x, &format!("{at}/{i}"), errors);
                }
            }
            "oneOf" => {
                let matching = rule
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter(|sub| {
                        let mut e = Vec::new();
                        validate(sub, v, at, &mut e);
                        e.is_empty()
                    })
                    .count();
                if matching != 1 {
                    errors.push(format!("{at}: {v} matches {matching} of the oneOf alternatives, not 1"));
                }
            }
            "const" => {
                let equal = match (rule.as_f64(), v.as_f64()) {
                    (Some(a), Some(b)) => a == b,
                    _ => rule == v,
                };
                if !equal {
                    errors.push(format!("{at}: {v} is not the constant {rule}"));
                }
            }
            "enum" => {
                if !rule.as_array().is_some_and(|a| a.contains(v)) {
                    errors.push(format!("{at}: {v} is not one of {rule}"));
                }
            }
            "minimum" | "maximum" => {
                if let (Some(bound), Some(x)) = (rule.as_f64(), v.as_f64())
                    && ((key == "minimum" && x < bound) || (key == "maximum" && x > bound))
                {
                    errors.push(format!("{at}: {x} breaks {key} {bound}"));
                }
            }
            "contentEncoding" => {
                assert_eq!(rule, "base64", "unsupported contentEncoding at {at}");
                if let Some(s) = v.as_str()
                    && !is_base64(s)
                {
                    errors.push(format!("{at}: not base64"));
                }
            }
            other => panic!("JSON schema keyword {other:?} at {at} is not supported by this validator"),
        }
    }
}

fn errors_of(schema: &Value, v: &Value) -> Vec<String> {
    let mut e = Vec::new();
    validate(schema, v, "", &mut e);
    e
}

fn vendored(name: &str) -> String {
    let file = name.strip_prefix("foxglove.").unwrap_or(name);
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../hamnav-navigation/schemas/foxglove/{file}.json"));
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn the_validator_rejects_what_the_published_schemas_forbid() {
    let scene: Value = serde_json::from_str(&vendored("foxglove.SceneUpdate")).unwrap();
    let ok = serde_json::json!({ "deletions": [], "entities": [] });
    assert!(errors_of(&scene, &ok).is_empty());
    // A missing required field, a wrong type, a deletion type outside the enumeration.
    let missing = serde_json::json!({ "entities": [] });
    assert!(errors_of(&scene, &missing)[0].contains("`deletions` missing"));
    let wrong = serde_json::json!({ "deletions": [], "entities": "none" });
    assert!(errors_of(&scene, &wrong)[0].contains("not of type"));
    let deletion = serde_json::json!({ "deletions": [
        { "timestamp": { "sec": 0, "nsec": 0 }, "type": 7, "id": "x" } ], "entities": [] });
    assert!(errors_of(&scene, &deletion)[0].contains("oneOf"), "{:?}", errors_of(&scene, &deletion));
    // A null (what serde writes for NaN) where a number must be, a negative time.
    let tf: Value = serde_json::from_str(&vendored("foxglove.FrameTransform")).unwrap();
    let mut msg = serde_json::json!({ "timestamp": { "sec": 1, "nsec": 5 }, "parent_frame_id": "world",
        "child_frame_id": "base_link", "translation": { "x": 0.0, "y": 0.0, "z": 1.0 },
        "rotation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 } });
    assert!(errors_of(&tf, &msg).is_empty(), "{:?}", errors_of(&tf, &msg));
    msg["translation"]["x"] = Value::Null;
    msg["timestamp"]["sec"] = serde_json::json!(-1);
    assert_eq!(errors_of(&tf, &msg).len(), 2, "{:?}", errors_of(&tf, &msg));
    // base64 and integer checks of the point cloud.
    let pc: Value = serde_json::from_str(&vendored("foxglove.PointCloud")).unwrap();
    let cloud = |data: &str, stride: Value| {
        serde_json::json!({ "timestamp": { "sec": 0, "nsec": 0 }, "frame_id": "world",
        "pose": { "position": { "x": 0, "y": 0, "z": 0 }, "orientation": { "x": 0, "y": 0, "z": 0, "w": 1 } },
        "point_stride": stride, "fields": [ { "name": "x", "offset": 0, "type": 7 } ], "data": data })
    };
    assert!(errors_of(&pc, &cloud("AAAA", serde_json::json!(4))).is_empty());
    assert_eq!(errors_of(&pc, &cloud("AA*A", serde_json::json!(4.5))).len(), 2);
}

/// A short flight past one obstacle of every kind (box, cylinder, sphere, cone, capsule and a
/// closed mesh), with a reduced LiDAR so the debug-profile test stays fast.
fn scenario(dir: &Path) -> ScenarioConfig {
    // A tetrahedron, 0.6 m across, well off the flight line.
    std::fs::write(
        dir.join("tetra.obj"),
        "v 0 0 0\nv 0.6 0 0\nv 0 0.6 0\nv 0 0 0.6\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n",
    )
    .unwrap();
    let text = format!(
        r#"
name = "foxglove"
robot = "{urdf}"
[start]
position_m = [0.0, 0.0, 1.5]
[goal]
position_m = [4.0, 0.0, 1.5]
[rates]
physics_hz = 480.0
control_hz = 120.0
planning_hz = 1.0
{sensor}[run]
timeout_s = 40.0
no_path_timeout_s = 3.0
[world]
kind = "custom"
ground_z_m = 0.0
bounds = {{ min_m = [-2.0, -4.0, -0.5], max_m = [7.0, 4.0, 3.0] }}
[[world.primitive]]
shape = "box"
position_m = [2.0, 1.5, 1.5]
size_m = [0.4, 0.4, 3.0]
rpy_rad = [0.0, 0.0, 0.4]
[[world.primitive]]
shape = "cylinder"
position_m = [2.0, -1.5, 2.0]
radius_m = 0.25
length_m = 4.0
[[world.primitive]]
shape = "sphere"
position_m = [3.0, 2.5, 1.0]
radius_m = 0.4
[[world.primitive]]
shape = "cone"
position_m = [3.5, -2.5, 1.0]
radius_m = 0.4
length_m = 2.0
[[world.primitive]]
shape = "capsule"
position_m = [1.0, 2.5, 1.0]
rpy_rad = [1.5707963267948966, 0.0, 0.0]
radius_m = 0.2
length_m = 1.0
[[world.mesh]]
path = "tetra.obj"
position_m = [1.0, -2.8, 0.0]
"#,
        urdf = common::hexarotor_urdf().display(),
        sensor = common::SMALL_SENSOR
    );
    let file = dir.join("scenario.toml");
    std::fs::write(&file, text).unwrap();
    ScenarioConfig::from_file(&file).unwrap()
}

struct Message {
    log_time_ns: u64,
    json: Value,
}

#[test]
fn a_navigation_log_shows_world_robot_voxels_path_scans_and_safety_under_the_published_schemas() {
    let dir = temp_dir("log");
    let config = scenario(&dir);
    let robot = hamnav_sim::Multirotor::from_urdf_file(common::hexarotor_urdf()).unwrap();
    let options = RunOptions { model_label: "true".into(), ..Default::default() };
    let out = dir.join("run");
    let res = run_and_write(&config, robot.rigid_body().clone(), options, &out, false, false).unwrap();
    let s = &res.summary;
    assert_eq!(s.status, NavigationStatus::Reached, "{}", s.message);

    // Every channel: its schema (the published one for Foxglove's messages), every message
    // valid against it.
    let bytes = std::fs::read(out.join("navigation.mcap")).unwrap();
    let mut schemas = BTreeMap::<String, String>::new();
    let mut by_topic = BTreeMap::<String, Vec<Message>>::new();
    let mut validated = 0usize;
    let mut parsed_schemas = BTreeMap::<String, Value>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        let schema = m.channel.schema.as_ref().unwrap_or_else(|| panic!("{topic}: no schema"));
        assert_eq!(schema.encoding, "jsonschema", "{topic}");
        assert_eq!(m.channel.message_encoding, "json", "{topic}");
        let schema_value = parsed_schemas.entry(schema.name.clone()).or_insert_with(|| {
            let text = std::str::from_utf8(&schema.data).unwrap();
            if schema.name.starts_with("foxglove.") {
                assert_eq!(
                    text,
                    vendored(&schema.name),
                    "{topic}: not the published schema of {}",
                    schema.name
                );
            }
            serde_json::from_str(text).unwrap()
        });
        let json: Value = serde_json::from_slice(&m.data).unwrap();
        let errors = errors_of(schema_value, &json);
        assert!(errors.is_empty(), "{topic} at {} ns breaks {}: {errors:?}", m.log_time, schema.name);
        validated += 1;
        schemas.insert(topic.clone(), schema.name.clone());
        by_topic.entry(topic).or_default().push(Message { log_time_ns: m.log_time, json });
    }
    for (topic, schema) in [
        ("/world/ground_truth", "foxglove.SceneUpdate"),
        ("/robot/model", "foxglove.SceneUpdate"),
        ("/tf", "foxglove.FrameTransform"),
        ("/robot/pose", "foxglove.PoseInFrame"),
        ("/map/occupied_local", "foxglove.SceneUpdate"),
        ("/map/occupied", "foxglove.SceneUpdate"),
        ("/path", "foxglove.SceneUpdate"),
        ("/lidar/points", "foxglove.PointCloud"),
        ("/governor/scene", "foxglove.SceneUpdate"),
        ("/safety", "hamnav.Safety"),
    ] {
        assert_eq!(schemas.get(topic).map(String::as_str), Some(schema), "{topic} in {schemas:?}");
    }
    assert!(validated > 100, "{validated} messages");

    // The true world, once at t = 0, marked as ground truth: one primitive per obstacle (a
    // capsule is a cylinder and two spheres, a cone a cylinder shrinking to its apex), the mesh
    // as its 4 triangles, the ground as a thin box.
    let world = &by_topic["/world/ground_truth"];
    assert_eq!(world.len(), 1);
    assert_eq!(world[0].log_time_ns, 0);
    let entities = world[0].json["entities"].as_array().unwrap();
    let entity = |id: &str| entities.iter().find(|e| e["id"] == id).unwrap_or_else(|| panic!("no {id}"));
    let obstacles = entity("obstacles");
    assert_eq!(obstacles["frame_id"], "world");
    assert!(obstacles["metadata"][0]["value"].as_str().unwrap().starts_with("ground truth"));
    assert_eq!(obstacles["cubes"].as_array().unwrap().len(), 1);
    let cylinders = obstacles["cylinders"].as_array().unwrap();
    assert_eq!(cylinders.len(), 3);
    assert_eq!(cylinders.iter().filter(|c| c["top_scale"] == 0.0).count(), 1, "one cone");
    assert_eq!(cylinders[0]["size"]["x"], 0.5);
    assert_eq!(cylinders[0]["size"]["z"], 4.0);
    assert_eq!(obstacles["spheres"].as_array().unwrap().len(), 3);
    assert_eq!(entity("meshes")["triangles"][0]["points"].as_array().unwrap().len(), 12);
    let ground = &entity("ground")["cubes"][0];
    assert!((ground["pose"]["position"]["z"].as_f64().unwrap() + 0.01).abs() < 1e-12);

    // The robot: the URDF's 7 visuals (hub and 6 rotor discs) and 6 arms, in base_link,
    // frame-locked; /tf moves base_link in the world.
    let model = &by_topic["/robot/model"];
    assert_eq!(model.len(), 1);
    let robot_entity = &model[0].json["entities"][0];
    assert_eq!(robot_entity["frame_id"], "base_link");
    assert_eq!(robot_entity["frame_locked"], true);
    let parts = robot_entity["cylinders"].as_array().unwrap();
    assert_eq!(parts.len(), 7 + 6);
    let discs = parts.iter().filter(|c| c["size"]["x"] == 0.045 && c["size"]["z"] == 0.004).count();
    assert_eq!(discs, 6, "rotor discs of radius 0.0225 m");
    let tf = &by_topic["/tf"];
    assert!(
        tf.iter().all(|m| m.json["parent_frame_id"] == "world" && m.json["child_frame_id"] == "base_link")
    );

    // Voxels as cubes of the map's voxel size; the final map once, at the end of the flight,
    // with every occupied voxel.
    let local = &by_topic["/map/occupied_local"];
    assert!(local.iter().any(|m| !m.json["entities"][0]["cubes"].as_array().unwrap().is_empty()));
    let last = &by_topic["/map/occupied"];
    assert_eq!(last.len(), 1);
    assert_eq!(last[0].log_time_ns, (s.sim_time_s * 1e9).round() as u64);
    assert!(last[0].log_time_ns > 0);
    let cubes = last[0].json["entities"][0]["cubes"].as_array().unwrap();
    assert_eq!(cubes.len(), s.occupied_voxels);
    assert!(cubes.iter().all(|c| c["size"]["x"] == 0.2));
    assert!(!by_topic["/path"].is_empty() && !by_topic["/lidar/points"].is_empty());

    // The shipped layout: the 3D panel follows base_link; every topic it names and every
    // plotted field is in the log.
    let layout_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/foxglove/hamnav-layout.json");
    let layout: Value = serde_json::from_slice(&std::fs::read(&layout_path).unwrap()).unwrap();
    let panels = layout["configById"].as_object().unwrap();
    let three_d = panels.iter().find(|(k, _)| k.starts_with("3D!")).expect("a 3D panel").1;
    assert_eq!(three_d["followTf"], "base_link");
    for topic in three_d["topics"].as_object().unwrap().keys() {
        assert!(by_topic.contains_key(topic), "the layout shows {topic}, which the log does not have");
    }
    let mut plotted = Vec::new();
    for (_, panel) in panels.iter().filter(|(k, _)| k.starts_with("Plot!")) {
        for p in panel["paths"].as_array().unwrap() {
            let (topic, field) = p["value"].as_str().unwrap().split_once('.').unwrap();
            let sample = &by_topic[topic][0].json;
            assert!(sample[field].is_number(), "the layout plots {topic}.{field}: {sample}");
            plotted.push(field.to_string());
        }
    }
    for field in ["delta_e_m2", "energy_m2", "true_distance_m"] {
        assert!(plotted.iter().any(|f| f == field), "the layout does not plot {field}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
