//! Fuzz targets for the file readers users feed: the MCAP dataset reader and the CSV / NPY /
//! NPZ / PX4 ULog importer. Every input, random bytes or a valid file mutated (bit flips, overwrites
//! with nasty integers, truncations, insertions, splices, numbers replaced by NaN, infinities,
//! huge or negative values), must give a dataset or an error naming the file: never a
//! panic, a hang or a giant allocation (see `fuzz/mod.rs`).
//!
//! A long run: `HAMNAV_FUZZ_CASES=20000 cargo test -p hamnav-hamiltonian --test fuzz_readers`
//! (see the crate README).

mod fuzz;
mod ulog_writer;

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use fuzz::{Printable, cases, mutated, names_file, random_bytes, run, work_dir};
use hamnav_hamiltonian::{
    DATASET_METADATA_NAME, Dataset, DatasetMeta, FORMAT_VERSION, ImportOptions, ReadOptions, UlogOptions,
    WINDOW_SCHEMA_JSON, WINDOW_SCHEMA_NAME, WINDOW_TOPIC, Window, WindowControl, Windowing, import_files,
    read_ulog, read_ulog_samples,
};
use hamnav_lie::{Vector12, coords_from_pose};
use nalgebra::{Matrix3, Vector3, Vector6};
use npyz::WriterBuilder as _;
use proptest::prelude::*;

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
const NPY_MAGIC: &[u8] = b"\x93NUMPY\x01\x00";

/// A rotation about z (exactly orthonormal up to rounding).
fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// A small log: `samples` samples of a body turning about z and drifting, with controls
/// held for 3 samples.
struct Log {
    t: Vec<f64>,
    p: Vec<Vector3<f64>>,
    r: Vec<Matrix3<f64>>,
    zeta: Vec<Vector6<f64>>,
    u: Vec<[f64; 2]>,
}

fn log(samples: usize, flight: usize) -> Log {
    let mut l = Log { t: vec![], p: vec![], r: vec![], zeta: vec![], u: vec![] };
    for k in 0..samples {
        let t = 0.25 + k as f64 / 120.0;
        l.t.push(t);
        l.p.push(Vector3::new(1.0 + 0.1 * t, -2.0 + flight as f64, 0.5 * t * t));
        l.r.push(rot_z(0.3 * t + flight as f64));
        l.zeta.push(Vector6::new(0.1, 0.0, t, 0.0, 0.0, 0.3));
        let hold = k / 3;
        l.u.push([0.25 + 0.01 * hold as f64, -0.5 * hold as f64]);
    }
    l
}

fn window(l: &Log, flight: u32, index: u32, range: std::ops::RangeInclusive<usize>) -> Window {
    let q: Vec<Vector12> = range.clone().map(|k| coords_from_pose(&l.p[k], &l.r[k])).collect();
    Window::from_world_samples(
        flight,
        index,
        l.t[range.clone()].to_vec(),
        &q,
        l.zeta[range.clone()].to_vec(),
        l.u[*range.start()].to_vec(),
    )
}

fn dataset() -> Dataset {
    let (a, b) = (log(7, 0), log(4, 1));
    Dataset { windows: vec![window(&a, 0, 0, 0..=3), window(&a, 0, 1, 3..=6), window(&b, 1, 0, 0..=3)] }
}

fn meta() -> DatasetMeta {
    DatasetMeta {
        robot: "hexarotor".into(),
        split: "train".into(),
        source: "fuzz".into(),
        seed: Some(7),
        config: "a = 1\n".into(),
        extra: BTreeMap::from([("note".to_string(), "x".to_string())]),
    }
}

/// One window as the JSON message the dataset format holds (`per_sample_u`: `u` as one row
/// per sample).
fn window_json(w: &Window, per_sample_u: bool) -> String {
    let rows = |v: Vec<&[f64]>| serde_json::to_string(&v).unwrap();
    let u = if per_sample_u {
        serde_json::to_string(&vec![&w.u; w.t_s.len()]).unwrap()
    } else {
        serde_json::to_string(&w.u).unwrap()
    };
    format!(
        r#"{{"flight":{},"index":{},"t_s":{},"q":{},"zeta":{},"u":{},"position_offset_m":{}}}"#,
        w.flight,
        w.index,
        serde_json::to_string(&w.t_s).unwrap(),
        rows(w.q.iter().map(|q| q.as_slice()).collect()),
        rows(w.zeta.iter().map(|z| z.as_slice()).collect()),
        u,
        serde_json::to_string(w.position_offset_m.as_slice()).unwrap(),
    )
}

