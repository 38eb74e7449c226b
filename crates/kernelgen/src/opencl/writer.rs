//! The naga IR -> OpenCL C 1.2 writer.
//!
//! Translation rules (the "why" of every non-obvious choice):
//!
//! - **Resources.** WGSL's resources are module-scope globals; OpenCL C only
//!   has kernel arguments. Each `__kernel` takes its bindings in binding order
//!   (storage buffers as `__global` pointers, the uniform block by value),
//!   then one `uint NAME_len` per runtime-sized array (WGSL's `arrayLength`).
//!   Helper functions receive every global they use (directly or through
//!   callees) as extra trailing parameters, as naga's MSL back end does.
//! - **Workgroup memory.** OpenCL 1.2 `__local` variables must be declared at
//!   kernel scope, so every `var<workgroup>` is declared at the top of each
//!   kernel that uses it and handed to helpers as a `__local` pointer (the
//!   same hoisting Metal needs for threadgroup memory). Like the SPIR-V path
//!   it is not zero-initialised: kernels write it before reading it.
//! - **Places and values.** Pointer-typed IR expressions are never
//!   materialised as C pointers; they are written as C lvalues ("places":
//!   `buf[i]`, `(*wg)[j]`, `local.x`). `Load` reads a place, `Store` assigns it.
//! - **Evaluation order.** Every `Load`, every named `let` and every
//!   expression used more than once is baked into a `const` temporary at its
//!   `Emit`, so reads happen exactly where the IR says; single-use pure
//!   expressions are inlined.
//! - **Loops.** `loop { body continuing { c } break if b }` becomes
//!   `bool init = true; while (true) { if (!init) { c; if (b) break; } init = false; body }`
//!   so `continue` in the body runs the continuing block, as in WGSL.
//! - **Atomics.** 32-bit integer atomics map to OpenCL 1.2's `atomic_*`
//!   built-ins. `atomicAdd` on `atomic<f32>` has no 1.2 built-in: it is a
//!   compare-exchange loop on the value's u32 bits (`yamata_atomic_add_f32_*`).
//! - **Layout.** Host-shared structs must have the same byte layout as WGSL's:
//!   padding is inserted where WGSL places a member later than C would, and a
//!   struct WGSL packs tighter than C can (a scalar in a `vec3`'s fourth slot,
//!   since OpenCL's `float3` is 16 bytes) is an error, never wrong code.
//! - **Numerics.** WGSL `round` is round-half-to-even (`rint`), `fract(x)` is
//!   `x - floor(x)`, float -> int conversion saturates (`convert_T_sat_rtz`),
//!   `inverseSqrt` is `rsqrt`.
//! - **Lane structs.** A struct of 8 or 16 `f32`s (the wide MLP's `Rows16`)
//!   is a `float8` / `float16`, and a value built lane by lane from one
//!   expression is that expression on whole vectors, so that a CPU driver
//!   runs it in its widest vector registers ([`lanes`]).
//!
//! Anything else is refused with [`Error::OpenClUnsupported`] naming the
//! construct and its source line.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::sync::LazyLock;

use naga::proc::{CaseInsensitiveKeywordSet, KeywordSet, NameKey, Namer, TypeResolution};
use naga::valid::FunctionInfo;
use naga::{
    AddressSpace, ArraySize, Expression, Function, GlobalVariable, Handle, Literal, MathFunction,
    Module, ScalarKind, Statement, StorageAccess, Type, TypeInner,
};

mod lanes;

use super::{OpenClKernel, OpenClProgram};
use crate::interface::OpenClArg;
use crate::{CompiledFamily, Error, Result};

/// Identifiers the generated code must not use: C and OpenCL C keywords,
/// OpenCL types and the built-in functions the writer emits.
static RESERVED: LazyLock<KeywordSet> = LazyLock::new(|| {
    let mut set = KeywordSet::default();
    set.extend([
        // C99
        "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
        "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
        "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch",
        "typedef", "union", "unsigned", "void", "volatile", "while", "_Bool", "_Complex",
        "_Imaginary", "bool", "true", "false",
        // OpenCL C qualifiers and types
        "__global", "global", "__local", "local", "__constant", "constant", "__private",
        "private", "__kernel", "kernel", "__read_only", "read_only", "__write_only",
        "write_only", "__read_write", "read_write", "uniform", "pipe", "half", "uchar", "ushort",
        "uint", "ulong", "size_t", "ptrdiff_t", "intptr_t", "uintptr_t", "image2d_t",
        "image3d_t", "sampler_t", "event_t", "quad", "complex", "imaginary",
        "float2", "float3", "float4", "float8", "float16", "int2", "int3", "int4", "int8",
        "int16", "uint2", "uint3", "uint4", "uint8", "uint16", "half2", "half3", "half4",
        "double2", "double3", "double4", "NULL", "INFINITY", "NAN", "MAXFLOAT",
        // built-ins the writer calls
        "get_global_id", "get_local_id", "get_group_id", "get_num_groups", "get_local_size",
        "get_global_size", "barrier", "mem_fence", "atomic_add", "atomic_sub", "atomic_xchg",
        "atomic_cmpxchg", "atomic_min", "atomic_max", "atomic_and", "atomic_or", "atomic_xor",
        "as_float", "as_uint", "as_int", "fabs", "abs", "fmin", "fmax", "min", "max", "clamp",
        "exp", "exp2", "log", "log2", "pow", "sqrt", "rsqrt", "floor", "ceil", "rint", "trunc",
        "fma", "mix", "step", "smoothstep", "sign", "dot", "cross", "length", "distance",
        "normalize", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh",
        "tanh", "asinh", "acosh", "atanh", "radians", "degrees", "isnan", "isinf", "popcount",
        "clz", "ldexp", "fmod", "select", "main",
    ]);
    set
});

/// Names the writer makes up itself start with these, so they never collide.
const RESERVED_PREFIXES: &[&str] = &["_e", "yamata_", "loop_init"];

pub(super) fn write(family: &CompiledFamily) -> Result<OpenClProgram> {
    let module = family.module();
    let mut names = naga::FastHashMap::default();
    let mut namer = Namer::default();
    namer.reset(
        module,
        &RESERVED,
        KeywordSet::empty(),
        CaseInsensitiveKeywordSet::empty(),
        RESERVED_PREFIXES,
        &mut names,
    );
    let lane_structs = lanes::lane_structs(module);
    let mut w = Writer { family, module, names, namer, lane_structs, out: String::new() };
    w.write_module()
}

/// How a global variable is seen from inside a function.
#[derive(Clone, Copy, PartialEq, Eq)]
enum GlobalRepr {
    /// `__global T* name`, indexed directly: `name[i]`.
    RuntimeArray,
    /// `__global T* name` / `__local T* name` / `T* name`: place is `(*name)`.
    Pointer,
    /// The uniform block, by value: place is `name`.
    ByValue,
}

/// Which function is being written.
#[derive(Clone, Copy)]
enum Origin {
    Function(Handle<Function>),
    EntryPoint(usize),
}

struct Writer<'a> {
    family: &'a CompiledFamily,
    module: &'a Module,
    names: naga::FastHashMap<NameKey, String>,
    namer: Namer,
    /// Structs written as `float8` / `float16`, with their lane counts
    /// ([`lanes`]).
    lane_structs: HashMap<Handle<Type>, u32>,
    out: String,
}

/// Per-function state.
struct FnCtx<'a> {
    origin: Origin,
    function: &'a Function,
    info: &'a FunctionInfo,
    /// Name of the function, for error messages.
    display_name: String,
    /// Expressions baked into a temporary, with the temporary's name.
    baked: HashMap<Handle<Expression>, String>,
    /// Baked expressions visible in each open C scope.
    scopes: Vec<Vec<Handle<Expression>>>,
    indent: usize,
    loop_counter: usize,
}

impl FnCtx<'_> {
    fn in_scope(&self, h: Handle<Expression>) -> bool {
        self.scopes.iter().any(|s| s.contains(&h))
    }
    fn pad(&self) -> String {
        "    ".repeat(self.indent)
    }
}

impl<'a> Writer<'a> {
    fn unsupported(&self, function: &str, span: naga::Span, construct: impl Into<String>) -> Error {
        Error::OpenClUnsupported {
            family: self.family.family().to_string(),
            function: function.to_string(),
            at: self.family.line_of(span),
            construct: construct.into(),
        }
    }

