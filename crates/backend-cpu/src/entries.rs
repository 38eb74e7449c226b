//! The cpu device's kernels: one Rust implementation per entry point of
//! `kernels/*.wgsl`, each with exactly that entry point's contract, computed
//! by the oracle (f64 where it matters) and stored in the kernel's layouts.
//!
//! A dispatch is handled in two steps, so every check that needs only the
//! launch (parameters, grid, buffer sizes) happens before anything in the
//! submission runs:
//! - [`plan`]: decode the parameter block and check every index the kernel
//!   would touch against the buffers' sizes. Where a GPU would read or write
//!   out of bounds (robust buffer access makes that "some value" or a
//!   dropped write, differently per API), the cpu device refuses the launch
//!   with [`Error::InvalidLaunch`]: an oracle must not guess;
//! - [`Plan::run`]: compute and store. Checks that depend on buffer contents
//!   (a ray's sample range) happen here, before the command writes anything.
//!
//! Grid semantics: the element-wise kernels loop over the grid (grid-stride),
//! so their results do not depend on `groups.x`. Workgroups along y or z
//! would redo the x work (racing read-modify-writes in `axpy`, extra atomic
//! adds in `sum`), which no caller means: 1-D kernels must be launched with
//! `groups = [g, 1, 1]`. The scan kernels number blocks `x + y * groups.x`
//! (2-D, for more than 65535 blocks) and ignore z: they must have
//! `groups.z = 1`; which blocks exist *is* observable (every dispatched block
//! writes its `block_sums` entry, zero past `n`), and is reproduced.
//!
//! On the cores (module `parallel`): compositing, forward and backward, one
//! ray per item in fixed chunks (each ray's result is its own: the oracle's
//! values exactly). `fill`, `axpy`, `sum` and the scans stay sequential:
//! they are cheap, and `sum` is one f64 reduction the oracle specifies.

use yamata_compute::{EntryInterface, Error, Result, Specialization};
use yamata_kernels::{EntryDecl, EntryPoint};

use crate::hash_grid_entries::{self, HashGridPlan};
use crate::march_entries::{self, MarchPlan};
use crate::network_entries::{self, GluePlan};
use crate::memory::Bindings;
use crate::parallel::{self, ROWS_PER_TASK};
use crate::sh_loss_adam_entries::{self, ShLossAdamPlan};
use crate::mlp_entries::{self, MlpPlan};
use yamata_kernels::volume_render::{RayRange, RayResult, ResultGrad, Sample, SampleGrad};
// The declarations (`declared::family::Entry`) beside the oracle's modules of the same names.
use yamata_kernels as declared;
use yamata_reference::volume_render::{self, ForwardState, LayoutError, OutputGradient};
use yamata_reference::{primitives, reduce, scan};

