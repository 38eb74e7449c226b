//! No run is lost: `yamata train` killed with SIGKILL at random moments
//! (a big checkpoint saved every step) always resumes from its newest
//! checkpoint; SIGINT saves and says how to resume; a diverging run rolls
//! back and, when that does not help, stops with its last good checkpoint
//! kept; `train` does not overwrite a run by accident. On the cpu backend
//! (always there), through the binary.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use yamata_nerf::checkpoint::{Checkpoint, TensorData};
use yamata_nerf::scene::{write_nerf_synthetic, SceneOptions};

fn command(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_yamata"));
    c.args(["--backend", "cpu"])
        .args(args)
        .env("NODEVICE_SELECT", "1")
        .env("YAMATA_LOG", "warn,yamata_nerf::run=info")
        .env_remove("YAMATA_BACKEND");
    c
}

fn run(args: &[&str]) -> Output {
    command(args).output().unwrap_or_else(|e| panic!("the yamata binary runs: {e}"))
}

fn scene(dir: &Path) -> PathBuf {
    let scene = dir.join("scene");
    write_nerf_synthetic(&scene, SceneOptions { width: 24, height: 24, n_train: 6, ..SceneOptions::default() })
        .unwrap_or_else(|e| panic!("the built-in scene: {e}"));
    scene
}

/// Small steps, a 2^17-entry table (a ~40 MB checkpoint with Adam's
/// moments), little evaluation.
const SMALL: [&str; 12] = [
    "--batch-samples", "1024", "--max-rays", "512", "--curve-points", "2", "--curve-rays", "64", "--eval-views", "1",
    "--log2-hashmap-size", "17",
];

fn saved_step(line: &str) -> Option<u64> {
    let rest = line.split("checkpoint saved at step ").nth(1)?;
    rest.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

/// A running `train` whose stderr is read line by line on a thread.
struct Training {
    child: Child,
    lines: mpsc::Receiver<String>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl Training {
    fn start(args: &[&str]) -> Training {
        let mut child = command(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("the yamata binary starts: {e}"));
        let stderr = child.stderr.take().unwrap_or_else(|| panic!("piped stderr"));
        let (tx, lines) = mpsc::channel();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Training { child, lines, reader: Some(reader) }
    }

    /// Lines until one reports a save, or `timeout`; every line read is
    /// kept in `log`. Returns the saved step.
    fn wait_for_save(&self, timeout: Duration, log: &mut Vec<String>) -> Option<u64> {
        let end = Instant::now() + timeout;
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            let line = self.lines.recv_timeout(left).ok()?;
            let step = saved_step(&line);
            log.push(line);
            if step.is_some() {
                return step;
            }
        }
        None
    }

    /// Wait for the process to end; the remaining lines go to `log`.
    fn finish(mut self, log: &mut Vec<String>) -> std::process::ExitStatus {
        let status = self.child.wait().unwrap_or_else(|e| panic!("wait: {e}"));
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        log.extend(self.lines.try_iter());
        status
    }
}

fn checkpoint_step(out: &Path) -> Result<u64, String> {
    let ckpt = Checkpoint::load(out).map_err(|e| e.to_string())?;
    ckpt.meta["step"].as_u64().ok_or_else(|| format!("no step in {}", ckpt.meta))
}

/// xorshift64*, seeded from the clock (printed, so a failure can be
/// replayed with `YAMATA_KILL_SEED`).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
}

