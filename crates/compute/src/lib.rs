//! `compute`: the device API every backend implements and every kernel user
//! speaks. No backend name appears outside its own crate and the selection
//! code in the `yamata` facade.
//!
//! The model:
//! - a [`Device`] is one adapter of one backend, with [`DeviceInfo`];
//! - [`Buffer`]s are untyped device allocations (sizes checked on every
//!   access); [`TypedBuffer`] adds an element type on top;
//! - a [`Kernel`] is one entry point of a `kernelgen` family, specialized and
//!   built for the device, carrying its reflected [`EntryInterface`];
//! - work is a list of [`Command`]s recorded into one submission
//!   ([`Device::submit`]), which runs them in order (each sees the previous
//!   one's writes) and returns when the device is done, with per-command
//!   device times when asked and supported.

pub mod buffer;
pub mod device;
pub mod error;
pub mod launch;
pub mod ops;
pub mod recording;

pub use buffer::{Buffer, BufferHandle, TypedBuffer};
pub use device::{
    BackendKind, Capabilities, Command, Device, DeviceInfo, DeviceType, Kernel, KernelHandle,
    SubmitOptions, SubmitReport,
};
pub use error::{Error, Result};
pub use launch::{groups_for, validate_command};
pub use recording::Recording;
pub use yamata_kernelgen as kernelgen;
pub use yamata_kernelgen::{EntryInterface, KernelSource, Specialization};
