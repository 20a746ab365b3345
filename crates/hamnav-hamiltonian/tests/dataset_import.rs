//! Importing flight logs (CSV, NPY, NPZ) into the dataset: the windows equal the ones the
//! log was recorded from, whatever the layout (rotation matrix or quaternion, body or world
//! velocities, one file per flight or a flight column), and every bad input is rejected with
//! an error naming the file, the line or row, and the column.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use hamnav_hamiltonian::{
    Dataset, Dynamics, ImportFormat, ImportOptions, Integrator, RigidBody, VelocityFrame, VelocityState,
    Window, Windowing, import_files,
};
use hamnav_lie::{Vector12, pose_from_coords, so3_exp};
use nalgebra::{UnitQuaternion, Vector3, Vector6};
use npyz::WriterBuilder;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hamnav-import-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A zero-order-hold log: per-sample rows of one flight, `holds` holds of `n` samples.
struct Log {
    t: Vec<f64>,
    q: Vec<Vector12>,
    zeta: Vec<Vector6<f64>>,
    /// Per-sample control (the hold's; the last sample repeats the last hold's).
    u: Vec<Vec<f64>>,
}

fn log(flight: u32, holds: usize, n: usize) -> Log {
    let body = RigidBody::paper_hexarotor();
    let mut dynamics = Dynamics::new(&body);
    let mut x = VelocityState::from_pose(
        &Vector3::new(0.5 * flight as f64, 1.0, -0.3),
        &so3_exp(&Vector3::new(0.2, 0.4 * flight as f64, -0.1)),
        &Vector3::new(0.2, -0.1, 0.0),
        &Vector3::new(-1.0, 0.5, 2.0),
    );
    let mut out = Log { t: vec![10.0], q: vec![x.q], zeta: vec![x.zeta], u: vec![] };
    for h in 0..holds {
        let u = vec![
            0.01 * h as f64 - 0.02,
            0.005 * flight as f64,
            0.26 + 0.001 * h as f64,
            1e-5,
            -3e-6 * h as f64,
            2e-6,
        ];
        for k in 1..=n {
            x = dynamics.step_velocity(&x, &u, 1.0 / 120.0, Integrator::LieRk4).unwrap();
            out.t.push(10.0 + (h * n + k) as f64 / 120.0);
            out.q.push(x.q);
            out.zeta.push(x.zeta);
            out.u.push(u.clone());
        }
    }
    let last = out.u.last().unwrap().clone();
    out.u.push(last);
    out
}

/// The windows the log was recorded as (one per hold).
fn expected(logs: &[Log], n: usize) -> Dataset {
    let mut windows = Vec::new();
    for (f, l) in logs.iter().enumerate() {
        for h in 0..(l.t.len() - 1) / n {
            let r = h * n..=(h + 1) * n;
            windows.push(Window::from_world_samples(
                f as u32,
                h as u32,
                l.t[r.clone()].to_vec(),
                &l.q[r.clone()],
                l.zeta[r.clone()].to_vec(),
                l.u[h * n].clone(),
            ));
        }
    }
    Dataset { windows }
}

#[derive(Clone, Copy, PartialEq)]
enum Rot {
    Matrix,
    Quaternion,
    Both,
}

fn quat(q: &Vector12) -> UnitQuaternion<f64> {
    let (_, r) = pose_from_coords(q);
    UnitQuaternion::from_matrix(&r)
}

