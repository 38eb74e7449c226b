//! Golden snapshots of the SPIR-V Vulkan gets, disassembled, one per build
//! the project makes (family x specialization, the table in
//! `specializations/`), every entry point of the family in one file: what
//! a kernel, a helper or a naga upgrade changes in the Vulkan path shows up
//! as a reviewable diff beside the OpenCL C one.

mod specializations;

use yamata_kernelgen::{compile, SpirvOptions};

#[test]
fn spirv_snapshots() {
    specializations::check_table();
    for build in specializations::BUILDS {
        let fam = compile(&build.family, &build.specialization()).unwrap_or_else(|e| panic!("{}: {e}", build.name()));
        let mut text = String::new();
        for entry in fam.entry_points() {
            // The options the Vulkan backend builds with.
            let asm = fam
                .spirv_disassembly(entry, SpirvOptions::default())
                .unwrap_or_else(|e| panic!("{}::{entry}: {e}", build.name()));
            text.push_str(&format!("; ---------------- entry point `{entry}`\n{asm}\n"));
        }
        let mut settings = insta::Settings::clone_current();
        settings.set_description(build.description());
        settings.bind(|| insta::assert_snapshot!(build.name(), text));
    }
}

/// The disassembler reads naga's output back in full: the disassembly has
/// one line per instruction of the binary (an instruction's first word holds
/// its length in words, so the binary can be walked without a parser).
#[test]
fn disassembly_covers_every_instruction() {
    let fam = compile(&yamata_kernelgen::families::VOLUME_RENDER, &Default::default()).unwrap();
    let words = fam.spirv("backward", SpirvOptions::default()).unwrap();
    let mut instructions = 0;
    let mut at = 5;
    while at < words.len() {
        let len = (words[at] >> 16) as usize;
        assert!(len > 0, "zero-length instruction at word {at}");
        at += len;
        instructions += 1;
    }
    assert_eq!(at, words.len());
    let asm = yamata_kernelgen::spirv::disassemble(&words).unwrap();
    let lines = asm.lines().filter(|l| !l.starts_with(';')).count();
    assert_eq!(lines, instructions, "{asm}");
}
