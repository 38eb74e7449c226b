use std::process::ExitCode;

use serde_json::json;
use yamata::DeviceInfo;

#[derive(clap::Args)]
pub struct Args {
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

fn info_json(i: &DeviceInfo) -> serde_json::Value {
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
        "f16": c.f16,
        "cooperative_matrix": c.cooperative_matrix,
        "timestamps": c.timestamps,
    })
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let statuses = yamata::probe_all();
    if args.json {
        let out: Vec<_> = statuses
            .iter()
            .map(|s| match &s.devices {
                Ok(ds) => json!({
                    "backend": s.backend.to_string(),
                    "compiled_in": s.compiled_in,
                    "available": true,
                    "devices": ds.iter().map(|d| info_json(d.info())).collect::<Vec<_>>(),
                }),
                Err(e) => json!({
                    "backend": s.backend.to_string(),
                    "compiled_in": s.compiled_in,
                    "available": false,
                    "reason": e.to_string(),
                    "devices": [],
                }),
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(ExitCode::SUCCESS);
    }
    for s in &statuses {
        match &s.devices {
            Err(e) => println!("{:<7} unavailable: {e}", s.backend.to_string()),
            Ok(ds) if ds.is_empty() => println!("{:<7} no devices", s.backend.to_string()),
            Ok(ds) => {
                for d in ds {
                    let i = d.info();
                    let c = &i.caps;
                    println!("{:<7} {} ({}, {})", s.backend.to_string(), i.name, i.device_type, i.driver);
                    println!(
                        "        subgroup {}, workgroup <= {} invocations {:?}, {} KiB shared, buffers <= {} MiB",
                        c.subgroup_size.map_or("n/a".to_string(), |v| v.to_string()),
                        c.max_workgroup_invocations,
                        c.max_workgroup_size,
                        c.shared_memory_bytes / 1024,
                        c.max_buffer_bytes >> 20
                    );
                    println!(
                        "        float atomics {}, f16 {}, cooperative matrix {}, timestamps {}",
                        yes(c.float_atomics),
                        yes(c.f16),
                        yes(c.cooperative_matrix),
                        yes(c.timestamps)
                    );
                }
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
