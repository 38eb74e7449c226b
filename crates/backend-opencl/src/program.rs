//! Building an [`OpenClProgram`] (OpenCL C from kernelgen, or written by
//! hand in tests) for one device, and making launchable kernels of it.

use std::ffi::CString;
use std::sync::{Arc, Mutex};

use cl3::error_codes::{
    CL_BUILD_PROGRAM_FAILURE, CL_COMPILER_NOT_AVAILABLE, CL_INVALID_BUILD_OPTIONS,
};
use cl3::kernel::{
    CL_KERNEL_COMPILE_WORK_GROUP_SIZE, CL_KERNEL_NUM_ARGS, CL_KERNEL_WORK_GROUP_SIZE,
};
use cl3::program::CL_PROGRAM_BUILD_LOG;
use cl3::types::cl_device_id;
use yamata_compute::{Error, Result};
use yamata_kernelgen::{EntryInterface, OpenClArg, OpenClKernel, OpenClProgram};

use crate::error::{cl_error, code_name, ClResultExt};
use crate::objects::{ContextObject, KernelObject, ProgramObject};
use crate::query::{sizes, string, unsigned};

/// What [`Error::Compile`] names as the target.
const TARGET: &str = "OpenCL C 1.2";

/// Build options: the language version the writer emits, and nothing that
/// relaxes IEEE behaviour (no -cl-fast-relaxed-math, -cl-mad-enable, ...):
/// results must match the other backends and the reference.
const BUILD_OPTIONS: &std::ffi::CStr = c"-cl-std=CL1.2";

/// A `cl_device_id`. Root device ids are plain handles (not reference
/// counted), valid while the platform is loaded, and usable from any thread.
#[derive(Clone, Copy, Debug)]
pub(crate) struct DeviceId(pub(crate) cl_device_id);
// SAFETY: see above.
unsafe impl Send for DeviceId {}
unsafe impl Sync for DeviceId {}

/// A program built for one device: every `__kernel` of one OpenCL C source.
#[derive(Debug)]
pub struct BuiltProgram {
    /// For messages: the kernel family (or a test's name).
    name: String,
    device_name: String,
    device: DeviceId,
    /// Kernels and buffers must come from the same context.
    pub(crate) context: Arc<ContextObject>,
    program: ProgramObject,
    source: String,
    kernels: Vec<OpenClKernel>,
}

impl BuiltProgram {
    pub(crate) fn build(
        context: &Arc<ContextObject>,
        device: DeviceId,
        device_name: &str,
        name: &str,
        program: &OpenClProgram,
    ) -> Result<Arc<Self>> {
        let raw =
            cl3::program::create_program_with_source(context.raw(), &[program.source.as_str()])
                .cl("clCreateProgramWithSource")?;
        let built = ProgramObject::from_raw(raw);
        let status = cl3::program::build_program(
            built.raw(),
            &[device.0],
            BUILD_OPTIONS,
            None,
            std::ptr::null_mut(),
        );
        let log = cl3::program::get_program_build_data(built.raw(), device.0, CL_PROGRAM_BUILD_LOG)
            .map(|bytes| string(&bytes));
        if let Err(code) = status {
            if !matches!(
                code,
                CL_BUILD_PROGRAM_FAILURE | CL_INVALID_BUILD_OPTIONS | CL_COMPILER_NOT_AVAILABLE
            ) {
                return Err(cl_error("clBuildProgram", code));
            }
            let log = match log {
                Ok(log) if !log.is_empty() => format!("{}\n{log}", code_name(code)),
                _ => format!("clBuildProgram failed: {} (no build log)", code_name(code)),
            };
            return Err(Error::Compile {
                device: device_name.into(),
                kernel: name.into(),
                target: TARGET.into(),
                generated: program.source.clone(),
                log,
            });
        }
        if let Ok(log) = log.as_deref() {
            if !log.is_empty() {
                tracing::debug!("OpenCL build log for `{name}` on {device_name}:\n{log}");
            }
        }
        Ok(Arc::new(Self {
            name: name.into(),
            device_name: device_name.into(),
            device,
            context: Arc::clone(context),
            program: built,
            source: program.source.clone(),
            kernels: program.kernels.clone(),
        }))
    }

