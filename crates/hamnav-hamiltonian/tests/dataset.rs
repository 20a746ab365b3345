//! The MCAP dataset format: exact round trips, byte-identical rewrites, flight reassembly,
//! and every bad-input case rejected with an error naming the file, the window and the field.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use hamnav_hamiltonian::{
    DATASET_METADATA_NAME, Dataset, DatasetError, DatasetMeta, Dynamics, Integrator, ReadOptions, RigidBody,
    VelocityState, WINDOW_SCHEMA_JSON, WINDOW_SCHEMA_NAME, WINDOW_TOPIC, Window,
};
use hamnav_lie::so3_exp;
use nalgebra::Vector3;
use serde_json::{Value, json};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hamnav-dataset-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Two flights of `windows` windows of N = 5 under constant wrenches, from the true model.
fn sample_dataset(windows: u32) -> Dataset {
    let body = RigidBody::paper_hexarotor();
    let mut dynamics = Dynamics::new(&body);
    let mut out = Vec::new();
    for flight in 0..2u32 {
        let mut x = VelocityState::from_pose(
            &Vector3::new(1.0 + flight as f64, -2.0, 0.5),
            &so3_exp(&Vector3::new(0.3, -0.2, 0.1 * flight as f64)),
            &Vector3::new(0.1, 0.0, -0.2),
            &Vector3::new(1.0, -2.0, 0.5),
        );
        let mut t = 0.0;
        for index in 0..windows {
            let u = vec![0.01 * index as f64, -0.02, 0.27, 1e-5, -2e-5, 3e-5 * flight as f64];
            let (mut ts, mut q, mut zeta) = (vec![t], vec![x.q], vec![x.zeta]);
            for k in 1..=5 {
                for _ in 0..4 {
                    x = dynamics.step_velocity(&x, &u, 1.0 / 480.0, Integrator::LieRk4).unwrap();
                }
                t = (index * 5 + k) as f64 / 120.0;
                ts.push(t);
                q.push(x.q);
                zeta.push(x.zeta);
            }
            out.push(Window::from_world_samples(flight, index, ts, &q, zeta, u));
        }
    }
    Dataset { windows: out }
}

fn meta() -> DatasetMeta {
    DatasetMeta {
        robot: "hexarotor".into(),
        split: "train".into(),
        source: "test".into(),
        seed: Some(7),
        config: "a = 1\n".into(),
        extra: BTreeMap::from([("note".to_string(), "x".to_string())]),
    }
}

/// The JSON message of a window, as the writer makes it.
fn window_json(w: &Window) -> Value {
    json!({
        "flight": w.flight,
        "index": w.index,
        "t_s": w.t_s,
        "q": w.q.iter().map(|q| q.as_slice().to_vec()).collect::<Vec<_>>(),
        "zeta": w.zeta.iter().map(|z| z.as_slice().to_vec()).collect::<Vec<_>>(),
        "u": w.u,
        "position_offset_m": w.position_offset_m.as_slice(),
    })
}

fn meta_map(windows: usize, steps: usize, input_dim: usize) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("format".to_string(), DATASET_METADATA_NAME.to_string()),
        ("format_version".to_string(), "1".to_string()),
        ("steps".to_string(), steps.to_string()),
        ("input_dim".to_string(), input_dim.to_string()),
        ("windows".to_string(), windows.to_string()),
    ])
}

/// Writes an MCAP file with arbitrary window messages and metadata (for crafting bad files).
fn write_raw(path: &Path, messages: &[Value], metadata: Option<BTreeMap<String, String>>, topic: &str) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().compression(None).create(file).unwrap();
    let schema = w.add_schema(WINDOW_SCHEMA_NAME, "jsonschema", WINDOW_SCHEMA_JSON.as_bytes()).unwrap();
    let channel = w.add_channel(schema, topic, "json", &BTreeMap::new()).unwrap();
    for (i, m) in messages.iter().enumerate() {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i as u32,
            log_time: i as u64,
            publish_time: i as u64,
        };
        w.write_to_known_channel(&header, serde_json::to_string(m).unwrap().as_bytes()).unwrap();
    }
    if let Some(metadata) = metadata {
        w.write_metadata(&mcap::records::Metadata { name: DATASET_METADATA_NAME.to_string(), metadata })
            .unwrap();
    }
    w.finish().unwrap();
}

