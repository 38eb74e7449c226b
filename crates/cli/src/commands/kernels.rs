use std::process::ExitCode;

use anyhow::{bail, Context};
use yamata_kernelgen::{families, Specialization, SpirvOptions};

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Target {
    /// What wgpu gets: the family with its `// #import`ed helpers pasted in.
    Wgsl,
    /// What Vulkan gets, disassembled (`--hex` for the words themselves).
    Spirv,
    /// What OpenCL gets.
    Opencl,
}

#[derive(clap::Args)]
pub struct Args {
    /// Target to emit.
    #[arg(long, value_enum)]
    emit: Option<Target>,
    /// Kernel family (a file in kernels/); omit to list them.
    name: Option<String>,
    /// Entry point (SPIR-V is per entry point; default: all).
    #[arg(long)]
    entry: Option<String>,
    /// Override constant, NAME=VALUE (repeatable).
    #[arg(long = "set", value_parser = parse_override)]
    overrides: Vec<(String, f64)>,
    /// With `--emit spirv`: a hex dump of the binary's words instead of the
    /// disassembly.
    #[arg(long)]
    hex: bool,
    /// With `--emit wgsl|spirv`: float atomics lowered to compare-exchange
    /// loops, what a Vulkan or wgpu device without them (or with
    /// `YAMATA_FLOAT_ATOMICS=emulated`) gets.
    #[arg(long)]
    emulate_float_atomics: bool,
}

fn parse_override(s: &str) -> Result<(String, f64), String> {
    let (k, v) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected NAME=VALUE"))?;
    let v: f64 = v.parse().map_err(|_| format!("`{s}`: `{v}` is not a number"))?;
    Ok((k.to_string(), v))
}

pub fn run(args: Args) -> anyhow::Result<(String, ExitCode)> {
    let mut out = String::new();
    let Some(name) = args.name else {
        for f in families::ALL {
            let fam = yamata_kernelgen::compile(f, &Specialization::new())?;
            outln!(out, "{:<16} {}", f.family, fam.entry_points().join(", "));
        }
        return Ok((out, ExitCode::SUCCESS));
    };
    let source = families::by_name(&name)?;
    let spec: Specialization = args.overrides.into_iter().collect();
    let mut fam = yamata_kernelgen::compile(&source, &spec)?;
    let entries: Vec<String> = match &args.entry {
        Some(e) => {
            fam.interface(e)?;
            vec![e.clone()]
        }
        None => fam.entry_points().into_iter().map(String::from).collect(),
    };
    let target = args.emit.unwrap_or(Target::Wgsl);
    if args.hex && !matches!(target, Target::Spirv) {
        bail!("--hex is for --emit spirv (the other targets are text)");
    }
    if args.emulate_float_atomics {
        if matches!(target, Target::Opencl) {
            bail!("--emulate-float-atomics is for --emit wgsl|spirv (the OpenCL C writer always lowers them itself)");
        }
        fam = fam.lower_float_atomics()?;
    }
    match target {
        Target::Wgsl => {
            let constants = fam.wgsl_constants();
            if !constants.is_empty() {
                let s: Vec<_> = constants.iter().map(|(k, v)| format!("{k}={v}")).collect();
                outln!(out, "// pipeline constants: {}", s.join(", "));
            }
            outp!(out, "{}", fam.wgsl());
        }
        Target::Opencl => outp!(out, "{}", fam.opencl()?.source),
        Target::Spirv => {
            for e in &entries {
                let words = fam.spirv(e, SpirvOptions::default()).with_context(|| format!("entry `{e}`"))?;
                if words.len() < 5 {
                    bail!("entry `{e}`: SPIR-V module is truncated");
                }
                outln!(out,
                    "; SPIR-V {}.{} for {name}::{e}: {} words, id bound {}",
                    (words[1] >> 16) & 0xff,
                    (words[1] >> 8) & 0xff,
                    words.len(),
                    words[3]
                );
                if args.hex {
                    for chunk in words.chunks(8) {
                        let line: Vec<String> = chunk.iter().map(|w| format!("{w:08x}")).collect();
                        outln!(out, "{}", line.join(" "));
                    }
                } else {
                    let text = yamata_kernelgen::spirv::disassemble(&words)
                        .map_err(anyhow::Error::msg)
                        .with_context(|| format!("entry `{e}`"))?;
                    outln!(out, "{text}");
                }
            }
        }
    }
    Ok((out, ExitCode::SUCCESS))
}
