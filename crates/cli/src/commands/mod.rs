pub mod conformance;
pub mod devices;
pub mod kernels;
