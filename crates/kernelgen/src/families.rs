//! The kernel sources, compiled into the binary: one WGSL file per kernel family
//! under `kernels/` at the workspace root, and the helpers they share under
//! `kernels/common/`. No backend has its own copy.

/// One `.wgsl` file: a family of related entry points sharing helpers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KernelSource {
    /// The file stem; also the name `yamata kernels --emit` takes.
    pub family: &'static str,
    /// The WGSL text as written: `// #import common/NAME` lines name the
    /// [`COMMON`] modules it uses (pasted in by [`crate::front::import`]).
    pub wgsl: &'static str,
}

/// One `kernels/common/NAME.wgsl` file: helpers several families import.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CommonModule {
    /// `common/NAME`, as a family's `// #import` line names it.
    pub name: &'static str,
    /// The WGSL text (it may import other modules itself).
    pub wgsl: &'static str,
}

macro_rules! family {
    ($name:ident, $file:literal) => {
        pub const $name: KernelSource = KernelSource {
            family: $file,
            wgsl: include_str!(concat!("../../../kernels/", $file, ".wgsl")),
        };
    };
}

macro_rules! common {
    ($name:ident, $file:literal) => {
        pub const $name: CommonModule = CommonModule {
            name: concat!("common/", $file),
            wgsl: include_str!(concat!("../../../kernels/common/", $file, ".wgsl")),
        };
    };
}

// The PCG hash and `unit_float`: ray_march, occupancy.
common!(RANDOM, "random");
// The packed ray sample `Sample`: ray_march writes it, volume_render reads it.
common!(SAMPLE, "sample");
// trunc_exp's clamped gradient: mlp (the Exponential output), network (sigma).
common!(TRUNC_EXP, "trunc_exp");
// binary16 pairs in a u32 (the f16 storage): primitives, adam.
common!(HALF, "half");
// The occupancy bitfield's cells and mip levels: occupancy, ray_march.
common!(BITFIELD, "bitfield");

/// Every module under `kernels/common/`: what `// #import` lines resolve against.
pub const COMMON: &[CommonModule] = &[RANDOM, SAMPLE, TRUNC_EXP, HALF, BITFIELD];

family!(PRIMITIVES, "primitives");
family!(REDUCE, "reduce");
family!(SCAN, "scan");
family!(VOLUME_RENDER, "volume_render");
family!(HASH_GRID, "hash_grid");
family!(SPHERICAL_HARMONICS, "spherical_harmonics");
family!(MLP, "mlp");
family!(LOSS, "loss");
family!(ADAM, "adam");
family!(NETWORK, "network");
family!(RAY_MARCH, "ray_march");
family!(OCCUPANCY, "occupancy");

/// Every kernel family, for listing, snapshot tests and `yamata kernels`.
pub const ALL: &[KernelSource] =
    &[
        PRIMITIVES, REDUCE, SCAN, VOLUME_RENDER, HASH_GRID, SPHERICAL_HARMONICS, MLP, LOSS, ADAM, NETWORK, RAY_MARCH,
        OCCUPANCY,
    ];

/// Look a family up by name.
pub fn by_name(name: &str) -> crate::Result<KernelSource> {
    ALL.iter().copied().find(|k| k.family == name).ok_or_else(|| {
        crate::Error::UnknownFamily(
            name.to_string(),
            ALL.iter().map(|k| k.family).collect::<Vec<_>>().join(", "),
        )
    })
}