fn metadata_map(ds: &Dataset) -> BTreeMap<String, String> {
    BTreeMap::from(
        [
            ("format", DATASET_METADATA_NAME),
            ("format_version", FORMAT_VERSION),
            ("robot", "hexarotor"),
            ("split", "train"),
            ("seed", "7"),
            ("extra.note", "x"),
            ("steps", &ds.steps().to_string()),
            ("input_dim", &ds.input_dim().to_string()),
            ("windows", &ds.len().to_string()),
            ("flights", "2"),
        ]
        .map(|(k, v)| (k.to_string(), v.to_string())),
    )
}

/// An MCAP file of the given messages and metadata, uncompressed (chunked or not).
fn mcap_file(messages: &[Vec<u8>], metadata: BTreeMap<String, String>, chunks: bool) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new().compression(None).use_chunks(chunks).create(&mut out).unwrap();
        let schema = w.add_schema(WINDOW_SCHEMA_NAME, "jsonschema", WINDOW_SCHEMA_JSON.as_bytes()).unwrap();
        let channel = w.add_channel(schema, WINDOW_TOPIC, "json", &BTreeMap::new()).unwrap();
        for (i, m) in messages.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: i as u64,
                publish_time: i as u64,
            };
            w.write_to_known_channel(&header, m).unwrap();
        }
        w.write_metadata(&mcap::records::Metadata { name: DATASET_METADATA_NAME.into(), metadata }).unwrap();
        w.finish().unwrap();
    }
    out.into_inner()
}

/// The messages and metadata of a dataset as one text (messages, then `key=value` lines,
/// separated by `\n@@\n`), to be mutated and then wrapped into a valid MCAP file.
fn dataset_text(ds: &Dataset, per_sample_u: bool) -> Vec<u8> {
    let mut parts: Vec<String> =
        ds.windows.iter().enumerate().map(|(i, w)| window_json(w, per_sample_u && i == 1)).collect();
    parts.push(metadata_map(ds).iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join("\n"));
    parts.join("\n@@\n").into_bytes()
}

fn wrap_dataset_text(text: &[u8]) -> Vec<u8> {
    let text = String::from_utf8_lossy(text);
    let mut parts: Vec<&str> = text.split("\n@@\n").collect();
    let meta_text = parts.pop().unwrap_or_default();
    let metadata = meta_text
        .lines()
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let messages: Vec<Vec<u8>> = parts.iter().map(|p| p.as_bytes().to_vec()).collect();
    mcap_file(&messages, metadata, false)
}

/// Reads a dataset file and uses what it gives; an error must name the file.
fn check_dataset(path: &Path) -> Result<(), String> {
    match Dataset::read_with(path, &ReadOptions::default()) {
        Ok((ds, _meta)) => {
            ds.validate(&ReadOptions::default()).map_err(|e| format!("read, but invalid: {e}"))?;
            for f in ds.flight_ids() {
                let _ = ds.flight_trajectory(f, 1e-9);
            }
            Ok(())
        }
        Err(e) => names_file(&e.to_string(), path),
    }
}

fn dataset_seeds(dir: &Path) -> Vec<Vec<u8>> {
    let ds = dataset();
    let path = dir.join("seed.mcap");
    ds.write(&path, &meta()).unwrap();
    let zstd = std::fs::read(&path).unwrap();
    let messages: Vec<Vec<u8>> =
        ds.windows.iter().enumerate().map(|(i, w)| window_json(w, i == 1).into_bytes()).collect();
    let seeds = vec![
        zstd,
        mcap_file(&messages, metadata_map(&ds), true),
        mcap_file(&messages, metadata_map(&ds), false),
    ];
    for s in &seeds {
        std::fs::write(&path, s).unwrap();
        assert!(Dataset::read(&path).is_ok(), "a seed does not read: {:?}", Printable(s));
    }
    seeds
}

