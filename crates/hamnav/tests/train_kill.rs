//! `hamnav train` killed at random instants: the `hamnav` binary is started on a tiny run
//! (Adam then Levenberg-Marquardt, checkpoints every 2 iterations), killed with SIGKILL or
//! interrupted with SIGINT (Ctrl-C) at seeded random instants spread over a whole
//! uninterrupted run (reading the data, training, writing checkpoints, the final evaluation
//! and plots), and resumed with `--resume` (or started again when no checkpoint was committed
//! yet), until it finishes. After every kill the run folder holds a complete checkpoint (or
//! none), and in the end every output (weights, optimizer state, checkpoint metadata, loss
//! log, metrics but their wall times, plots, the resolved configuration; `provenance.json`
//! records the invocation, so only its presence is compared) equals the uninterrupted run's
//! byte for byte, with no file left over.

mod common;

use std::collections::BTreeMap;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use hamnav_hamiltonian::{checkpoint_files, load_checkpoint};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const BIN: &str = env!("CARGO_BIN_EXE_hamnav");

/// Writes the data and the config into `dir`.
fn setup(dir: &Path) {
    common::write_datasets(dir, &common::flights(2, 4, 6, 1), &common::flights(2, 3, 6, 2));
    let config = common::config(6, 1e-2).replace(
        "iterations = 6\n",
        "iterations = 6\noptimizer = \"adam-then-lm\"\nlm = { iterations = 4, l2 = 1e-6 }\n",
    ) + "rotation_samples = 512\n";
    std::fs::write(dir.join("train.toml"), config).unwrap();
}

/// Starts `hamnav train` into `out`: `--resume` when a checkpoint is committed there.
fn start(dir: &Path, out: &Path) -> (Child, bool) {
    let resume = out.join("checkpoint.json").exists();
    let mut cmd = Command::new(BIN);
    cmd.arg("train")
        .arg("--data")
        .arg(dir.join("sim-train.mcap"))
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if resume {
        cmd.arg("--resume");
    } else {
        cmd.arg("--config").arg(dir.join("train.toml"));
    }
    (cmd.spawn().unwrap(), resume)
}

fn finish(child: Child) -> (ExitStatus, String) {
    let out = child.wait_with_output().unwrap();
    (out.status, String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Every file under `dir` (relative path -> bytes), the wall times of `metrics.json` dropped.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            let mut bytes = std::fs::read(&path).unwrap();
            if path.file_name().is_some_and(|n| n == "provenance.json") {
                // The record of the invocation (its command line and time), not an output:
                // only its presence and schema are compared.
                let json: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                bytes = json["schema"].as_str().unwrap().as_bytes().to_vec();
            }
            if path.file_name().is_some_and(|n| n == "metrics.json") {
                let text = String::from_utf8(bytes).unwrap();
                let kept: Vec<&str> = text
                    .lines()
                    .filter(|l| {
                        !l.trim_start().starts_with("\"wall_s\"")
                            && !l.trim_start().starts_with("\"s_per_iter\"")
                    })
                    .collect();
                bytes = kept.join("\n").into_bytes();
            }
            out.insert(path.strip_prefix(dir).unwrap().to_path_buf(), bytes);
        }
    }
    out
}

