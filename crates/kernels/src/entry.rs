//! Entry points as types: what one WGSL entry point binds, declared once.
//!
//! Each entry point of `kernels/*.wgsl` is one binding struct (its storage
//! buffers as named, typed fields; see [`crate::array`]) that implements
//! [`EntryPoint`] (family, name, parameter block, binding list) and
//! [`Bindings`] (the buffers of one dispatch, in binding order). The
//! `kernel_family!` macro writes all of it from a declaration of a few
//! lines per entry, so an entry's name exists only there.
//!
//! A [`TypedKernel<E>`] is a built kernel that only takes `E`'s binding
//! struct and `E::Params`: the buffers are bound by name, never by
//! position, and its build checks the reflected interface against the
//! declaration ([`EntryDecl::check`]).

use std::fmt;
use std::marker::PhantomData;

use yamata_compute::kernelgen::{BindingKind, EntryInterface};
use yamata_compute::{Buffer, Device, Kernel, KernelSource, Recording, Result, Specialization};

use crate::layout::{Layout, WgslType};

/// How a storage binding is accessed (`var<storage, read>` or `read_write`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    Read,
    ReadWrite,
}

impl Access {
    /// The reflected kind this access is declared as.
    pub fn kind(self) -> BindingKind {
        match self {
            Access::Read => BindingKind::StorageRead,
            Access::ReadWrite => BindingKind::StorageReadWrite,
        }
    }
}

/// One declared storage binding.
#[derive(Clone, Copy, Debug)]
pub struct BindingDecl {
    /// The WGSL variable's name (and the binding struct's field).
    pub name: &'static str,
    pub access: Access,
    /// `size_of` the host element type: the WGSL array stride.
    pub element_bytes: usize,
    /// The host element type's layout, for the reflection test.
    pub element: fn() -> Layout,
}

/// Everything declared about one entry point, as a value (for tables and checks).
#[derive(Clone, Copy, Debug)]
pub struct EntryDecl {
    pub source: KernelSource,
    pub name: &'static str,
    /// Storage bindings in binding order.
    pub bindings: &'static [BindingDecl],
    /// `size_of` the parameter block (0: the entry has none).
    pub params_bytes: usize,
    pub params: fn() -> Layout,
}

/// How a reflected interface differs from its declaration.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InterfaceMismatch {
    pub family: &'static str,
    pub entry: &'static str,
    /// One line per difference, each naming the binding it is about.
    pub problems: Vec<String>,
}

impl fmt::Display for InterfaceMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}::{} differs from its declaration: {}", self.family, self.entry, self.problems.join("; "))
    }
}

impl std::error::Error for InterfaceMismatch {}

impl EntryDecl {
    /// The family's name (the `.wgsl` file stem).
    pub fn family(&self) -> &'static str {
        self.source.family
    }

    /// Check `iface` (the entry point reflected by kernelgen) against this
    /// declaration: the same storage bindings in binding order, each with
    /// the same name, access and element stride (the size, for a fixed-size
    /// binding), and a parameter block of `size_of::<Params>()` bytes.
    pub fn check(&self, iface: &EntryInterface) -> std::result::Result<(), InterfaceMismatch> {
        let mut problems = Vec::new();
        let storage: Vec<_> = iface.storage_bindings().collect();
        for (index, (declared, reflected)) in self.bindings.iter().zip(&storage).enumerate() {
            let at = format!("binding {index} (@binding({}))", reflected.binding);
            if declared.name != reflected.name {
                problems.push(format!("{at} is `{}` in the WGSL, declared as `{}`", reflected.name, declared.name));
                continue;
            }
            if declared.access.kind() != reflected.kind {
                problems.push(format!(
                    "`{}` is {:?} in the WGSL, declared {:?}",
                    declared.name, reflected.kind, declared.access
                ));
            }
            let stride = reflected.runtime_array_stride.map_or(reflected.min_size, u64::from);
            if stride != declared.element_bytes as u64 {
                problems.push(format!(
                    "`{}` has {stride}-byte elements in the WGSL, declared {}",
                    declared.name, declared.element_bytes
                ));
            }
        }
        for missing in storage.iter().skip(self.bindings.len()) {
            problems.push(format!("`{}` (@binding({})) is not declared", missing.name, missing.binding));
        }
        for extra in self.bindings.iter().skip(storage.len()) {
            problems.push(format!("`{}` is declared but the entry point does not bind it", extra.name));
        }
        if iface.uniform_size() != self.params_bytes as u64 {
            let name = iface.uniform().map_or("(none)", |u| u.name.as_str());
            problems.push(format!(
                "parameter block `{name}` is {} bytes in the WGSL, declared {}",
                iface.uniform_size(),
                self.params_bytes
            ));
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(InterfaceMismatch { family: self.family(), entry: self.name, problems })
        }
    }
}

