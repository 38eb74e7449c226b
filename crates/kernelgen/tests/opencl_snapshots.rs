//! Golden snapshots of the generated OpenCL C, one per build the project
//! makes (family x specialization, the table in `specializations/`): every
//! change to the writer, a kernel or a `kernels/common/` helper shows up as
//! a reviewable diff (`cargo insta review`).

mod specializations;

use yamata_kernelgen::{compile, OpenClArg};

#[test]
fn opencl_c_snapshots() {
    specializations::check_table();
    for build in specializations::BUILDS {
        let fam = compile(&build.family, &build.specialization()).unwrap_or_else(|e| panic!("{}: {e}", build.name()));
        let program = fam.opencl().unwrap_or_else(|e| panic!("{}: {e}", build.name()));
        let mut settings = insta::Settings::clone_current();
        settings.set_description(build.description());
        settings.bind(|| insta::assert_snapshot!(build.name(), program.source));
        // Every entry point becomes a kernel whose args cover its bindings.
        for entry in fam.entry_points() {
            let k = program.kernel(entry).unwrap_or_else(|| panic!("{}: no kernel {entry}", build.name()));
            let iface = fam.interface(entry).unwrap();
            let buffers = k.args.iter().filter(|a| matches!(a, OpenClArg::Buffer { .. })).count();
            assert_eq!(buffers, iface.storage_bindings().count(), "{}: {entry}", build.name());
        }
    }
}