/// Kills or interrupts runs into `out` at random instants of `0..span`, resuming each time,
/// until one finishes before its signal (or after `max_kills`, lets the last one finish).
/// Returns how each kill ended.
fn killed_and_resumed(
    dir: &Path,
    out: &Path,
    span: Duration,
    max_kills: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<String> {
    let mut log = Vec::new();
    for k in 0..max_kills {
        let (child, resumed) = start(dir, out);
        let pid = child.id();
        let at = span.mul_f64(rng.random::<f64>());
        // SIGKILL and SIGINT in turn (a chain's first kill is a SIGKILL of a fresh run).
        let sigint = k % 2 == 1;
        std::thread::sleep(at);
        let sent = Instant::now();
        let mut child = child;
        if sigint {
            // Ctrl-C as a terminal sends it.
            let _ = Command::new("kill").arg("-INT").arg(pid.to_string()).status();
        } else {
            let _ = child.kill();
        }
        let (status, stderr) = finish(child);
        let answered = sent.elapsed();
        let what = if sigint { "SIGINT" } else { "SIGKILL" };
        // Finished before the signal, killed by it, or (SIGINT once its handler is installed)
        // stopped cleanly with status 130; never an error.
        let ok = status.success()
            || status.signal() == Some(if sigint { 2 } else { 9 })
            || (sigint && status.code() == Some(130));
        assert!(ok, "kill {k} ({what} at {at:?}): {status:?}\n{stderr}");
        if sigint && status.code() == Some(130) {
            assert!(stderr.contains("stopped"), "kill {k}: no message after Ctrl-C:\n{stderr}");
            assert!(answered < Duration::from_secs(10), "kill {k}: Ctrl-C answered after {answered:?}");
        }
        // Whatever the instant, the committed checkpoint (if any) is complete.
        if out.join("checkpoint.json").exists()
            && let Err(e) = load_checkpoint(out)
        {
            panic!("kill {k} ({what} at {at:?}): the checkpoint does not load: {e}");
        }
        log.push(format!(
            "{what} at {:.0} ms ({}): {}",
            at.as_secs_f64() * 1e3,
            if resumed { "resumed" } else { "fresh" },
            status
                .code()
                .map_or_else(|| format!("signal {}", status.signal().unwrap_or(0)), |c| format!("exit {c}"))
        ));
        if status.success() {
            return log;
        }
    }
    let (child, _) = start(dir, out);
    let (status, stderr) = finish(child);
    assert!(status.success(), "the final resume failed: {status:?}\n{stderr}");
    log.push("let finish".into());
    log
}

#[test]
fn a_run_killed_at_random_instants_and_resumed_equals_an_uninterrupted_one_bit_for_bit() {
    let dir = common::temp_dir("kill");
    setup(&dir);
    let full = dir.join("full");
    let t0 = Instant::now();
    let (child, _) = start(&dir, &full);
    let (status, stderr) = finish(child);
    let span = t0.elapsed();
    assert!(status.success(), "{status:?}\n{stderr}");
    let expected = snapshot(&full);
    // The run folder: the metadata, one checkpoint set, the loss log, metrics and plots.
    let set = checkpoint_files(&full).unwrap();
    for file in
        [set.model.clone(), set.optimizer.clone(), full.join("loss_log.csv"), full.join("metrics.json")]
    {
        assert!(expected.contains_key(file.strip_prefix(&full).unwrap()), "{} missing", file.display());
    }
    assert!(expected.keys().any(|p| p.to_str() == Some("rollouts.png")));
    let seed = std::env::var("HAMNAV_KILL_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(11);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Chains of kills, each run into a new folder until it finishes, until 8 kills were sent.
    let (mut kills, mut chain) = (0, 0);
    while kills < 8 {
        let run = dir.join(format!("run{chain}"));
        let log = killed_and_resumed(&dir, &run, span.mul_f64(1.1), 4, &mut rng);
        kills += log.iter().filter(|l| l.starts_with("SIG")).count();
        eprintln!("uninterrupted run {:.0} ms; chain {chain}: {log:?}", span.as_secs_f64() * 1e3);
        let got = snapshot(&run);
        let names = |m: &BTreeMap<PathBuf, Vec<u8>>| m.keys().cloned().collect::<Vec<_>>();
        assert_eq!(names(&got), names(&expected), "chain {chain}: the run folders hold different files");
        for (path, bytes) in &expected {
            assert!(
                got[path] == *bytes,
                "chain {chain}: {} differs from the uninterrupted run's",
                path.display()
            );
        }
        chain += 1;
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