/// A file with the sample windows' JSON after `edit`, and consistent metadata.
fn crafted(dir: &Path, name: &str, edit: impl FnOnce(&mut Vec<Value>)) -> PathBuf {
    let ds = sample_dataset(3);
    let mut msgs: Vec<Value> = ds.windows.iter().map(window_json).collect();
    edit(&mut msgs);
    let path = dir.join(format!("{name}.mcap"));
    write_raw(&path, &msgs, Some(meta_map(msgs.len(), 5, 6)), WINDOW_TOPIC);
    path
}

fn read_err(path: &Path) -> String {
    read_err_with(path, &ReadOptions::default())
}

fn read_err_with(path: &Path, options: &ReadOptions) -> String {
    let e = Dataset::read_with(path, options).expect_err("the file should be rejected");
    let msg = e.to_string();
    assert!(msg.starts_with(&path.display().to_string()), "error does not name the file: {msg}");
    msg
}

#[test]
fn round_trip_is_exact_and_rewrites_are_byte_identical() {
    let dir = temp_dir("roundtrip");
    let mut ds = sample_dataset(4);
    // Values that a lossy float format would change.
    ds.windows[0].u[0] = 0.1 + 0.2;
    ds.windows[1].u[1] = 1e-300;
    ds.windows[2].u[2] = -0.0;
    ds.windows[3].position_offset_m.x = std::f64::consts::PI * 1e7;
    let path = dir.join("a.mcap");
    ds.write(&path, &meta()).unwrap();
    let (back, m) = Dataset::read_with(&path, &ReadOptions::default()).unwrap();
    assert_eq!(back, ds);
    for (a, b) in back.windows.iter().zip(&ds.windows) {
        for (x, y) in a.u.iter().zip(&b.u) {
            assert_eq!(x.to_bits(), y.to_bits());
        }
    }
    assert_eq!(m, meta());
    assert_eq!((back.len(), back.steps(), back.input_dim()), (8, 5, 6));
    assert_eq!(Dataset::read(&path).unwrap(), ds);

    let path2 = dir.join("b.mcap");
    ds.write(&path2, &meta()).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), std::fs::read(&path2).unwrap());
    // No temporary file is left behind.
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

#[test]
fn reader_sorts_windows_and_reassembles_contiguous_flights() {
    let dir = temp_dir("sorted");
    let ds = sample_dataset(4);
    // Written out of order by another tool: the reader sorts by (flight, index).
    let mut msgs: Vec<Value> = ds.windows.iter().map(window_json).collect();
    msgs.reverse();
    let path = dir.join("rev.mcap");
    write_raw(&path, &msgs, Some(meta_map(msgs.len(), 5, 6)), WINDOW_TOPIC);
    let back = Dataset::read(&path).unwrap();
    assert_eq!(back, ds);
    assert_eq!(back.flight_ids(), vec![0, 1]);
    assert_eq!(back.flight(1).len(), 4);

    let traj = back.flight_trajectory(1, 1e-12).unwrap();
    assert_eq!(traj.t_s.len(), 4 * 5 + 1);
    assert_eq!(traj.controls.len(), 4);
    assert_eq!(traj.t_s[20], 20.0 / 120.0);
    // World positions: the first sample of window k is its offset.
    for (k, w) in back.flight(1).iter().enumerate() {
        assert_eq!(traj.q[5 * k].fixed_rows::<3>(0).into_owned(), w.position_offset_m);
    }
    // A gap in a flight is refused.
    let mut gap = back.clone();
    gap.windows.remove(1);
    let e = gap.flight_trajectory(0, 1e-12).unwrap_err().to_string();
    assert!(e.contains("field `index`") && e.contains("not contiguous"), "{e}");
}