#[test]
fn mcap_dataset_random_bytes() {
    let dir = work_dir("mcap-random");
    let input = dir.join("input.mcap");
    let strategy = prop_oneof![random_bytes(b"", 512), random_bytes(MCAP_MAGIC, 2048)];
    run("mcap-random", cases(300), &input, strategy, check_dataset);
}

#[test]
fn mcap_dataset_mutated_files() {
    let dir = work_dir("mcap-file");
    let seeds = dataset_seeds(&dir);
    run("mcap-file", cases(800), &dir.join("input.mcap"), mutated(seeds), check_dataset);
}

#[test]
fn mcap_dataset_mutated_messages_and_metadata() {
    let dir = work_dir("mcap-content");
    let ds = dataset();
    let seeds = vec![dataset_text(&ds, false), dataset_text(&ds, true)];
    for s in &seeds {
        let path = dir.join("seed.mcap");
        std::fs::write(&path, wrap_dataset_text(s)).unwrap();
        Dataset::read(&path).unwrap_or_else(|e| panic!("a seed does not read: {e}"));
    }
    let strategy = mutated(seeds).prop_map(|text| wrap_dataset_text(&text));
    run("mcap-content", cases(800), &dir.join("input.mcap"), strategy, check_dataset);
}

// ---------------------------------------------------------------------------------------
// Import: CSV, NPY, NPZ

/// Imports one file with hold windows and with fixed windows of 3 steps; an error must
/// name the file.
fn check_import(path: &Path) -> Result<(), String> {
    let paths = [path.to_path_buf()];
    let fixed = ImportOptions { windowing: Windowing::Fixed, steps: Some(3), ..ImportOptions::default() };
    for options in [ImportOptions::default(), fixed] {
        match import_files(&paths, &options) {
            Ok((ds, report)) => {
                ds.validate(&ReadOptions { rotation_tolerance: 1e-6, ..ReadOptions::default() })
                    .map_err(|e| format!("imported, but invalid: {e}"))?;
                if report.windows != ds.len() {
                    return Err(format!(
                        "the report counts {} windows, the dataset has {}",
                        report.windows,
                        ds.len()
                    ));
                }
            }
            Err(e) => names_file(&e.to_string(), path)?,
        }
    }
    Ok(())
}

const R_NAMES: [&str; 9] = ["r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33"];

/// Columns of a CSV log: `quat` writes a quaternion instead of the matrix.
fn csv(logs: &[Log], quat: bool, flight_column: bool) -> Vec<u8> {
    let mut header: Vec<&str> = vec!["t", "px", "py", "pz"];
    if quat {
        header.extend(["qw", "qx", "qy", "qz"]);
    } else {
        header.extend(R_NAMES);
    }
    header.extend(["vx", "vy", "vz", "wx", "wy", "wz", "u0", "u1"]);
    if flight_column {
        header.push("flight");
    }
    let mut s = format!("# a log\n{}\n", header.join(","));
    for (f, l) in logs.iter().enumerate() {
        for k in 0..l.t.len() {
            let mut row = vec![l.t[k], l.p[k].x, l.p[k].y, l.p[k].z];
            if quat {
                let q = nalgebra::UnitQuaternion::from_matrix(&l.r[k]);
                row.extend([q.w, q.i, q.j, q.k]);
            } else {
                row.extend(l.r[k].transpose().iter());
            }
            row.extend(l.zeta[k].iter());
            row.extend(l.u[k]);
            if flight_column {
                row.push(f as f64);
            }
            let fields: Vec<String> = row.iter().map(|x| format!("{x:?}")).collect();
            s.push_str(&fields.join(", "));
            s.push('\n');
        }
    }
    s.into_bytes()
}

fn table(l: &Log) -> Vec<f64> {
    let mut v = Vec::new();
    for k in 0..l.t.len() {
        v.push(l.t[k]);
        v.extend(l.p[k].iter());
        v.extend(l.r[k].transpose().iter());
        v.extend(l.zeta[k].iter());
        v.extend(l.u[k]);
    }
    v
}

