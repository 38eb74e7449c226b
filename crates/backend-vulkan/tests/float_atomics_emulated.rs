//! The kernels with float atomics, lowered to compare-exchange loops
//! (`FloatAtomicsPolicy::Emulated`, what a device without
//! VK_EXT_shader_atomic_float builds), under the Khronos validation layer:
//! every entry point of every build the NeRF makes of them is created as a
//! pipeline (the layer validates the SPIR-V there), and the reduction runs,
//! with integers whose sum is exact in any order, so a lost or doubled add
//! of the loop shows as a wrong bit.

mod common;

use std::sync::Arc;

use common::{assert_no_validation_errors, init_tracing, validated};
use yamata_backend_vulkan::{devices_with, InstanceOptions};
use yamata_compute::{groups_for, Device, FloatAtomics, FloatAtomicsPolicy, Recording, Specialization, SubmitOptions, TypedBuffer};
use yamata_kernelgen::families;
use yamata_kernels::reduce::{Sum, SumParams};
use yamata_kernels::EntryPoint;

fn emulated() -> Option<Arc<dyn Device>> {
    init_tracing();
    let options = InstanceOptions { float_atomics: FloatAtomicsPolicy::Emulated, ..validated() };
    match devices_with(&options) {
        Ok(_) if yamata_compute::ci::is_ci() && !yamata_backend_vulkan::validation_layer_active() => {
            // Zero validation errors mean nothing without the layer.
            panic!("CI and the Khronos validation layer is not active (apt-get install vulkan-validationlayers)")
        }
        Ok(mut list) => Some(list.remove(0)),
        Err(e) => {
            assert!(!yamata_compute::ci::is_ci(), "CI=true and Vulkan is unusable: {e}");
            eprintln!("skipping: no Vulkan device: {e}");
            None
        }
    }
}

#[test]
fn lowered_pipelines_are_validation_clean() {
    let Some(dev) = emulated() else { return };
    assert_eq!(dev.float_atomics(), FloatAtomics::Emulated);
    let mlp: Specialization = [
        ("HIDDEN_LAYERS", 2.0),
        ("IN_DIM", 32.0),
        ("OUTPUT_ACTIVATION", 1.0),
        ("OUT_DIM", 3.0),
        ("WIDTH", 64.0),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let grid: Specialization =
        [("N_FEATURES", 2.0), ("WORKGROUP_SIZE", 64.0)].into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    let builds = [
        (families::REDUCE, Specialization::new()),
        (families::LOSS, Specialization::new()),
        (families::HASH_GRID, grid),
        (families::MLP, mlp),
    ];
    let mut float_atomic_entries = 0;
    for (family, spec) in &builds {
        let compiled = yamata_kernelgen::compile(family, spec).unwrap();
        for entry in compiled.entry_points() {
            let kernel = dev.kernel(family, entry, spec).unwrap_or_else(|e| panic!("{}::{entry}: {e}", family.family));
            float_atomic_entries += usize::from(kernel.interface().uses_float_atomics);
        }
    }
    assert!(float_atomic_entries >= 4, "{float_atomic_entries} entry points with float atomics");
    assert_no_validation_errors();
}

#[test]
fn lowered_reduction_adds_every_element_once() {
    let Some(dev) = emulated() else { return };
    // Small integers: every partial sum stays below 2^24, so f32 addition
    // is exact in any order, and many workgroups contend for the one word.
    let n = 200_003usize;
    let x: Vec<f32> = (0..n).map(|i| (i % 7) as f32).collect();
    let want: f64 = x.iter().map(|&v| f64::from(v)).sum();
    let input = TypedBuffer::from_slice(&*dev, &x).unwrap();
    let out = TypedBuffer::<f32>::from_slice(&*dev, &[0.0]).unwrap();
    let k = Sum::kernel(&*dev, &Specialization::new()).unwrap();
    let groups = groups_for(n as u64, k.workgroup_size()[0], 64);
    assert!(groups > 1, "one atomic per workgroup: several must contend");
    let mut rec = Recording::new();
    k.dispatch(&mut rec, &Sum { sum_in: &input, sum_out: &out }, &SumParams { n: n as u32 }, [groups, 1, 1]);
    rec.submit(&*dev, SubmitOptions::default()).unwrap();
    assert_eq!(f64::from(out.read(&*dev).unwrap()[0]), want);
    assert_no_validation_errors();
}
