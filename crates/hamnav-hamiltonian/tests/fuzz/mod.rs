//! The fuzzing harness shared by the `fuzz_readers` suites of `hamnav-hamiltonian` and
//! `hamnav-sim` (the latter includes this file by path): proptest over arbitrary bytes and
//! over mutations of valid seed files, on a fixed seed, with a guard against hangs (a
//! watchdog that ends the process, naming the input file) and against giant allocations (a
//! counting allocator: one allocation over [`ALLOCATION_LIMIT`] fails the case).
//!
//! `HAMNAV_FUZZ_CASES=N` runs `N` cases per target instead of the default (a long run);
//! `HAMNAV_FUZZ_SEED=S` (an integer) draws another sequence of cases.

#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

/// The largest single allocation a reader may make for one (small) fuzz input. Readers must
/// refuse a header that claims more than the file holds before allocating for it.
pub const ALLOCATION_LIMIT: usize = 256 << 20;
/// Allocations above this are refused outright (the process aborts, naming the limit).
const HARD_ALLOCATION_LIMIT: usize = 4 << 30;
/// A case that runs longer than this is a hang: the watchdog ends the process.
const HANG_LIMIT: Duration = Duration::from_secs(60);

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: every call is forwarded to the system allocator unchanged (or refused with null,
// which the allocation API allows); the thread-local is a const-initialized `Cell` without
// a destructor, so touching it never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        if layout.size() > HARD_ALLOCATION_LIMIT {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        if layout.size() > HARD_ALLOCATION_LIMIT {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        if new_size > HARD_ALLOCATION_LIMIT {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

fn note(size: usize) {
    let _ = LARGEST.try_with(|c| c.set(c.get().max(size)));
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The cases in flight, by target: when each started and the file holding its input.
fn in_flight() -> &'static Mutex<HashMap<&'static str, (Instant, PathBuf)>> {
    static CASES: OnceLock<Mutex<HashMap<&'static str, (Instant, PathBuf)>>> = OnceLock::new();
    static WATCHDOG: OnceLock<()> = OnceLock::new();
    let cases = CASES.get_or_init(|| Mutex::new(HashMap::new()));
    WATCHDOG.get_or_init(|| {
        std::thread::spawn(|| {
            loop {
                std::thread::sleep(Duration::from_millis(500));
                let Some(map) = CASES.get() else { continue };
                let map = map.lock().unwrap_or_else(|e| e.into_inner());
                for (target, (start, path)) in map.iter() {
                    if start.elapsed() > HANG_LIMIT {
                        eprintln!(
                            "fuzz target `{target}`: a case ran for more than {HANG_LIMIT:?} (a hang); \
                             its input is {}",
                            path.display()
                        );
                        std::process::exit(3);
                    }
                }
            }
        });
    });
    cases
}

/// Cases per target: `HAMNAV_FUZZ_CASES` if set, else `default`.
pub fn cases(default: u32) -> u32 {
    std::env::var("HAMNAV_FUZZ_CASES").ok().and_then(|s| s.trim().parse().ok()).unwrap_or(default)
}

fn rng() -> TestRng {
    match std::env::var("HAMNAV_FUZZ_SEED").ok().and_then(|s| s.trim().parse::<u64>().ok()) {
        Some(seed) => {
            let mut bytes = [0u8; 32];
            bytes[..8].copy_from_slice(&seed.to_le_bytes());
            TestRng::from_seed(RngAlgorithm::ChaCha, &bytes)
        }
        None => TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    }
}

/// A folder of its own for a target's input files.
pub fn work_dir(target: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hamnav-fuzz-{}", std::process::id())).join(target);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    dir
}

/// Runs `check` on `cases` inputs of `strategy` (on the fixed seed). `input` is the file the
/// input is written to before each case; `check` reads it and returns `Err` for a bad
/// outcome (a panic is caught by proptest). A case also fails when it allocates more than
/// [`ALLOCATION_LIMIT`] at once. Failing inputs are shrunk and the smallest one is kept in
/// `<input>.failed` for a regression test.
pub fn run<S>(
    target: &'static str,
    cases: u32,
    input: &Path,
    strategy: S,
    check: impl Fn(&Path) -> Result<(), String>,
) where
    S: Strategy<Value = Vec<u8>>,
{
    let config = Config { cases, failure_persistence: None, max_shrink_iters: 2048, ..Config::default() };
    let mut runner = TestRunner::new_with_rng(config, rng());
    let ran = Cell::new(0u64);
    let started = Instant::now();
    let result = runner.run(&strategy, |bytes| {
        ran.set(ran.get() + 1);
        std::fs::write(input, &bytes)
            .map_err(|e| TestCaseError::fail(format!("{}: {e}", input.display())))?;
        in_flight()
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(target, (Instant::now(), input.to_path_buf()));
        LARGEST.with(|c| c.set(0));
        // A panic becomes a failure here, so that the input is kept like any other.
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| check(input))).unwrap_or_else(
            |payload| {
                let message = payload
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                Err(format!("panicked: {message}"))
            },
        );
        let largest = LARGEST.with(Cell::get);
        in_flight().lock().unwrap_or_else(|e| e.into_inner()).remove(target);
        let keep = |why: String| {
            let _ = std::fs::write(input.with_extension("failed"), &bytes);
            TestCaseError::fail(format!("{why} (input of {} bytes: {:?})", bytes.len(), Printable(&bytes)))
        };
        if largest > ALLOCATION_LIMIT {
            return Err(keep(format!("allocated {largest} bytes at once (limit {ALLOCATION_LIMIT})")));
        }
        outcome.map_err(keep)
    });
    in_flight().lock().unwrap_or_else(|e| e.into_inner()).remove(target);
    let secs = started.elapsed().as_secs_f64();
    eprintln!("fuzz target `{target}`: {} cases in {secs:.1} s", ran.get());
    if let Err(e) = result {
        panic!("fuzz target `{target}` failed: {e}");
    }
    assert!(ran.get() >= u64::from(cases.min(3)), "fuzz target `{target}` ran only {} cases", ran.get());
}

