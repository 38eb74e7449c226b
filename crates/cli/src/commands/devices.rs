use std::process::ExitCode;

use serde_json::json;
use yamata::Device;
use yamata_nerf::model::autotune;

#[derive(clap::Args)]
pub struct Args {
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

fn info_json(d: &dyn Device) -> serde_json::Value {
    let i = d.info();
    let c = &i.caps;
    json!({
        "name": i.name,
        "device_type": i.device_type.to_string(),
        "driver": i.driver,
        "subgroup_size": c.subgroup_size,
        "max_workgroup_invocations": c.max_workgroup_invocations,
        "max_workgroup_size": c.max_workgroup_size,
        "max_workgroups": c.max_workgroups,
        "shared_memory_bytes": c.shared_memory_bytes,
        "max_buffer_bytes": c.max_buffer_bytes,
        "float_atomics": c.float_atomics,
        // What the kernels use: native, or emulated (a compare-exchange loop).
        "float_atomics_mode": d.float_atomics().name(),
        "f16": c.f16,
        "cooperative_matrix": c.cooperative_matrix,
        "timestamps": c.timestamps,
        // Kernel variants chosen by timing on this device and driver.
        "autotune": autotune::choices(i).into_iter().map(|(key, c)| json!({
            "choice": key,
            "chosen": c.chosen,
            "candidates_ms": c.candidates,
            "workload": c.workload,
        })).collect::<Vec<_>>(),
    })
}

/// One line per tuned choice of the device, or why there is none.
fn autotune_lines(out: &mut String, info: &yamata::DeviceInfo) {
    let choices = autotune::choices(info);
    if choices.is_empty() {
        let why = if !autotune::enabled() {
            "off (YAMATA_AUTOTUNE=off)"
        } else if info.backend == yamata::BackendKind::Cpu {
            "none (one implementation per kernel)"
        } else {
            "nothing tuned yet (tuned on first training)"
        };
        outln!(out, "        autotune: {why}");
        return;
    }
    for (key, c) in choices {
        let times: Vec<String> = c.candidates.iter().map(|(n, ms)| format!("{n} {ms:.2} ms")).collect();
        outln!(out, "        autotune {key}: {} ({}; {})", c.chosen, times.join(", "), c.workload);
    }
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

pub fn run(args: Args, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    let mut out = String::new();
    let choice = backend.unwrap_or(yamata::BackendChoice::Auto);
    let statuses = yamata::probe_all();
    if args.json {
        let backends: Vec<_> = statuses
            .iter()
            .map(|s| {
                let (devices, reason) = match &s.devices {
                    Ok(ds) => (ds.iter().map(|d| info_json(d.as_ref())).collect::<Vec<_>>(), None),
                    // Left out of the build: the reason names the feature, not the error wrapper.
                    Err(_) if !s.compiled_in => (Vec::new(), Some(yamata::not_built_in_reason(s.backend))),
                    Err(e) => (Vec::new(), Some(e.to_string())),
                };
                let mut entry = json!({
                    "backend": s.backend.to_string(),
                    "compiled_in": s.compiled_in,
                    "cargo_feature": yamata::cargo_feature(s.backend),
                    "available": s.devices.is_ok(),
                    "devices": devices,
                });
                if let Some(reason) = reason {
                    entry["reason"] = json!(reason);
                }
                entry
            })
            .collect();
        let selected = match yamata::select(choice) {
            Ok(d) => json!({ "choice": choice.to_string(), "backend": d.info().backend.to_string(), "device": d.info().name }),
            Err(e) => json!({ "choice": choice.to_string(), "error": e.to_string() }),
        };
        outln!(out, "{}", serde_json::to_string_pretty(&json!({ "backends": backends, "selected": selected }))?);
        return Ok((out, ExitCode::SUCCESS));
    }
    for s in &statuses {
        match &s.devices {
            Err(_) if !s.compiled_in => {
                outln!(out, "{:<7} {}", s.backend.to_string(), yamata::not_built_in_reason(s.backend))
            }
            Err(e) => outln!(out, "{:<7} unavailable: {e}", s.backend.to_string()),
            Ok(ds) if ds.is_empty() => outln!(out, "{:<7} no devices", s.backend.to_string()),
            Ok(ds) => {
                for d in ds {
                    let i = d.info();
                    let c = &i.caps;
                    outln!(out, "{:<7} {} ({}, {})", s.backend.to_string(), i.name, i.device_type, i.driver);
                    outln!(out, 
                        "        subgroup {}, workgroup <= {} invocations {:?}, {} KiB shared, buffers <= {} MiB",
                        c.subgroup_size.map_or("n/a".to_string(), |v| v.to_string()),
                        c.max_workgroup_invocations,
                        c.max_workgroup_size,
                        c.shared_memory_bytes / 1024,
                        c.max_buffer_bytes >> 20
                    );
                    outln!(out, 
                        "        float atomics {} (kernels: {}), f16 {}, cooperative matrix {}, timestamps {}",
                        yes(c.float_atomics),
                        d.float_atomics(),
                        yes(c.f16),
                        yes(c.cooperative_matrix),
                        yes(c.timestamps)
                    );
                    autotune_lines(&mut out, i);
                }
            }
        }
    }
    if let Some(path) = autotune::cache_path() {
        outln!(out, "\nautotune cache: {}", path.display());
    }
    match yamata::select(choice) {
        Ok(d) => outln!(out, "\nselected ({choice}): {} {}", d.info().backend, d.info().name),
        Err(e) => outln!(out, "\nselected ({choice}): none: {e}"),
    }
    Ok((out, ExitCode::SUCCESS))
}