#[test]
fn a_run_killed_at_random_moments_always_resumes_from_its_newest_checkpoint() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let data = scene(dir.path());
    let out = dir.path().join("run");
    let (data_s, out_s) = (data.to_str().unwrap_or_default(), out.to_str().unwrap_or_default());
    let seed = std::env::var("YAMATA_KILL_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or_else(|| {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(1, |d| d.as_nanos() as u64) | 1
    });
    println!("YAMATA_KILL_SEED={seed}");
    let mut rng = Rng(seed);
    const KILLS: usize = 20;
    let mut last_saved = 0;
    let mut survived = 0;
    let mut inside_a_save = 0;
    for kill in 0..KILLS {
        let mut args = vec!["train", "--data", data_s, "--out", out_s, "--steps", "1000000", "--checkpoint-every", "1"];
        args.extend(SMALL);
        if kill > 0 {
            args.push("--resume");
        }
        let training = Training::start(&args);
        let mut log = Vec::new();
        let first = training.wait_for_save(Duration::from_secs(120), &mut log);
        assert!(first.is_some(), "kill {kill}: no checkpoint saved within 120 s:\n{}", log.join("\n"));
        // Anywhere in the following steps and saves (a save takes about as
        // long as a step here): the kill lands inside a save about half the
        // time.
        let delay = Duration::from_millis(rng.next() % 1500);
        let until = Instant::now() + delay;
        let mut seen = first;
        while let Some(left) = until.checked_duration_since(Instant::now()) {
            match training.lines.recv_timeout(left) {
                Ok(line) => {
                    seen = saved_step(&line).or(seen);
                    log.push(line);
                }
                Err(_) => break,
            }
        }
        let mut training = training;
        training.child.kill().unwrap_or_else(|e| panic!("SIGKILL: {e}"));
        training.finish(&mut log);
        // A kill inside a save leaves its temp file, or the new
        // generation beside the old one before the clean-up.
        let leftovers = std::fs::read_dir(&out)
            .map(|d| {
                d.filter_map(|e| e.ok()?.file_name().into_string().ok())
                    .filter(|n| n.contains(".tmp-") || (n.starts_with("checkpoint.") && n.ends_with(".safetensors")))
                    .count()
            })
            .unwrap_or(0);
        if leftovers > 1 {
            inside_a_save += 1;
        }
        // Saves the process announced before it died are on disk.
        let announced = log.iter().filter_map(|l| saved_step(l)).max().or(seen).unwrap_or(0);
        let step = checkpoint_step(&out).unwrap_or_else(|e| panic!("kill {kill} after {delay:?}: the checkpoint does not load: {e}"));
        assert!(
            step >= announced && step <= announced + 1,
            "kill {kill} after {delay:?}: the checkpoint is at step {step}, the last announced save at {announced}"
        );
        assert!(step >= last_saved, "kill {kill}: went back from step {last_saved} to {step}");
        last_saved = step;
        survived += 1;
    }
    // A last resume runs to its end and leaves one generation, no temp files.
    let more = (last_saved + 2).to_string();
    let mut args = vec!["train", "--data", data_s, "--out", out_s, "--steps", &more, "--resume", "--checkpoint-every", "1"];
    args.extend(SMALL);
    let done = run(&args);
    assert!(done.status.success(), "{}", String::from_utf8_lossy(&done.stderr));
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap_or_else(|e| panic!("{e}"))
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.contains("checkpoint"))
        .collect();
    names.sort();
    assert_eq!(names.len(), 2, "one manifest and one generation: {names:?}");
    assert!(names.iter().all(|n| !n.contains(".tmp-")), "{names:?}");
    println!(
        "{survived} of {KILLS} SIGKILLs survived ({inside_a_save} landed inside a save, leaving a temp file or a second generation); the run went on to step {}",
        last_saved + 2
    );
}