fn npy<T: npyz::Serialize + npyz::AutoSerialize + Copy>(shape: &[u64], data: &[T], fortran: bool) -> Vec<u8> {
    let mut buf = Vec::new();
    let order = if fortran { npyz::Order::Fortran } else { npyz::Order::C };
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .order(order)
        .writer(&mut buf)
        .begin_nd()
        .unwrap();
    w.extend(data.iter().copied()).unwrap();
    w.finish().unwrap();
    buf
}

fn npz(arrays: &[(&str, Vec<u8>)], deflate: bool) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    let mut zip = zip::ZipWriter::new(&mut out);
    let method = if deflate { zip::CompressionMethod::Deflated } else { zip::CompressionMethod::Stored };
    let options = zip::write::SimpleFileOptions::default().compression_method(method);
    for (name, bytes) in arrays {
        zip.start_file(format!("{name}.npy"), options).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
    out.into_inner()
}

fn npz_arrays(l: &Log, quat: bool, flights: bool) -> Vec<(&'static str, Vec<u8>)> {
    let n = l.t.len() as u64;
    let p: Vec<f64> = l.p.iter().flat_map(|p| p.iter().copied().collect::<Vec<_>>()).collect();
    let r: Vec<f64> = l.r.iter().flat_map(|r| r.transpose().iter().copied().collect::<Vec<_>>()).collect();
    let v: Vec<f64> = l.zeta.iter().flat_map(|z| z.iter().take(3).copied().collect::<Vec<_>>()).collect();
    let w: Vec<f64> = l.zeta.iter().flat_map(|z| z.iter().skip(3).copied().collect::<Vec<_>>()).collect();
    let u: Vec<f32> = l.u.iter().flat_map(|u| u.map(|x| x as f32)).collect();
    let mut out = vec![("t", npy(&[n], &l.t, false)), ("p", npy(&[n, 3], &p, false))];
    if quat {
        let q: Vec<f64> =
            l.r.iter()
                .flat_map(|r| {
                    let q = nalgebra::UnitQuaternion::from_matrix(r);
                    [q.i, q.j, q.k, q.w]
                })
                .collect();
        out.push(("quat_xyzw", npy(&[n, 4], &q, false)));
    } else {
        out.push(("R", npy(&[n, 3, 3], &r, false)));
    }
    out.extend([
        ("v", npy(&[n, 3], &v, true)),
        ("w", npy(&[n, 3], &w, false)),
        ("u", npy(&[n, 2], &u, false)),
    ]);
    if flights {
        let f: Vec<i64> = (0..l.t.len() as i64).map(|k| k / 7).collect();
        out.push(("flight", npy(&[n], &f, false)));
    }
    out
}

fn import_seeds(dir: &Path, ext: &str) -> Vec<Vec<u8>> {
    let logs = [log(13, 0), log(10, 1)];
    let seeds = match ext {
        "csv" => vec![csv(&logs[..1], false, false), csv(&logs, true, true)],
        "npy" => {
            let rows = logs[0].t.len() as u64;
            let data = table(&logs[0]);
            let data32: Vec<f32> = data.iter().map(|x| *x as f32).collect();
            // A column-major copy: the same table in Fortran order.
            let (n, m) = (rows as usize, 21);
            let fortran: Vec<f64> = (0..n * m).map(|k| data[(k % n) * m + k / n]).collect();
            vec![
                npy(&[rows, 21], &data, false),
                npy(&[rows, 21], &data32, false),
                npy(&[rows, 21], &fortran, true),
            ]
        }
        _ => vec![
            npz(&npz_arrays(&logs[0], false, true), false),
            npz(&npz_arrays(&logs[0], true, false), true),
        ],
    };
    let path = dir.join(format!("seed.{ext}"));
    for s in &seeds {
        std::fs::write(&path, s).unwrap();
        import_files(std::slice::from_ref(&path), &ImportOptions::default())
            .unwrap_or_else(|e| panic!("a seed does not import: {e}"));
    }
    seeds
}

fn import_target(ext: &'static str, target: &'static str, default_cases: u32) {
    let dir = work_dir(target);
    let seeds = import_seeds(&dir, ext);
    run(target, cases(default_cases), &dir.join(format!("input.{ext}")), mutated(seeds), check_import);
}

