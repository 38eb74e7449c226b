//! Device identity: every [`CoreDevice`](super::CoreDevice) gets a number
//! at creation and stamps it into each [`crate::Buffer`] and
//! [`crate::Kernel`] it makes, so "is this object mine?" is one comparison
//! in the core, for every backend, instead of a downcast-and-compare in each.

use std::any::Any;
use std::fmt;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::buffer::BufferHandle;
use crate::device::KernelHandle;

/// Which core device made an object. Never reused within a process.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct DeviceId(u64);

impl DeviceId {
    pub(crate) fn fresh() -> Self {
        static NEXT: AtomicU64 = AtomicU64::new(1);
        Self(NEXT.fetch_add(1, Ordering::Relaxed))
    }
}

/// A backend's raw buffer or kernel inside a [`crate::Buffer`] /
/// [`crate::Kernel`]; only the core unwraps it.
pub(crate) struct Raw<T>(pub T);

impl<T: fmt::Debug> fmt::Debug for Raw<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl<T: Send + Sync + fmt::Debug + 'static> BufferHandle for Raw<T> {
    fn as_any(&self) -> &dyn Any {
        self
    }
}

impl<T: Send + Sync + fmt::Debug + 'static> KernelHandle for Raw<T> {
    fn as_any(&self) -> &dyn Any {
        self
    }
}