    fn write_module(&mut self) -> Result<OpenClProgram> {
        let module = self.module;
        let spec = self.family.specialization();
        let imports: String =
            self.family.imports().iter().map(|m| format!(", kernels/{m}.wgsl")).collect();
        let _ = writeln!(
            self.out,
            "// Generated by yamata-kernelgen from kernels/{}.wgsl{imports}: do not edit.\n// OpenCL C 1.2.{}",
            self.family.family(),
            if spec.is_empty() {
                String::new()
            } else {
                format!(
                    " Specialization: {}.",
                    spec.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(", ")
                )
            }
        );
        self.out.push('\n');

        self.write_types()?;
        self.write_constants()?;
        let spaces = self.float_atomic_spaces();
        self.write_float_atomic_helpers(&spaces);
        self.write_half_helpers();

        // Prototypes first, so helper order never matters.
        let mut bodies = Vec::new();
        for (handle, function) in module.functions.iter() {
            let sig = self.function_signature(handle, function)?;
            let _ = writeln!(self.out, "{sig};");
            bodies.push((handle, sig));
        }
        if !bodies.is_empty() {
            self.out.push('\n');
        }
        for (handle, sig) in bodies {
            let function = &module.functions[handle];
            let info = &self.family.info()[handle];
            let _ = writeln!(self.out, "{sig} {{");
            let mut ctx = FnCtx {
                origin: Origin::Function(handle),
                function,
                info,
                display_name: function.name.clone().unwrap_or_default(),
                baked: HashMap::new(),
                scopes: vec![Vec::new()],
                indent: 1,
                loop_counter: 0,
            };
            self.write_locals(&mut ctx)?;
            self.write_block(&mut ctx, &function.body)?;
            self.out.push_str("}\n\n");
        }

        let mut kernels = Vec::new();
        for (index, ep) in module.entry_points.iter().enumerate() {
            if ep.stage != naga::ShaderStage::Compute {
                continue;
            }
            kernels.push(self.write_entry_point(index)?);
        }
        Ok(OpenClProgram { source: std::mem::take(&mut self.out), kernels })
    }

    // ---------------------------------------------------------------- types