#[test]
fn import_csv_mutated() {
    import_target("csv", "csv", 800);
}

#[test]
fn import_npy_mutated() {
    import_target("npy", "npy", 800);
}

#[test]
fn import_npz_mutated() {
    import_target("npz", "npz", 800);
}

#[test]
fn import_random_bytes() {
    for (ext, prefix) in [("csv", &b"t,px,py,pz,"[..]), ("npy", NPY_MAGIC), ("npz", &b"PK\x03\x04"[..])] {
        let dir = work_dir(&format!("random-{ext}"));
        let input: PathBuf = dir.join(format!("input.{ext}"));
        let strategy = prop_oneof![random_bytes(b"", 256), random_bytes(prefix, 1024)];
        let target = match ext {
            "csv" => "random-csv",
            "npy" => "random-npy",
            _ => "random-npz",
        };
        run(target, cases(200), &input, strategy, check_import);
    }
}

// ---------------------------------------------------------------------------------------
// Import: PX4 ULog

/// Reads a ULog file raw, converted, and imported with hold windows and with fixed windows of
/// 3 steps holding the mean input; an error must name the file.
fn check_ulog(path: &Path) -> Result<(), String> {
    if let Err(e) = read_ulog(path, &["vehicle_attitude", "actuator_motors"]) {
        names_file(&e.to_string(), path)?;
    }
    let uniform = UlogOptions { rate_hz: Some(30.0), airborne_only: false, ..UlogOptions::default() };
    if let Err(e) = read_ulog_samples(path, &uniform) {
        names_file(&e.to_string(), path)?;
    }
    let paths = [path.to_path_buf()];
    let fixed = ImportOptions {
        windowing: Windowing::Fixed,
        steps: Some(3),
        window_control: WindowControl::Mean,
        ..ImportOptions::default()
    };
    for options in [ImportOptions::default(), fixed] {
        match import_files(&paths, &options) {
            Ok((ds, report)) => {
                ds.validate(&ReadOptions { rotation_tolerance: 1e-6, ..ReadOptions::default() })
                    .map_err(|e| format!("imported, but invalid: {e}"))?;
                if report.windows != ds.len() || report.ulog.len() != 1 {
                    return Err(format!(
                        "the report counts {} windows, the dataset has {}",
                        report.windows,
                        ds.len()
                    ));
                }
            }
            Err(e) => names_file(&e.to_string(), path)?,
        }
    }
    Ok(())
}

/// Seeds: two short synthetic flights (one with a gap and a dropout) and the real PX4 log of
/// the tests cut to its first 120 kB at a message boundary (its definitions and the first
/// seconds of data).
fn ulog_seeds() -> Vec<Vec<u8>> {
    let short = ulog_writer::Flight { duration_s: 1.0, ..ulog_writer::Flight::default() };
    let holey = ulog_writer::Flight { duration_s: 1.2, gap: Some((0.6, 0.9)), dropout_ms: Some(40), ..short };
    let real =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/px4_events_filtered.ulg"))
            .expect("the ULog fixture");
    let mut cut = 16;
    while cut + 3 <= real.len() && cut < 120_000 {
        cut += 3 + usize::from(u16::from_le_bytes([real[cut], real[cut + 1]]));
    }
    vec![short.write(), holey.write(), real[..cut.min(real.len())].to_vec()]
}

#[test]
fn import_ulog_mutated() {
    let dir = work_dir("ulog");
    let seeds = ulog_seeds();
    let path = dir.join("seed.ulg");
    for s in &seeds[..2] {
        std::fs::write(&path, s).unwrap();
        import_files(std::slice::from_ref(&path), &ImportOptions::default())
            .unwrap_or_else(|e| panic!("a seed does not import: {e}"));
    }
    run("ulog", cases(400), &dir.join("input.ulg"), mutated(seeds), check_ulog);
}

#[test]
fn import_ulog_random_bytes() {
    let dir = work_dir("random-ulog");
    let header = &[0x55u8, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35, 0x01, 0, 0, 0, 0, 0, 0, 0, 0][..];
    let strategy = prop_oneof![random_bytes(b"", 256), random_bytes(header, 2048)];
    run("random-ulog", cases(400), &dir.join("input.ulg"), strategy, check_ulog);
}