/// Bytes shown as text where they are printable, escaped elsewhere.
pub struct Printable<'a>(pub &'a [u8]);

impl std::fmt::Debug for Printable<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "b\"{}\"", self.0.escape_ascii())
    }
}

/// Checks that a reader's error names the input file (by its file name).
pub fn names_file(message: &str, path: &Path) -> Result<(), String> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    if message.contains(&name) { Ok(()) } else { Err(format!("the error does not name the file: {message}")) }
}

/// Numbers that readers must survive in place of any number of a valid file.
pub const NASTY_NUMBERS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "+inf",
    "1e308",
    "1e309",
    "-1e308",
    "1e-320",
    "0",
    "-0",
    "-1",
    "0.5",
    "1e6",
    "1e12",
    "65536",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "1152921504606846976",
    "-9223372036854775808",
    "99999999999999999999999999",
    "1.5",
    "",
];

/// Little-endian integers that binary readers must survive in any field.
const NASTY_INTEGERS: &[u64] = &[
    0,
    1,
    2,
    0x7f,
    0x80,
    0xff,
    0x7fff,
    0x8000,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    1 << 32,
    1 << 40,
    1 << 60,
    i64::MAX as u64,
    1 << 63,
    u64::MAX,
];

/// One edit of a seed file.
#[derive(Clone, Debug)]
pub enum Mutation {
    /// Flip one bit.
    Flip(Index, u8),
    /// Overwrite one byte.
    Overwrite(Index, u8),
    /// Write a nasty little-endian integer of 1, 2, 4 or 8 bytes.
    Integer(Index, u8, u64),
    /// Cut the file at a point.
    Truncate(Index),
    /// Insert bytes.
    Insert(Index, Vec<u8>),
    /// Delete up to `n` bytes.
    Delete(Index, u16),
    /// Repeat a range of up to `n` bytes in place, `k` times.
    Duplicate(Index, u16, u8),
    /// Insert a range of up to `n` bytes of a seed (`seed`, from `from`).
    Splice(Index, Index, Index, u16),
    /// Replace the `nth` number of the text with one of [`NASTY_NUMBERS`].
    Number(Index, Index),
    /// Replace the `nth` number of the text with a random integer or float.
    RandomNumber(Index, String),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        2 => (any::<Index>(), 0..8u8).prop_map(|(i, b)| Mutation::Flip(i, b)),
        2 => (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Mutation::Overwrite(i, b)),
        2 => (any::<Index>(), prop::sample::select(vec![1u8, 2, 4, 8]), prop::sample::select(NASTY_INTEGERS))
            .prop_map(|(i, w, v)| Mutation::Integer(i, w, v)),
        1 => any::<Index>().prop_map(Mutation::Truncate),
        1 => (any::<Index>(), prop::collection::vec(any::<u8>(), 1..16)).prop_map(|(i, b)| Mutation::Insert(i, b)),
        1 => (any::<Index>(), 1..64u16).prop_map(|(i, n)| Mutation::Delete(i, n)),
        1 => (any::<Index>(), 1..256u16, 1..8u8).prop_map(|(i, n, k)| Mutation::Duplicate(i, n, k)),
        1 => (any::<Index>(), any::<Index>(), any::<Index>(), 1..256u16)
            .prop_map(|(i, s, f, n)| Mutation::Splice(i, s, f, n)),
        4 => (any::<Index>(), any::<Index>()).prop_map(|(n, v)| Mutation::Number(n, v)),
        1 => (any::<Index>(), prop_oneof!["-?[0-9]{1,20}", "-?[0-9]{1,3}\\.[0-9]{0,3}(e-?[0-9]{1,3})?"])
            .prop_map(|(n, s)| Mutation::RandomNumber(n, s)),
    ]
}