/// One entry point of a kernel family: implemented (by [`kernel_family!`])
/// for its binding struct with the `'static` lifetime.
pub trait EntryPoint: Sized + 'static {
    /// The family (`.wgsl` file) the entry point is in.
    const FAMILY: KernelSource;
    /// The WGSL function name: the only place it is written on the host.
    const NAME: &'static str;
    /// The `#[repr(C)]` twin of its `var<uniform>` struct (`()` for none).
    type Params: WgslType;
    /// Its storage bindings, in binding order.
    const BINDINGS: &'static [BindingDecl];

    /// The declaration as a value.
    const DECL: EntryDecl = EntryDecl {
        source: Self::FAMILY,
        name: Self::NAME,
        bindings: Self::BINDINGS,
        params_bytes: std::mem::size_of::<Self::Params>(),
        params: <Self::Params as WgslType>::layout,
    };

    /// Build the entry point for `device` with the given override values,
    /// and check its reflected interface against the declaration.
    fn kernel(device: &dyn Device, spec: &Specialization) -> Result<TypedKernel<Self>> {
        TypedKernel::new(device.kernel(&Self::FAMILY, Self::NAME, spec)?)
    }
}

/// The buffers of one dispatch of `Self::Entry`.
pub trait Bindings<'a> {
    type Entry: EntryPoint;
    /// The buffers in binding order.
    fn buffers(&self) -> Vec<&'a Buffer>;
}

/// A built entry point that only dispatches with its own binding struct.
pub struct TypedKernel<E> {
    kernel: Kernel,
    entry: PhantomData<fn() -> E>,
}

impl<E> Clone for TypedKernel<E> {
    fn clone(&self) -> Self {
        Self { kernel: self.kernel.clone(), entry: PhantomData }
    }
}

impl<E> fmt::Debug for TypedKernel<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("TypedKernel").field(&self.kernel).finish()
    }
}

impl<E: EntryPoint> TypedKernel<E> {
    /// `kernel` as entry point `E`, if it is `E` (family and name) and its
    /// reflected interface matches `E`'s declaration.
    pub fn new(kernel: Kernel) -> Result<Self> {
        let iface = kernel.interface();
        let problems = if (iface.family.as_str(), iface.entry.as_str()) != (E::FAMILY.family, E::NAME) {
            vec![format!("the kernel is `{}`", kernel.name())]
        } else {
            E::DECL.check(iface).err().map_or_else(Vec::new, |m| m.problems)
        };
        if !problems.is_empty() {
            return Err(yamata_compute::kernelgen::Error::Interface {
                family: E::FAMILY.family.into(),
                entry: E::NAME.into(),
                message: format!("not the declared entry point: {}", problems.join("; ")),
            }
            .into());
        }
        Ok(Self { kernel, entry: PhantomData })
    }

    /// The untyped kernel (interface, workgroup size).
    pub fn kernel(&self) -> &Kernel {
        &self.kernel
    }

    pub fn workgroup_size(&self) -> [u32; 3] {
        self.kernel.workgroup_size()
    }

