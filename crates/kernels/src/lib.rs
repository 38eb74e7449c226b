//! `kernels`: every kernel family of `kernels/*.wgsl` as a typed Rust module.
//!
//! One module per family holds:
//! - `SOURCE`, the family's [`KernelSource`] (kernelgen's constant);
//! - the `#[repr(C)]` host twins of its WGSL structs: parameter blocks and
//!   element types, field for field ([`layout`]);
//! - one binding struct per entry point, whose fields are the entry's
//!   storage bindings by their WGSL names, typed by element
//!   (`&'a dyn ArrayOf<T>`, see [`array`]), implementing [`EntryPoint`] and
//!   [`Bindings`] ([`entry`]);
//! - `ENTRIES`, the declarations of all of them.
//!
//! The parameter structs live here and nowhere else: the oracle
//! (`yamata_reference`), the cpu device and the host wrappers import them.
//! [`ops`] holds the host wrappers of the generic kernels (fill, axpy, sum,
//! exclusive scan).
//!
//! A buffer of the wrong element type in a slot does not compile, and
//! buffers are bound by name, not position. What the type system cannot see
//! (two `u32` slots swapped in a *declaration*, a stale stride, a twin out
//! of step with its WGSL struct) the reflection test of this crate checks:
//! every declared entry against kernelgen's reflected interface and naga's
//! types, and every WGSL entry point declared. A built [`TypedKernel`]
//! checks its reflected interface against its declaration again at run time.
//!
//! ```no_run
//! use yamata_compute::{Device, Recording, Result, Specialization, SubmitOptions, TypedBuffer};
//! use yamata_kernels::occupancy::{GridParams, SplatMax};
//! use yamata_kernels::EntryPoint;
//!
//! fn splat(
//!     device: &dyn Device,
//!     cells: &TypedBuffer<u32>,
//!     sigma: &TypedBuffer<f32>,
//!     tmp: &TypedBuffer<u32>,
//!     params: &GridParams,
//! ) -> Result<()> {
//!     let kernel = SplatMax::kernel(device, &Specialization::new())?;
//!     let mut rec = Recording::new();
//!     let bindings = SplatMax { sm_cells: cells, sm_sigma: sigma, sm_tmp: tmp };
//!     kernel.dispatch_items(&mut rec, device, &bindings, params, u64::from(params.n));
//!     rec.submit(device, SubmitOptions::default())?;
//!     Ok(())
//! }
//! ```
//!
//! The same with `sm_cells` and `sm_sigma` swapped does not compile (a
//! `TypedBuffer<f32>` is not an `ArrayOf<u32>`):
//!
//! ```compile_fail,E0277
//! # use yamata_compute::TypedBuffer;
//! # use yamata_kernels::occupancy::SplatMax;
//! # fn f<'a>(cells: &'a TypedBuffer<u32>, sigma: &'a TypedBuffer<f32>, tmp: &'a TypedBuffer<u32>) -> SplatMax<'a> {
//! SplatMax { sm_cells: sigma, sm_sigma: cells, sm_tmp: tmp }
//! # }
//! ```
//!
//! # Adding a kernel
//!
//! 1. The WGSL: a new entry point in a `kernels/*.wgsl` file, or a new file
//!    (then a `family!` line in `yamata_kernelgen::families`).
//! 2. Its declaration here: in the family's module, the `wgsl_struct!` twin
//!    of any new WGSL struct and a few lines in `kernel_family!` (binding
//!    struct name, entry name, parameter type, bindings); a new family also
//!    gets its module file and its name in the `families!` list of this
//!    file ([`FAMILIES`]). The reflection test fails
//!    until the declaration matches the WGSL.
//! 3. The oracle in `yamata_reference` (f64 where it matters).
//! 4. The cpu device's implementation of the entry, looked up by its
//!    [`EntryDecl`].
//! 5. The host wrapper that records it, through `E::kernel` and
//!    [`TypedKernel::dispatch`].
//! 6. One conformance case comparing every backend with the oracle.

pub mod array;
pub mod entry;
pub mod layout;
pub mod ops;

#[cfg(test)]
mod reflection;

pub use array::{ArrayOf, ArrayView};
pub use entry::{Access, BindingDecl, Bindings, EntryDecl, EntryPoint, InterfaceMismatch, TypedKernel};
pub use layout::{Layout, WgslType};
pub use yamata_compute::KernelSource;

/// One kernel family: its source and its declared entry points.
#[derive(Clone, Copy, Debug)]
pub struct Family {
    pub source: KernelSource,
    pub entries: &'static [EntryDecl],
}

/// The family modules and [`FAMILIES`], from one list in the order of
/// `yamata_kernelgen::families::ALL`.
macro_rules! families {
    ($($module:ident),* $(,)?) => {
        $(pub mod $module;)*

        /// Every family, in the order of `yamata_kernelgen::families::ALL`.
        pub const FAMILIES: &[Family] = &[$(Family { source: $module::SOURCE, entries: $module::ENTRIES }),*];
    };
}

families!(
    primitives,
    reduce,
    scan,
    volume_render,
    hash_grid,
    spherical_harmonics,
    mlp,
    loss,
    adam,
    network,
    ray_march,
    occupancy,
);

/// The declaration of `family::entry`, if there is one.
pub fn find(family: &str, entry: &str) -> Option<&'static EntryDecl> {
    FAMILIES
        .iter()
        .filter(|f| f.source.family == family)
        .flat_map(|f| f.entries)
        .find(|e| e.name == entry)
}
