//! Kernels: one compute pipeline per (family, entry, specialization), one
//! shader module per (family, specialization); the core caches both.
//!
//! kernelgen parses, validates and specializes the family and reflects the
//! entry's interface; wgpu gets the original WGSL with the specialization
//! as pipeline constants, and an explicit bind group layout built from that
//! interface (so the layout is the one every backend launches against, not
//! wgpu's guess from the shader). The core has checked the interface against
//! the device's limits, which matters here: wgpu 30 checks workgroup sizes
//! only before overrides are applied, and never checks workgroup memory.

use yamata_compute::kernelgen::CompiledFamily;
use yamata_compute::{Error, Result};
use yamata_kernelgen::{BindingKind, EntryInterface};

use crate::device::WgpuHal;
use crate::errors::{describe, ErrorScope};

/// What the compiler is called in `Error::Compile`.
const TARGET: &str = "WGSL (wgpu)";

/// One family's shader module, and the pipeline constants its pipelines
/// take: the specialization for the WGSL as written, none for the lowered
/// WGSL (written from the specialized module).
pub struct WgpuModule {
    pub(crate) shader: wgpu::ShaderModule,
    pub(crate) constants: Vec<(String, f64)>,
    /// The WGSL the module was made from, for compile errors.
    pub(crate) wgsl: String,
}

/// The wgpu objects behind a `yamata_compute::Kernel`.
#[derive(Debug)]
pub struct WgpuKernel {
    pub(crate) pipeline: wgpu::ComputePipeline,
    pub(crate) layout: wgpu::BindGroupLayout,
}

impl WgpuHal {
    fn compile_error(&self, wgsl: &str, kernel: String, log: String) -> Error {
        Error::Compile { device: self.info.name.clone(), kernel, target: TARGET.into(), generated: wgsl.to_string(), log }
    }

    /// The family's shader module. Errors are the compiler log.
    pub(crate) fn shader_module(&self, family: &CompiledFamily) -> Result<WgpuModule> {
        let scope = ErrorScope::push(&self.device);
        let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(family.family()),
            source: wgpu::ShaderSource::Wgsl(family.wgsl().into()),
        });
        match scope.pop() {
            None => Ok(WgpuModule {
                shader: module,
                constants: family.wgsl_constants().into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
                wgsl: family.wgsl().to_string(),
            }),
            Some(e) => Err(self.compile_error(
                family.wgsl(),
                family.family().to_string(),
                format!("creating the shader module: {}", describe(&e)),
            )),
        }
    }

    /// The bind group layout and compute pipeline of one entry point.
    pub(crate) fn pipeline(
        &self,
        module: &WgpuModule,
        _family: &CompiledFamily,
        interface: &EntryInterface,
    ) -> Result<WgpuKernel> {
        let name = format!("{}::{}", interface.family, interface.entry);
        let scope = ErrorScope::push(&self.device);
        let layout = self
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(&name),
                entries: &layout_entries(interface),
            });
        let pipeline_layout = self
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(&name),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let constants: Vec<(&str, f64)> = module.constants.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&name),
                layout: Some(&pipeline_layout),
                module: &module.shader,
                entry_point: Some(&interface.entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    // Every kernel writes workgroup memory before reading it;
                    // zeroing it costs up to 4x on some drivers (naga's
                    // polyfill made one kernel 324 ms instead of 82 ms).
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
        if let Some(e) = scope.pop() {
            return Err(self.compile_error(
                &module.wgsl,
                name,
                format!("building the bind group layout and compute pipeline: {}", describe(&e)),
            ));
        }
        Ok(WgpuKernel { pipeline, layout })
    }
}

/// The bind group layout of an entry point, from its reflected interface.
fn layout_entries(interface: &EntryInterface) -> Vec<wgpu::BindGroupLayoutEntry> {
    interface
        .bindings
        .iter()
        .map(|b| wgpu::BindGroupLayoutEntry {
            binding: b.binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: match b.kind {
                    BindingKind::StorageRead => {
                        wgpu::BufferBindingType::Storage { read_only: true }
                    }
                    BindingKind::StorageReadWrite => {
                        wgpu::BufferBindingType::Storage { read_only: false }
                    }
                    BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                },
                has_dynamic_offset: false,
                min_binding_size: wgpu::BufferSize::new(b.min_size),
            },
            count: None,
        })
        .collect()
}