#[cfg(unix)]
#[test]
fn sigint_saves_the_run_and_says_how_to_resume() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let data = scene(dir.path());
    let out = dir.path().join("run");
    let (data_s, out_s) = (data.to_str().unwrap_or_default(), out.to_str().unwrap_or_default());
    let mut args = vec!["train", "--data", data_s, "--out", out_s, "--max-seconds", "600", "--checkpoint-every", "5"];
    args.extend(SMALL);
    let training = Training::start(&args);
    let mut log = Vec::new();
    let saved = training.wait_for_save(Duration::from_secs(120), &mut log);
    assert!(saved.is_some(), "no checkpoint within 120 s:\n{}", log.join("\n"));
    let pid = training.child.id().to_string();
    let sent = Command::new("kill").args(["-INT", &pid]).status().unwrap_or_else(|e| panic!("kill -INT: {e}"));
    assert!(sent.success());
    let status = training.finish(&mut log);
    let text = log.join("\n");
    assert!(!status.success(), "an interrupted run exits non-zero:\n{text}");
    let line = log.iter().find(|l| l.contains("interrupted at step")).unwrap_or_else(|| panic!("no interruption message:\n{text}"));
    assert!(line.contains("--resume") && line.contains(out_s), "{line}");
    let step = checkpoint_step(&out).unwrap_or_else(|e| panic!("{e}"));
    let said: u64 = line
        .split("interrupted at step ")
        .nth(1)
        .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert_eq!(step, said, "the checkpoint is the state the message names");
}

#[test]
fn a_diverging_run_rolls_back_then_stops_with_its_last_good_checkpoint() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let data = scene(dir.path());
    let out = dir.path().join("run");
    let (data_s, out_s) = (data.to_str().unwrap_or_default(), out.to_str().unwrap_or_default());
    let mut args = vec!["train", "--data", data_s, "--out", out_s, "--steps", "200", "--checkpoint-every", "1", "--lr", "1e30"];
    args.extend(SMALL);
    let o = run(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a run that keeps diverging fails:\n{stderr}");
    assert_eq!(stderr.matches("rolled back to the checkpoint").count(), 3, "{stderr}");
    let last = stderr.lines().last().unwrap_or_default();
    assert!(last.contains("diverged again after 3 rollbacks") && last.contains("last good checkpoint") && last.contains(out_s), "{last}");
    let ckpt = Checkpoint::load(&out).unwrap_or_else(|e| panic!("the good checkpoint loads: {e}"));
    for (name, t) in &ckpt.tensors {
        if let TensorData::F32(v) = &t.data {
            assert!(v.iter().all(|x| x.is_finite()), "{name} holds a non-finite value");
        }
    }
    assert!(ckpt.meta["lr_scale"].as_f64().is_some_and(|s| s <= 1.0), "{}", ckpt.meta["lr_scale"]);
}

#[test]
fn train_does_not_overwrite_a_run_by_accident() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let data = scene(dir.path());
    let out = dir.path().join("run");
    let (data_s, out_s) = (data.to_str().unwrap_or_default(), out.to_str().unwrap_or_default());
    let mut args = vec!["train", "--data", data_s, "--out", out_s, "--steps", "2"];
    args.extend(SMALL);
    let first = run(&args);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let again = run(&args);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(!again.status.success(), "{stderr}");
    let line = stderr.trim();
    assert!(!line.contains('\n') && line.contains("--resume") && line.contains("--overwrite") && line.contains("checkpoint.json"), "{line}");
    args.push("--overwrite");
    let over = run(&args);
    assert!(over.status.success(), "{}", String::from_utf8_lossy(&over.stderr));
}

#[test]
fn an_output_folder_that_cannot_take_the_run_fails_before_any_step() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let data = scene(dir.path());
    let out = dir.path().join("run");
    std::fs::create_dir_all(out.join("checkpoint.json")).unwrap_or_else(|e| panic!("{e}"));
    let (data_s, out_s) = (data.to_str().unwrap_or_default(), out.to_str().unwrap_or_default());
    let mut args = vec!["train", "--data", data_s, "--out", out_s, "--steps", "100000"];
    args.extend(SMALL);
    let started = Instant::now();
    let o = run(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    let last = stderr.lines().last().unwrap_or_default();
    assert!(last.contains("checkpoint.json") && last.contains("is a folder"), "{last}");
    assert!(!stderr.contains("checkpoint saved"), "a step ran first:\n{stderr}");
    println!("refused in {:.1} s: {last}", started.elapsed().as_secs_f64());
}