    /// Record a dispatch over an explicit grid of workgroups.
    pub fn dispatch<'a, B: Bindings<'a, Entry = E>>(
        &'a self,
        rec: &mut Recording<'a>,
        bindings: &B,
        params: &E::Params,
        groups: [u32; 3],
    ) {
        rec.dispatch(&self.kernel, &bindings.buffers(), params, groups);
    }

    /// Record a grid-stride dispatch over `items` work items (as many
    /// workgroups as cover them, capped at the device's limit).
    pub fn dispatch_items<'a, B: Bindings<'a, Entry = E>>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        bindings: &B,
        params: &E::Params,
        items: u64,
    ) {
        rec.dispatch_items(device, &self.kernel, &bindings.buffers(), params, items);
    }
}

/// `read` / `read_write` in a declaration, as an [`Access`].
macro_rules! access {
    (read) => {
        $crate::entry::Access::Read
    };
    (read_write) => {
        $crate::entry::Access::ReadWrite
    };
}
pub(crate) use access;

/// Declare a kernel family's entry points. For each entry point: its binding
/// struct (the name), the WGSL function name, the parameter block type and
/// the storage bindings in binding order, each `wgsl_name: access
/// element_type`. Entry points with the same bindings (a kernel and its
/// naive baseline) are written together, `Forward = "forward", ForwardNaive
/// = "forward_naive"; ...`, and `ForwardNaive: From<Forward>`:
///
/// ```text
/// kernel_family! {
///     family: PRIMITIVES;
///     /// `y[i] = a * x[i] + y[i]`
///     Axpy = "axpy"; params AxpyParams; {
///         axpy_x: read f32,
///         axpy_y: read_write f32,
///     }
/// }
/// ```
///
/// writes `pub use ...::PRIMITIVES as SOURCE`, `pub struct Axpy<'a> {
/// pub axpy_x: &'a dyn ArrayOf<f32>, pub axpy_y: &'a dyn ArrayOf<f32> }`
/// with its [`EntryPoint`] and [`Bindings`] impls, and `pub const ENTRIES`:
/// every declared entry of the family.
macro_rules! kernel_family {
    (
        family: $family:ident;
        $(
            $(#[$meta:meta])*
            $($name:ident = $entry:literal),+ ; params $params:ty ; $fields:tt
        )*
    ) => {
        /// The family's WGSL source.
        pub use yamata_kernelgen::families::$family as SOURCE;

        $(
            $crate::entry::kernel_family!(@group [$(#[$meta])*] $($name = $entry),+ ; $params ; $fields);
        )*

        /// Every declared entry point of the family.
        pub const ENTRIES: &[$crate::entry::EntryDecl] =
            &[$($(<$name<'static> as $crate::entry::EntryPoint>::DECL),+),*];
    };
    // Entry points with the same signature: one binding struct each, and
    // the first one's converts into the others' (a host wrapper that picks
    // a variant at run time fills in one struct).
    (@group $metas:tt $first:ident = $first_entry:literal $(, $name:ident = $entry:literal)* ; $params:ty ; $fields:tt) => {
        $crate::entry::kernel_family!(@entry $metas $first = $first_entry; $params; $fields);
        $(
            $crate::entry::kernel_family!(@entry $metas $name = $entry; $params; $fields);
            $crate::entry::kernel_family!(@same_bindings $first => $name $fields);
        )*
    };
    (@same_bindings $from:ident => $to:ident { $($field:ident : $access:ident $ty:ty),* $(,)? }) => {
        impl<'a> From<$from<'a>> for $to<'a> {
            fn from(b: $from<'a>) -> Self {
                Self { $($field: b.$field),* }
            }
        }
    };
    (@entry [$(#[$meta:meta])*] $name:ident = $entry:literal; $params:ty;
        { $($field:ident : $access:ident $ty:ty),* $(,)? }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy)]
        pub struct $name<'a> {
            $(pub $field: &'a dyn $crate::array::ArrayOf<$ty>),*
        }

        impl $crate::entry::EntryPoint for $name<'static> {
            const FAMILY: yamata_compute::KernelSource = SOURCE;
            const NAME: &'static str = $entry;
            type Params = $params;
            const BINDINGS: &'static [$crate::entry::BindingDecl] = &[$($crate::entry::BindingDecl {
                name: stringify!($field),
                access: $crate::entry::access!($access),
                element_bytes: std::mem::size_of::<$ty>(),
                element: <$ty as $crate::layout::WgslType>::layout,
            }),*];
        }

        impl<'a> $crate::entry::Bindings<'a> for $name<'a> {
            type Entry = $name<'static>;
            fn buffers(&self) -> Vec<&'a yamata_compute::Buffer> {
                vec![$(self.$field.buffer()),*]
            }
        }
    };
}
pub(crate) use kernel_family;