// ---------------------------------------------------------------------------------------
// Regressions: the inputs the targets found, and the headers they were guarding against.

/// Reads `bytes` as a file named `name` with `read` and returns the error it must give,
/// checking that no allocation on the way came near the claimed sizes.
fn refused<T, E: std::fmt::Display>(
    name: &str,
    bytes: &[u8],
    read: impl FnOnce(&Path) -> Result<T, E>,
) -> String {
    let dir = work_dir("regressions");
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    let (result, largest) = fuzz::largest_allocation(|| read(&path));
    assert!(largest < 1 << 20, "{name}: allocated {largest} bytes at once");
    let message = match result {
        Ok(_) => panic!("{name}: accepted"),
        Err(e) => e.to_string(),
    };
    names_file(&message, &path).unwrap();
    message
}

fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
    [&[opcode][..], &(body.len() as u64).to_le_bytes(), body].concat()
}

/// An MCAP file of the given records between a header and a data end, footer and magic.
fn mcap_records(records: &[Vec<u8>]) -> Vec<u8> {
    let mut out = MCAP_MAGIC.to_vec();
    out.extend(record(0x01, &[0; 8]));
    for r in records {
        out.extend(r);
    }
    out.extend(record(0x0f, &[0; 4]));
    out.extend(record(0x02, &[0; 20]));
    out.extend(MCAP_MAGIC);
    out
}

#[test]
fn regression_mcap_string_claiming_4_gib() {
    // Found by `mcap-file`: a metadata record whose name length was overwritten. The mcap
    // crate reserved the claimed 4 GiB before reading (1.7 GB in the case found).
    let bytes = mcap_records(&[record(0x0c, &0xffff_fff0u32.to_le_bytes())]);
    let e = refused("string.mcap", &bytes, |p| Dataset::read(p));
    assert!(e.contains("the metadata name claims 4294967280 bytes, but only 0 are left"), "{e}");
}

#[test]
fn regression_mcap_chunk_record_claiming_2_62_bytes() {
    // Found by `mcap-file`: a record inside an uncompressed chunk claiming 2^62 bytes made
    // the mcap crate reserve them (an abort: "memory allocation of ... bytes failed").
    let inner = [&[0x05u8][..], &(1u64 << 62).to_le_bytes(), &[0; 8]].concat();
    let mut chunk = Vec::new();
    chunk.extend([0u8; 16]);
    chunk.extend((inner.len() as u64).to_le_bytes());
    chunk.extend(0u32.to_le_bytes()); // no CRC
    chunk.extend(0u32.to_le_bytes()); // compression ""
    chunk.extend((inner.len() as u64).to_le_bytes());
    chunk.extend(&inner);
    let bytes = mcap_records(&[record(0x06, &chunk)]);
    let e = refused("chunk.mcap", &bytes, |p| Dataset::read(p));
    assert!(e.contains("not a readable MCAP file"), "{e}");
}

#[test]
fn regression_mcap_chunk_record_longer_than_its_chunk() {
    // Found by a long run of `mcap-file`: a record inside an uncompressed chunk longer than
    // the rest of the chunk (but not than the file) made the mcap crate's reader subtract
    // past zero ("attempt to subtract with overflow" in its linear reader).
    let inner = [&[0x05u8][..], &50u64.to_le_bytes(), &[0; 8]].concat();
    let mut chunk = Vec::new();
    chunk.extend([0u8; 16]);
    chunk.extend((inner.len() as u64).to_le_bytes());
    chunk.extend(0u32.to_le_bytes());
    chunk.extend(0u32.to_le_bytes());
    chunk.extend((inner.len() as u64).to_le_bytes());
    chunk.extend(&inner);
    let bytes = mcap_records(&[record(0x06, &chunk), record(0x0c, &[0; 64])]);
    let e = refused("long-record.mcap", &bytes, |p| Dataset::read(p));
    assert!(e.contains("holds a record at its byte 0 that does not fit in the 17 bytes left of it"), "{e}");
}

