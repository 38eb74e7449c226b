//! Golden snapshots of the generated OpenCL C, one per kernel family: every
//! change to the writer or a kernel shows up as a reviewable diff
//! (`cargo insta review`).

use yamata_kernelgen::{compile, families, OpenClArg, Specialization};

#[test]
fn opencl_c_snapshots() {
    for src in families::ALL {
        let fam = compile(src, &Specialization::new()).unwrap_or_else(|e| panic!("{e}"));
        let program = fam.opencl().unwrap_or_else(|e| panic!("{e}"));
        insta::assert_snapshot!(src.family, program.source);
        // Every entry point becomes a kernel whose args cover its bindings.
        for entry in fam.entry_points() {
            let k = program.kernel(entry).unwrap_or_else(|| panic!("no kernel {entry}"));
            let iface = fam.interface(entry).unwrap();
            let buffers = k.args.iter().filter(|a| matches!(a, OpenClArg::Buffer { .. })).count();
            assert_eq!(buffers, iface.storage_bindings().count(), "{entry}");
        }
    }
}