#[test]
fn truncated_and_corrupt_files_are_rejected() {
    let dir = temp_dir("truncated");
    let ds = sample_dataset(3);
    let path = dir.join("good.mcap");
    ds.write(&path, &meta()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let mut cases = 0;
    for cut in [0, 7, 8, bytes.len() / 3, bytes.len() / 2, bytes.len() - 9, bytes.len() - 1] {
        let p = dir.join(format!("cut{cut}.mcap"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let msg = read_err(&p);
        assert!(msg.contains("truncated or corrupt"), "cut at {cut}: {msg}");
        cases += 1;
    }
    assert!(cases >= 3);
    // A flipped byte inside the compressed chunk.
    let mut bad = bytes.clone();
    let mid = bytes.len() / 3;
    bad[mid] ^= 0x5a;
    let p = dir.join("flipped.mcap");
    std::fs::write(&p, &bad).unwrap();
    let msg = read_err(&p);
    assert!(msg.contains("truncated or corrupt") || msg.contains("window #"), "{msg}");
    // Not an MCAP file at all, and no file.
    let p = dir.join("text.mcap");
    std::fs::write(&p, "t,px,py\n").unwrap();
    assert!(read_err(&p).contains("truncated or corrupt"));
    let msg = Dataset::read(dir.join("missing.mcap")).unwrap_err().to_string();
    assert!(msg.contains("missing.mcap: cannot read"), "{msg}");
}

#[test]
fn wrong_lengths_are_named() {
    let dir = temp_dir("lengths");
    type Edit = Box<dyn FnOnce(&mut Vec<Value>)>;
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "q-rows",
            Box::new(|m| m[1]["q"].as_array_mut().unwrap().truncate(5)),
            "window #1 (flight 0, index 1): field `q`: has 5 rows",
        ),
        (
            "q-entries",
            Box::new(|m| m[2]["q"][3].as_array_mut().unwrap().truncate(11)),
            "field `q[3]`: has 11 entries, expected 12",
        ),
        (
            "zeta-entries",
            Box::new(|m| m[4]["zeta"][0].as_array_mut().unwrap().push(json!(1.0))),
            "(flight 1, index 1): field `zeta[0]`: has 7 entries",
        ),
        (
            "zeta-rows",
            Box::new(|m| m[0]["zeta"].as_array_mut().unwrap().pop().map(drop).unwrap_or(())),
            "field `zeta`: has 5 rows",
        ),
        (
            "t-short",
            Box::new(|m| {
                m[0]["t_s"] = json!([0.0]);
                m[0]["q"] = json!([m[0]["q"][0]]);
                m[0]["zeta"] = json!([m[0]["zeta"][0]]);
            }),
            "field `t_s`: has 1 samples",
        ),
        ("u-empty", Box::new(|m| m[3]["u"] = json!([])), "(flight 1, index 0): field `u`: is empty"),
        (
            "offset",
            Box::new(|m| m[5]["position_offset_m"] = json!([0.0, 1.0])),
            "field `position_offset_m`: has 2 entries, expected 3",
        ),
        (
            "missing",
            Box::new(|m| {
                m[2].as_object_mut().unwrap().remove("zeta");
            }),
            "(flight 0, index 2): field `zeta`: is missing",
        ),
        (
            "string",
            Box::new(|m| m[2]["t_s"][2] = json!("0.1")),
            "field `t_s[2]`: must be a number, got a string",
        ),
        (
            "flight",
            Box::new(|m| m[2]["flight"] = json!(-1)),
            "window #2: field `flight`: must be a whole number",
        ),
    ];
    let mut n = 0;
    for (name, edit, want) in cases {
        let path = crafted(&dir, name, edit);
        let msg = read_err(&path);
        assert!(msg.contains(want), "{name}: `{msg}` does not contain `{want}`");
        n += 1;
    }
    assert!(n >= 3);
}

#[test]
fn nan_and_infinite_values_are_named() {
    let dir = temp_dir("nan");
    // serde_json writes NaN and infinities as null.
    let path = crafted(&dir, "null", |m| m[3]["q"][2][7] = Value::Null);
    let msg = read_err(&path);
    assert!(msg.contains("(flight 1, index 0): field `q[2][7]`: is null (NaN or infinite"), "{msg}");
    let path = crafted(&dir, "null-u", |m| m[1]["u"][4] = Value::Null);
    assert!(read_err(&path).contains("field `u[4]`"));
    // A number too large for f64 is not valid JSON for f64.
    let ds = sample_dataset(1);
    let text = serde_json::to_string(&window_json(&ds.windows[0])).unwrap().replacen("0.27", "1e999", 1);
    let path = dir.join("inf.mcap");
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut w = mcap::WriteOptions::new().create(file).unwrap();
        let s = w.add_schema(WINDOW_SCHEMA_NAME, "jsonschema", WINDOW_SCHEMA_JSON.as_bytes()).unwrap();
        let c = w.add_channel(s, WINDOW_TOPIC, "json", &BTreeMap::new()).unwrap();
        let h = mcap::records::MessageHeader { channel_id: c, sequence: 0, log_time: 0, publish_time: 0 };
        w.write_to_known_channel(&h, text.as_bytes()).unwrap();
        w.write_metadata(&mcap::records::Metadata {
            name: DATASET_METADATA_NAME.into(),
            metadata: meta_map(1, 5, 6),
        })
        .unwrap();
        w.finish().unwrap();
    }
    let msg = read_err(&path);
    assert!(msg.contains("window #0: field `*`: is not valid JSON"), "{msg}");
    // In memory, the validator names non-finite values.
    let mut ds = sample_dataset(2);
    ds.windows[2].zeta[4][5] = f64::INFINITY;
    let msg = ds.validate(&ReadOptions::default()).unwrap_err().to_string();
    assert!(msg.contains("(flight 1, index 0): field `zeta[4][5]`: inf is not finite"), "{msg}");
    ds.windows[2].zeta[4][5] = 0.0;
    ds.windows[0].t_s[3] = f64::NAN;
    assert!(ds.validate(&ReadOptions::default()).unwrap_err().to_string().contains("field `t_s[3]`: NaN"));
    // And writing refuses them, naming the destination.
    let msg = ds.write(dir.join("w.mcap"), &meta()).unwrap_err().to_string();
    assert!(msg.contains("w.mcap") && msg.contains("t_s[3]"), "{msg}");
    assert!(!dir.join("w.mcap").exists());
}

