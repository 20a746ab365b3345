//! Criterion benchmarks of the SO(3) exponential and logarithm.
#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hamnav_lie::nalgebra::Vector3;
use hamnav_lie::{so3_exp, so3_log};

fn bench(c: &mut Criterion) {
    let w = Vector3::new(0.3, -1.1, 0.7);
    let r = so3_exp(&w);
    let near_pi = so3_exp(&(w.normalize() * (std::f64::consts::PI - 1e-4)));
    c.bench_function("so3_exp", |b| b.iter(|| so3_exp(black_box(&w))));
    c.bench_function("so3_log", |b| b.iter(|| so3_log(black_box(&r))));
    c.bench_function("so3_log_near_pi", |b| b.iter(|| so3_log(black_box(&near_pi))));
}

criterion_group!(benches, bench);
criterion_main!(benches);
