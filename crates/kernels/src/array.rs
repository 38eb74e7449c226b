//! Typed buffer slots: the fields of a binding struct.
//!
//! A binding of WGSL type `array<T>` is a field `&'a dyn ArrayOf<T>`. A
//! [`TypedBuffer<T>`] is an `ArrayOf<T>` and nothing else, so a buffer of
//! another element type in that slot does not compile. Where a kernel reads
//! a buffer as another type on purpose (the loss reads the compositor's
//! 8-float `RayResult` rows as `f32` with a row stride), the caller says so
//! with [`ArrayView::reinterpret`].

use std::marker::PhantomData;

use bytemuck::{Pod, TransparentWrapper};
use yamata_compute::{Buffer, Error, Result, TypedBuffer};

/// A device buffer seen as a WGSL `array<T>`.
pub trait ArrayOf<T: Pod> {
    fn buffer(&self) -> &Buffer;
}

impl<T: Pod> ArrayOf<T> for TypedBuffer<T> {
    fn buffer(&self) -> &Buffer {
        TypedBuffer::buffer(self)
    }
}

/// A [`Buffer`] whose bytes the caller declares to be `T`s: borrowed from
/// the buffer itself, so it lives as long as the buffer does (a recording
/// may hold it after the function that made it returns).
#[derive(TransparentWrapper)]
#[repr(transparent)]
#[transparent(Buffer)]
pub struct ArrayView<T> {
    buffer: Buffer,
    element: PhantomData<fn() -> T>,
}

impl<T: Pod> ArrayView<T> {
    /// The buffer of `typed`, read as `T`s: its size must be a whole number of them.
    pub fn reinterpret<U: Pod>(typed: &TypedBuffer<U>) -> Result<&ArrayView<T>> {
        let bytes = typed.buffer().size();
        let element = std::mem::size_of::<T>() as u64;
        if element == 0 || !bytes.is_multiple_of(element) {
            return Err(Error::BufferRange(format!(
                "a {bytes}-byte buffer of {} is not a whole number of {element}-byte {}",
                std::any::type_name::<U>(),
                std::any::type_name::<T>()
            )));
        }
        Ok(Self::wrap_ref(typed.buffer()))
    }

    /// An untyped buffer the caller knows to hold `T`s (launch validation
    /// still checks the size against the element stride).
    pub fn assume(buffer: &Buffer) -> &ArrayView<T> {
        Self::wrap_ref(buffer)
    }

    /// Elements of `T` the buffer holds.
    pub fn len(&self) -> usize {
        (self.buffer.size() / std::mem::size_of::<T>().max(1) as u64) as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl<T: Pod> ArrayOf<T> for ArrayView<T> {
    fn buffer(&self) -> &Buffer {
        &self.buffer
    }
}
