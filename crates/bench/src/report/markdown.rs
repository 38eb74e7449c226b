//! `report.md`: one section per part of the run, one table per kernel
//! family. Every figure comes from the report's own fields.

use super::{Report, PSNR_PLOT, RENDERING_PLOT, TRAINING_PLOT};
use crate::kernels::KernelRow;
use crate::tradeoffs;

fn num(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        _ => "-".into(),
    }
}

/// Scientific notation for rates and errors that span decades.
fn sci(v: Option<f64>) -> String {
    match v {
        Some(0.0) => "0".into(),
        Some(v) if v.is_finite() => format!("{v:.2e}"),
        _ => "-".into(),
    }
}

fn pct(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite()).map_or("-".into(), |v| format!("{:.1}%", 100.0 * v))
}

fn mib(bytes: Option<u64>) -> String {
    bytes.map_or("-".into(), |b| format!("{:.0}", b as f64 / (1u64 << 20) as f64))
}

pub fn render(r: &Report) -> String {
    let mut out = String::new();
    let s = &mut out;
    md!(s, "# yamata bench");
    md!(s);
    md!(
        s,
        "Measured {} UTC on {} ({} threads) by `{}` ({} sizes, {:.0} s in all). Every figure below was measured in this run.",
        r.date,
        r.host_cpu,
        r.limits.threads,
        r.command,
        r.plan.kernel_size,
        r.seconds
    );
    md!(s);
    md!(s, "| backend | device | type |");
    md!(s, "|---|---|---|");
    for b in &r.backends {
        md!(s, "| {} | {} | {} |", b.backend, b.device, b.device_type);
    }
    for u in &r.unavailable {
        md!(s, "| {} | not measured: {} | |", u.backend, u.reason);
    }
    limits(s, r);
    kernels(s, r);
    end_to_end(s, r);
    tradeoffs_section(s, r);
    skipping(s, r);
    step_profiles(s, r);
    let missing = r.missing();
    if !missing.is_empty() {
        md!(s);
        md!(s, "## Incomplete");
        md!(s);
        for m in missing {
            md!(s, "- {m}");
        }
    }
    out
}

fn limits(s: &mut String, r: &Report) {
    let l = &r.limits;
    md!(s);
    md!(s, "## 1. The machine's limits");
    md!(s);
    md!(s, "| limit | measured | how |");
    md!(s, "|---|---|---|");
    md!(s, "| arithmetic | {:.1} GFLOP/s | sgemm {}^3, matrixmultiply, {} threads, best of several |", l.sgemm_gflops, l.sgemm_n, l.threads);
    md!(
        s,
        "| memory | {:.1} GB/s | the better of a STREAM copy ({:.1} GB/s) and an in-place update ({:.1} GB/s) of {} MiB, rayon, read + write counted |",
        l.memory_gbs(),
        l.copy_gbs,
        l.update_gbs,
        l.copy_mib
    );
    md!(s);
    md!(
        s,
        "A kernel's *of limit* is its GFLOP/s over the sgemm figure when arithmetic binds it (the MLP), else its GB/s (the least traffic it must move) over the memory figure; only for CPU devices, whose limits these are. Above 100% the kernel's working set stayed in a cache, whose bandwidth the DRAM probes do not measure."
    );
}

