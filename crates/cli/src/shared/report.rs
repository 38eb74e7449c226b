//! What a training command shows: a progress bar (or log lines off a
//! terminal) while it runs, and the summary of its metrics at the end.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressStyle};
use yamata_nerf::run::{Metrics, Progress};

/// A progress bar on a terminal, a log line every few seconds otherwise.
pub struct Reporter {
    bar: Option<ProgressBar>,
    last_log: std::time::Instant,
}

/// A bar of 1000 steps on stderr when it is a terminal (`None`
/// otherwise: the caller logs lines instead).
pub fn progress_bar() -> Option<ProgressBar> {
    std::io::stderr().is_terminal().then(|| {
        let b = ProgressBar::new(1000);
        b.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {percent:>3}% {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b
    })
}

impl Reporter {
    pub fn new() -> Self {
        Self { bar: progress_bar(), last_log: std::time::Instant::now() }
    }

    pub fn update(&mut self, p: &Progress) {
        if let Some((done, total)) = p.evaluated {
            let msg = format!("evaluating test view {done} of {total}");
            match &self.bar {
                Some(b) => b.set_message(msg),
                None => eprintln!("[{:7.1} s] {msg}", p.seconds),
            }
            return;
        }
        let psnr = p.psnr.map_or("-".to_string(), |v| format!("{v:.2} dB"));
        let msg = format!(
            "step {} loss {:.5} psnr {} {:.0} rays/s {:.1} samples/ray",
            p.stats.step + 1,
            p.stats.loss,
            psnr,
            p.rays_per_second,
            p.stats.samples_per_ray()
        );
        match &self.bar {
            Some(b) => {
                b.set_position((p.fraction * 1000.0) as u64);
                b.set_message(msg);
            }
            None => {
                if self.last_log.elapsed().as_secs_f64() >= 5.0 {
                    eprintln!("[{:7.1} s] {msg}", p.seconds);
                    self.last_log = std::time::Instant::now();
                }
            }
        }
    }

    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// Progress of a view-by-view job (`eval`): a bar on a terminal, a line
/// per view otherwise.
pub fn view_progress(what: &'static str) -> impl FnMut(usize, usize) {
    let mut bar: Option<ProgressBar> = None;
    let terminal = std::io::stderr().is_terminal();
    move |done, total| {
        if terminal {
            let b = bar.get_or_insert_with(|| {
                let b = ProgressBar::new(total as u64);
                b.set_style(
                    ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
                        .unwrap_or_else(|_| ProgressStyle::default_bar())
                        .progress_chars("=> "),
                );
                b.set_message(what);
                b
            });
            b.set_position(done as u64);
            if done == total {
                b.finish_and_clear();
            }
        } else {
            eprintln!("{what}: {done} of {total}");
        }
    }
}

pub fn summary(out: &mut String, m: &Metrics, dir: &std::path::Path) {
    outln!(out, "backend   {} ({})", m.backend, m.device);
    outln!(out, "trained   {} steps in {:.1} s: {:.0} rays/s, {:.0} samples/s, {:.1} samples/ray", m.steps, m.train_seconds, m.rays_per_second, m.samples_per_second, m.samples_per_ray);
    let masked = if m.masked_views > 0 { format!(" (PSNR over the kept pixels of {} masked)", m.masked_views) } else { String::new() };
    outln!(out, "{}      PSNR {:.2} dB, SSIM {:.4} on {} views{masked}, {} background", m.split, m.psnr, m.ssim, m.eval_views, m.background);
    outln!(
        out,
        "curve     {} points in {:.1} s of evaluation ({:.0}% of the training seconds){}",
        m.curve.len(),
        m.curve_seconds,
        100.0 * m.curve_seconds / m.train_seconds.max(1e-9),
        if m.curve_skipped > 0 {
            format!("; {} left out to stay under {:.0}%", m.curve_skipped, 100.0 * yamata_nerf::run::CURVE_MAX_SHARE)
        } else {
            String::new()
        }
    );
    for (db, s) in &m.crossings {
        match s {
            Some(s) => outln!(out, "curve     reached {db} dB at {s:.1} s"),
            None => outln!(out, "curve     did not reach {db} dB"),
        }
    }
    let t = &m.step_traffic;
    if m.steps_run > 0 {
        let n = m.steps_run as f64;
        outln!(
            out,
            "device    per step: {:.1} submissions, {:.1} dispatches, {:.1} fills, {:.1} copies, {:.1} host reads ({:.0} B), {:.1} host writes",
            t.submissions as f64 / n,
            t.dispatches as f64 / n,
            t.fills as f64 / n,
            t.copies as f64 / n,
            t.reads as f64 / n,
            t.read_bytes as f64 / n,
            t.writes as f64 / n
        );
    }
    if let Some(b) = m.peak_memory_bytes {
        outln!(out, "memory    {:.0} MiB peak resident", b as f64 / (1024.0 * 1024.0));
    }
    outln!(out, "wrote     {}", dir.display());
}