fn csv(logs: &[Log], with_flight: bool, rot: Rot, world_velocity: bool) -> String {
    let m = logs[0].u[0].len();
    let mut s = String::from("# a flight log\n");
    let mut header = vec!["t", "px", "py", "pz"];
    if rot != Rot::Quaternion {
        header.extend(["r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33"]);
    }
    if rot != Rot::Matrix {
        header.extend(["qw", "qx", "qy", "qz"]);
    }
    header.extend(["vx", "vy", "vz", "wx", "wy", "wz"]);
    let us: Vec<String> = (0..m).map(|j| format!("u{j}")).collect();
    let mut header: Vec<String> = header.into_iter().map(String::from).collect();
    header.extend(us);
    header.push("note".into());
    if with_flight {
        header.push("flight".into());
    }
    writeln!(s, "{}", header.join(", ")).unwrap();
    for (f, l) in logs.iter().enumerate() {
        for i in 0..l.t.len() {
            let q = &l.q[i];
            let mut row = vec![l.t[i], q[0], q[1], q[2]];
            if rot != Rot::Quaternion {
                row.extend(q.iter().skip(3));
            }
            if rot != Rot::Matrix {
                let uq = quat(q);
                row.extend([uq.w, uq.i, uq.j, uq.k]);
            }
            let (_, r) = pose_from_coords(q);
            let (mut v, mut w) =
                (l.zeta[i].fixed_rows::<3>(0).into_owned(), l.zeta[i].fixed_rows::<3>(3).into_owned());
            if world_velocity {
                v = r * v;
                w = r * w;
            }
            row.extend(v.iter().chain(w.iter()));
            row.extend(&l.u[i]);
            row.push(7.0);
            if with_flight {
                row.push(100.0 - f as f64);
            }
            writeln!(s, "{}", row.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(",")).unwrap();
        }
        s.push('\n');
    }
    s
}