#[cfg(test)]
mod tests {
    use yamata_compute::{Command, TypedBuffer};

    use super::*;
    use crate::primitives::{Axpy, AxpyParams, Fill};
    use crate::ArrayView;

    // The cpu device: real kernels and buffers of a device that needs no
    // driver. It links its own copy of this crate (a dev-dependency cycle),
    // so only the compute API's types cross over; the typed kernels here are
    // built from its untyped `Kernel`s.
    fn device() -> impl Device {
        yamata_backend_cpu::device()
    }

    /// The built kernel of entry point `E`, untyped.
    fn kernel_of<E: EntryPoint>(device: &dyn Device) -> Kernel {
        let kernel = device.kernel(&E::FAMILY, E::NAME, &Specialization::new());
        kernel.unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn a_kernel_is_only_typed_as_its_own_entry_point() {
        let d = device();
        assert!(TypedKernel::<Axpy<'static>>::new(kernel_of::<Axpy>(&d)).is_ok());
        let err = TypedKernel::<Axpy<'static>>::new(kernel_of::<Fill>(&d)).map(|_| ()).unwrap_err().to_string();
        assert!(err.contains("primitives::fill") && err.contains("axpy"), "{err}");
        assert!(TypedKernel::<Fill<'static>>::new(kernel_of::<Fill>(&d)).is_ok());
    }

    #[test]
    fn entry_points_with_the_same_bindings_convert() {
        use crate::mlp::{Forward, ForwardNaive};
        let d = device();
        let buffers: Vec<_> = (0..4).map(|_| d.alloc(64).unwrap_or_else(|e| panic!("{e}"))).collect();
        let view = |i: usize| ArrayView::<f32>::assume(&buffers[i]);
        let fused = Forward { fw_input: view(0), fw_weights: ArrayView::<u32>::assume(&buffers[1]), fw_output: view(2), fw_record: view(3) };
        let naive = ForwardNaive::from(fused);
        let same = naive.buffers().iter().zip(&buffers).all(|(a, b)| a.same(b));
        assert!(same && <ForwardNaive as EntryPoint>::NAME == "forward_naive");
    }

    #[test]
    fn a_dispatch_binds_the_named_buffers_in_binding_order() {
        let d = device();
        let x = TypedBuffer::<f32>::zeroed(&d, 16).unwrap_or_else(|e| panic!("{e}"));
        let y = TypedBuffer::<f32>::zeroed(&d, 16).unwrap_or_else(|e| panic!("{e}"));
        let axpy = Axpy::kernel(&d, &Specialization::new()).unwrap_or_else(|e| panic!("{e}"));
        let mut rec = Recording::new();
        // Written in the other order than the WGSL binds them.
        let bindings = Axpy { axpy_y: &y, axpy_x: &x };
        let params = AxpyParams { n: 16, a: 2.0 };
        axpy.dispatch(&mut rec, &bindings, &params, [1, 1, 1]);
        let commands = rec.commands();
        let [Command::Dispatch { buffers, params: bytes, groups, .. }] = commands.as_slice() else {
            panic!("{} commands", commands.len());
        };
        assert!(buffers.len() == 2 && buffers[0].same(x.buffer()) && buffers[1].same(y.buffer()));
        assert_eq!((*bytes, *groups), (bytemuck::bytes_of(&params), [1, 1, 1]));
    }
}