#[test]
fn regression_mcap_chunk_claiming_a_huge_expansion() {
    // A zstd chunk claiming 2^60 bytes uncompressed from 4: refused before decompressing.
    let mut chunk = Vec::new();
    chunk.extend([0u8; 16]);
    chunk.extend((1u64 << 60).to_le_bytes());
    chunk.extend(0u32.to_le_bytes());
    chunk.extend(4u32.to_le_bytes());
    chunk.extend(b"zstd");
    chunk.extend(4u64.to_le_bytes());
    chunk.extend([0x28, 0xb5, 0x2f, 0xfd]);
    let bytes = mcap_records(&[record(0x06, &chunk)]);
    let e = refused("expansion.mcap", &bytes, |p| Dataset::read(p));
    assert!(e.contains("claims 1152921504606846976 bytes uncompressed from 4 compressed"), "{e}");
}

fn npy_header(version: u8, dict: &str) -> Vec<u8> {
    let mut out = b"\x93NUMPY".to_vec();
    out.extend([version, 0]);
    if version == 1 {
        out.extend((dict.len() as u16).to_le_bytes());
    } else {
        out.extend((dict.len() as u32).to_le_bytes());
    }
    out.extend(dict.as_bytes());
    out
}

fn import(path: &Path) -> Result<(), hamnav_hamiltonian::ImportError> {
    import_files(&[path.to_path_buf()], &ImportOptions::default()).map(|_| ())
}

#[test]
fn regression_npy_shape_whose_product_overflows() {
    // npyz multiplies the shape unchecked: an overflow panic in debug builds, a wrapped
    // count in release ones.
    let dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296, 2), }\n";
    let e = refused("overflow.npy", &npy_header(1, dict), import);
    assert!(e.contains("holds more than 268435456 values"), "{e}");
}

#[test]
fn regression_npy_header_claiming_2_60_values() {
    let dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (1152921504606846976,), }\n";
    let e = refused("huge.npy", &npy_header(1, dict), import);
    assert!(e.contains("holds more than 268435456 values"), "{e}");
    // Within the limit but more than the file holds.
    let dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (1000, 21), }\n";
    let e = refused("short.npy", &npy_header(1, dict), import);
    assert!(e.contains("needs 168000 bytes of data, but 0 follow the header"), "{e}");
}

#[test]
fn regression_npy_header_length_claiming_4_gib() {
    // A version 2 preamble claiming a 4 GiB header: npyz allocated it before reading.
    let mut bytes = npy_header(2, "{}");
    bytes[8..12].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
    let e = refused("header.npy", &bytes, import);
    assert!(e.contains("the header claims 4294967280 bytes"), "{e}");
}

#[test]
fn regression_npy_zero_sized_and_structured_dtypes() {
    // A zero-sized dtype with a huge shape would read 2^60 empty items.
    for (descr, expected) in [("'|V0'", "unsupported dtype |V0"), ("[('a', '<f8')]", "structured array")] {
        let dict =
            format!("{{'descr': {descr}, 'fortran_order': False, 'shape': (1152921504606846976,), }}\n");
        let e = refused("dtype.npy", &npy_header(1, &dict), import);
        assert!(e.contains(expected), "{e}");
    }
}

#[test]
fn regression_npz_entry_claiming_more_than_the_limit() {
    // An NPZ whose `t.npy` entry claims a size beyond the limit: refused before reading.
    let t = npy(&[3], &[0.0, 1.0, 2.0], false);
    let declared = t.len() as u32;
    let mut bytes = npz(&[("t", t)], false);
    // The uncompressed size fields (after the equal compressed ones: the entry is stored).
    let len = bytes.len();
    let mut patched = 0;
    for i in 4..len - 4 {
        if bytes[i..i + 4] == declared.to_le_bytes() && bytes[i - 4..i] == declared.to_le_bytes() {
            bytes[i..i + 4].copy_from_slice(&0xf000_0000u32.to_le_bytes());
            patched += 1;
        }
    }
    assert!(patched > 0, "no size field found");
    let dir = work_dir("regressions");
    let path = dir.join("entry.npz");
    std::fs::write(&path, &bytes).unwrap();
    let (result, largest) = fuzz::largest_allocation(|| import(&path));
    assert!(largest < 1 << 20, "allocated {largest} bytes at once");
    names_file(&result.unwrap_err().to_string(), &path).unwrap();
}