    /// The OpenCL C source this program was built from.
    pub fn source(&self) -> &str {
        &self.source
    }

    fn mismatch(&self, kernel: &str, why: String) -> Error {
        Error::Compile {
            device: self.device_name.clone(),
            kernel: kernel.into(),
            target: TARGET.into(),
            generated: self.source.clone(),
            log: format!("the generated kernel does not match its interface: {why}"),
        }
    }

    /// The `__kernel` for `interface.entry`, checked against the interface
    /// (arguments, workgroup size) so a writer/interface disagreement is an
    /// error here rather than wrong results later.
    pub(crate) fn kernel(self: &Arc<Self>, interface: &EntryInterface) -> Result<OpenClKernelHandle> {
        let full_name = format!("{}::{}", self.name, interface.entry);
        let declared = self
            .kernels
            .iter()
            .find(|k| k.entry == interface.entry)
            .ok_or_else(|| {
                self.mismatch(
                    &full_name,
                    format!("the program has no `__kernel` `{}`", interface.entry),
                )
            })?;
        let args = plan_arguments(interface, &declared.args)
            .map_err(|why| self.mismatch(&full_name, why))?;

        let c_name = CString::new(declared.function.as_str())
            .map_err(|_| self.mismatch(&full_name, "entry name contains NUL".into()))?;
        let kernel = KernelObject::from_raw(
            cl3::kernel::create_kernel(self.program.raw(), &c_name).cl("clCreateKernel")?,
        );

        let num_args = unsigned(
            "CL_KERNEL_NUM_ARGS",
            &cl3::kernel::get_kernel_data(kernel.raw(), CL_KERNEL_NUM_ARGS)
                .cl("clGetKernelInfo")?,
        )?;
        if num_args != args.len() as u64 {
            return Err(self.mismatch(
                &full_name,
                format!(
                    "the `__kernel` takes {num_args} arguments, its argument list names {}",
                    args.len()
                ),
            ));
        }
        let work_group_info = |param, what| {
            cl3::kernel::get_kernel_work_group_data(kernel.raw(), self.device.0, param)
                .cl(&format!("clGetKernelWorkGroupInfo({what})"))
        };
        // reqd_work_group_size, if the source declares one ([0, 0, 0] if not).
        let compiled = sizes(
            "CL_KERNEL_COMPILE_WORK_GROUP_SIZE",
            &work_group_info(
                CL_KERNEL_COMPILE_WORK_GROUP_SIZE,
                "CL_KERNEL_COMPILE_WORK_GROUP_SIZE",
            )?,
        )?;
        let wanted: Vec<u64> = interface
            .workgroup_size
            .iter()
            .map(|&v| u64::from(v))
            .collect();
        if compiled.iter().any(|&v| v != 0) && compiled != wanted {
            return Err(self.mismatch(
                &full_name,
                format!("reqd_work_group_size is {compiled:?}, the interface says {wanted:?}"),
            ));
        }
        // A kernel's own limit can be below the device's (registers, local memory).
        let limit = unsigned(
            "CL_KERNEL_WORK_GROUP_SIZE",
            &work_group_info(CL_KERNEL_WORK_GROUP_SIZE, "CL_KERNEL_WORK_GROUP_SIZE")?,
        )?;
        if u64::from(interface.invocations()) > limit {
            return Err(Error::Unsupported {
                device: self.device_name.clone(),
                kernel: full_name,
                feature: format!(
                    "{} invocations per workgroup (this kernel's limit on the device is {limit})",
                    interface.invocations()
                ),
            });
        }

        Ok(OpenClKernelHandle {
            kernel: Mutex::new(kernel),
            args,
            _program: Arc::clone(self),
        })
    }
}

/// Where one `__kernel` argument's value comes from at dispatch time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum ArgSource {
    /// The dispatch's buffer number `index` (storage-binding order).
    Buffer { index: usize },
    /// The dispatch's parameter bytes, by value.
    Params,
    /// `buffers[index].size() / stride`, as a `cl_uint`.
    ArrayLength { index: usize, stride: u32 },
}

