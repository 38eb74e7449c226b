//! Host types that stand for WGSL types, and a description of their memory
//! layout that the reflection test compares with the WGSL declaration.
//!
//! Every element type of a binding and every parameter block implements
//! [`WgslType`]: the scalars and arrays here, and the `#[repr(C)]` structs
//! through `wgsl_struct!`. A [`Layout`] records what a
//! kernel sees of the type: 4-byte scalars by kind, arrays by length and
//! stride, structs by field name and byte offset.

use bytemuck::Pod;

/// The 4-byte scalar kinds kernels use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scalar {
    U32,
    I32,
    F32,
}

impl Scalar {
    /// The WGSL spelling, for messages.
    pub fn wgsl(self) -> &'static str {
        match self {
            Scalar::U32 => "u32",
            Scalar::I32 => "i32",
            Scalar::F32 => "f32",
        }
    }
}

/// One field of a host struct.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    /// Byte offset in the struct (`core::mem::offset_of!`).
    pub offset: usize,
    pub layout: Layout,
}

/// What a kernel sees of a host type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Layout {
    /// `()`: an entry point without a parameter block.
    Empty,
    Scalar(Scalar),
    /// `[T; len]`; `stride` is `size_of::<T>()`.
    Array { element: Box<Layout>, len: usize, stride: usize },
    /// A `#[repr(C)]` struct: its name (the WGSL struct's), size and fields in order.
    Struct { name: &'static str, size: usize, fields: Vec<Field> },
}

impl Layout {
    /// Size in bytes.
    pub fn size(&self) -> usize {
        match self {
            Layout::Empty => 0,
            Layout::Scalar(_) => 4,
            Layout::Array { len, stride, .. } => len * stride,
            Layout::Struct { size, .. } => *size,
        }
    }
}

/// A host type with a WGSL twin: plain old data whose bytes a kernel reads
/// as that WGSL type.
pub trait WgslType: Pod {
    fn layout() -> Layout;
}

macro_rules! scalar {
    ($($rust:ty => $kind:ident),*) => {
        $(impl WgslType for $rust {
            fn layout() -> Layout {
                Layout::Scalar(Scalar::$kind)
            }
        })*
    };
}

scalar!(u32 => U32, i32 => I32, f32 => F32);

impl<T: WgslType, const N: usize> WgslType for [T; N]
where
    [T; N]: Pod,
{
    fn layout() -> Layout {
        Layout::Array { element: Box::new(T::layout()), len: N, stride: std::mem::size_of::<T>() }
    }
}

impl WgslType for () {
    fn layout() -> Layout {
        Layout::Empty
    }
}

/// Declare `#[repr(C)]` host twins of WGSL structs: the struct with
/// `Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable` (plus any
/// `#[derive]` given) and its [`WgslType`] layout, from one declaration.
/// The struct's name and field names are the WGSL ones; a field `x: [T; N]`
/// stands for WGSL members `x0 .. x{N-1}` of type `T` (so `pad: [u32; 3]`
/// covers `pad0, pad1, pad2`).
macro_rules! wgsl_struct {
    ($(
        $(#[$meta:meta])*
        pub struct $name:ident {
            $($(#[$field_meta:meta])* pub $field:ident : $ty:ty),* $(,)?
        }
    )*) => {$(
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct $name {
            $($(#[$field_meta])* pub $field: $ty),*
        }

        impl $crate::layout::WgslType for $name {
            fn layout() -> $crate::layout::Layout {
                $crate::layout::Layout::Struct {
                    name: stringify!($name),
                    size: std::mem::size_of::<$name>(),
                    fields: vec![$($crate::layout::Field {
                        name: stringify!($field),
                        offset: std::mem::offset_of!($name, $field),
                        layout: <$ty as $crate::layout::WgslType>::layout(),
                    }),*],
                }
            }
        }
    )*};
}
pub(crate) use wgsl_struct;

#[cfg(test)]
mod tests {
    use super::*;

    wgsl_struct! {
        pub struct Pair {
            pub a: u32,
            pub b: [f32; 3],
        }
    }

    #[test]
    fn a_struct_describes_its_fields_at_their_offsets() {
        let Layout::Struct { name, size, fields } = Pair::layout() else {
            panic!("not a struct: {:?}", Pair::layout());
        };
        assert_eq!((name, size), ("Pair", 16));
        assert_eq!(fields.iter().map(|f| (f.name, f.offset)).collect::<Vec<_>>(), [("a", 0), ("b", 4)]);
        assert_eq!(
            fields[1].layout,
            Layout::Array { element: Box::new(Layout::Scalar(Scalar::F32)), len: 3, stride: 4 }
        );
        assert_eq!(fields[1].layout.size(), 12);
    }
}
