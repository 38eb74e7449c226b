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
//!
//! Under the API, two layers, as wgpu-core over wgpu-hal:
//! - [`hal`]: the thin `unsafe` trait a backend implements with its raw API
//!   objects, its safety contract written on it;
//! - [`core`]: [`CoreDevice`], the [`Device`] of any hal device, doing once
//!   what the contract promises the backend (validation, device ownership,
//!   the kernel cache, timestamp reports).
//!
//! [`testing`] (feature `testing`) is the device-contract test suite every
//! backend instantiates with [`device_contract_tests!`].

pub mod buffer;
pub mod ci;
pub mod core;
pub mod device;
pub mod error;
pub mod hal;
pub mod launch;
pub mod profile;
pub mod recording;
#[cfg(feature = "testing")]
pub mod testing;

pub use buffer::{Buffer, TypedBuffer};
pub use device::{
    BackendKind, Capabilities, Command, Device, DeviceInfo, DeviceType, Kernel, SubmitOptions,
    SubmitReport,
};
pub use error::{Error, Result};
pub use hal::{FloatAtomics, FloatAtomicsPolicy};
pub use crate::core::traffic::Traffic;
pub use crate::core::CoreDevice;
pub use launch::groups_for;
pub use recording::Recording;
pub use yamata_kernelgen as kernelgen;
pub use yamata_kernelgen::{EntryInterface, KernelSource, Specialization};