/// Map the writer's argument list onto the dispatch's buffers and params.
fn plan_arguments(
    interface: &EntryInterface,
    args: &[OpenClArg],
) -> std::result::Result<Vec<ArgSource>, String> {
    let storage_index = |binding: u32| {
        interface
            .storage_bindings()
            .position(|b| b.binding == binding)
            .ok_or_else(|| {
                format!("@binding({binding}) is not a storage binding of the entry point")
            })
    };
    args.iter()
        .map(|arg| match *arg {
            OpenClArg::Buffer { binding } => Ok(ArgSource::Buffer { index: storage_index(binding)? }),
            OpenClArg::Uniform { binding, size } => match interface.uniform() {
                Some(u) if u.binding == binding && u.min_size == size => Ok(ArgSource::Params),
                Some(u) => Err(format!(
                    "uniform argument @binding({binding}) of {size} bytes; the interface's is @binding({}) of {} bytes",
                    u.binding, u.min_size
                )),
                None => Err(format!("uniform argument @binding({binding}) but the entry point has no uniform")),
            },
            OpenClArg::ArrayLength { binding, stride } => {
                let index = storage_index(binding)?;
                let declared = interface.storage_bindings().nth(index).and_then(|b| b.runtime_array_stride);
                if declared != Some(stride) {
                    return Err(format!(
                        "array length of @binding({binding}) with stride {stride}; the interface's stride is {declared:?}"
                    ));
                }
                if stride == 0 {
                    return Err(format!("array length of @binding({binding}) with stride 0"));
                }
                Ok(ArgSource::ArrayLength { index, stride })
            }
        })
        .collect()
}

/// This backend's kernel object behind a `yamata_compute::Kernel`.
#[derive(Debug)]
pub struct OpenClKernelHandle {
    /// The kernel holds its argument values: set and enqueue under this lock.
    pub(crate) kernel: Mutex<KernelObject>,
    pub(crate) args: Vec<ArgSource>,
    /// Keeps the program (and its context) alive as long as the kernel.
    _program: Arc<BuiltProgram>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use yamata_kernelgen::{Binding, BindingKind};

    fn binding(binding: u32, kind: BindingKind, min_size: u64, stride: Option<u32>) -> Binding {
        Binding {
            binding,
            name: format!("b{binding}"),
            kind,
            min_size,
            runtime_array_stride: stride,
            atomic: false,
        }
    }

    fn interface() -> EntryInterface {
        EntryInterface {
            family: "t".into(),
            entry: "e".into(),
            workgroup_size: [64, 1, 1],
            bindings: vec![
                binding(0, BindingKind::StorageRead, 4, Some(4)),
                binding(1, BindingKind::Uniform, 8, None),
                binding(3, BindingKind::StorageReadWrite, 16, Some(16)),
            ],
            workgroup_memory_bytes: 0,
            uses_float_atomics: false,
        }
    }

    #[test]
    fn arguments_map_to_storage_order() {
        let plan = plan_arguments(
            &interface(),
            &[
                OpenClArg::Buffer { binding: 3 },
                OpenClArg::Buffer { binding: 0 },
                OpenClArg::Uniform {
                    binding: 1,
                    size: 8,
                },
                OpenClArg::ArrayLength {
                    binding: 3,
                    stride: 16,
                },
            ],
        );
        assert_eq!(
            plan,
            Ok(vec![
                ArgSource::Buffer { index: 1 },
                ArgSource::Buffer { index: 0 },
                ArgSource::Params,
                ArgSource::ArrayLength {
                    index: 1,
                    stride: 16
                },
            ])
        );
    }

    #[test]
    fn disagreements_are_refused() {
        let i = interface();
        assert!(plan_arguments(&i, &[OpenClArg::Buffer { binding: 1 }]).is_err());
        assert!(plan_arguments(&i, &[OpenClArg::Buffer { binding: 7 }]).is_err());
        assert!(plan_arguments(
            &i,
            &[OpenClArg::Uniform {
                binding: 1,
                size: 4
            }]
        )
        .is_err());
        assert!(plan_arguments(
            &i,
            &[OpenClArg::ArrayLength {
                binding: 0,
                stride: 8
            }]
        )
        .is_err());
    }
}