/// The cpu device's implementations, each registered against the typed
/// declaration (`yamata_kernels`) of the entry point it implements: `Entry`
/// names the implementation, [`IMPLEMENTED`] holds the declarations in the
/// same order. A kernel is matched to a row by its reflected family and
/// entry, then checked against the row's declaration, so no entry name is
/// written here.
macro_rules! implementations {
    ($($variant:ident => $family:ident::$binding:ident),* $(,)?) => {
        /// The entry points the cpu device implements.
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub(crate) enum Entry {
            $($variant),*
        }

        /// The declaration each [`Entry`] implements, in `Entry`'s order.
        pub(crate) static IMPLEMENTED: &[(Entry, EntryDecl)] = &[
            $((Entry::$variant, <yamata_kernels::$family::$binding<'static> as EntryPoint>::DECL)),*
        ];
    };
}

implementations! {
    Fill => primitives::Fill,
    Axpy => primitives::Axpy,
    PackHalf => primitives::PackHalf,
    Sum => reduce::Sum,
    ScanBlocks => scan::ScanBlocks,
    AddBlockOffsets => scan::AddBlockOffsets,
    RenderForward => volume_render::Forward,
    RenderBackward => volume_render::Backward,
    ShEncode => spherical_harmonics::Encode,
    Loss => loss::Loss,
    AdamStep => adam::Update,
    AdamStepBlocks => adam::UpdateBlocks,
    AdamStepQuads => adam::UpdateQuads,
    AdamStepHalf => adam::UpdateHalf,
    AdamStepHalfBlocks => adam::UpdateHalfBlocks,
    MlpForward => mlp::Forward,
    MlpForwardNaive => mlp::ForwardNaive,
    MlpForwardBlocked => mlp::ForwardBlocked,
    MlpForwardWide => mlp::ForwardWide,
    MlpBackward => mlp::Backward,
    MlpBackwardNaive => mlp::BackwardNaive,
    MlpBackwardBlocked => mlp::BackwardBlocked,
    MlpBackwardWide => mlp::BackwardWide,
    MlpReduceSlices => mlp::ReduceSlices,
    MlpWeightGrad => mlp::WeightGrad,
    HashForward => hash_grid::Forward,
    HashForwardQuads => hash_grid::ForwardQuads,
    HashForwardHalf => hash_grid::ForwardHalf,
    HashForwardReuse => hash_grid::ForwardReuse,
    HashForwardQuadsReuse => hash_grid::ForwardQuadsReuse,
    HashBackward => hash_grid::Backward,
    HashBackwardAtomic => hash_grid::BackwardAtomic,
    HashBackwardLevel => hash_grid::BackwardLevel,
    GlueForward => network::Forward,
    GlueBackward => network::Backward,
    GenerateRays => ray_march::GenerateRays,
    MarchCount => ray_march::MarchCount,
    MarchCountResume => ray_march::MarchCountResume,
    MarchWrite => ray_march::MarchWrite,
    PackSamples => ray_march::PackSamples,
    UnpackGrads => ray_march::UnpackGrads,
    TruncateRays => ray_march::TruncateRays,
    ReuseSources => ray_march::ReuseSources,
    SampleCells => occupancy::SampleCells,
    SplatMax => occupancy::SplatMax,
    Decay => occupancy::Decay,
    Bitfield => occupancy::Bitfield,
    BitfieldPool => occupancy::BitfieldPool,
    BitfieldMip => occupancy::BitfieldMip,
}

impl Entry {
    /// The implementation of the declared entry point `iface` reflects, by
    /// its family and entry (not yet checked against the declaration).
    pub(crate) fn find(iface: &EntryInterface) -> Option<Entry> {
        IMPLEMENTED
            .iter()
            .find(|(_, decl)| decl.family() == iface.family && decl.name == iface.entry)
            .map(|&(entry, _)| entry)
    }

    /// The declaration this implementation was written for: the storage
    /// bindings (access, element stride) and parameter block it decodes.
    pub(crate) fn decl(self) -> &'static EntryDecl {
        // `IMPLEMENTED` lists the variants in declaration order.
        &IMPLEMENTED[self as usize].1
    }
}

/// The parameter block of a dispatch of `E`, as `E`'s declared
/// `#[repr(C)]` parameter struct (the core checked its size).
pub(crate) fn params_of<E: EntryPoint>(params: &[u8], bad: &dyn Fn(String) -> Error) -> Result<E::Params> {
    bytemuck::try_pod_read_unaligned(params).map_err(|_| {
        let full = std::any::type_name::<E::Params>();
        let name = full.rsplit("::").next().unwrap_or(full);
        bad(format!("the {}-byte parameter block is not a {name}", params.len()))
    })
}

/// A cpu kernel: which implementation to run.
#[derive(Debug)]
pub struct CpuKernel {
    pub(crate) entry: Entry,
    /// The override values it was built with (as given: overrides not named
    /// keep the source's default), for entries whose contract depends on them.
    pub(crate) spec: Specialization,
}

/// A dispatch decoded and checked against its buffers' sizes.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Plan {
    Fill {
        n: usize,
        value: f32,
    },
    Axpy {
        n: usize,
        a: f32,
    },
    /// `n` f32 values into `ceil(n / 2)` binary16 pairs.
    PackHalf {
        n: usize,
    },
    Sum {
        n: usize,
    },
    /// `covered`: elements the dispatched blocks reach (`min(n, blocks * block)`).
    ScanBlocks {
        covered: usize,
        block: usize,
        blocks: usize,
    },
    AddBlockOffsets {
        covered: usize,
        block: usize,
    },
    RenderForward {
        n_rays: usize,
        min_transmittance: f32,
    },
    RenderBackward {
        n_rays: usize,
    },
    /// `kernels/{spherical_harmonics,loss,adam}.wgsl` (see `sh_loss_adam_entries`).
    ShLossAdam(ShLossAdamPlan),
    /// `kernels/mlp.wgsl` (see `mlp_entries`).
    Mlp(MlpPlan),
    /// `kernels/hash_grid.wgsl` (see `hash_grid_entries`).
    HashGrid(HashGridPlan),
    /// `kernels/network.wgsl` (see `network_entries`).
    Glue(GluePlan),
    /// `kernels/{ray_march,occupancy}.wgsl` (see `march_entries`).
    March(MarchPlan),
}

