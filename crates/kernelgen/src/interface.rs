//! What a host needs to know about one kernel entry point to launch it on any
//! backend: its workgroup size and its bindings, reflected from naga's IR.
//!
//! Binding convention (every kernel in `kernels/` follows it, and
//! [`reflect`](crate::module::CompiledFamily::interface) checks it):
//! - everything lives in `@group(0)`;
//! - storage buffers are the buffers a dispatch supplies, in binding order;
//! - at most one `var<uniform>` holds the small per-dispatch parameters, given
//!   to a dispatch as raw bytes (a `#[repr(C)]` struct of 4-byte fields on the host).

/// How a binding is accessed by the kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BindingKind {
    /// `var<storage, read>`.
    StorageRead,
    /// `var<storage, read_write>`.
    StorageReadWrite,
    /// `var<uniform>`: the dispatch's parameter block.
    Uniform,
}

/// One resource binding of an entry point.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Binding {
    /// `@binding(N)` in `@group(0)`.
    pub binding: u32,
    /// The variable's name in the WGSL source.
    pub name: String,
    pub kind: BindingKind,
    /// Smallest valid size in bytes (the fixed part of the type; one element
    /// for a runtime-sized array). Zero-length buffers are never bound.
    pub min_size: u64,
    /// For a runtime-sized array: the array stride, so a buffer's size must
    /// be a multiple of it and `arrayLength` is `size / stride`. `None` for
    /// fixed-size types.
    pub runtime_array_stride: Option<u32>,
    /// The element type contains atomics.
    pub atomic: bool,
}

/// Everything needed to build a pipeline and validate a launch of one entry point.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EntryInterface {
    /// Kernel family (the `.wgsl` file's stem).
    pub family: String,
    /// Entry point name.
    pub entry: String,
    /// `@workgroup_size`, with overrides applied.
    pub workgroup_size: [u32; 3],
    /// Bindings the entry point uses, sorted by binding index.
    pub bindings: Vec<Binding>,
    /// Bytes of `var<workgroup>` memory the entry point uses.
    pub workgroup_memory_bytes: u64,
    /// The entry point (or a function it calls) does an `atomicAdd` on an `atomic<f32>`.
    pub uses_float_atomics: bool,
}

impl EntryInterface {
    /// The storage bindings, in the order a dispatch supplies buffers.
    pub fn storage_bindings(&self) -> impl Iterator<Item = &Binding> {
        self.bindings.iter().filter(|b| b.kind != BindingKind::Uniform)
    }

    /// The parameter block, if the entry point has one.
    pub fn uniform(&self) -> Option<&Binding> {
        self.bindings.iter().find(|b| b.kind == BindingKind::Uniform)
    }

    /// Size in bytes of the parameter block (0 without one).
    pub fn uniform_size(&self) -> u64 {
        self.uniform().map_or(0, |b| b.min_size)
    }

    /// Invocations per workgroup.
    pub fn invocations(&self) -> u32 {
        self.workgroup_size.iter().product()
    }
}

/// One argument of a generated OpenCL C `__kernel`, in order.
///
/// The OpenCL C writer turns every binding into an argument (storage buffers
/// as `__global` pointers, the uniform block as a by-value struct) and then
/// appends one `uint` element count per runtime-sized storage array, which is
/// how WGSL's `arrayLength` is answered on OpenCL.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OpenClArg {
    /// A `__global` buffer for `@binding(binding)`.
    Buffer { binding: u32 },
    /// The uniform block for `@binding(binding)`, passed by value (`size` bytes).
    Uniform { binding: u32, size: u64 },
    /// Element count of the runtime-sized array at `@binding(binding)`:
    /// buffer size / `stride`.
    ArrayLength { binding: u32, stride: u32 },
}