fn assert_same(got: &Dataset, want: &Dataset, tol: f64) {
    assert_eq!(got.len(), want.len());
    for (a, b) in got.windows.iter().zip(&want.windows) {
        assert_eq!((a.flight, a.index), (b.flight, b.index));
        assert_eq!(a.t_s, b.t_s);
        assert_eq!(a.u, b.u);
        for k in 0..a.q.len() {
            assert!((a.q[k] - b.q[k]).amax() <= tol, "q differs by {}", (a.q[k] - b.q[k]).amax());
            assert!((a.zeta[k] - b.zeta[k]).amax() <= tol * 10.0);
        }
        assert!((a.position_offset_m - b.position_offset_m).amax() <= tol);
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn csv_with_a_flight_column_gives_the_recorded_windows_exactly() {
    let dir = temp_dir("csv");
    let logs = [log(0, 6, 5), log(1, 4, 5)];
    let p = write(&dir, "log.csv", &csv(&logs, true, Rot::Matrix, false));
    let (ds, report) = import_files(std::slice::from_ref(&p), &ImportOptions::default()).unwrap();
    assert_same(&ds, &expected(&logs, 5), 0.0);
    assert_eq!(ds, expected(&logs, 5));
    assert_eq!((report.flights, report.windows, report.steps, report.input_dim), (2, 10, 5, 6));
    assert_eq!((report.samples, report.dropped_holds, report.dropped_intervals), (31 + 21, 0, 0));
    // The result is a valid dataset file.
    let out = dir.join("out.mcap");
    ds.write(&out, &Default::default()).unwrap();
    assert_eq!(Dataset::read(&out).unwrap(), ds);
}

#[test]
fn quaternions_world_velocities_and_one_file_per_flight() {
    let dir = temp_dir("quat");
    let logs = [log(0, 3, 5), log(1, 3, 5)];
    let a = write(&dir, "a.csv", &csv(&logs[..1], false, Rot::Quaternion, true));
    let b = write(&dir, "b.csv", &csv(&logs[1..], false, Rot::Both, true));
    let options = ImportOptions { velocity_frame: VelocityFrame::World, ..ImportOptions::default() };
    let (ds, report) = import_files(&[a, b], &options).unwrap();
    assert_eq!(report.flights, 2);
    assert_same(&ds, &expected(&logs, 5), 1e-14);
}

fn npy_bytes(shape: &[u64], data: &[f64]) -> Vec<u8> {
    let mut buf = Vec::new();
    let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(&mut buf).begin_nd().unwrap();
    w.extend(data.iter().copied()).unwrap();
    w.finish().unwrap();
    buf
}

fn npy_f32_bytes(shape: &[u64], data: &[f32]) -> Vec<u8> {
    let mut buf = Vec::new();
    let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(&mut buf).begin_nd().unwrap();
    w.extend(data.iter().copied()).unwrap();
    w.finish().unwrap();
    buf
}

fn table(l: &Log) -> Vec<f64> {
    let mut v = Vec::new();
    for i in 0..l.t.len() {
        v.push(l.t[i]);
        v.extend(l.q[i].iter());
        v.extend(l.zeta[i].iter());
        v.extend(&l.u[i]);
    }
    v
}

#[test]
fn npy_with_default_and_named_columns() {
    let dir = temp_dir("npy");
    let logs = [log(0, 5, 5)];
    let rows = logs[0].t.len() as u64;
    let p = dir.join("log.npy");
    std::fs::write(&p, npy_bytes(&[rows, 25], &table(&logs[0]))).unwrap();
    let (ds, _) = import_files(std::slice::from_ref(&p), &ImportOptions::default()).unwrap();
    assert_eq!(ds, expected(&logs, 5));
    // Named columns in another order.
    let mut names: Vec<String> =
        hamnav_hamiltonian::DEFAULT_NPY_COLUMNS.iter().map(|s| s.to_string()).collect();
    names.extend((0..6).map(|j| format!("u{j}")));
    let order: Vec<usize> = (0..25).rev().collect();
    let data = table(&logs[0]);
    let shuffled: Vec<f64> =
        data.chunks(25).flat_map(|row| order.iter().map(move |&j| row[j])).collect::<Vec<_>>();
    let p2 = dir.join("shuffled.npy");
    std::fs::write(&p2, npy_bytes(&[rows, 25], &shuffled)).unwrap();
    let options = ImportOptions {
        columns: Some(order.iter().map(|&j| names[j].clone()).collect()),
        ..ImportOptions::default()
    };
    let (ds2, _) = import_files(std::slice::from_ref(&p2), &options).unwrap();
    assert_eq!(ds2, ds);
}

fn npz(path: &Path, arrays: &[(&str, Vec<u8>)], deflate: bool) {
    let file = std::fs::File::create(path).unwrap();
    let mut zip = zip::ZipWriter::new(file);
    let method = if deflate { zip::CompressionMethod::Deflated } else { zip::CompressionMethod::Stored };
    let options = zip::write::SimpleFileOptions::default().compression_method(method);
    for (name, bytes) in arrays {
        zip.start_file(format!("{name}.npy"), options).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
}

fn npz_arrays(l: &Log, quat_xyzw: bool) -> Vec<(&'static str, Vec<u8>)> {
    let n = l.t.len() as u64;
    let mut p = Vec::new();
    let mut r = Vec::new();
    let mut qa = Vec::new();
    let mut v = Vec::new();
    let mut w = Vec::new();
    let mut u = Vec::new();
    for i in 0..l.t.len() {
        p.extend(l.q[i].iter().take(3));
        r.extend(l.q[i].iter().skip(3));
        let uq = quat(&l.q[i]);
        qa.extend([uq.i, uq.j, uq.k, uq.w]);
        v.extend(l.zeta[i].iter().take(3));
        w.extend(l.zeta[i].iter().skip(3));
        u.extend(&l.u[i]);
    }
    let rot =
        if quat_xyzw { ("quat_xyzw", npy_bytes(&[n, 4], &qa)) } else { ("R", npy_bytes(&[n, 3, 3], &r)) };
    vec![
        ("t", npy_bytes(&[n], &l.t)),
        ("p", npy_bytes(&[n, 3], &p)),
        rot,
        ("v", npy_bytes(&[n, 3], &v)),
        ("w", npy_bytes(&[n, 3], &w)),
        ("u", npy_bytes(&[n, 6], &u)),
    ]
}

#[test]
fn npz_named_arrays_stored_or_deflated() {
    let dir = temp_dir("npz");
    let logs = [log(0, 4, 5)];
    let p = dir.join("log.npz");
    npz(&p, &npz_arrays(&logs[0], false), true);
    let (ds, _) = import_files(&[p], &ImportOptions::default()).unwrap();
    assert_eq!(ds, expected(&logs, 5));
    let p = dir.join("quat.npz");
    npz(&p, &npz_arrays(&logs[0], true), false);
    let (ds, _) = import_files(&[p], &ImportOptions::default()).unwrap();
    assert_same(&ds, &expected(&logs, 5), 1e-14);
    // A flight array splits the samples; float32 data are read too (their rotations are
    // within the default tolerance of SO(3), and are projected onto it).
    let l = &logs[0];
    let n = l.t.len() as u64;
    let mut arrays = npz_arrays(l, false);
    let flights: Vec<f64> = (0..l.t.len()).map(|i| if i < 11 { 3.0 } else { 4.0 }).collect();
    arrays.push(("flight", npy_bytes(&[n], &flights)));
    let r32: Vec<f32> = l.q.iter().flat_map(|q| q.iter().skip(3).map(|x| *x as f32)).collect();
    arrays[2] = ("R", npy_f32_bytes(&[n, 9], &r32));
    let p = dir.join("split.npz");
    npz(&p, &arrays, true);
    let (ds, report) = import_files(&[p], &ImportOptions::default()).unwrap();
    assert_eq!(report.flights, 2);
    // The first flight (samples 0..=10) has two holds; the second starts mid-hold.
    assert_eq!(ds.flight(0).len(), 2);
    for w in &ds.windows {
        for q in &w.q {
            assert!(hamnav_lie::orthonormality_error(&pose_from_coords(q).1) < 1e-14);
        }
    }
}

#[test]
fn windowing_options() {
    let dir = temp_dir("windowing");
    let logs = [log(0, 4, 5)];
    let p = write(&dir, "log.csv", &csv(&logs, false, Rot::Matrix, false));
    // Fixed windows of the hold length give the same windows.
    let fixed = ImportOptions { windowing: Windowing::Fixed, steps: Some(5), ..ImportOptions::default() };
    assert_eq!(import_files(std::slice::from_ref(&p), &fixed).unwrap().0, expected(&logs, 5));
    // Holds cut into windows of 2 steps: two per hold, one interval of each hold left out.
    let cut = ImportOptions { steps: Some(2), ..ImportOptions::default() };
    let (ds, report) = import_files(std::slice::from_ref(&p), &cut).unwrap();
    assert_eq!((ds.len(), ds.steps(), report.dropped_intervals), (8, 2, 4));
    assert_eq!(ds.windows[2].t_s[0], logs[0].t[5]);
    // Fixed windows that straddle a change of control are an error naming the row.
    let fixed3 = ImportOptions { windowing: Windowing::Fixed, steps: Some(3), ..ImportOptions::default() };
    let e = import_files(std::slice::from_ref(&p), &fixed3).unwrap_err().to_string();
    assert!(e.contains("log.csv: line 8, column `u0`: the control changes inside window 1"), "{e}");
    let e = import_files(
        std::slice::from_ref(&p),
        &ImportOptions { windowing: Windowing::Fixed, ..ImportOptions::default() },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("need the number of steps"), "{e}");
    // The model's input dimension.
    let e = import_files(&[p], &ImportOptions { expected_input_dim: Some(4), ..ImportOptions::default() })
        .unwrap_err()
        .to_string();
    assert!(e.contains("the windows have 6 control inputs (u), but 4 are expected"), "{e}");
}

fn import_err(dir: &Path, name: &str, text: &str) -> String {
    let p = write(dir, name, text);
    let e = import_files(std::slice::from_ref(&p), &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.starts_with(&p.display().to_string()), "error does not name the file: {e}");
    e
}

#[test]
fn bad_csv_inputs_are_named() {
    let dir = temp_dir("badcsv");
    let good = csv(&[log(0, 3, 5)], false, Rot::Matrix, false);
    let lines: Vec<&str> = good.lines().collect();
    let edit = |line: usize, col: usize, value: &str| -> String {
        let mut out = lines.clone().into_iter().map(String::from).collect::<Vec<_>>();
        let mut f: Vec<String> = out[line].split(',').map(String::from).collect();
        f[col] = value.to_string();
        out[line] = f.join(",");
        out.join("\n")
    };
    // Line numbers are the file's (the comment is line 1, the header line 2).
    let e = import_err(&dir, "nan.csv", &edit(4, 6, "nan"));
    assert!(e.contains("line 5, column `r13`: NaN is not finite"), "{e}");
    let e = import_err(&dir, "inf.csv", &edit(6, 14, "inf"));
    assert!(e.contains("line 7, column `vy`: inf is not finite"), "{e}");
    let e = import_err(&dir, "text.csv", &edit(3, 1, "abc"));
    assert!(e.contains("line 4, column `px`: `abc` is not a number"), "{e}");
    let e = import_err(&dir, "rot.csv", &edit(5, 4, "0.5"));
    assert!(e.contains("line 6, column `r11..r33`: R is not a rotation"), "{e}");
    let e = import_err(&dir, "time.csv", &edit(9, 0, "10.0"));
    assert!(e.contains("line 10, column `t`: times must be strictly increasing"), "{e}");
    let short = lines[..6].join("\n") + "\n1,2,3\n";
    let e = import_err(&dir, "fields.csv", &short);
    assert!(e.contains("line 7, column `*`: has 3 fields"), "{e}");
    let no_u = good.replace("u0,", "x0,").replace(" u0,", " x0,");
    let e = import_err(&dir, "nou.csv", &no_u);
    assert!(e.contains("missing column `u0`"), "{e}");
    let no_w = good.replacen(" wz,", " wq,", 1);
    let e = import_err(&dir, "now.csv", &no_w);
    assert!(e.contains("missing column `wz` (found: ") && e.contains("wq"), "{e}");
    let no_rot = "t,px,py,pz,vx,vy,vz,wx,wy,wz,u0\n0,0,0,0,0,0,0,0,0,0,0\n";
    assert!(import_err(&dir, "norot.csv", no_rot).contains("missing column `r11..r33 (rotation matrix"));
    let q = csv(&[log(0, 2, 5)], false, Rot::Quaternion, false);
    let qlines: Vec<String> = q.lines().map(String::from).collect();
    let mut f: Vec<String> = qlines[3].split(',').map(String::from).collect();
    f[4] = "0.3".into();
    let mut bad = qlines.clone();
    bad[3] = f.join(",");
    let e = import_err(&dir, "quat.csv", &bad.join("\n"));
    assert!(e.contains("line 4, column `qw, qx, qy, qz`: quaternion norm"), "{e}");
    let both = csv(&[log(0, 2, 5)], false, Rot::Both, false);
    let blines: Vec<String> = both.lines().map(String::from).collect();
    let mut f: Vec<String> = blines[3].split(',').map(String::from).collect();
    let (qx, qy) = (f[14].clone(), f[15].clone());
    f[14] = qy;
    f[15] = qx;
    let mut bad = blines.clone();
    bad[3] = f.join(",");
    let e = import_err(&dir, "disagree.csv", &bad.join("\n"));
    assert!(e.contains("the quaternion disagrees with r11..r33"), "{e}");
    let fl = csv(&[log(0, 2, 5)], true, Rot::Matrix, false);
    let flines: Vec<String> = fl.lines().map(String::from).collect();
    let mut f: Vec<String> = flines[3].split(',').map(String::from).collect();
    *f.last_mut().unwrap() = "1.5".into();
    let mut bad = flines.clone();
    bad[3] = f.join(",");
    let e = import_err(&dir, "flight.csv", &bad.join("\n"));
    assert!(e.contains("line 4, column `flight`: 1.5 is not a whole number"), "{e}");
    assert!(import_err(&dir, "empty.csv", "# nothing\n").contains("no header row"));
    assert!(import_err(&dir, "dup.csv", "t,t\n1,2\n").contains("repeated column name `t`"));
    assert!(import_err(&dir, "header-only.csv", lines[1]).contains("has no samples"));
    // Files with different control dimensions.
    let a = write(&dir, "a.csv", &good);
    let b = write(&dir, "b.csv", &good.replace(" u5,", " x5,"));
    let e = import_files(&[a, b], &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("b.csv: has 5 control columns"), "{e}");
    // Unknown extension.
    let p = write(&dir, "log.txt", &good);
    let e = import_files(std::slice::from_ref(&p), &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("log.txt: unknown format"), "{e}");
    assert!(
        import_files(&[p], &ImportOptions { format: Some(ImportFormat::Csv), ..Default::default() }).is_ok()
    );
}

#[test]
fn bad_array_inputs_are_named() {
    let dir = temp_dir("badnpy");
    let l = log(0, 3, 5);
    let n = l.t.len() as u64;
    let p = dir.join("wide.npy");
    std::fs::write(&p, npy_bytes(&[n * 25], &table(&l))).unwrap();
    let e = import_files(&[p], &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("wide.npy: must hold a 2-D array (samples x columns), got shape [400]"), "{e}");
    let p = dir.join("narrow.npy");
    std::fs::write(&p, npy_bytes(&[n * 25 / 19, 19], &table(&l)[..(n * 25 / 19 * 19) as usize])).unwrap();
    let e = import_files(std::slice::from_ref(&p), &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("has 19 columns; the default layout needs 19"), "{e}");
    let e = import_files(&[p], &ImportOptions { columns: Some(vec!["t".into()]), ..Default::default() })
        .unwrap_err()
        .to_string();
    assert!(e.contains("has 19 columns but 1 column names were given"), "{e}");
    let mut bytes = npy_bytes(&[n, 25], &table(&l));
    bytes.truncate(bytes.len() - 100);
    let p = dir.join("truncated.npy");
    std::fs::write(&p, &bytes).unwrap();
    let e = import_files(&[p], &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("truncated.npy: array `(the .npy file)`"), "{e}");
    let p = dir.join("garbage.npy");
    std::fs::write(&p, b"not numpy").unwrap();
    let e = import_files(&[p], &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("not a readable NPY array"), "{e}");
    let mut data = table(&l);
    data[25 * 5 + 4] += 1e-3;
    let p = dir.join("rot.npy");
    std::fs::write(&p, npy_bytes(&[n, 25], &data)).unwrap();
    let e = import_files(&[p], &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("rot.npy: row 5, column `r11..r33`: R is not a rotation: max |R^T R - I| = 2"), "{e}");
    let mut data = table(&l);
    data[25 * 4 + 20] = f64::NAN;
    let p = dir.join("nan.npy");
    std::fs::write(&p, npy_bytes(&[n, 25], &data)).unwrap();
    let e = import_files(&[p], &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("nan.npy: row 4, column `u1`: NaN is not finite"), "{e}");

    let mut arrays = npz_arrays(&l, false);
    arrays.retain(|(name, _)| *name != "w");
    let p = dir.join("now.npz");
    npz(&p, &arrays, true);
    let e = import_files(&[p], &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("now.npz: missing column `w` (found: R, p, t, u, v)"), "{e}");
    let mut arrays = npz_arrays(&l, false);
    arrays[3] = ("v", npy_bytes(&[n - 1, 3], &vec![0.0; ((n - 1) * 3) as usize]));
    let p = dir.join("shape.npz");
    npz(&p, &arrays, false);
    let e = import_files(&[p], &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("array `v` has shape [15, 3], expected (n, 3) (n = 16 samples, from `t`)"), "{e}");
    let p = dir.join("notzip.npz");
    std::fs::write(&p, b"PK but not really").unwrap();
    let e = import_files(&[p], &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("not a readable NPZ (zip) archive"), "{e}");
}

/// A log whose control changes at every sample (a controller at the sample rate): holds of one
/// sample, so the timing of every control matters.
fn log_changing_every_sample(samples: usize) -> Log {
    let mut l = log(0, samples, 1);
    for (j, u) in l.u.iter_mut().enumerate() {
        let s = (j as f64 * 0.7).sin();
        u[0] = 0.02 * s;
        u[1] = -0.015 * (j as f64 * 1.3).cos();
        u[2] = 0.26 + 0.03 * s;
        u[3] = 2e-5 * (j as f64 * 0.9).sin();
        u[4] = -1e-5 * s;
        u[5] = 1e-5 * (j as f64 * 0.4).cos();
    }
    // Re-fly with these controls so that sample j's control acts on [t_j, t_(j+1)).
    let body = RigidBody::paper_hexarotor();
    let mut dynamics = Dynamics::new(&body);
    let mut x = VelocityState { q: l.q[0], zeta: l.zeta[0] };
    for j in 0..samples {
        x = dynamics.step_velocity(&x, &l.u[j], 1.0 / 120.0, Integrator::LieRk4).unwrap();
        l.q[j + 1] = x.q;
        l.zeta[j + 1] = x.zeta;
    }
    l
}

#[test]
fn control_timing_is_explicit_and_the_other_one_is_warned_about() {
    use hamnav_hamiltonian::ControlTiming;
    let dir = temp_dir("timing");
    let l = log_changing_every_sample(120);
    let want = expected(std::slice::from_ref(&l), 1);
    let p = write(&dir, "applies.csv", &csv(std::slice::from_ref(&l), false, Rot::Matrix, false));
    let (ds, report) = import_files(std::slice::from_ref(&p), &ImportOptions::default()).unwrap();
    assert_eq!(ds, want);
    let c = report.timing_check.unwrap();
    assert!(report.warnings.is_empty() && c.chosen_rms < 0.1 * c.other_rms, "{c:?} {:?}", report.warnings);
    // The same flight logged with each sample's producing control: the default warns (and
    // names the option), the matching option imports the recorded windows exactly.
    let mut produced = log_changing_every_sample(120);
    for j in (1..produced.u.len()).rev() {
        produced.u[j] = produced.u[j - 1].clone();
    }
    let p = write(&dir, "produced.csv", &csv(std::slice::from_ref(&produced), false, Rot::Matrix, false));
    let (_, report) = import_files(std::slice::from_ref(&p), &ImportOptions::default()).unwrap();
    assert_eq!(report.warnings.len(), 1, "{report:?}");
    assert!(report.warnings[0].contains("--control-timing produced-sample"), "{}", report.warnings[0]);
    let options = ImportOptions { control_timing: ControlTiming::ProducedSample, ..ImportOptions::default() };
    let (ds, report) = import_files(&[p], &options).unwrap();
    assert!(report.warnings.is_empty(), "{:?}", report.warnings);
    // The first logged control (which acted before the log) is dropped; the rest match.
    assert_eq!(ds.len(), want.len());
    for (a, b) in ds.windows.iter().zip(&want.windows) {
        assert_eq!((a.t_s.clone(), a.u.clone()), (b.t_s.clone(), b.u.clone()));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn per_window_arrays_of_the_papers_layout() {
    // (W, N + 1, ...) arrays, one control per window: each window its own flight.
    let dir = temp_dir("per-window");
    let (holds, n) = (4, 5);
    let l = log(0, holds, n);
    let want = expected(std::slice::from_ref(&l), n);
    let (w, s) = (holds as u64, (n + 1) as u64);
    let (mut t, mut p, mut r, mut v, mut om, mut u) = (vec![], vec![], vec![], vec![], vec![], vec![]);
    for h in 0..holds {
        for k in h * n..=(h + 1) * n {
            t.push(l.t[k]);
            p.extend(l.q[k].iter().take(3));
            r.extend(l.q[k].iter().skip(3));
            v.extend(l.zeta[k].iter().take(3));
            om.extend(l.zeta[k].iter().skip(3));
        }
        u.extend(&l.u[h * n]);
    }
    let path = dir.join("windows.npz");
    npz(
        &path,
        &[
            ("t", npy_bytes(&[w, s], &t)),
            ("p", npy_bytes(&[w, s, 3], &p)),
            ("R", npy_bytes(&[w, s, 3, 3], &r)),
            ("v", npy_bytes(&[w, s, 3], &v)),
            ("w", npy_bytes(&[w, s, 3], &om)),
            ("u", npy_bytes(&[w, 6], &u)),
        ],
        true,
    );
    let (ds, report) = import_files(std::slice::from_ref(&path), &ImportOptions::default()).unwrap();
    assert_eq!((report.flights, report.windows, report.steps), (holds, holds, n));
    for (k, (a, b)) in ds.windows.iter().zip(&want.windows).enumerate() {
        assert_eq!((a.flight, a.index), (k as u32, 0));
        assert_eq!((&a.t_s, &a.u, &a.q, &a.zeta), (&b.t_s, &b.u, &b.q, &b.zeta));
    }
    // A control array of the wrong shape is named with the per-window layout.
    let bad = dir.join("bad.npz");
    npz(
        &bad,
        &[
            ("t", npy_bytes(&[w, s], &t)),
            ("p", npy_bytes(&[w, s, 3], &p)),
            ("R", npy_bytes(&[w, s, 3, 3], &r)),
            ("v", npy_bytes(&[w, s, 3], &v)),
            ("w", npy_bytes(&[w, s, 3], &om)),
            ("u", npy_bytes(&[w + 1, 6], &[u.clone(), vec![0.0; 6]].concat())),
        ],
        false,
    );
    let e = import_files(&[bad], &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("bad.npz") && e.contains("`u`") && e.contains("(W, m)"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