/// Decode and check one dispatch of `entry`. `buffer_sizes` (the bound
/// buffers' sizes in bytes, in binding order) and `params` have passed the
/// core's validation (count, sizes, strides, parameter size).
pub(crate) fn plan(
    entry: Entry,
    kernel: &str,
    iface: &EntryInterface,
    spec: &Specialization,
    buffer_sizes: &[u64],
    params: &[u8],
    groups: [u32; 3],
) -> Result<Plan> {
    let bad = |reason: String| Error::InvalidLaunch {
        kernel: kernel.into(),
        reason,
    };
    let bindings = entry.decl().bindings;
    if buffer_sizes.len() != bindings.len() {
        return Err(bad(format!(
            "{} buffers for {} bindings",
            buffer_sizes.len(),
            bindings.len()
        )));
    }
    // Elements of the binding's declared element type in the buffer at `slot`.
    let len = |slot: usize| buffer_sizes[slot] / bindings[slot].element_bytes as u64;
    // An index range `0..need` the kernel touches in binding `slot`.
    let fits = |slot: usize, need: u64, what: &str| -> Result<()> {
        let have = len(slot);
        if need > have {
            let name = bindings[slot].name;
            return Err(bad(format!(
                "{what}: the kernel would access `{name}` up to element {need}, it has {have}"
            )));
        }
        Ok(())
    };
    let one_dimensional = || -> Result<()> {
        if groups[1] != 1 || groups[2] != 1 {
            return Err(bad(format!(
                "grid {groups:?}: this kernel loops over groups.x only; workgroups along y or z would redo its work"
            )));
        }
        Ok(())
    };
    let two_dimensional = || -> Result<()> {
        if groups[2] != 1 {
            return Err(bad(format!(
                "grid {groups:?}: scan blocks are numbered x + y * groups.x; workgroups along z would race on them"
            )));
        }
        Ok(())
    };
    let block = iface.invocations() as usize;
    Ok(match entry {
        Entry::GenerateRays
        | Entry::MarchCount
        | Entry::MarchCountResume
        | Entry::MarchWrite
        | Entry::PackSamples
        | Entry::UnpackGrads
        | Entry::TruncateRays
        | Entry::ReuseSources
        | Entry::SampleCells
        | Entry::SplatMax
        | Entry::Decay
        | Entry::Bitfield
        | Entry::BitfieldPool
        | Entry::BitfieldMip => {
            one_dimensional()?;
            Plan::March(march_entries::plan(entry, params, &fits, &bad)?)
        }
        Entry::ShEncode | Entry::Loss => {
            one_dimensional()?;
            Plan::ShLossAdam(sh_loss_adam_entries::plan(entry, params, block, &fits, &bad)?)
        }
        // One element per invocation over a 2-D grid (its own check).
        Entry::AdamStep | Entry::AdamStepBlocks | Entry::AdamStepQuads | Entry::AdamStepHalf | Entry::AdamStepHalfBlocks => {
            let half = matches!(entry, Entry::AdamStepHalf | Entry::AdamStepHalfBlocks);
            let whole_blocks = matches!(entry, Entry::AdamStepBlocks | Entry::AdamStepHalfBlocks);
            let quads = matches!(entry, Entry::AdamStepQuads);
            let shape = sh_loss_adam_entries::AdamShape { half, whole_blocks, quads };
            Plan::ShLossAdam(sh_loss_adam_entries::plan_adam(params, block, groups, shape, &fits, &bad)?)
        }
        Entry::MlpForward
        | Entry::MlpForwardNaive
        | Entry::MlpForwardBlocked
        | Entry::MlpForwardWide
        | Entry::MlpBackward
        | Entry::MlpBackwardNaive
        | Entry::MlpBackwardBlocked
        | Entry::MlpBackwardWide
        | Entry::MlpReduceSlices => {
            one_dimensional()?;
            // Every mlp entry takes the forward's `MlpParams`.
            let p = params_of::<declared::mlp::Forward>(params, &bad)?;
            Plan::Mlp(mlp_entries::plan(entry, &p, spec, groups, block, &fits, &bad)?)
        }
        // Blocks of weights over x, row slices over y (its own check).
        Entry::MlpWeightGrad => {
            let p = params_of::<declared::mlp::Forward>(params, &bad)?;
            Plan::Mlp(mlp_entries::plan(entry, &p, spec, groups, block, &fits, &bad)?)
        }
        Entry::GlueForward | Entry::GlueBackward => {
            one_dimensional()?;
            let p = params_of::<declared::network::Forward>(params, &bad)?;
            Plan::Glue(network_entries::plan(entry, &p, spec, &fits)?)
        }
        Entry::HashForward | Entry::HashForwardQuads | Entry::HashForwardHalf | Entry::HashForwardReuse | Entry::HashForwardQuadsReuse | Entry::HashBackward | Entry::HashBackwardAtomic | Entry::HashBackwardLevel => {
            one_dimensional()?;
            let p = params_of::<declared::hash_grid::Forward>(params, &bad)?;
            Plan::HashGrid(hash_grid_entries::plan(entry, &p, spec, &fits, &bad)?)
        }
        Entry::Fill => {
            one_dimensional()?;
            let p = params_of::<declared::primitives::Fill>(params, &bad)?;
            fits(0, u64::from(p.n), "n")?;
            Plan::Fill {
                n: p.n as usize,
                value: p.value,
            }
        }
        Entry::Axpy => {
            one_dimensional()?;
            let p = params_of::<declared::primitives::Axpy>(params, &bad)?;
            fits(0, u64::from(p.n), "n")?;
            fits(1, u64::from(p.n), "n")?;
            Plan::Axpy {
                n: p.n as usize,
                a: p.a,
            }
        }
        Entry::PackHalf => {
            one_dimensional()?;
            let p = params_of::<declared::primitives::PackHalf>(params, &bad)?;
            let n = u64::from(p.n);
            fits(0, n, "n")?;
            fits(1, n.div_ceil(2), "ceil(n / 2) pairs")?;
            Plan::PackHalf { n: p.n as usize }
        }
        Entry::Sum => {
            one_dimensional()?;
            if !block.is_power_of_two() {
                return Err(bad(format!(
                    "WORKGROUP_SIZE {block} is not a power of two: the kernel's tree reduction would drop partial sums"
                )));
            }
            let p = params_of::<declared::reduce::Sum>(params, &bad)?;
            fits(0, u64::from(p.n), "n")?;
            fits(1, 1, "the result")?;
            Plan::Sum { n: p.n as usize }
        }
        Entry::ScanBlocks | Entry::AddBlockOffsets => {
            two_dimensional()?;
            let n = if entry == Entry::ScanBlocks {
                params_of::<declared::scan::ScanBlocks>(params, &bad)?.n
            } else {
                params_of::<declared::scan::AddBlockOffsets>(params, &bad)?.n
            };
            let blocks = u64::from(groups[0]) * u64::from(groups[1]);
            let covered = u64::from(n).min(blocks * block as u64);
            if entry == Entry::ScanBlocks {
                fits(0, covered, "n")?;
                fits(1, covered, "n")?;
                // Only workgroups holding a real block write a total (at
                // least one, for n = 0); a 2-D grid may have spare ones.
                let written = u64::from(n.max(1)).div_ceil(block as u64).min(blocks);
                fits(2, written, "one block total per block holding elements below n")?;
                Plan::ScanBlocks {
                    covered: covered as usize,
                    block,
                    blocks: written as usize,
                }
            } else {
                fits(0, covered, "n")?;
                fits(
                    1,
                    covered.div_ceil(block as u64),
                    "one offset per block holding elements below n",
                )?;
                Plan::AddBlockOffsets {
                    covered: covered as usize,
                    block,
                }
            }
        }
        Entry::RenderForward | Entry::RenderBackward => {
            one_dimensional()?;
            let p = params_of::<declared::volume_render::Forward>(params, &bad)?;
            let n = u64::from(p.n_rays);
            if entry == Entry::RenderForward {
                fits(1, n, "n_rays")?;
                fits(2, 3 * n, "3 background floats per ray")?;
                fits(3, n, "n_rays")?;
                Plan::RenderForward {
                    n_rays: n as usize,
                    min_transmittance: p.min_transmittance,
                }
            } else {
                fits(1, n, "n_rays")?;
                fits(2, n, "n_rays")?;
                fits(3, n, "n_rays")?;
                fits(5, 3 * n, "3 background gradients per ray")?;
                Plan::RenderBackward { n_rays: n as usize }
            }
        }
    })
}