/// The byte ranges of the numbers in `bytes` (as text: an optional sign, digits, a point,
/// an exponent).
fn numbers(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let start = i;
        let signed = matches!(bytes[i], b'-' | b'+') && bytes.get(i + 1).is_some_and(u8::is_ascii_digit);
        if bytes[i].is_ascii_digit() || signed {
            // Not inside a name such as `u0` or `r11`.
            if start > 0 && (bytes[start - 1].is_ascii_alphabetic() || bytes[start - 1] == b'_') {
                i += 1;
                continue;
            }
            i += 1;
            while i < bytes.len() {
                let b = bytes[i];
                let exp_sign = matches!(b, b'-' | b'+') && matches!(bytes[i - 1], b'e' | b'E');
                if b.is_ascii_digit() || b == b'.' || b == b'e' || b == b'E' || exp_sign {
                    i += 1;
                } else {
                    break;
                }
            }
            out.push((start, i));
        } else {
            i += 1;
        }
    }
    out
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation, seeds: &[Vec<u8>]) {
    let len = bytes.len();
    let at = |i: &Index, extra: usize| i.index(len + extra);
    match m {
        Mutation::Flip(i, bit) if len > 0 => bytes[at(i, 0)] ^= 1 << bit,
        Mutation::Overwrite(i, b) if len > 0 => bytes[at(i, 0)] = *b,
        Mutation::Integer(i, width, v) => {
            let w = usize::from(*width);
            if len >= w {
                let p = i.index(len - w + 1);
                bytes[p..p + w].copy_from_slice(&v.to_le_bytes()[..w]);
            }
        }
        Mutation::Truncate(i) => bytes.truncate(at(i, 1)),
        Mutation::Insert(i, b) => {
            let p = at(i, 1);
            bytes.splice(p..p, b.iter().copied());
        }
        Mutation::Delete(i, n) if len > 0 => {
            let p = at(i, 0);
            bytes.drain(p..(p + usize::from(*n)).min(len));
        }
        Mutation::Duplicate(i, n, k) if len > 0 => {
            let p = at(i, 0);
            let piece = bytes[p..(p + usize::from(*n)).min(len)].to_vec();
            for _ in 0..*k {
                bytes.splice(p..p, piece.iter().copied());
            }
        }
        Mutation::Splice(i, s, f, n) => {
            let other = &seeds[s.index(seeds.len())];
            if !other.is_empty() {
                let from = f.index(other.len());
                let piece = &other[from..(from + usize::from(*n)).min(other.len())];
                let p = at(i, 1);
                bytes.splice(p..p, piece.iter().copied());
            }
        }
        Mutation::Number(nth, v) => replace_number(bytes, nth, NASTY_NUMBERS[v.index(NASTY_NUMBERS.len())]),
        Mutation::RandomNumber(nth, s) => replace_number(bytes, nth, s),
        _ => {}
    }
}

fn replace_number(bytes: &mut Vec<u8>, nth: &Index, with: &str) {
    let spans = numbers(bytes);
    if !spans.is_empty() {
        let (a, b) = spans[nth.index(spans.len())];
        bytes.splice(a..b, with.bytes());
    }
}

/// Valid seed files, each edited by 1 to 8 random mutations.
pub fn mutated(seeds: Vec<Vec<u8>>) -> impl Strategy<Value = Vec<u8>> {
    assert!(!seeds.is_empty(), "no seed files");
    let count = seeds.len();
    (0..count, prop::collection::vec(mutation(), 1..8)).prop_map(move |(s, edits)| {
        let mut bytes = seeds[s].clone();
        for m in &edits {
            apply(&mut bytes, m, &seeds);
        }
        bytes
    })
}

/// Purely random bytes, optionally after a fixed prefix (a format's magic number, so that
/// the reader gets past it).
pub fn random_bytes(prefix: &'static [u8], max_len: usize) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(any::<u8>(), 0..max_len).prop_map(move |tail| [prefix, &tail].concat())
}

/// Runs `f` and returns its result with the largest single allocation it made.
pub fn largest_allocation<T>(f: impl FnOnce() -> T) -> (T, usize) {
    LARGEST.with(|c| c.set(0));
    let out = f();
    (out, LARGEST.with(Cell::get))
}
