pub mod bench;
pub mod conformance;
pub mod devices;
pub mod export;
pub mod kernels;
pub mod train;
pub mod render;
pub mod demo;