fn kernels(s: &mut String, r: &Report) {
    md!(s);
    md!(s, "## 2. Kernels on every backend");
    md!(s);
    md!(
        s,
        "Throughput from the median wall-clock run (record, submit, wait); error: the largest relative error against the f64 oracle on the same inputs, and the worst element's error over its bound (the conformance suite's error model: <= 1 passes)."
    );
    let mut families: Vec<&str> = r.kernels.iter().map(|k| k.family.as_str()).collect();
    families.dedup();
    for family in families {
        let rows: Vec<&KernelRow> = r.kernels.iter().filter(|k| k.family == family).collect();
        md!(s);
        md!(s, "### {family}");
        md!(s);
        md!(s, "| variant | backend | items/s | GFLOP/s | GB/s | of limit | vs fastest | max rel error | error / bound | ok |");
        md!(s, "|---|---|---|---|---|---|---|---|---|---|");
        for k in &rows {
            let ok = if k.error.is_none() && k.within_bounds { "yes" } else { "**no**" };
            md!(
                s,
                "| {} | {} | {} {} | {} | {} | {} ({:?}) | {} | {} | {} | {} |",
                k.variant,
                k.backend,
                sci(k.items_per_s),
                k.unit,
                num(k.gflops, 2),
                num(k.gbs, 2),
                pct(k.fraction_of_limit),
                k.limit,
                num(k.vs_fastest, 2),
                sci(k.max_rel_error),
                num(k.worst_error_over_bound, 3),
                ok
            );
        }
        for k in rows.iter().filter(|k| k.error.is_some()) {
            md!(s, "- {} on {}: {}", k.variant, k.backend, k.error.as_deref().unwrap_or_default());
        }
        // wgpu runs on the same driver as ash here: its cost over the raw API.
        let mut ratios = Vec::new();
        for k in rows.iter().filter(|k| k.backend == "wgpu") {
            if let Some(v) = rows.iter().find(|v| v.backend == "vulkan" && v.variant == k.variant) {
                if let (Some(w), Some(a)) = (k.items_per_s, v.items_per_s) {
                    ratios.push(format!("{} {:.2}", k.variant, w / a));
                }
            }
        }
        if !ratios.is_empty() {
            md!(s);
            md!(s, "wgpu / vulkan (ash), items/s: {}", ratios.join(", "));
        }
    }
}

fn end_to_end(s: &mut String, r: &Report) {
    md!(s);
    md!(s, "## 3. End to end: the same scene on every backend");
    md!(s);
    md!(
        s,
        "`{}`, {} s of training per backend with that device's defaults, test split on white, PSNR over the first {} test views. The curve (and its \"s to\" crossings) renders from the same views, whole when they have at most {} pixels, else that many random pixel centers. \"curve s\": wall seconds of the PSNR curve's evaluations, outside the training seconds (a point is left out when it would take them over {:.0}% of those; the first is always taken, and with whole views the last is the final evaluation).",
        r.data,
        r.plan.train_seconds,
        r.plan.eval_views,
        r.plan.curve_rays,
        100.0 * yamata_nerf::run::CURVE_MAX_SHARE
    );
    md!(s);
    md!(s, "![test PSNR vs training seconds]({PSNR_PLOT})");
    md!(s);
    md!(s, "| backend | steps | curve s | samples/s | samples/ray | s to 20 dB | s to 25 dB | s to 28 dB | PSNR | SSIM | render ms/frame | peak MiB |");
    md!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for e in &r.end_to_end {
        let Some(t) = &e.run else {
            md!(s, "| {} | failed: {} | | | | | | | | | | |", e.backend, e.error.as_deref().unwrap_or_default());
            continue;
        };
        md!(
            s,
            "| {} | {} | {:.1} | {} | {:.1} | {} | {} | {} | {:.2} | {:.3} | {} ({}x{}) | {} |",
            e.backend,
            t.steps,
            t.curve_seconds,
            sci(Some(t.samples_per_second)),
            t.samples_per_ray,
            num(t.seconds_to(20.0), 1),
            num(t.seconds_to(25.0), 1),
            num(t.seconds_to(28.0), 1),
            t.psnr,
            t.ssim,
            num(e.render_ms_per_frame, 0),
            t.width,
            t.height,
            mib(t.peak_memory_bytes)
        );
    }
}

