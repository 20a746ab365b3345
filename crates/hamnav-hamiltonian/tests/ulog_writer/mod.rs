//! A small PX4 ULog writer for tests: the 16-byte header, flag bits ('B'), formats ('F'),
//! an info message ('I'), subscriptions ('A'), data ('D') and dropouts ('O'), laid out as
//! PX4's logger writes them (docs.px4.io, "ULog File Format"), and the message layouts of
//! the topics the importer reads.

#![allow(dead_code)]

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// A field value of a message being written.
#[derive(Clone, Copy, Debug)]
pub enum V {
    U64(u64),
    F32(f32),
    Bool(bool),
    U8(u8),
}

/// A ULog file being written.
pub struct Writer {
    pub bytes: Vec<u8>,
    /// msg_id -> the topic's field types (in order), to check the payloads written.
    next_id: u16,
}

fn message(out: &mut Vec<u8>, kind: u8, payload: &[u8]) {
    out.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    out.push(kind);
    out.extend_from_slice(payload);
}

impl Writer {
    /// The header (version 1, start `start_us`), flag bits and one info message.
    pub fn new(start_us: u64) -> Self {
        let mut bytes = vec![0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35, 0x01];
        bytes.extend_from_slice(&start_us.to_le_bytes());
        let mut flags = vec![0u8; 16];
        flags.extend_from_slice(&[0u8; 24]);
        message(&mut bytes, b'B', &flags);
        let key = b"char[8] sys_name";
        let mut info = vec![key.len() as u8];
        info.extend_from_slice(key);
        info.extend_from_slice(b"hamnavsi");
        message(&mut bytes, b'I', &info);
        Self { bytes, next_id: 0 }
    }

    /// A format definition, e.g. `("vehicle_attitude", "uint64_t timestamp;float[4] q;")`.
    pub fn format(&mut self, name: &str, fields: &str) {
        message(&mut self.bytes, b'F', format!("{name}:{fields}").as_bytes());
    }

    /// Subscribes to a topic (instance `multi_id`); returns its msg_id.
    pub fn add(&mut self, name: &str, multi_id: u8) -> u16 {
        let id = self.next_id;
        self.next_id += 1;
        let mut p = vec![multi_id];
        p.extend_from_slice(&id.to_le_bytes());
        p.extend_from_slice(name.as_bytes());
        message(&mut self.bytes, b'A', &p);
        id
    }

    /// A data message.
    pub fn data(&mut self, id: u16, values: &[V]) {
        let mut p = id.to_le_bytes().to_vec();
        for v in values {
            match v {
                V::U64(x) => p.extend_from_slice(&x.to_le_bytes()),
                V::F32(x) => p.extend_from_slice(&x.to_le_bytes()),
                V::Bool(x) => p.push(u8::from(*x)),
                V::U8(x) => p.push(*x),
            }
        }
        message(&mut self.bytes, b'D', &p);
    }

    /// A dropout of `ms` milliseconds.
    pub fn dropout(&mut self, ms: u16) {
        message(&mut self.bytes, b'O', &ms.to_le_bytes());
    }
}

/// The layouts of the topics the importer reads (as in PX4 1.14, trimmed). Two end in a
/// padding field, whose bytes the logger does not write (a data message stops at the last
/// field that is not trailing padding).
pub fn formats(w: &mut Writer) {
    w.format("vehicle_attitude", "uint64_t timestamp;uint64_t timestamp_sample;float[4] q;");
    w.format(
        "vehicle_local_position",
        "uint64_t timestamp;uint64_t timestamp_sample;bool xy_valid;bool z_valid;bool v_xy_valid;bool v_z_valid;\
         float x;float y;float z;float vx;float vy;float vz;uint8_t[4] _padding0;",
    );
    w.format("vehicle_angular_velocity", "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;");
    w.format("actuator_motors", "uint64_t timestamp;uint64_t timestamp_sample;float[12] control;");
    w.format("vehicle_land_detected", "uint64_t timestamp;bool landed;uint8_t[7] _padding0;");
}

/// The ids of the subscribed topics.
pub struct Ids {
    pub att: u16,
    pub lpos: u16,
    pub rates: u16,
    pub motors: u16,
    pub land: u16,
}

pub fn subscribe(w: &mut Writer) -> Ids {
    Ids {
        att: w.add("vehicle_attitude", 0),
        lpos: w.add("vehicle_local_position", 0),
        rates: w.add("vehicle_angular_velocity", 0),
        motors: w.add("actuator_motors", 0),
        land: w.add("vehicle_land_detected", 0),
    }
}