#[test]
fn non_orthonormal_rotations_are_rejected_within_a_tolerance() {
    let dir = temp_dir("rotation");
    let path = crafted(&dir, "scaled", |m| {
        let x = m[4]["q"][3][6].as_f64().unwrap();
        m[4]["q"][3][6] = json!(x * 1.001 + 1e-3);
    });
    let msg = read_err(&path);
    assert!(msg.contains("(flight 1, index 1): field `q[3][3..12]`: R is not a rotation"), "{msg}");
    // A reflection is orthonormal but not a rotation.
    let path = crafted(&dir, "reflection", |m| {
        for j in 3..6 {
            let x = m[0]["q"][1][j].as_f64().unwrap();
            m[0]["q"][1][j] = json!(-x);
        }
    });
    assert!(read_err(&path).contains("det R = -1"));
    // A tiny error is accepted by default and rejected by a stricter tolerance.
    let path = crafted(&dir, "tiny", |m| {
        let x = m[0]["q"][2][3].as_f64().unwrap();
        m[0]["q"][2][3] = json!(x + 1e-8);
    });
    assert!(Dataset::read(&path).is_ok());
    let strict = ReadOptions { rotation_tolerance: 1e-10, ..ReadOptions::default() };
    assert!(read_err_with(&path, &strict).contains("field `q[2][3..12]`"));
}

#[test]
fn times_must_increase_strictly() {
    let dir = temp_dir("times");
    let path = crafted(&dir, "equal", |m| m[2]["t_s"][3] = m[2]["t_s"][2].clone());
    let msg = read_err(&path);
    assert!(msg.contains("(flight 0, index 2): field `t_s[3]`: times must be strictly increasing"), "{msg}");
    let path = crafted(&dir, "back", |m| m[5]["t_s"][5] = json!(0.0));
    assert!(read_err(&path).contains("(flight 1, index 2): field `t_s[5]`"));
}

#[test]
fn per_sample_controls_are_accepted_only_when_constant() {
    let dir = temp_dir("controls");
    let ds = sample_dataset(3);
    let per_sample = |m: &mut Vec<Value>, i: usize| {
        let u = m[i]["u"].clone();
        m[i]["u"] = json!(vec![u; 6]);
    };
    let path = crafted(&dir, "constant", |m| per_sample(m, 1));
    assert_eq!(Dataset::read(&path).unwrap(), ds);
    let path = crafted(&dir, "varying", |m| {
        per_sample(m, 1);
        m[1]["u"][2][4] = json!(-1.9e-5);
    });
    let msg = read_err(&path);
    assert!(
        msg.contains("(flight 0, index 1): field `u[2][4]`: the control varies within the window"),
        "{msg}"
    );
    // Below the tolerance counts as constant.
    let path = crafted(&dir, "jitter", |m| {
        per_sample(m, 1);
        m[1]["u"][2][2] = json!(0.27 + 1e-12);
    });
    assert!(Dataset::read(&path).is_ok());
    let path = crafted(&dir, "rows", |m| {
        per_sample(m, 1);
        m[1]["u"].as_array_mut().unwrap().pop();
    });
    assert!(read_err(&path).contains("field `u`: has 5 rows; per-sample controls need one per sample (6)"));
}

