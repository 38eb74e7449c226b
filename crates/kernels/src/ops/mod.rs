//! Host-side wrappers of the generic kernels (fill, axpy, sum, exclusive
//! scan): functions that record the dispatches a whole operation needs into a [`Recording`](yamata_compute::Recording).
//! They speak only the device API, so they run on every backend, and build
//! their kernels as the typed entry points of [`crate::primitives`],
//! [`crate::reduce`] and [`crate::scan`].

pub mod primitives;
pub mod reduce;
pub mod scan;
