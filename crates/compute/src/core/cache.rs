//! The kernel cache of one device: built kernels by (family, WGSL text,
//! specialization, entry point), and what their entry points share (the
//! backend's module) by (family, WGSL text, specialization).
//!
//! The WGSL text is part of the key so two sources under one family name
//! (a test's hand-made kernel, say) never collide; override values are
//! compared by their bits (`f64` is not `Eq`).

use std::collections::HashMap;

use yamata_kernelgen::{KernelSource, Specialization};

use crate::Kernel;

/// A family specialised one way.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub(crate) struct ModuleKey {
    family: &'static str,
    wgsl: &'static str,
    spec: Vec<(String, u64)>,
}

impl ModuleKey {
    pub(crate) fn new(source: &KernelSource, spec: &Specialization) -> Self {
        Self {
            family: source.family,
            wgsl: source.wgsl,
            spec: spec.iter().map(|(k, v)| (k.clone(), v.to_bits())).collect(),
        }
    }
}

/// One entry point of a family specialised one way.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub(crate) struct KernelKey {
    pub(crate) module: ModuleKey,
    entry: String,
}

impl KernelKey {
    pub(crate) fn new(source: &KernelSource, entry: &str, spec: &Specialization) -> Self {
        Self { module: ModuleKey::new(source, spec), entry: entry.to_string() }
    }
}

/// Built kernels and modules. Modules are kept for as long as the device:
/// a later entry point of the same family and specialisation reuses them.
pub(crate) struct KernelCache<M> {
    pub(crate) kernels: HashMap<KernelKey, Kernel>,
    pub(crate) modules: HashMap<ModuleKey, M>,
}

impl<M> Default for KernelCache<M> {
    fn default() -> Self {
        Self { kernels: HashMap::new(), modules: HashMap::new() }
    }
}
