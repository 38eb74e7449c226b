use std::any::Any;
use std::marker::PhantomData;
use std::sync::Arc;

use crate::core::DeviceId;
use crate::{Device, Error, Result};

/// A backend's raw buffer behind a [`Buffer`], as the core wraps it. Private
/// to this crate: only [`crate::core::CoreDevice`] makes buffers (stamped
/// with its id) and unwraps them, so every buffer a launch binds has passed
/// the core's ownership check.
pub(crate) trait BufferHandle: Any + Send + Sync + std::fmt::Debug {
    fn as_any(&self) -> &dyn Any;
}

/// An untyped device allocation of `size` bytes (a multiple of 4).
#[derive(Clone, Debug)]
pub struct Buffer {
    handle: Arc<dyn BufferHandle>,
    size: u64,
    /// The core device that made it.
    owner: DeviceId,
}

impl Buffer {
    /// A buffer made by the core device `owner`.
    pub(crate) fn owned(owner: DeviceId, handle: Arc<dyn BufferHandle>, size: u64) -> Self {
        Self { handle, size, owner }
    }
    pub(crate) fn owner(&self) -> DeviceId {
        self.owner
    }
    pub(crate) fn handle(&self) -> &dyn BufferHandle {
        &*self.handle
    }
    pub fn size(&self) -> u64 {
        self.size
    }
    /// Check that `[offset, offset + len)` lies in the buffer and is 4-byte aligned.
    pub fn check_range(&self, offset: u64, len: u64) -> Result<()> {
        let end = offset.checked_add(len);
        if end.is_none_or(|e| e > self.size) {
            return Err(Error::BufferRange(format!(
                "bytes {offset}..{} of a {}-byte buffer",
                offset.saturating_add(len),
                self.size
            )));
        }
        if !offset.is_multiple_of(4) || !len.is_multiple_of(4) {
            return Err(Error::BufferRange(format!(
                "offset {offset} and length {len} must be multiples of 4"
            )));
        }
        Ok(())
    }
    /// Same allocation (identity, not contents).
    pub fn same(&self, other: &Buffer) -> bool {
        Arc::ptr_eq(&self.handle, &other.handle)
    }
}

/// A [`Buffer`] holding `len` values of `T`.
#[derive(Debug)]
pub struct TypedBuffer<T: bytemuck::Pod> {
    buffer: Buffer,
    len: usize,
    _t: PhantomData<T>,
}

impl<T: bytemuck::Pod> Clone for TypedBuffer<T> {
    fn clone(&self) -> Self {
        Self { buffer: self.buffer.clone(), len: self.len, _t: PhantomData }
    }
}

impl<T: bytemuck::Pod> TypedBuffer<T> {
    fn bytes_for(len: usize) -> Result<u64> {
        let elem = std::mem::size_of::<T>();
        if !elem.is_multiple_of(4) {
            return Err(Error::BufferRange(format!(
                "element size {elem} is not a multiple of 4 bytes"
            )));
        }
        // Zero-length buffers cannot be bound on every API: keep at least one element.
        Ok((len.max(1) * elem) as u64)
    }

    /// Allocate `len` elements (contents unspecified).
    pub fn new(device: &dyn Device, len: usize) -> Result<Self> {
        let buffer = device.alloc(Self::bytes_for(len)?)?;
        Ok(Self { buffer, len, _t: PhantomData })
    }

    /// Allocate `len` elements followed by `spare` more that reads, writes
    /// and [`Self::len`] leave out (contents unspecified): room for a kernel
    /// that reads the buffer in wider units than `T`.
    pub fn with_spare(device: &dyn Device, len: usize, spare: usize) -> Result<Self> {
        let buffer = device.alloc(Self::bytes_for(len + spare)?)?;
        Ok(Self { buffer, len, _t: PhantomData })
    }

    /// Allocate and upload.
    pub fn from_slice(device: &dyn Device, data: &[T]) -> Result<Self> {
        let b = Self::new(device, data.len())?;
        if !data.is_empty() {
            device.write(&b.buffer, 0, bytemuck::cast_slice(data))?;
        }
        Ok(b)
    }

    /// Allocate `len` zeroed elements.
    pub fn zeroed(device: &dyn Device, len: usize) -> Result<Self> {
        Self::zeroed_with_spare(device, len, 0)
    }

    /// [`Self::with_spare`], every byte zeroed (the spare elements too).
    pub fn zeroed_with_spare(device: &dyn Device, len: usize, spare: usize) -> Result<Self> {
        let b = Self::with_spare(device, len, spare)?;
        device.submit(
            &[crate::Command::Fill { buffer: &b.buffer, offset: 0, size: b.buffer.size(), value: 0 }],
            crate::SubmitOptions::default(),
        )?;
        Ok(b)
    }

    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn buffer(&self) -> &Buffer {
        &self.buffer
    }

    /// Overwrite the contents from `data` (which must have `len` elements).
    pub fn write(&self, device: &dyn Device, data: &[T]) -> Result<()> {
        if data.len() != self.len {
            return Err(Error::BufferRange(format!(
                "writing {} elements into a buffer of {}",
                data.len(),
                self.len
            )));
        }
        if data.is_empty() {
            return Ok(());
        }
        device.write(&self.buffer, 0, bytemuck::cast_slice(data))
    }

    /// Download all elements.
    pub fn read(&self, device: &dyn Device) -> Result<Vec<T>> {
        let mut out = vec![T::zeroed(); self.len];
        if !out.is_empty() {
            device.read(&self.buffer, 0, bytemuck::cast_slice_mut(&mut out))?;
        }
        Ok(out)
    }
}