fn tradeoffs_section(s: &mut String, r: &Report) {
    let backend = r.tradeoff_backend.as_deref().unwrap_or("none");
    md!(s);
    md!(s, "## 4. Run time against error ({backend})");
    md!(s);
    md!(
        s,
        "Each setting changed alone from the default, {} s of training each. *front*: at some second of its curve no other setting had a higher test PSNR (the upper envelope of the plot).",
        r.plan.sweep_seconds
    );
    md!(s);
    md!(s, "![training settings]({TRAINING_PLOT})");
    md!(s);
    md!(s, "| setting | steps | samples/s | samples/ray | s to 20 dB | s to 25 dB | PSNR | front |");
    md!(s, "|---|---|---|---|---|---|---|---|");
    for row in &r.training_tradeoffs {
        let name = if row.is_default { format!("**{}**", row.setting) } else { row.setting.clone() };
        let Some(t) = &row.run else {
            md!(s, "| {name} | {} | | | | | | |", row.error.as_deref().unwrap_or_default());
            continue;
        };
        md!(
            s,
            "| {name} | {} | {} | {:.1} | {} | {} | {:.2} | {} |",
            t.steps,
            sci(Some(t.samples_per_second)),
            t.samples_per_ray,
            num(t.seconds_to(20.0), 1),
            num(t.seconds_to(25.0), 1),
            t.psnr,
            if row.pareto { "yes" } else { "" }
        );
    }
    md!(s);
    md!(s, "Rendering the default run's field, test views at the dataset's size; *front*: no other setting is both faster and more accurate.");
    md!(s);
    md!(s, "![render settings]({RENDERING_PLOT})");
    md!(s);
    md!(s, "| setting | ms/frame | samples/ray | PSNR | front |");
    md!(s, "|---|---|---|---|---|");
    for t in &r.rendering_tradeoffs {
        let name = if t.is_default { format!("**{}**", t.setting) } else { t.setting.clone() };
        match (&t.rendering, &t.error) {
            (Some(x), _) => md!(s, "| {name} | {:.1} | {:.1} | {:.2} | {} |", x.ms_per_frame, x.samples_per_ray, x.psnr, if t.pareto { "yes" } else { "" }),
            (None, err) => md!(s, "| {name} | failed: {} | | | |", err.as_deref().unwrap_or_default()),
        }
    }
}

fn skipping(s: &mut String, r: &Report) {
    let labels = [tradeoffs::DEFAULT, tradeoffs::NO_OCCUPANCY, tradeoffs::NO_EARLY_STOP, tradeoffs::UNIFORM];
    md!(s);
    md!(s, "## 5. Skipping what the scene does not need");
    md!(s);
    md!(
        s,
        "The occupancy grid skips empty space; early termination stops compositing at T < 1e-4 and occlusion truncation stops marching there (one switch). Against uniform marching, on {}:",
        r.tradeoff_backend.as_deref().unwrap_or("none")
    );
    md!(s);
    md!(s, "| | training samples/ray | training samples/s | training PSNR | render samples/ray | render ms/frame | render PSNR |");
    md!(s, "|---|---|---|---|---|---|---|");
    for label in labels {
        let t = r.training_tradeoffs.iter().find(|t| t.setting == label).and_then(|t| t.run.as_ref());
        let x = r.rendering_tradeoffs.iter().find(|x| x.setting == label).and_then(|x| x.rendering);
        md!(
            s,
            "| {label} | {} | {} | {} | {} | {} | {} |",
            num(t.map(|t| t.samples_per_ray), 1),
            sci(t.map(|t| t.samples_per_second)),
            num(t.map(|t| t.psnr), 2),
            num(x.map(|x| x.samples_per_ray), 1),
            num(x.map(|x| x.ms_per_frame), 1),
            num(x.map(|x| x.psnr), 2)
        );
    }
}

fn step_profiles(s: &mut String, r: &Report) {
    md!(s);
    md!(s, "## 6. A training step, kernel by kernel");
    md!(s);
    md!(
        s,
        "Each backend trains the scene with its defaults until the grid culls, then a few steps are measured through a profiling device: device time per command from timestamps, host wall time around every submission and read. *host + driver*: the wall time the device's commands do not account for (recording, launches, waits: the fixed cost per step)."
    );
    md!(s);
    let profiles: Vec<_> = r.step_profiles.iter().filter_map(|p| p.profile.clone()).collect();
    s.push_str(&crate::step_profile::markdown(&profiles));
    for p in r.step_profiles.iter().filter(|p| p.profile.is_none()) {
        md!(s);
        md!(s, "{}: not measured: {}", p.backend, p.error.as_deref().unwrap_or("no profile"));
    }
}
