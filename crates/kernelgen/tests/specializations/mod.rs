//! Every specialization the project builds, in one table: what the snapshot
//! tests generate for each target. A new `Specialization` passed to
//! `Device::kernel` anywhere in the tree gets a row here (and its snapshots).
//!
//! Exact maps, as the callers pass them: a map that spells out the WGSL
//! defaults (the NeRF's hash grid sets `WORKGROUP_SIZE = 64`, the default) is
//! its own build, with its own `// Specialization:` line in the OpenCL C.
//! Left out: the backends' own tests, which build `primitives`, `reduce` and
//! `scan` at several `WORKGROUP_SIZE`s to test specialization itself.

use yamata_kernelgen::{families, KernelSource, Specialization};

/// One build of a family.
pub struct Build {
    pub family: KernelSource,
    /// The snapshot's name after the family's (`mlp@I32-W64-H1-O16-none`);
    /// empty for the empty map, whose snapshot is named by the family alone.
    pub label: &'static str,
    pub overrides: &'static [(&'static str, f64)],
    /// Where the project builds it.
    pub used_by: &'static str,
}

impl Build {
    pub fn name(&self) -> String {
        if self.label.is_empty() {
            self.family.family.to_string()
        } else {
            format!("{}@{}", self.family.family, self.label)
        }
    }

    pub fn specialization(&self) -> Specialization {
        self.overrides.iter().map(|&(k, v)| (k.to_string(), v)).collect()
    }

    /// The snapshot's description: the overrides and where they are used.
    pub fn description(&self) -> String {
        let values: Vec<String> = self.overrides.iter().map(|(k, v)| format!("{k}={v}")).collect();
        let values = if values.is_empty() { "WGSL defaults".to_string() } else { values.join(", ") };
        format!("{} ({values}); used by {}", self.family.family, self.used_by)
    }
}

const fn defaults(family: KernelSource, used_by: &'static str) -> Build {
    Build { family, label: "", overrides: &[], used_by }
}

/// `kernels/mlp.wgsl` for one network shape: IN_DIM, WIDTH, HIDDEN_LAYERS,
/// OUT_DIM, OUTPUT_ACTIVATION (0 none, 1 sigmoid, 2 exp), the five keys
/// `MlpConfig::specialization` (crates/nerf/src/model/mlp.rs) sets.
macro_rules! mlp {
    ($label:literal, $i:literal, $w:literal, $h:literal, $o:literal, $act:literal, $used_by:literal) => {
        Build {
            family: families::MLP,
            label: $label,
            overrides: &[
                ("HIDDEN_LAYERS", $h),
                ("IN_DIM", $i),
                ("OUTPUT_ACTIVATION", $act),
                ("OUT_DIM", $o),
                ("WIDTH", $w),
            ],
            used_by: $used_by,
        }
    };
}

/// `kernels/hash_grid.wgsl` with `N_FEATURES` features per level, as
/// `HashGrid::new` (crates/nerf/src/model/hash_grid.rs) builds it.
macro_rules! hash_grid {
    ($label:literal, $f:literal, $used_by:literal) => {
        Build {
            family: families::HASH_GRID,
            label: $label,
            overrides: &[("N_FEATURES", $f), ("WORKGROUP_SIZE", 64.0)],
            used_by: $used_by,
        }
    };
}

pub const BUILDS: &[Build] = &[
    defaults(families::PRIMITIVES, "kernels::ops::primitives (fill, axpy)"),
    defaults(families::REDUCE, "kernels::ops::reduce (sum: loss and occupancy means)"),
    defaults(families::SCAN, "kernels::ops::scan (the march's sample offsets)"),
    defaults(families::VOLUME_RENDER, "nerf::render (compositing, forward and backward)"),
    defaults(families::SPHERICAL_HARMONICS, "nerf::model::spherical_harmonics (the direction encoding)"),
    defaults(families::LOSS, "nerf::model::loss"),
    defaults(families::ADAM, "nerf::model::adam"),
    defaults(families::RAY_MARCH, "nerf::march::{rays, marcher} (ray generation, march, pack/unpack, truncation)"),
    defaults(families::OCCUPANCY, "nerf::march::occupancy (the occupancy grid update)"),
    defaults(families::NETWORK, "tests/src/cases/network.rs (the glue's conformance case)"),
    Build {
        family: families::NETWORK,
        label: "D16-SH16",
        overrides: &[("DENSITY_WIDTH", 16.0), ("SH_WIDTH", 16.0)],
        used_by: "nerf::model::network::NerfNetwork::new (16 density features, SH degree 4)",
    },
    hash_grid!(
        "F2",
        2.0,
        "nerf::model::hash_grid (instant-ngp's default); tests/src/cases/hash_grid.rs main config; \
         tests/src/workloads/hash_grid.rs (yamata bench)"
    ),
    hash_grid!("F1", 1.0, "tests/src/cases/hash_grid.rs (one level of one feature; the widths sweep)"),
    hash_grid!("F4", 4.0, "tests/src/cases/hash_grid.rs (the widths sweep)"),
    hash_grid!("F8", 8.0, "tests/src/cases/hash_grid.rs (L=12 F=8; the widths sweep)"),
    mlp!("I32-W64-H1-O16-none", 32.0, 64.0, 1.0, 16.0, 0.0, "nerf::model::network (the density MLP)"),
    mlp!("I32-W64-H2-O3-sigmoid", 32.0, 64.0, 2.0, 3.0, 1.0, "nerf::model::network (the color MLP)"),
    mlp!("I20-W16-H3-O24-none", 20.0, 16.0, 3.0, 24.0, 0.0, "tests/src/cases/mlp.rs SHAPES[0]"),
    mlp!("I3-W32-H1-O3-sigmoid", 3.0, 32.0, 1.0, 3.0, 1.0, "tests/src/cases/mlp.rs SHAPES[1]"),
    mlp!("I32-W64-H2-O16-exp", 32.0, 64.0, 2.0, 16.0, 2.0, "tests/src/cases/mlp.rs SHAPES[2]"),
    mlp!("I32-W128-H2-O3-sigmoid", 32.0, 128.0, 2.0, 3.0, 1.0, "tests/src/cases/mlp.rs SHAPES[3]"),
    mlp!("I16-W16-H1-O16-exp", 16.0, 16.0, 1.0, 16.0, 2.0, "tests/src/cases/mlp.rs EXP16 (central differences)"),
    mlp!("I32-W32-H2-O16-none", 32.0, 32.0, 2.0, 16.0, 0.0, "tests/src/workloads/mlp.rs, width 32 (yamata bench)"),
    mlp!("I32-W64-H2-O16-none", 32.0, 64.0, 2.0, 16.0, 0.0, "tests/src/workloads/mlp.rs, width 64 (yamata bench)"),
    mlp!("I32-W128-H2-O16-none", 32.0, 128.0, 2.0, 16.0, 0.0, "tests/src/workloads/mlp.rs, width 128 (yamata bench)"),
];

/// The table covers every family, and no build twice.
pub fn check_table() {
    for src in families::ALL {
        assert!(BUILDS.iter().any(|b| b.family == *src), "no build of {} in the table", src.family);
    }
    for (i, a) in BUILDS.iter().enumerate() {
        for b in &BUILDS[..i] {
            assert!(a.name() != b.name(), "{} is in the table twice", a.name());
            assert!(
                a.family != b.family || a.specialization() != b.specialization(),
                "{} and {} are the same build",
                a.name(),
                b.name()
            );
        }
    }
}