#[test]
fn inconsistent_windows_and_input_dimension_are_rejected() {
    let dir = temp_dir("consistency");
    let path = crafted(&dir, "dim", |m| m[4]["u"].as_array_mut().unwrap().push(json!(0.0)));
    let msg = read_err(&path);
    assert!(
        msg.contains(
            "(flight 1, index 1): field `u`: has 7 control inputs, but the dataset's windows have 6"
        ),
        "{msg}"
    );
    let path = crafted(&dir, "steps", |m| {
        for key in ["t_s", "q", "zeta"] {
            m[5][key].as_array_mut().unwrap().pop();
        }
    });
    assert!(
        read_err(&path).contains(
            "(flight 1, index 2): field `t_s`: has N = 4 steps, but the dataset's windows have N = 5"
        )
    );
    // The consumer's input dimension.
    let path = crafted(&dir, "ok", |_| {});
    let msg = read_err_with(&path, &ReadOptions::expecting_input_dim(4));
    assert!(msg.contains("the windows have 6 control inputs (u), but 4 are expected"), "{msg}");
    let e = Dataset::read_with(&path, &ReadOptions::expecting_input_dim(4)).unwrap_err();
    assert!(matches!(e, DatasetError::InputDim { expected: 4, actual: 6, .. }));
    assert!(Dataset::read_with(&path, &ReadOptions::expecting_input_dim(6)).is_ok());
    // Duplicates and unshifted windows.
    let path = crafted(&dir, "dup", |m| m[2]["index"] = json!(1));
    assert!(read_err(&path).contains("(flight 0, index 1): field `flight/index`: duplicates window #1"));
    let path = crafted(&dir, "unshifted", |m| m[2]["q"][0][1] = json!(0.5));
    assert!(read_err(&path).contains("field `q[0][0..3]`: the window must start at position 0"));
}

#[test]
fn file_level_problems_are_named() {
    let dir = temp_dir("file");
    let ds = sample_dataset(3);
    let msgs: Vec<Value> = ds.windows.iter().map(window_json).collect();
    let p = dir.join("nometa.mcap");
    write_raw(&p, &msgs, None, WINDOW_TOPIC);
    assert!(read_err(&p).contains("no `hamnav.dataset` metadata record"));
    let p = dir.join("count.mcap");
    write_raw(&p, &msgs[..5], Some(meta_map(6, 5, 6)), WINDOW_TOPIC);
    assert!(read_err(&p).contains("metadata `windows` = \"6\": the file holds 5 window messages"));
    let p = dir.join("steps.mcap");
    write_raw(&p, &msgs, Some(meta_map(6, 4, 6)), WINDOW_TOPIC);
    assert!(read_err(&p).contains("metadata `steps` = \"4\""));
    let p = dir.join("version.mcap");
    let mut m = meta_map(6, 5, 6);
    m.insert("format_version".into(), "9".into());
    write_raw(&p, &msgs, Some(m), WINDOW_TOPIC);
    assert!(read_err(&p).contains("metadata `format_version` = \"9\": unsupported version"));
    let p = dir.join("missing-key.mcap");
    let mut m = meta_map(6, 5, 6);
    m.remove("input_dim");
    write_raw(&p, &msgs, Some(m), WINDOW_TOPIC);
    assert!(read_err(&p).contains("metadata `input_dim` = \"\": is missing"));
    let p = dir.join("topic.mcap");
    write_raw(&p, &msgs, Some(meta_map(0, 5, 6)), "/other");
    assert!(read_err(&p).contains("contains no windows"));
    // An empty dataset is not written.
    let msg = Dataset::default().write(dir.join("empty.mcap"), &meta()).unwrap_err().to_string();
    assert!(msg.contains("empty.mcap: contains no windows"), "{msg}");
}