/// `&slice[..n]`, `n` already checked by [`plan`] (an error, not a panic, if not).
fn prefix<'s, T>(slice: &'s [T], n: usize, kernel: &str) -> Result<&'s [T]> {
    slice.get(..n).ok_or_else(|| short(kernel, n, slice.len()))
}

fn prefix_mut<'s, T>(slice: &'s mut [T], n: usize, kernel: &str) -> Result<&'s mut [T]> {
    let len = slice.len();
    slice.get_mut(..n).ok_or_else(|| short(kernel, n, len))
}

fn short(kernel: &str, n: usize, len: usize) -> Error {
    Error::InvalidLaunch {
        kernel: kernel.into(),
        reason: format!("{n} elements needed, the buffer has {len}"),
    }
}

impl Plan {
    /// Run the planned dispatch on its bindings (slots in binding order).
    pub(crate) fn run(self, kernel: &str, mut b: Bindings<'_>) -> Result<()> {
        let layout = |e: LayoutError| Error::InvalidLaunch {
            kernel: kernel.into(),
            reason: e.0,
        };
        match self {
            Plan::Mlp(p) => p.run(kernel, b)?,
            Plan::HashGrid(p) => p.run(kernel, b)?,
            Plan::Glue(p) => p.run(kernel, b)?,
            Plan::March(p) => p.run(kernel, b)?,
            Plan::ShLossAdam(p) => p.run(kernel, b)?,
            Plan::Fill { n, value } => {
                primitives::fill(prefix_mut(b.write::<f32>(0)?, n, kernel)?, value);
            }
            Plan::Axpy { n, a } => {
                let x = prefix(b.read::<f32>(0)?, n, kernel)?;
                let y = prefix_mut(b.write::<f32>(1)?, n, kernel)?;
                let updated = primitives::axpy(a, x, y);
                for (y, v) in y.iter_mut().zip(updated) {
                    *y = v as f32;
                }
            }
            Plan::PackHalf { n } => {
                let packed = primitives::pack_half(prefix(b.read::<f32>(0)?, n, kernel)?);
                prefix_mut(b.write::<u32>(1)?, packed.len(), kernel)?.copy_from_slice(&packed);
            }
            Plan::Sum { n } => {
                // The kernel atomically adds each workgroup's sum into a
                // result the caller zeroed: the result is *added to*.
                let values = prefix(b.read::<f32>(0)?, n, kernel)?;
                let out = prefix_mut(b.write::<f32>(1)?, 1, kernel)?;
                out[0] = (f64::from(out[0]) + reduce::sum(values)) as f32;
            }
            Plan::ScanBlocks {
                covered,
                block,
                blocks,
            } => {
                let input = prefix(b.read::<u32>(0)?, covered, kernel)?;
                let scanned = scan::scan_blocks(input, block);
                prefix_mut(b.write::<u32>(1)?, covered, kernel)?.copy_from_slice(&scanned.scanned);
                // Every real block writes its total.
                let sums = prefix_mut(b.write::<u32>(2)?, blocks, kernel)?;
                sums.fill(0);
                for (s, v) in sums.iter_mut().zip(scanned.block_sums) {
                    *s = v;
                }
            }
            Plan::AddBlockOffsets { covered, block } => {
                let data = prefix_mut(b.write::<u32>(0)?, covered, kernel)?;
                let offsets = b.read::<u32>(1)?;
                scan::add_block_offsets(data, offsets, block);
            }
            Plan::RenderForward {
                n_rays,
                min_transmittance,
            } => {
                let samples = b.read::<Sample>(0)?;
                let rays = prefix(b.read::<RayRange>(1)?, n_rays, kernel)?;
                let background = prefix(b.read::<f32>(2)?, 3 * n_rays, kernel)?;
                // All rays are checked (and computed) before anything is written.
                let rendered = parallel::first_error(parallel::map_items(n_rays, ROWS_PER_TASK, |i| {
                    Ok(volume_render::forward(
                        volume_render::ray_samples(samples, rays, i)?,
                        volume_render::ray_background(background, i)?,
                        min_transmittance,
                    ))
                }))
                .map_err(layout)?;
                let results = prefix_mut(b.write::<RayResult>(3)?, n_rays, kernel)?;
                for (out, f) in results.iter_mut().zip(&rendered) {
                    *out = f.to_result();
                }
            }
            Plan::RenderBackward { n_rays } => {
                let samples = b.read::<Sample>(0)?;
                let rays = prefix(b.read::<RayRange>(1)?, n_rays, kernel)?;
                let results = prefix(b.read::<RayResult>(2)?, n_rays, kernel)?;
                let grads = prefix(b.read::<ResultGrad>(3)?, n_rays, kernel)?;
                let grad_samples = b.write::<SampleGrad>(4)?;
                let grad_background = prefix_mut(b.write::<f32>(5)?, 3 * n_rays, kernel)?;
                // The kernel reads C, T_final and samples_used from the
                // forward's results buffer (f32), as given.
                let computed = parallel::first_error(parallel::map_items(n_rays, ROWS_PER_TASK, |i| {
                    let state: ForwardState = results[i].into();
                    let grad: OutputGradient = grads[i].into();
                    Ok(volume_render::backward(volume_render::ray_samples(samples, rays, i)?, &state, &grad))
                }))
                .map_err(layout)?;
                for (i, ray) in rays.iter().enumerate() {
                    let first = ray.first as usize;
                    if first + ray.count as usize > grad_samples.len() {
                        return Err(layout(LayoutError(format!(
                            "ray {i} has samples {first}..{first}+{}, beyond the {} sample gradients given",
                            ray.count,
                            grad_samples.len()
                        ))));
                    }
                }
                for ((ray, g), bg) in rays
                    .iter()
                    .zip(&computed)
                    .zip(grad_background.chunks_exact_mut(3))
                {
                    // In range: checked above.
                    let dst = grad_samples
                        .get_mut(ray.first as usize..)
                        .unwrap_or_default();
                    for (out, s) in dst.iter_mut().zip(&g.samples) {
                        *out = s.to_grad();
                    }
                    for (out, v) in bg.iter_mut().zip(g.background) {
                        *out = v as f32;
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A new entry point declared in `yamata_kernels` without a cpu
    /// implementation fails here, by name (the cpu device is what every
    /// machine trains on, so it implements every entry).
    #[test]
    fn every_declared_entry_has_a_cpu_implementation() {
        let missing: Vec<String> = yamata_kernels::FAMILIES
            .iter()
            .flat_map(|f| f.entries)
            .filter(|decl| {
                !IMPLEMENTED.iter().any(|(_, d)| d.family() == decl.family() && d.name == decl.name)
            })
            .map(|decl| format!("{}::{}", decl.family(), decl.name))
            .collect();
        assert!(missing.is_empty(), "no cpu implementation of {}", missing.join(", "));
    }

    /// Each declaration has one implementation, and `Entry::decl` is its row.
    #[test]
    fn each_implementation_has_its_own_declaration() {
        for (i, (entry, decl)) in IMPLEMENTED.iter().enumerate() {
            assert_eq!(*entry as usize, i, "{entry:?} is out of order in IMPLEMENTED");
            assert!(std::ptr::eq(entry.decl(), decl));
            let twins = IMPLEMENTED.iter().filter(|(_, d)| (d.family(), d.name) == (decl.family(), decl.name)).count();
            assert_eq!(twins, 1, "{}::{} has {twins} implementations", decl.family(), decl.name);
        }
    }
}
