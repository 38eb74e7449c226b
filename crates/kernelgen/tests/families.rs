//! Every kernel family parses, validates, specializes and reflects.

use yamata_kernelgen::{compile, families, BindingKind, Specialization};

#[test]
fn every_family_compiles_and_reflects() {
    for src in families::ALL {
        let fam = compile(src, &Specialization::new()).unwrap_or_else(|e| panic!("{e}"));
        let entries = fam.entry_points();
        assert!(!entries.is_empty(), "{} has no entry points", src.family);
        for e in entries {
            let iface = fam.interface(e).unwrap_or_else(|e| panic!("{e}"));
            assert!(iface.invocations() > 0);
            assert!(iface.bindings.iter().filter(|b| b.kind == BindingKind::Uniform).count() <= 1);
            let words = fam.spirv(e, Default::default()).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(words[0], 0x0723_0203, "SPIR-V magic");
        }
    }
}

#[test]
fn specialization_changes_workgroup_size_and_rejects_unknown_names() {
    let spec: Specialization = [("WORKGROUP_SIZE".to_string(), 128.0)].into();
    let fam = compile(&families::REDUCE, &spec).unwrap();
    let iface = fam.interface("sum").unwrap();
    assert_eq!(iface.workgroup_size, [128, 1, 1]);
    assert_eq!(iface.workgroup_memory_bytes, 128 * 4);
    assert!(iface.uses_float_atomics);

    let bad: Specialization = [("NO_SUCH_CONSTANT".to_string(), 1.0)].into();
    let err = compile(&families::REDUCE, &bad).unwrap_err().to_string();
    assert!(err.contains("NO_SUCH_CONSTANT"), "{err}");
}

#[test]
fn volume_render_interface_matches_host_layout() {
    let fam = compile(&families::VOLUME_RENDER, &Specialization::new()).unwrap();
    let fw = fam.interface("forward").unwrap();
    let strides: Vec<_> = fw.storage_bindings().map(|b| b.runtime_array_stride).collect();
    assert_eq!(strides, vec![Some(24), Some(8), Some(4), Some(32)]);
    assert_eq!(fw.uniform_size(), 8);
    let bw = fam.interface("backward").unwrap();
    assert_eq!(bw.storage_bindings().count(), 6);
}