pub fn attitude(w: &mut Writer, ids: &Ids, t_us: u64, r_ned_frd: &Matrix3<f64>) {
    let q = UnitQuaternion::from_matrix(r_ned_frd);
    let mut v = vec![V::U64(t_us), V::U64(t_us)];
    v.extend([q.w, q.i, q.j, q.k].map(|x| V::F32(x as f32)));
    w.data(ids.att, &v);
}

pub fn local_position(w: &mut Writer, ids: &Ids, t_us: u64, p: &Vector3<f64>, v: &Vector3<f64>) {
    let mut m = vec![V::U64(t_us), V::U64(t_us), V::Bool(true), V::Bool(true), V::Bool(true), V::Bool(true)];
    m.extend([p.x, p.y, p.z, v.x, v.y, v.z].map(|x| V::F32(x as f32)));
    w.data(ids.lpos, &m);
}

pub fn rates(w: &mut Writer, ids: &Ids, t_us: u64, w_frd: &Vector3<f64>) {
    let mut m = vec![V::U64(t_us), V::U64(t_us)];
    m.extend([w_frd.x, w_frd.y, w_frd.z].map(|x| V::F32(x as f32)));
    w.data(ids.rates, &m);
}

/// Motor commands: `u` for the first channels, NaN (unused) for the rest of the 12.
pub fn motors(w: &mut Writer, ids: &Ids, t_us: u64, u: &[f32]) {
    let mut m = vec![V::U64(t_us), V::U64(t_us)];
    m.extend((0..12).map(|k| V::F32(u.get(k).copied().unwrap_or(f32::NAN))));
    w.data(ids.motors, &m);
}

pub fn land(w: &mut Writer, ids: &Ids, t_us: u64, landed: bool) {
    w.data(ids.land, &[V::U64(t_us), V::Bool(landed)]);
}

/// A rotation about the NED down axis (a yaw in PX4's convention).
pub fn yaw_ned(psi: f64) -> Matrix3<f64> {
    let (s, c) = psi.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// The synthetic flight of the tests: starting at `start_us`, attitude and rates at 100 Hz,
/// local position at 50 Hz, motors at 25 Hz (four channels, the command changing at each
/// message), landed for the first 0.5 s; yawing at `yaw_rate` rad/s about down, flying at the
/// constant NED velocity `v_ned` from `p0`. Local position is silent over `gap` (s since the
/// start), if given.
pub struct Flight {
    pub start_us: u64,
    pub duration_s: f64,
    pub yaw_rate: f64,
    pub v_ned: Vector3<f64>,
    pub p0: Vector3<f64>,
    pub gap: Option<(f64, f64)>,
    pub dropout_ms: Option<u16>,
}

impl Default for Flight {
    fn default() -> Self {
        Self {
            start_us: 1_000_000,
            duration_s: 3.0,
            yaw_rate: 0.4,
            v_ned: Vector3::new(1.0, -0.5, -0.25),
            p0: Vector3::new(2.0, 3.0, -10.0),
            gap: None,
            dropout_ms: None,
        }
    }
}

/// The motor command published at message `k` (at `k / 25` s).
pub fn command(k: u64) -> [f32; 4] {
    let x = k as f32;
    [0.5 + 0.01 * x, 0.5 - 0.01 * x, 0.4 + 0.002 * x, 0.6]
}

impl Flight {
    pub fn pose(&self, t: f64) -> (Vector3<f64>, Matrix3<f64>) {
        (self.p0 + self.v_ned * t, yaw_ned(0.3 + self.yaw_rate * t))
    }

    pub fn write(&self) -> Vec<u8> {
        let mut w = Writer::new(self.start_us);
        formats(&mut w);
        let ids = subscribe(&mut w);
        // 100 Hz ticks: every message is written at its tick, in time order.
        let ticks = (self.duration_s * 100.0).round() as u64;
        for k in 0..=ticks {
            let t = k as f64 / 100.0;
            let t_us = self.start_us + k * 10_000;
            if k % 4 == 0 {
                motors(&mut w, &ids, t_us, &command(k / 4));
            }
            if k % 10 == 0 {
                land(&mut w, &ids, t_us, t < 0.5);
            }
            let (p, r) = self.pose(t);
            attitude(&mut w, &ids, t_us, &r);
            rates(&mut w, &ids, t_us, &Vector3::new(0.0, 0.0, self.yaw_rate));
            let silent = self.gap.is_some_and(|(a, b)| t > a && t < b);
            if k % 2 == 0 && !silent {
                local_position(&mut w, &ids, t_us, &p, &self.v_ned);
            }
            if k == ticks / 2
                && let Some(ms) = self.dropout_ms
            {
                w.dropout(ms);
            }
        }
        w.bytes
    }
}