    /// Address spaces (`"__global"`, `"__local"`) holding `atomic<f32>` variables.
    fn float_atomic_spaces(&self) -> Vec<&'static str> {
        let mut spaces = Vec::new();
        for (_, var) in self.module.global_variables.iter() {
            if !self.type_has_float_atomic(var.ty) {
                continue;
            }
            let space = match var.space {
                AddressSpace::WorkGroup => "__local",
                _ => "__global",
            };
            if !spaces.contains(&space) {
                spaces.push(space);
            }
        }
        spaces
    }

    fn type_has_float_atomic(&self, ty: Handle<Type>) -> bool {
        match self.module.types[ty].inner {
            TypeInner::Atomic(s) => s.kind == ScalarKind::Float,
            TypeInner::Array { base, .. } => self.type_has_float_atomic(base),
            TypeInner::Struct { ref members, .. } => members.iter().any(|m| self.type_has_float_atomic(m.ty)),
            _ => false,
        }
    }

    fn write_float_atomic_helpers(&mut self, spaces: &[&str]) {
        for &space in spaces {
            let short = &space[2..];
            let _ = write!(
                self.out,
                "// atomicAdd on f32: OpenCL 1.2 has no float atomics, so retry a\n\
                 // compare-exchange on the u32 bits until no other invocation intervened.\n\
                 float yamata_atomic_add_f32_{short}(volatile {space} float* p, float v) {{\n\
                 \x20   volatile {space} uint* bits = (volatile {space} uint*)p;\n\
                 \x20   uint expected = *bits;\n\
                 \x20   uint seen;\n\
                 \x20   for (;;) {{\n\
                 \x20       seen = atomic_cmpxchg(bits, expected, as_uint(as_float(expected) + v));\n\
                 \x20       if (seen == expected) break;\n\
                 \x20       expected = seen;\n\
                 \x20   }}\n\
                 \x20   return as_float(seen);\n\
                 }}\n\n"
            );
        }
    }

    /// Whether any function or entry point calls `fun`.
    fn uses_math(&self, fun: MathFunction) -> bool {
        let calls = |f: &Function| f.expressions.iter().any(|(_, e)| matches!(e, Expression::Math { fun: g, .. } if *g == fun));
        self.module.functions.iter().any(|(_, f)| calls(f)) || self.module.entry_points.iter().any(|ep| calls(&ep.function))
    }

    /// WGSL's `pack2x16float` / `unpack2x16float` (written only where
    /// used): two IEEE binary16 values in a `uint`, the first in the low 16
    /// bits. `vstore_half_rte` / `vload_half` are core OpenCL 1.2 (no
    /// `cl_khr_fp16`) and convert as IEEE does, to nearest even.
    fn write_half_helpers(&mut self) {
        if self.uses_math(MathFunction::Pack2x16float) {
            self.out.push_str(
                "// pack2x16float: v.x to the low 16 bits, v.y to the high, as binary16.\n\
                 uint yamata_pack2x16float(float2 v) {\n\
                 \x20   ushort h[2];\n\
                 \x20   vstore_half_rte(v.x, 0, (__private half*)h);\n\
                 \x20   vstore_half_rte(v.y, 1, (__private half*)h);\n\
                 \x20   return (uint)h[0] | ((uint)h[1] << 16);\n\
                 }\n\n",
            );
        }
        if self.uses_math(MathFunction::Unpack2x16float) {
            self.out.push_str(
                "// unpack2x16float: the low 16 bits to .x, the high to .y, widened exactly.\n\
                 float2 yamata_unpack2x16float(uint v) {\n\
                 \x20   ushort h[2];\n\
                 \x20   h[0] = (ushort)(v & 0xffffu);\n\
                 \x20   h[1] = (ushort)(v >> 16);\n\
                 \x20   return (float2)(vload_half(0, (const __private half*)h), vload_half(1, (const __private half*)h));\n\
                 }\n\n",
            );
        }
    }

    fn scalar_name(&self, scalar: naga::Scalar, function: &str) -> Result<&'static str> {
        Ok(match (scalar.kind, scalar.width) {
            (ScalarKind::Float, 4) => "float",
            (ScalarKind::Sint, 4) => "int",
            (ScalarKind::Uint, 4) => "uint",
            (ScalarKind::Bool, _) => "bool",
            _ => {
                return Err(self.unsupported(
                    function,
                    naga::Span::UNDEFINED,
                    format!("scalar type {:?}{} (only 32-bit scalars and bool)", scalar.kind, scalar.width * 8),
                ))
            }
        })
    }

    /// C spelling of a non-array, non-pointer type.
    fn type_name(&self, ty: Handle<Type>) -> Result<String> {
        let inner = &self.module.types[ty].inner;
        self.inner_type_name(inner, Some(ty))
    }

    fn inner_type_name(&self, inner: &TypeInner, handle: Option<Handle<Type>>) -> Result<String> {
        Ok(match *inner {
            TypeInner::Scalar(s) => self.scalar_name(s, "")?.to_string(),
            TypeInner::Atomic(s) => self.scalar_name(s, "")?.to_string(),
            TypeInner::Vector { size, scalar } => {
                if scalar.kind == ScalarKind::Bool {
                    return Err(self.unsupported("", naga::Span::UNDEFINED, "vector of bool"));
                }
                format!("{}{}", self.scalar_name(scalar, "")?, size as u8)
            }
            TypeInner::Struct { .. } => match handle {
                Some(h) => self.names[&NameKey::Type(h)].clone(),
                None => return Err(self.unsupported("", naga::Span::UNDEFINED, "anonymous struct")),
            },
            ref other => {
                return Err(self.unsupported(
                    "",
                    naga::Span::UNDEFINED,
                    format!("type {other:?} in this position"),
                ))
            }
        })
    }

    /// A C declaration of `declarator` with type `ty` (arrays nest C-style:
    /// `array<array<f32,2>,3>` -> `float x[3][2]`).
    fn declaration(&self, ty: Handle<Type>, declarator: &str) -> Result<String> {
        match self.module.types[ty].inner {
            TypeInner::Array { base, size, .. } => {
                let n = match size.resolve(self.module.to_ctx()) {
                    Ok(naga::proc::IndexableLength::Known(n)) => n,
                    _ => {
                        return Err(self.unsupported(
                            "",
                            naga::Span::UNDEFINED,
                            format!("runtime-sized array in a declaration of `{declarator}`"),
                        ))
                    }
                };
                self.declaration(base, &format!("{declarator}[{n}]"))
            }
            _ => Ok(format!("{} {declarator}", self.type_name(ty)?)),
        }
    }

    /// (size, alignment) of a type under OpenCL C's rules, for layout checks.
    fn c_layout(&self, ty: Handle<Type>) -> (u32, u32) {
        match self.module.types[ty].inner {
            TypeInner::Scalar(s) | TypeInner::Atomic(s) => (u32::from(s.width), u32::from(s.width)),
            TypeInner::Vector { size, scalar } => {
                // OpenCL: 3-component vectors take the size and alignment of 4.
                let n = match size as u32 {
                    3 => 4,
                    n => n,
                };
                let b = n * u32::from(scalar.width);
                (b, b)
            }
            TypeInner::Array { base, size, .. } => {
                let (s, a) = self.c_layout(base);
                let n = match size.resolve(self.module.to_ctx()) {
                    Ok(naga::proc::IndexableLength::Known(n)) => n,
                    _ => 1,
                };
                (s * n, a)
            }
            TypeInner::Struct { ref members, .. } => {
                let mut off = 0u32;
                let mut align = 1u32;
                for m in members {
                    let (s, a) = self.c_layout(m.ty);
                    off = off.next_multiple_of(a) + s;
                    align = align.max(a);
                }
                (off.next_multiple_of(align), align)
            }
            _ => (0, 1),
        }
    }

    fn write_types(&mut self) -> Result<()> {
        let module = self.module;
        for (handle, ty) in module.types.iter() {
            match ty.inner {
                TypeInner::Struct { .. } if self.lanes_of(handle).is_some() => {
                    let name = &self.names[&NameKey::Type(handle)];
                    let n = self.lanes_of(handle).unwrap_or_default();
                    let _ = writeln!(
                        self.out,
                        "// {n} f32 lanes as one vector (member i is component s{{i}}), 4-byte aligned like the struct.\n\
                         typedef float{n} __attribute__((aligned(4))) {name};\n"
                    );
                }
                TypeInner::Struct { ref members, span } => {
                    let name = self.names[&NameKey::Type(handle)].clone();
                    let mut body = String::new();
                    let mut c_off = 0u32;
                    let mut align = 1u32;
                    let mut pads = 0;
                    for (i, m) in members.iter().enumerate() {
                        let (size, a) = self.c_layout(m.ty);
                        let natural = c_off.next_multiple_of(a);
                        let member_name = self.names[&NameKey::StructMember(handle, i as u32)].clone();
                        if m.offset < natural {
                            return Err(self.unsupported(
                                "",
                                naga::Span::UNDEFINED,
                                format!(
                                    "layout of struct `{name}`: member `{member_name}` is at byte {} in WGSL but cannot \
                                     come before byte {natural} in OpenCL C (a vec3 is 16 bytes there); \
                                     use a vec4 or reorder the members",
                                    m.offset
                                ),
                            ));
                        }
                        if m.offset > natural {
                            let _ = writeln!(body, "    uchar _pad{pads}[{}];", m.offset - natural);
                            pads += 1;
                        }
                        self.check_array_strides(m.ty, &name)?;
                        let decl = self.declaration(m.ty, &member_name)?;
                        let _ = writeln!(body, "    {decl};");
                        c_off = m.offset + size;
                        align = align.max(a);
                    }
                    let c_size = c_off.next_multiple_of(align);
                    if span > c_size {
                        let _ = writeln!(body, "    uchar _pad{pads}[{}];", span - c_size);
                    } else if span < c_size {
                        return Err(self.unsupported(
                            "",
                            naga::Span::UNDEFINED,
                            format!("layout of struct `{name}`: {span} bytes in WGSL, {c_size} in OpenCL C"),
                        ));
                    }
                    let _ = writeln!(self.out, "typedef struct {{\n{body}}} {name};\n");
                }
                TypeInner::Array { .. } => self.check_array_strides(handle, "an array")?,
                _ => {}
            }
        }
        Ok(())
    }

    /// WGSL array strides must equal the C element size (they differ for
    /// e.g. `array<vec3<f32>, N>` only in uniform buffers, which WGSL forbids).
    fn check_array_strides(&self, ty: Handle<Type>, what: &str) -> Result<()> {
        if let TypeInner::Array { base, stride, .. } = self.module.types[ty].inner {
            let (size, align) = self.c_layout(base);
            let c_stride = size.next_multiple_of(align);
            if stride != c_stride {
                return Err(self.unsupported(
                    "",
                    naga::Span::UNDEFINED,
                    format!("array stride {stride} in {what} (OpenCL C would use {c_stride})"),
                ));
            }
            self.check_array_strides(base, what)?;
        }
        Ok(())
    }

    fn write_constants(&mut self) -> Result<()> {
        let module = self.module;
        let mut any = false;
        for (handle, c) in module.constants.iter() {
            if self.module.types[c.ty].inner.is_abstract(&module.types) {
                continue; // abstract constants are folded into their uses
            }
            let name = self.names[&NameKey::Constant(handle)].clone();
            let decl = self.declaration(c.ty, &name)?;
            let value = self.const_expression(c.init, &module.global_expressions, true)?;
            let _ = writeln!(self.out, "__constant {decl} = {value};");
            any = true;
        }
        if any {
            self.out.push('\n');
        }
        Ok(())
    }

    /// A constant expression (module constants and local initialisers).
    /// `braces`: write aggregates as `{...}` initialisers rather than
    /// compound literals (needed for arrays, which C cannot use as values).
    fn const_expression(
        &self,
        h: Handle<Expression>,
        arena: &naga::Arena<Expression>,
        braces: bool,
    ) -> Result<String> {
        Ok(match arena[h] {
            Expression::Literal(lit) => self.literal(lit)?,
            Expression::Constant(c) => self.names[&NameKey::Constant(c)].clone(),
            Expression::ZeroValue(ty) => self.zero_value(ty, braces)?,
            Expression::Splat { size, value } => {
                let ty = self.const_type_name(arena, value, Some(size))?;
                format!("({ty})({})", self.const_expression(value, arena, false)?)
            }
            Expression::Compose { ty, ref components } => {
                let parts = components
                    .iter()
                    .map(|&c| self.const_expression(c, arena, braces))
                    .collect::<Result<Vec<_>>>()?
                    .join(", ");
                match self.module.types[ty].inner {
                    TypeInner::Vector { .. } => format!("({})({parts})", self.type_name(ty)?),
                    TypeInner::Struct { .. } if self.lanes_of(ty).is_some() => {
                        format!("(({})({parts}))", self.type_name(ty)?)
                    }
                    TypeInner::Array { .. } if braces => format!("{{{parts}}}"),
                    TypeInner::Struct { .. } if braces => format!("{{{parts}}}"),
                    TypeInner::Struct { .. } => format!("(({}){{{parts}}})", self.type_name(ty)?),
                    _ => {
                        return Err(self.unsupported("", arena.get_span(h), "array value outside an initialiser"))
                    }
                }
            }
            ref other => {
                return Err(self.unsupported("", arena.get_span(h), format!("constant expression {other:?}")))
            }
        })
    }

    fn const_type_name(
        &self,
        arena: &naga::Arena<Expression>,
        value: Handle<Expression>,
        size: Option<naga::VectorSize>,
    ) -> Result<String> {
        let scalar = match arena[value] {
            Expression::Literal(lit) => lit.scalar(),
            _ => return Err(self.unsupported("", arena.get_span(value), "splat of a non-literal constant")),
        };
        let base = self.scalar_name(scalar, "")?;
        Ok(match size {
            Some(s) => format!("{base}{}", s as u8),
            None => base.to_string(),
        })
    }

    fn literal(&self, lit: Literal) -> Result<String> {
        Ok(match lit {
            Literal::F32(v) if v.is_nan() => "NAN".into(),
            Literal::F32(v) if v.is_infinite() => {
                if v > 0.0 { "INFINITY".into() } else { "(-INFINITY)".into() }
            }
            Literal::F32(v) => {
                // Rust's Debug form is the shortest string that round-trips,
                // and always has a '.' or an exponent.
                let s = format!("{v:?}");
                if v < 0.0 { format!("({s}f)") } else { format!("{s}f") }
            }
            Literal::U32(v) => format!("{v}u"),
            Literal::I32(v) if v == i32::MIN => "(-2147483647 - 1)".into(),
            Literal::I32(v) if v < 0 => format!("({v})"),
            Literal::I32(v) => format!("{v}"),
            Literal::Bool(b) => b.to_string(),
            other => {
                return Err(self.unsupported(
                    "",
                    naga::Span::UNDEFINED,
                    format!("literal {other:?} (only 32-bit scalars and bool)"),
                ))
            }
        })
    }

    fn zero_value(&self, ty: Handle<Type>, braces: bool) -> Result<String> {
        Ok(match self.module.types[ty].inner {
            TypeInner::Scalar(s) => match s.kind {
                ScalarKind::Float => "0.0f".into(),
                ScalarKind::Uint => "0u".into(),
                ScalarKind::Sint => "0".into(),
                ScalarKind::Bool => "false".into(),
                _ => return Err(self.unsupported("", naga::Span::UNDEFINED, "abstract zero value")),
            },
            TypeInner::Vector { .. } => format!("({})(0)", self.type_name(ty)?),
            TypeInner::Struct { .. } if self.lanes_of(ty).is_some() => format!("(({})(0.0f))", self.type_name(ty)?),
            TypeInner::Array { .. } | TypeInner::Struct { .. } if braces => "{0}".into(),
            TypeInner::Struct { .. } => format!("(({}){{0}})", self.type_name(ty)?),
            _ => return Err(self.unsupported("", naga::Span::UNDEFINED, "zero value of an array outside an initialiser")),
        })
    }

    // ------------------------------------------------------------ globals

    fn global_repr(&self, var: &GlobalVariable) -> GlobalRepr {
        match var.space {
            AddressSpace::Uniform => GlobalRepr::ByValue,
            AddressSpace::Storage { .. } => match self.module.types[var.ty].inner {
                TypeInner::Array { size: ArraySize::Dynamic, .. } => GlobalRepr::RuntimeArray,
                _ => GlobalRepr::Pointer,
            },
            _ => GlobalRepr::Pointer,
        }
    }

    /// Element type of a runtime array (or the type itself).
    fn pointee(&self, var: &GlobalVariable) -> Handle<Type> {
        match self.module.types[var.ty].inner {
            TypeInner::Array { base, size: ArraySize::Dynamic, .. } => base,
            _ => var.ty,
        }
    }

    fn address_space_qualifier(&self, space: AddressSpace, atomic: bool) -> &'static str {
        match (space, atomic) {
            (AddressSpace::Storage { .. }, true) => "volatile __global",
            (AddressSpace::Storage { access }, false) if !access.contains(StorageAccess::STORE) => {
                "__global const"
            }
            (AddressSpace::Storage { .. }, false) => "__global",
            (AddressSpace::WorkGroup, true) => "volatile __local",
            (AddressSpace::WorkGroup, false) => "__local",
            _ => "",
        }
    }

    fn type_has_atomic(&self, ty: Handle<Type>) -> bool {
        match self.module.types[ty].inner {
            TypeInner::Atomic(_) => true,
            TypeInner::Array { base, .. } => self.type_has_atomic(base),
            TypeInner::Struct { ref members, .. } => members.iter().any(|m| self.type_has_atomic(m.ty)),
            _ => false,
        }
    }

    /// The parameter declaring a global inside a function (kernel argument
    /// or helper parameter), and for runtime arrays the length parameter.
    fn global_parameter(&self, handle: Handle<GlobalVariable>) -> Result<Vec<String>> {
        let var = &self.module.global_variables[handle];
        let name = self.names[&NameKey::GlobalVariable(handle)].clone();
        let atomic = self.type_has_atomic(var.ty);
        let q = self.address_space_qualifier(var.space, atomic);
        Ok(match self.global_repr(var) {
            GlobalRepr::RuntimeArray => {
                let elem = self.pointee(var);
                vec![
                    format!("{q} {}", self.declaration(elem, &format!("*{name}"))?),
                    format!("const uint {name}_len"),
                ]
            }
            GlobalRepr::ByValue => vec![format!("const {}", self.declaration(var.ty, &name)?)],
            GlobalRepr::Pointer => {
                let q = if q.is_empty() { String::new() } else { format!("{q} ") };
                vec![format!("{q}{}", self.declaration(var.ty, &format!("(*{name})"))?)]
            }
        })
    }

    /// Globals a function uses (itself or through callees), in arena order.
    fn used_globals(&self, info: &FunctionInfo) -> Vec<Handle<GlobalVariable>> {
        self.module
            .global_variables
            .iter()
            .filter(|(h, _)| !info[*h].is_empty())
            .map(|(h, _)| h)
            .collect()
    }

    // ---------------------------------------------------------- functions

    fn function_signature(&self, handle: Handle<Function>, function: &Function) -> Result<String> {
        let fname = self.names[&NameKey::Function(handle)].clone();
        let ret = match function.result {
            Some(ref r) => {
                if matches!(self.module.types[r.ty].inner, TypeInner::Array { .. }) {
                    return Err(self.unsupported(&fname, self.module.functions.get_span(handle), "returning an array"));
                }
                self.type_name(r.ty)?
            }
            None => "void".into(),
        };
        let mut params = Vec::new();
        for (i, arg) in function.arguments.iter().enumerate() {
            let aname = self.names[&NameKey::FunctionArgument(handle, i as u32)].clone();
            params.push(match self.module.types[arg.ty].inner {
                TypeInner::Pointer { base, space } => {
                    let q = self.address_space_qualifier(space, self.type_has_atomic(base));
                    let q = if q.is_empty() { String::new() } else { format!("{q} ") };
                    format!("{q}{}", self.declaration(base, &format!("(*{aname})"))?)
                }
                TypeInner::Array { .. } => {
                    return Err(self.unsupported(&fname, self.module.functions.get_span(handle), "an array passed by value"))
                }
                _ => self.declaration(arg.ty, &aname)?,
            });
        }
        let info = &self.family.info()[handle];
        for g in self.used_globals(info) {
            params.extend(self.global_parameter(g)?);
        }
        let params = if params.is_empty() { "void".to_string() } else { params.join(", ") };
        // A struct passed or returned by value goes through the stack in
        // the CPU ABI, and the callee's wide loads of the caller's narrow
        // stores stall on store forwarding (perf on PoCL: half of the
        // MLP forward's record stores' time on one load); inlined, the
        // struct stays in registers. Only those: inlining every helper
        // makes PoCL's compile ~1.5x slower for no more speed.
        let by_value_struct = |ty: Handle<naga::Type>| matches!(self.module.types[ty].inner, TypeInner::Struct { .. });
        let inline = function.result.as_ref().is_some_and(|r| by_value_struct(r.ty))
            || function.arguments.iter().any(|a| by_value_struct(a.ty));
        let attr = if inline { "__attribute__((always_inline)) " } else { "" };
        Ok(format!("{attr}{ret} {fname}({params})"))
    }

    fn local_name(&self, ctx: &FnCtx, local: Handle<naga::LocalVariable>) -> String {
        let key = match ctx.origin {
            Origin::Function(f) => NameKey::FunctionLocal(f, local),
            Origin::EntryPoint(i) => NameKey::EntryPointLocal(i as _, local),
        };
        self.names[&key].clone()
    }

    fn argument_name(&self, ctx: &FnCtx, index: u32) -> String {
        let key = match ctx.origin {
            Origin::Function(f) => NameKey::FunctionArgument(f, index),
            Origin::EntryPoint(i) => NameKey::EntryPointArgument(i as _, index),
        };
        self.names[&key].clone()
    }

    /// Local variables, declared (and zero- or const-initialised) up front as
    /// WGSL's function-scope `var`s are.
    fn write_locals(&mut self, ctx: &mut FnCtx) -> Result<()> {
        for (handle, local) in ctx.function.local_variables.iter() {
            let name = self.local_name(ctx, handle);
            let decl = self.declaration(local.ty, &name).map_err(|e| self.relocate(e, ctx, naga::Span::UNDEFINED))?;
            let init = match local.init {
                Some(init) => self.const_expression(init, &ctx.function.expressions, true)?,
                None => self.zero_value(local.ty, true)?,
            };
            let _ = writeln!(self.out, "{}{decl} = {init};", ctx.pad());
        }
        Ok(())
    }

    /// Attach the function name (and a line, if known) to an error raised
    /// without that context.
    fn relocate(&self, e: Error, ctx: &FnCtx, span: naga::Span) -> Error {
        match e {
            Error::OpenClUnsupported { family, function, at, construct } => Error::OpenClUnsupported {
                family,
                function: if function.is_empty() { ctx.display_name.clone() } else { function },
                at: if at.line == 0 { self.family.line_of(span) } else { at },
                construct,
            },
            other => other,
        }
    }

    fn write_entry_point(&mut self, index: usize) -> Result<OpenClKernel> {
        let module = self.module;
        let ep = &module.entry_points[index];
        let info = self.family.info().get_entry_point(index);
        let iface = self.family.interface(&ep.name)?;
        let kname = self.names[&NameKey::EntryPoint(index as _)].clone();

        // Kernel arguments: bindings in binding order, then array lengths.
        let mut by_binding: Vec<(u32, Handle<GlobalVariable>)> = self
            .used_globals(info)
            .into_iter()
            .filter_map(|g| module.global_variables[g].binding.as_ref().map(|b| (b.binding, g)))
            .collect();
        by_binding.sort_by_key(|(b, _)| *b);
        let mut params = Vec::new();
        let mut args = Vec::new();
        let mut lengths = Vec::new();
        for &(binding, g) in &by_binding {
            let var = &module.global_variables[g];
            let mut decls = self.global_parameter(g)?;
            match self.global_repr(var) {
                GlobalRepr::ByValue => {
                    args.push(OpenClArg::Uniform { binding, size: iface.uniform_size() });
                }
                GlobalRepr::RuntimeArray => {
                    args.push(OpenClArg::Buffer { binding });
                    let stride = match module.types[var.ty].inner {
                        TypeInner::Array { stride, .. } => stride,
                        _ => 0,
                    };
                    lengths.push((OpenClArg::ArrayLength { binding, stride }, decls.pop().unwrap_or_default()));
                }
                GlobalRepr::Pointer => args.push(OpenClArg::Buffer { binding }),
            }
            params.extend(decls);
        }
        for (arg, decl) in lengths {
            args.push(arg);
            params.push(decl);
        }
        let [x, y, z] = ep.workgroup_size;
        let _ = writeln!(
            self.out,
            "__kernel __attribute__((reqd_work_group_size({x}, {y}, {z})))\nvoid {kname}({}) {{",
            params.join(",\n    ")
        );

        let mut ctx = FnCtx {
            origin: Origin::EntryPoint(index),
            function: &ep.function,
            info,
            display_name: ep.name.clone(),
            baked: HashMap::new(),
            scopes: vec![Vec::new()],
            indent: 1,
            loop_counter: 0,
        };

        // Workgroup and private globals: storage here, pointers for the body.
        for g in self.used_globals(info) {
            let var = &module.global_variables[g];
            let name = self.names[&NameKey::GlobalVariable(g)].clone();
            if !matches!(var.space, AddressSpace::WorkGroup | AddressSpace::Private) {
                continue;
            }
            let storage_decl = self.declaration(var.ty, &format!("{name}_storage"))?;
            let ptr_decl = self.declaration(var.ty, &format!("(*{name})"))?;
            match var.space {
                AddressSpace::WorkGroup => {
                    let q = self.address_space_qualifier(var.space, self.type_has_atomic(var.ty));
                    let _ = writeln!(self.out, "    {q} {storage_decl};");
                    let _ = writeln!(self.out, "    {q} {ptr_decl} = &{name}_storage;");
                }
                AddressSpace::Private => {
                    let init = match var.init {
                        Some(i) => self.const_expression(i, &module.global_expressions, true)?,
                        None => self.zero_value(var.ty, true)?,
                    };
                    let _ = writeln!(self.out, "    {storage_decl} = {init};");
                    let _ = writeln!(self.out, "    {ptr_decl} = &{name}_storage;");
                }
                _ => {}
            }
        }

        // Built-in inputs.
        for (i, arg) in ep.function.arguments.iter().enumerate() {
            let name = self.argument_name(&ctx, i as u32);
            let value = match arg.binding {
                Some(naga::Binding::BuiltIn(b)) => self.builtin(b, &ep.name)?,
                None => match module.types[arg.ty].inner {
                    TypeInner::Struct { ref members, .. } => {
                        let parts = members
                            .iter()
                            .map(|m| match m.binding {
                                Some(naga::Binding::BuiltIn(b)) => self.builtin(b, &ep.name),
                                _ => Err(self.unsupported(&ep.name, naga::Span::UNDEFINED, "non-builtin kernel input")),
                            })
                            .collect::<Result<Vec<_>>>()?;
                        format!("(({}){{{}}})", self.type_name(arg.ty)?, parts.join(", "))
                    }
                    _ => return Err(self.unsupported(&ep.name, naga::Span::UNDEFINED, "kernel input without a built-in")),
                },
                Some(_) => return Err(self.unsupported(&ep.name, naga::Span::UNDEFINED, "user-defined kernel input location")),
            };
            let decl = self.declaration(arg.ty, &name)?;
            let _ = writeln!(self.out, "    const {decl} = {value};");
        }

        self.write_locals(&mut ctx)?;
        self.write_block(&mut ctx, &ep.function.body)?;
        self.out.push_str("}\n\n");
        Ok(OpenClKernel { entry: ep.name.clone(), function: kname, args })
    }

    fn builtin(&self, b: naga::BuiltIn, entry: &str) -> Result<String> {
        use naga::BuiltIn as B;
        let v3 = |f: &str| format!("(uint3)((uint){f}(0), (uint){f}(1), (uint){f}(2))");
        Ok(match b {
            B::GlobalInvocationId => v3("get_global_id"),
            B::LocalInvocationId => v3("get_local_id"),
            B::WorkGroupId => v3("get_group_id"),
            B::NumWorkGroups => v3("get_num_groups"),
            B::WorkGroupSize => v3("get_local_size"),
            // OpenCL 1.2 has no get_local_linear_id: x + X (y + Y z).
            B::LocalInvocationIndex => "(uint)(get_local_id(0) + get_local_size(0) * \
                 (get_local_id(1) + get_local_size(1) * get_local_id(2)))"
                .into(),
            other => {
                return Err(self.unsupported(entry, naga::Span::UNDEFINED, format!("built-in {other:?}")))
            }
        })
    }

    // --------------------------------------------------------- statements

    fn write_block(&mut self, ctx: &mut FnCtx, block: &naga::Block) -> Result<()> {
        for (stmt, span) in block.span_iter() {
            self.write_statement(ctx, stmt, *span)
                .map_err(|e| self.relocate(e, ctx, *span))?;
        }
        Ok(())
    }

    fn write_scoped_block(&mut self, ctx: &mut FnCtx, block: &naga::Block) -> Result<()> {
        ctx.indent += 1;
        ctx.scopes.push(Vec::new());
        let r = self.write_block(ctx, block);
        ctx.scopes.pop();
        ctx.indent -= 1;
        r
    }

    fn write_statement(&mut self, ctx: &mut FnCtx, stmt: &Statement, span: naga::Span) -> Result<()> {
        let pad = ctx.pad();
        match *stmt {
            Statement::Emit(ref range) => {
                for h in range.clone() {
                    self.maybe_bake(ctx, h)?;
                }
            }
            Statement::Block(ref b) => {
                let _ = writeln!(self.out, "{pad}{{");
                self.write_scoped_block(ctx, b)?;
                let _ = writeln!(self.out, "{pad}}}");
            }
            Statement::If { condition, ref accept, ref reject } => {
                let c = self.value(ctx, condition)?;
                let _ = writeln!(self.out, "{pad}if ({}) {{", strip_parens(&c));
                self.write_scoped_block(ctx, accept)?;
                if !reject.is_empty() {
                    let _ = writeln!(self.out, "{pad}}} else {{");
                    self.write_scoped_block(ctx, reject)?;
                }
                let _ = writeln!(self.out, "{pad}}}");
            }
            Statement::Switch { selector, ref cases } => {
                let s = self.value(ctx, selector)?;
                let _ = writeln!(self.out, "{pad}switch ({}) {{", strip_parens(&s));
                for case in cases {
                    let label = match case.value {
                        naga::SwitchValue::I32(v) => format!("case {v}:"),
                        naga::SwitchValue::U32(v) => format!("case {v}u:"),
                        naga::SwitchValue::Default => "default:".into(),
                    };
                    if case.fall_through && case.body.is_empty() {
                        let _ = writeln!(self.out, "{pad}{label}");
                        continue;
                    }
                    let _ = writeln!(self.out, "{pad}{label} {{");
                    self.write_scoped_block(ctx, &case.body)?;
                    if case.fall_through {
                        let _ = writeln!(self.out, "{pad}}}");
                    } else {
                        let _ = writeln!(self.out, "{pad}    break;\n{pad}}}");
                    }
                }
                let _ = writeln!(self.out, "{pad}}}");
            }
            Statement::Loop { ref body, ref continuing, break_if } => {
                if continuing.is_empty() && break_if.is_none() {
                    let _ = writeln!(self.out, "{pad}while (true) {{");
                    self.write_scoped_block(ctx, body)?;
                    let _ = writeln!(self.out, "{pad}}}");
                } else {
                    let flag = format!("loop_init{}", ctx.loop_counter);
                    ctx.loop_counter += 1;
                    let _ = writeln!(self.out, "{pad}bool {flag} = true;");
                    let _ = writeln!(self.out, "{pad}while (true) {{");
                    let _ = writeln!(self.out, "{pad}    if (!{flag}) {{");
                    ctx.indent += 1;
                    ctx.scopes.push(Vec::new());
                    self.write_scoped_block(ctx, continuing)?;
                    if let Some(b) = break_if {
                        let c = self.value(ctx, b)?;
                        let _ = writeln!(self.out, "{pad}        if ({}) break;", strip_parens(&c));
                    }
                    ctx.scopes.pop();
                    ctx.indent -= 1;
                    let _ = writeln!(self.out, "{pad}    }}");
                    let _ = writeln!(self.out, "{pad}    {flag} = false;");
                    self.write_scoped_block(ctx, body)?;
                    let _ = writeln!(self.out, "{pad}}}");
                }
            }
            Statement::Break => {
                let _ = writeln!(self.out, "{pad}break;");
            }
            Statement::Continue => {
                let _ = writeln!(self.out, "{pad}continue;");
            }
            Statement::Return { value } => match value {
                Some(v) => {
                    let v = self.value(ctx, v)?;
                    let _ = writeln!(self.out, "{pad}return {};", strip_parens(&v));
                }
                None => {
                    let _ = writeln!(self.out, "{pad}return;");
                }
            },
            Statement::ControlBarrier(b) => {
                let flags = self.fence_flags(b, ctx, span)?;
                let _ = writeln!(self.out, "{pad}barrier({flags});");
            }
            Statement::MemoryBarrier(b) => {
                let flags = self.fence_flags(b, ctx, span)?;
                let _ = writeln!(self.out, "{pad}mem_fence({flags});");
            }
            Statement::Store { pointer, value } => {
                if matches!(self.resolve(ctx, value), TypeInner::Array { .. }) {
                    return Err(self.unsupported(&ctx.display_name, span, "storing a whole array"));
                }
                let p = self.place(ctx, pointer)?;
                let v = self.value(ctx, value)?;
                let _ = writeln!(self.out, "{pad}{p} = {};", strip_parens(&v));
            }
            Statement::Atomic { pointer, ref fun, value, result } => {
                let call = self.atomic(ctx, pointer, fun, value, result, span)?;
                match result {
                    Some(r) => self.bake_as(ctx, r, &call)?,
                    None => {
                        let _ = writeln!(self.out, "{pad}{call};");
                    }
                }
            }
            Statement::WorkGroupUniformLoad { pointer, result } => {
                // workgroupUniformLoad = barrier; load; barrier.
                let p = self.place(ctx, pointer)?;
                let _ = writeln!(self.out, "{pad}barrier(CLK_LOCAL_MEM_FENCE);");
                self.bake_as(ctx, result, &p)?;
                let _ = writeln!(self.out, "{pad}barrier(CLK_LOCAL_MEM_FENCE);");
            }
            Statement::Call { function, ref arguments, result } => {
                let callee = &self.module.functions[function];
                let mut args = Vec::new();
                for (i, &a) in arguments.iter().enumerate() {
                    let is_ptr = matches!(
                        self.module.types[callee.arguments[i].ty].inner,
                        TypeInner::Pointer { .. }
                    );
                    args.push(if is_ptr {
                        format!("&{}", self.place(ctx, a)?)
                    } else {
                        strip_parens(&self.value(ctx, a)?).to_string()
                    });
                }
                let callee_info = &self.family.info()[function];
                for g in self.used_globals(callee_info) {
                    let name = self.names[&NameKey::GlobalVariable(g)].clone();
                    args.push(name.clone());
                    if self.global_repr(&self.module.global_variables[g]) == GlobalRepr::RuntimeArray {
                        args.push(format!("{name}_len"));
                    }
                }
                let call = format!("{}({})", self.names[&NameKey::Function(function)], args.join(", "));
                match result {
                    Some(r) => self.bake_as(ctx, r, &call)?,
                    None => {
                        let _ = writeln!(self.out, "{pad}{call};");
                    }
                }
            }
            ref other => {
                return Err(self.unsupported(&ctx.display_name, span, format!("statement {}", statement_name(other))))
            }
        }
        Ok(())
    }

    fn fence_flags(&self, b: naga::Barrier, ctx: &FnCtx, span: naga::Span) -> Result<String> {
        let mut flags = Vec::new();
        if b.contains(naga::Barrier::WORK_GROUP) {
            flags.push("CLK_LOCAL_MEM_FENCE");
        }
        if b.contains(naga::Barrier::STORAGE) {
            flags.push("CLK_GLOBAL_MEM_FENCE");
        }
        if b.intersects(naga::Barrier::SUB_GROUP | naga::Barrier::TEXTURE) || flags.is_empty() {
            return Err(self.unsupported(&ctx.display_name, span, format!("barrier {b:?}")));
        }
        Ok(flags.join(" | "))
    }

    fn atomic(
        &mut self,
        ctx: &mut FnCtx,
        pointer: Handle<Expression>,
        fun: &naga::AtomicFunction,
        value: Handle<Expression>,
        result: Option<Handle<Expression>>,
        span: naga::Span,
    ) -> Result<String> {
        use naga::AtomicFunction as A;
        let (scalar, space) = match *self.resolve(ctx, pointer) {
            TypeInner::Pointer { base, space } => match self.module.types[base].inner {
                TypeInner::Atomic(s) => (s, space),
                _ => return Err(self.unsupported(&ctx.display_name, span, "atomic on a non-atomic")),
            },
            _ => return Err(self.unsupported(&ctx.display_name, span, "atomic through a value pointer")),
        };
        let p = format!("&{}", self.place(ctx, pointer)?);
        let v = strip_parens(&self.value(ctx, value)?).to_string();
        let suffix = match space {
            AddressSpace::WorkGroup => "local",
            _ => "global",
        };
        if scalar.kind == ScalarKind::Float {
            return Ok(match *fun {
                A::Add => format!("yamata_atomic_add_f32_{suffix}({p}, {v})"),
                A::Subtract => format!("yamata_atomic_add_f32_{suffix}({p}, -({v}))"),
                A::Exchange { compare: None } => {
                    let q = if suffix == "local" { "__local" } else { "__global" };
                    format!("as_float(atomic_xchg((volatile {q} uint*)({p}), as_uint({v})))")
                }
                ref other => {
                    return Err(self.unsupported(&ctx.display_name, span, format!("f32 atomic {other:?}")))
                }
            });
        }
        Ok(match *fun {
            A::Add => format!("atomic_add({p}, {v})"),
            A::Subtract => format!("atomic_sub({p}, {v})"),
            A::And => format!("atomic_and({p}, {v})"),
            A::InclusiveOr => format!("atomic_or({p}, {v})"),
            A::ExclusiveOr => format!("atomic_xor({p}, {v})"),
            A::Min => format!("atomic_min({p}, {v})"),
            A::Max => format!("atomic_max({p}, {v})"),
            A::Exchange { compare: None } => format!("atomic_xchg({p}, {v})"),
            A::Exchange { compare: Some(cmp) } => {
                // atomicCompareExchangeWeak returns {old_value, exchanged}.
                let c = strip_parens(&self.value(ctx, cmp)?).to_string();
                let Some(r) = result else {
                    return Ok(format!("atomic_cmpxchg({p}, {c}, {v})"));
                };
                let ty = match ctx.function.expressions[r] {
                    Expression::AtomicResult { ty, .. } => self.type_name(ty)?,
                    _ => return Err(self.unsupported(&ctx.display_name, span, "compare-exchange result")),
                };
                let old = format!("_e{}_old", r.index());
                let _ = writeln!(
                    self.out,
                    "{}const {} {old} = atomic_cmpxchg({p}, {c}, {v});",
                    ctx.pad(),
                    self.scalar_name(scalar, &ctx.display_name)?
                );
                format!("(({ty}){{{old}, {old} == {c}}})")
            }
        })
    }

    // -------------------------------------------------------- expressions

    fn resolve<'b>(&'b self, ctx: &'b FnCtx, h: Handle<Expression>) -> &'b TypeInner {
        match ctx.info[h].ty {
            TypeResolution::Handle(t) => &self.module.types[t].inner,
            TypeResolution::Value(ref inner) => inner,
        }
    }

    /// C type spelling of an expression's (value) type.
    fn expr_type_name(&self, ctx: &FnCtx, h: Handle<Expression>) -> Result<String> {
        match ctx.info[h].ty {
            TypeResolution::Handle(t) => self.type_name(t),
            TypeResolution::Value(ref inner) => self.inner_type_name(inner, None),
        }
    }

    /// Bake `h` into a temporary if the evaluation-order rules say so.
    fn maybe_bake(&mut self, ctx: &mut FnCtx, h: Handle<Expression>) -> Result<()> {
        let inner = self.resolve(ctx, h);
        if matches!(inner, TypeInner::Pointer { .. } | TypeInner::ValuePointer { .. }) {
            return Ok(()); // places are written where they are used
        }
        let named = ctx.function.named_expressions.contains_key(&h);
        let is_load = matches!(ctx.function.expressions[h], Expression::Load { .. });
        let refs = ctx.info[h].ref_count;
        if named || is_load || refs > 1 {
            let v = self.value_unbaked(ctx, h)?;
            self.bake_as(ctx, h, strip_parens(&v))?;
        }
        Ok(())
    }

    fn bake_as(&mut self, ctx: &mut FnCtx, h: Handle<Expression>, value: &str) -> Result<()> {
        let name = match ctx.function.named_expressions.get(&h) {
            Some(n) => self.namer.call(n),
            None => format!("_e{}", h.index()),
        };
        let ty = self.expr_type_name(ctx, h)?;
        let _ = writeln!(self.out, "{}const {ty} {name} = {value};", ctx.pad());
        ctx.baked.insert(h, name);
        if let Some(scope) = ctx.scopes.last_mut() {
            scope.push(h);
        }
        Ok(())
    }

    /// An expression as a C rvalue.
    fn value(&self, ctx: &FnCtx, h: Handle<Expression>) -> Result<String> {
        if let Some(name) = ctx.baked.get(&h) {
            if !ctx.in_scope(h) {
                return Err(self.unsupported(
                    &ctx.display_name,
                    ctx.function.expressions.get_span(h),
                    "a value used outside the block that computed it (e.g. a body `let` used in a `continuing` block)",
                ));
            }
            return Ok(name.clone());
        }
        self.value_unbaked(ctx, h)
    }

    fn value_unbaked(&self, ctx: &FnCtx, h: Handle<Expression>) -> Result<String> {
        let span = ctx.function.expressions.get_span(h);
        let fname = ctx.display_name.as_str();
        let bad = |what: String| self.unsupported(fname, span, what);
        Ok(match ctx.function.expressions[h] {
            Expression::Literal(lit) => self.literal(lit).map_err(|_| bad(format!("literal {lit:?}")))?,
            Expression::Constant(c) => self.names[&NameKey::Constant(c)].clone(),
            Expression::ZeroValue(ty) => self.zero_value(ty, false)?,
            Expression::Compose { ty, ref components } => {
                if let Some(vector) = self.lane_compose(ctx, ty, components)? {
                    return Ok(vector);
                }
                let parts = components
                    .iter()
                    .map(|&c| self.value(ctx, c).map(|s| strip_parens(&s).to_string()))
                    .collect::<Result<Vec<_>>>()?
                    .join(", ");
                match self.module.types[ty].inner {
                    TypeInner::Vector { .. } => format!("({})({parts})", self.type_name(ty)?),
                    TypeInner::Struct { .. } if self.lanes_of(ty).is_some() => {
                        format!("(({})({parts}))", self.type_name(ty)?)
                    }
                    TypeInner::Struct { .. } => format!("(({}){{{parts}}})", self.type_name(ty)?),
                    _ => return Err(bad("an array value (arrays are only supported as variables)".into())),
                }
            }
            Expression::Splat { size, value } => {
                let inner = self.resolve(ctx, value);
                let TypeInner::Scalar(s) = *inner else {
                    return Err(bad("splat of a non-scalar".into()));
                };
                format!("(({}{})({}))", self.scalar_name(s, fname)?, size as u8, self.value(ctx, value)?)
            }
            Expression::Swizzle { size, vector, pattern } => {
                let comps: String =
                    pattern[..size as usize].iter().map(|c| "xyzw".as_bytes()[*c as usize] as char).collect();
                format!("{}.{comps}", self.value(ctx, vector)?)
            }
            Expression::Access { base, index } => {
                if matches!(self.resolve(ctx, base), TypeInner::Pointer { .. } | TypeInner::ValuePointer { .. }) {
                    return Err(bad("pointer value".into()));
                }
                format!("{}[{}]", self.value(ctx, base)?, strip_parens(&self.value(ctx, index)?))
            }
            Expression::AccessIndex { base, index } => {
                let b = self.value(ctx, base)?;
                self.member_access(ctx, base, &b, index, false)?
            }
            Expression::FunctionArgument(i) => self.argument_name(ctx, i),
            Expression::Load { pointer } => self.place(ctx, pointer)?,
            Expression::Unary { op, expr } => {
                let e = self.value(ctx, expr)?;
                match op {
                    naga::UnaryOperator::Negate => format!("(-{e})"),
                    naga::UnaryOperator::LogicalNot => format!("(!{e})"),
                    naga::UnaryOperator::BitwiseNot => format!("(~{e})"),
                }
            }
            Expression::Binary { op, left, right } => self.binary(ctx, h, op, left, right)?,
            Expression::Select { condition, accept, reject } => {
                if !matches!(self.resolve(ctx, condition), TypeInner::Scalar(_)) {
                    return Err(bad("select with a vector condition".into()));
                }
                format!(
                    "({} ? {} : {})",
                    self.value(ctx, condition)?,
                    self.value(ctx, accept)?,
                    self.value(ctx, reject)?
                )
            }
            Expression::Relational { fun, argument } => {
                if !matches!(self.resolve(ctx, argument), TypeInner::Scalar(_)) {
                    return Err(bad(format!("{fun:?} on a vector (vectors of bool)")));
                }
                let a = strip_parens(&self.value(ctx, argument)?).to_string();
                match fun {
                    naga::RelationalFunction::IsNan => format!("isnan({a})"),
                    naga::RelationalFunction::IsInf => format!("isinf({a})"),
                    naga::RelationalFunction::All | naga::RelationalFunction::Any => a,
                }
            }
            Expression::Math { fun, arg, arg1, arg2, arg3 } => self.math(ctx, h, fun, arg, arg1, arg2, arg3)?,
            Expression::As { expr, kind, convert } => self.cast(ctx, h, expr, kind, convert)?,
            Expression::ArrayLength(array) => match ctx.function.expressions[array] {
                Expression::GlobalVariable(g) => format!("{}_len", self.names[&NameKey::GlobalVariable(g)]),
                _ => return Err(bad("arrayLength of something other than a bound array".into())),
            },
            Expression::CallResult(_)
            | Expression::AtomicResult { .. }
            | Expression::WorkGroupUniformLoadResult { .. } => {
                return Err(bad("a statement result used before its statement".into()))
            }
            Expression::GlobalVariable(_) | Expression::LocalVariable(_) => {
                return Err(bad("a pointer used as a value".into()))
            }
            ref other => return Err(bad(format!("expression {}", expression_name(other)))),
        })
    }

    /// `.member` / `.x` / `[i]` on a struct, vector or array.
    fn member_access(&self, ctx: &FnCtx, base: Handle<Expression>, b: &str, index: u32, through_pointer: bool) -> Result<String> {
        let mut inner = self.resolve(ctx, base);
        let mut ty_handle = None;
        if through_pointer {
            if let TypeInner::Pointer { base: pointee, .. } = *inner {
                inner = &self.module.types[pointee].inner;
                ty_handle = Some(pointee);
            } else if let TypeInner::ValuePointer { size: Some(_), .. } = *inner {
                return Ok(format!("{b}.{}", "xyzw".as_bytes()[index as usize] as char));
            }
        } else if let TypeResolution::Handle(t) = ctx.info[base].ty {
            ty_handle = Some(t);
        }
        Ok(match *inner {
            TypeInner::Struct { .. } => {
                let Some(t) = ty_handle else {
                    return Err(self.unsupported(&ctx.display_name, ctx.function.expressions.get_span(base), "anonymous struct"));
                };
                if self.lanes_of(t).is_some() {
                    return Ok(format!("{b}.{}", lanes::component(index)));
                }
                format!("{b}.{}", self.names[&NameKey::StructMember(t, index)])
            }
            TypeInner::Vector { .. } => format!("{b}.{}", "xyzw".as_bytes()[index as usize] as char),
            TypeInner::Array { .. } => format!("{b}[{index}]"),
            _ => {
                return Err(self.unsupported(
                    &ctx.display_name,
                    ctx.function.expressions.get_span(base),
                    "member access on this type",
                ))
            }
        })
    }

    /// A pointer expression as a C lvalue.
    fn place(&self, ctx: &FnCtx, h: Handle<Expression>) -> Result<String> {
        let span = ctx.function.expressions.get_span(h);
        Ok(match ctx.function.expressions[h] {
            Expression::GlobalVariable(g) => {
                let var = &self.module.global_variables[g];
                let name = self.names[&NameKey::GlobalVariable(g)].clone();
                match self.global_repr(var) {
                    GlobalRepr::RuntimeArray | GlobalRepr::ByValue => name,
                    GlobalRepr::Pointer => format!("(*{name})"),
                }
            }
            Expression::LocalVariable(l) => self.local_name(ctx, l),
            Expression::FunctionArgument(i) => format!("(*{})", self.argument_name(ctx, i)),
            Expression::Access { base, index } => {
                format!("{}[{}]", self.place(ctx, base)?, strip_parens(&self.value(ctx, index)?))
            }
            Expression::AccessIndex { base, index } => {
                let b = self.place(ctx, base)?;
                self.member_access(ctx, base, &b, index, true)?
            }
            ref other => {
                return Err(self.unsupported(&ctx.display_name, span, format!("pointer expression {}", expression_name(other))))
            }
        })
    }

    fn binary(
        &self,
        ctx: &FnCtx,
        h: Handle<Expression>,
        op: naga::BinaryOperator,
        left: Handle<Expression>,
        right: Handle<Expression>,
    ) -> Result<String> {
        use naga::BinaryOperator as B;
        if let TypeInner::Vector { scalar, .. } = *self.resolve(ctx, h) {
            if scalar.kind == ScalarKind::Bool {
                return Err(self.unsupported(
                    &ctx.display_name,
                    ctx.function.expressions.get_span(h),
                    "a vector comparison (vectors of bool)",
                ));
            }
        }
        let l = self.value(ctx, left)?;
        let r = self.value(ctx, right)?;
        let is_float = self.resolve(ctx, left).scalar_kind() == Some(ScalarKind::Float);
        let op = match op {
            B::Add => "+",
            B::Subtract => "-",
            B::Multiply => "*",
            B::Divide => "/",
            B::Modulo if is_float => {
                // WGSL's float % truncates like C's fmod.
                return Ok(format!("fmod({}, {})", strip_parens(&l), strip_parens(&r)));
            }
            B::Modulo => "%",
            B::Equal => "==",
            B::NotEqual => "!=",
            B::Less => "<",
            B::LessEqual => "<=",
            B::Greater => ">",
            B::GreaterEqual => ">=",
            B::And => "&",
            B::ExclusiveOr => "^",
            B::InclusiveOr => "|",
            B::LogicalAnd => "&&",
            B::LogicalOr => "||",
            B::ShiftLeft => "<<",
            B::ShiftRight => ">>",
        };
        Ok(format!("({l} {op} {r})"))
    }

    #[allow(clippy::too_many_arguments)]
    fn math(
        &self,
        ctx: &FnCtx,
        h: Handle<Expression>,
        fun: MathFunction,
        arg: Handle<Expression>,
        arg1: Option<Handle<Expression>>,
        arg2: Option<Handle<Expression>>,
        arg3: Option<Handle<Expression>>,
    ) -> Result<String> {
        use MathFunction as M;
        let span = ctx.function.expressions.get_span(h);
        let kind = self.resolve(ctx, arg).scalar_kind();
        let is_float = kind == Some(ScalarKind::Float);
        let mut args = vec![strip_parens(&self.value(ctx, arg)?).to_string()];
        for a in [arg1, arg2, arg3].into_iter().flatten() {
            args.push(strip_parens(&self.value(ctx, a)?).to_string());
        }
        let a = args.join(", ");
        let name = match fun {
            M::Abs if is_float => "fabs",
            // OpenCL's integer abs returns the unsigned type: cast back.
            M::Abs if kind == Some(ScalarKind::Sint) => {
                return Ok(format!("(({})abs({a}))", self.expr_type_name(ctx, h)?))
            }
            M::Abs => return Ok(args[0].clone()),
            M::Min if is_float => "fmin",
            M::Max if is_float => "fmax",
            M::Min => "min",
            M::Max => "max",
            M::Clamp => "clamp",
            M::Saturate => return Ok(format!("clamp({}, 0.0f, 1.0f)", args[0])),
            M::Cos => "cos",
            M::Cosh => "cosh",
            M::Sin => "sin",
            M::Sinh => "sinh",
            M::Tan => "tan",
            M::Tanh => "tanh",
            M::Acos => "acos",
            M::Asin => "asin",
            M::Atan => "atan",
            M::Atan2 => "atan2",
            M::Asinh => "asinh",
            M::Acosh => "acosh",
            M::Atanh => "atanh",
            M::Radians => "radians",
            M::Degrees => "degrees",
            M::Ceil => "ceil",
            M::Floor => "floor",
            M::Round => "rint", // WGSL rounds half to even
            M::Fract => return Ok(format!("({0} - floor({0}))", self.value(ctx, arg)?)),
            M::Trunc => "trunc",
            M::Ldexp => "ldexp",
            M::Exp => "exp",
            M::Exp2 => "exp2",
            M::Log => "log",
            M::Log2 => "log2",
            M::Pow => "pow",
            M::Dot if is_float => "dot",
            M::Cross => "cross",
            M::Distance => "distance",
            M::Length => "length",
            M::Normalize => "normalize",
            M::Sign if is_float => "sign",
            M::Fma => "fma",
            M::Mix => "mix",
            M::Step => "step",
            M::SmoothStep => "smoothstep",
            M::Sqrt => "sqrt",
            M::InverseSqrt => "rsqrt",
            M::CountOneBits => "popcount",
            M::CountLeadingZeros => "clz",
            M::Pack2x16float => "yamata_pack2x16float",
            M::Unpack2x16float => "yamata_unpack2x16float",
            other => {
                return Err(self.unsupported(&ctx.display_name, span, format!("math function {other:?}")))
            }
        };
        Ok(format!("{name}({a})"))
    }

    fn cast(
        &self,
        ctx: &FnCtx,
        h: Handle<Expression>,
        expr: Handle<Expression>,
        kind: ScalarKind,
        convert: Option<u8>,
    ) -> Result<String> {
        let span = ctx.function.expressions.get_span(h);
        let v = strip_parens(&self.value(ctx, expr)?).to_string();
        let src = self.resolve(ctx, expr);
        let src_kind = src.scalar_kind();
        let size = match *src {
            TypeInner::Vector { size, .. } => Some(size as u8),
            TypeInner::Scalar(_) => None,
            _ => return Err(self.unsupported(&ctx.display_name, span, "conversion of a non-scalar, non-vector")),
        };
        let target = self.scalar_name(naga::Scalar { kind, width: convert.unwrap_or(4) }, &ctx.display_name)?;
        let suffix = size.map(|n| n.to_string()).unwrap_or_default();
        Ok(match convert {
            None => format!("as_{target}{suffix}({v})"),
            Some(_) if kind == ScalarKind::Bool => format!("({v} != 0)"),
            Some(_) if src_kind == Some(ScalarKind::Bool) => format!("(({target})({v}))"),
            // WGSL float -> int conversion saturates and truncates.
            Some(_) if src_kind == Some(ScalarKind::Float) && kind != ScalarKind::Float => {
                format!("convert_{target}{suffix}_sat_rtz({v})")
            }
            Some(_) => format!("convert_{target}{suffix}({v})"),
        })
    }
}

/// `(a + b)` -> `a + b` where the context already delimits the expression.
fn strip_parens(s: &str) -> &str {
    if s.starts_with('(') && s.ends_with(')') {
        // Only strip when the outer parentheses enclose everything.
        let mut depth = 0;
        for (i, c) in s.char_indices() {
            match c {
                '(' => depth += 1,
                ')' => {
                    depth -= 1;
                    if depth == 0 && i != s.len() - 1 {
                        return s;
                    }
                }
                _ => {}
            }
        }
        // A cast like `(float)(x)` or a compound literal keeps its parentheses.
        let inner = &s[1..s.len() - 1];
        if inner.starts_with('(') || inner.ends_with('}') {
            return s;
        }
        return inner;
    }
    s
}

fn statement_name(s: &Statement) -> String {
    let d = format!("{s:?}");
    d.split([' ', '(', '{']).next().unwrap_or("?").to_string()
}

fn expression_name(e: &Expression) -> String {
    let d = format!("{e:?}");
    d.split([' ', '(', '{']).next().unwrap_or("?").to_string()
}
