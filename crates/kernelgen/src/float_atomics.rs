//! Float atomics lowered to integer compare-exchange loops, as a pass over
//! naga's IR, for devices whose SPIR-V or WGSL target has no `atomicAdd` on
//! `f32` (DX12 and Metal through wgpu, Vulkan without
//! VK_EXT_shader_atomic_float's `shaderBufferFloat32AtomicAdd`).
//!
//! The OpenCL C writer does the same in its own output ([`crate::opencl`]);
//! this pass does it once on the IR, so naga's SPIR-V and WGSL back ends
//! write the lowered kernel without knowing about it. On the module:
//! - every `var<storage>` whose type holds `atomic<f32>` is retyped to hold
//!   `atomic<u32>` instead (arrays and structs rebuilt around it with the same
//!   strides and offsets: both are 4 bytes, so the buffer is the same plain
//!   f32 data, bit for bit, and the reflected bindings do not change);
//! - every `atomicAdd(p, v)` (and `atomicSub`) on such a variable becomes
//!   ```text
//!   var old = atomicLoad(p);
//!   loop {
//!       let r = atomicCompareExchangeWeak(p, old, bitcast<u32>(bitcast<f32>(old) + v));
//!       if r.exchanged { break; }
//!       old = r.old_value;
//!   }
//!   ```
//!   (its first trips unrolled, see [`TRIES_BEFORE_LOOP`]), which is linearizable: the add takes effect at the one successful
//!   exchange, and the exchange only succeeds if no other invocation wrote
//!   the word since `old` was read, so every contribution is added exactly
//!   once (Herlihy & Shavit, *The Art of Multiprocessor Programming*, 5.8).
//!   The sum is the same f32 addition as the native atomic's, so only the
//!   order of the adds differs, which native float atomics do not fix either:
//!   the error bounds of a native kernel hold as they are. The weak exchange
//!   may fail spuriously; that only costs another trip around the loop.
//! - `atomicStore(p, v)` stores `bitcast<u32>(v)`.
//!
//! What the pass refuses (none of `kernels/` does it), naming the line:
//! `atomicLoad`, `atomicExchange` and an `atomicAdd` whose result is used
//! (each would turn an `f32` expression into a `u32` one that later
//! expressions already refer to, which naga's arenas cannot renumber here),
//! and float atomics outside `var<storage>` (WGSL has none).
//!
//! The lowered module is validated *without* naga's `SHADER_FLOAT32_ATOMIC`
//! capability, so a float atomic the pass missed is a validation error, not
//! a kernel that needs the feature after all.

use std::collections::BTreeSet;

use naga::valid::{FunctionInfo, ModuleInfo};
use naga::{
    AddressSpace, AtomicFunction, BinaryOperator, Block, Expression, Function, Handle, LocalVariable,
    PredeclaredType, ResourceBinding, Scalar, ScalarKind, Span, Statement, Type, TypeInner,
};

/// Why a module could not be lowered: the message and the span it is about.
#[derive(Debug)]
pub(crate) struct LowerError {
    pub span: Span,
    pub message: String,
}

fn refuse<T>(span: Span, message: impl Into<String>) -> Result<T, LowerError> {
    Err(LowerError { span, message: message.into() })
}

/// Whether `ty` is or holds an `atomic<f32>`.
pub(crate) fn holds_float_atomic(module: &naga::Module, ty: Handle<Type>) -> bool {
    match module.types[ty].inner {
        TypeInner::Atomic(s) => s.kind == ScalarKind::Float,
        TypeInner::Array { base, .. } => holds_float_atomic(module, base),
        TypeInner::Struct { ref members, .. } => members.iter().any(|m| holds_float_atomic(module, m.ty)),
        _ => false,
    }
}

/// Lower every float atomic of `module` in place (see the module docs) and
/// compact it (the old `atomic<f32>` types go, so the validator can be run
/// without float atomics). Returns the bindings of the variables retyped;
/// empty, and the module untouched, when it has no float atomics.
///
/// The variables are named by binding *and* name: entry points of one
/// family reuse binding numbers for different variables.
///
/// `info` is `module`'s validation: its reference counts say which atomic
/// results are used (naga's WGSL front end gives every `atomicAdd` a result
/// expression, used or not).
pub(crate) fn lower(
    module: &mut naga::Module,
    info: &ModuleInfo,
) -> Result<BTreeSet<(ResourceBinding, Option<String>)>, LowerError> {
    let targets: Vec<_> = module
        .global_variables
        .iter()
        .filter(|(_, var)| holds_float_atomic(module, var.ty))
        .map(|(h, var)| (h, var.space, var.binding, var.name.clone(), module.global_variables.get_span(h)))
        .collect();
    if targets.is_empty() {
        return Ok(BTreeSet::new());
    }
    let mut lowered = BTreeSet::new();
    for (handle, space, binding, name, span) in targets {
        if !matches!(space, AddressSpace::Storage { .. }) {
            return refuse(span, format!("an atomic<f32> in address space {space:?} (only var<storage> is lowered)"));
        }
        let Some(binding) = binding else {
            return refuse(span, "a var<storage> with atomic<f32> but no @binding");
        };
        let ty = module.global_variables[handle].ty;
        let retyped = retype(module, ty);
        module.global_variables.get_mut(handle).ty = retyped;
        lowered.insert((binding, name));
    }
    let types = Types {
        u32: module.types.insert(Type { name: None, inner: TypeInner::Scalar(Scalar::U32) }, Span::UNDEFINED),
        exchange_result: module.generate_predeclared_type(PredeclaredType::AtomicCompareExchangeWeakResult(Scalar::U32)),
    };
    // The pointers to an `atomic<f32>`, by the types naga resolved before
    // any retyping (handles of the old types are still valid here: types
    // were only added).
    let float_atomic_pointers = |function: &Function, info: &FunctionInfo| -> Vec<Handle<Expression>> {
        function
            .expressions
            .iter()
            .map(|(h, _)| h)
            .filter(|&h| match *info[h].ty.inner_with(&module.types) {
                TypeInner::Pointer { base, .. } => {
                    matches!(module.types[base].inner, TypeInner::Atomic(s) if s.kind == ScalarKind::Float)
                }
                _ => false,
            })
            .collect()
    };
    let mut pointers = Vec::new();
    for (handle, function) in module.functions.iter() {
        pointers.push(float_atomic_pointers(function, &info[handle]));
    }
    for (index, entry) in module.entry_points.iter().enumerate() {
        pointers.push(float_atomic_pointers(&entry.function, info.get_entry_point(index)));
    }
    let mut pointers = pointers.into_iter();
    let functions = module.functions.iter_mut().map(|(h, f)| (f, &info[h]));
    let entries = module.entry_points.iter_mut().enumerate().map(|(i, e)| (&mut e.function, info.get_entry_point(i)));
    for (function, function_info) in functions.chain(entries) {
        let pointers = pointers.next().unwrap_or_default();
        lower_function(function, function_info, &pointers, types)?;
    }
    fix_array_sizes(module)?;
    naga::compact::compact(module, naga::compact::KeepUnused::No);
    if let Some((_, o)) = module.overrides.iter().next() {
        return refuse(
            Span::UNDEFINED,
            format!("override `{}` is still referred to after specialization", o.name.as_deref().unwrap_or("?")),
        );
    }
    Ok(lowered)
}

/// Give every override-sized array (`var<workgroup> a: array<f32, N>`) its
/// specialized length, so that no `override` is left in the module.
///
/// naga's override processing leaves such arrays sized by the override (whose
/// value it has evaluated), and naga 30's WGSL writer prints that type as
/// `array<N>`, without its element type: the lowered module's WGSL would
/// not parse. WGSL allows override-sized arrays only in `var<workgroup>`,
/// so the workgroup variables' types are the ones to rebuild.
fn fix_array_sizes(module: &mut naga::Module) -> Result<(), LowerError> {
    let globals: Vec<_> = module.global_variables.iter().map(|(h, v)| (h, v.ty)).collect();
    for (handle, ty) in globals {
        let span = module.global_variables.get_span(handle);
        let fixed = sized(module, ty, span)?;
        module.global_variables.get_mut(handle).ty = fixed;
    }
    Ok(())
}

fn sized(module: &mut naga::Module, ty: Handle<Type>, span: Span) -> Result<Handle<Type>, LowerError> {
    let TypeInner::Array { base, size, stride } = module.types[ty].inner else {
        return Ok(ty);
    };
    let base = sized(module, base, span)?;
    let size = match size {
        naga::ArraySize::Pending(o) => {
            let value = module.overrides[o].init.map(|e| &module.global_expressions[e]);
            let n = match value {
                Some(&Expression::Literal(naga::Literal::U32(n))) => Some(n),
                Some(&Expression::Literal(naga::Literal::I32(n))) => u32::try_from(n).ok(),
                _ => None,
            };
            match n.and_then(std::num::NonZeroU32::new) {
                Some(n) => naga::ArraySize::Constant(n),
                None => return refuse(span, "an array sized by an override that specialization left without a positive value"),
            }
        }
        other => other,
    };
    let name = module.types[ty].name.clone();
    Ok(module.types.insert(Type { name, inner: TypeInner::Array { base, size, stride } }, module.types.get_span(ty)))
}

/// `ty` with every `atomic<f32>` in it replaced by `atomic<u32>`, layout kept.
fn retype(module: &mut naga::Module, ty: Handle<Type>) -> Handle<Type> {
    let inner = match module.types[ty].inner.clone() {
        TypeInner::Atomic(s) if s.kind == ScalarKind::Float => TypeInner::Atomic(Scalar::U32),
        TypeInner::Array { base, size, stride } => TypeInner::Array { base: retype(module, base), size, stride },
        TypeInner::Struct { members, span } => TypeInner::Struct {
            members: members
                .into_iter()
                .map(|m| naga::StructMember { ty: retype(module, m.ty), ..m })
                .collect(),
            span,
        },
        _ => return ty,
    };
    let name = module.types[ty].name.clone();
    let span = module.types.get_span(ty);
    module.types.insert(Type { name, inner }, span)
}

#[derive(Clone, Copy)]
struct Types {
    u32: Handle<Type>,
    /// `__atomic_compare_exchange_result<u32>`: `old_value` (0), `exchanged` (1).
    exchange_result: Handle<Type>,
}

fn lower_function(
    function: &mut Function,
    info: &FunctionInfo,
    float_atomic_pointers: &[Handle<Expression>],
    types: Types,
) -> Result<(), LowerError> {
    let on_lowered = |_: &Function, pointer| float_atomic_pointers.contains(&pointer);
    // Loads of a lowered variable (`atomicLoad`) would now yield u32 where
    // the expressions after them expect f32.
    for (h, expr) in function.expressions.iter() {
        if let Expression::Load { pointer } = *expr {
            if on_lowered(function, pointer) {
                return refuse(function.expressions.get_span(h), "atomicLoad of an atomic<f32> (only atomicAdd, atomicSub and atomicStore are lowered)");
            }
        }
    }
    let body = std::mem::take(&mut function.body);
    let used = |e: Handle<Expression>| info[e].ref_count > 0;
    function.body = lower_block(function, body, &Ctx { on_lowered: &on_lowered, used: &used, types })?;
    Ok(())
}

/// What [`lower_block`] needs besides the function.
struct Ctx<'a> {
    /// The pointer pointed at an `atomic<f32>` before the retyping.
    on_lowered: &'a dyn Fn(&Function, Handle<Expression>) -> bool,
    /// The original expression is referred to.
    used: &'a dyn Fn(Handle<Expression>) -> bool,
    types: Types,
}

fn lower_block(function: &mut Function, block: Block, ctx: &Ctx<'_>) -> Result<Block, LowerError> {
    let on_lowered = ctx.on_lowered;
    let mut out = Block::with_capacity(block.len());
    for (statement, span) in block.span_into_iter() {
        let statement = match statement {
            Statement::Atomic { pointer, fun, value, result } if on_lowered(function, pointer) => {
                let op = match fun {
                    AtomicFunction::Add => BinaryOperator::Add,
                    AtomicFunction::Subtract => BinaryOperator::Subtract,
                    other => return refuse(span, format!("{other:?} on an atomic<f32> (only atomicAdd, atomicSub and atomicStore are lowered)")),
                };
                if result.is_some_and(ctx.used) {
                    return refuse(span, "an atomicAdd on an atomic<f32> whose result is used (only statement-form adds are lowered)");
                }
                compare_exchange_loop(function, &mut out, Site { pointer, op, value, result, span }, ctx.types);
                continue;
            }
            Statement::Store { pointer, value } if on_lowered(function, pointer) => {
                // atomicStore(p, v): the bits of v.
                let bits = emit(function, &mut out, span, |e| {
                    e.append(Expression::As { expr: value, kind: ScalarKind::Uint, convert: None }, span)
                });
                Statement::Store { pointer, value: bits }
            }
            Statement::Block(b) => Statement::Block(lower_block(function, b, ctx)?),
            Statement::If { condition, accept, reject } => Statement::If {
                condition,
                accept: lower_block(function, accept, ctx)?,
                reject: lower_block(function, reject, ctx)?,
            },
            Statement::Loop { body, continuing, break_if } => Statement::Loop {
                body: lower_block(function, body, ctx)?,
                continuing: lower_block(function, continuing, ctx)?,
                break_if,
            },
            Statement::Switch { selector, cases } => Statement::Switch {
                selector,
                cases: cases
                    .into_iter()
                    .map(|c| Ok(naga::SwitchCase { body: lower_block(function, c.body, ctx)?, ..c }))
                    .collect::<Result<_, LowerError>>()?,
            },
            other => other,
        };
        out.push(statement, span);
    }
    Ok(out)
}

/// Append the expressions `make` creates and an `Emit` of them to `block`;
/// returns what `make` returns.
fn emit<T>(
    function: &mut Function,
    block: &mut Block,
    span: Span,
    make: impl FnOnce(&mut naga::Arena<Expression>) -> T,
) -> T {
    let start = function.expressions.len();
    let value = make(&mut function.expressions);
    block.push(Statement::Emit(function.expressions.range_from(start)), span);
    value
}

/// One `atomicAdd`/`atomicSub` being lowered.
struct Site {
    pointer: Handle<Expression>,
    op: BinaryOperator,
    value: Handle<Expression>,
    /// Its (unused) result expression, if the front end made one.
    result: Option<Handle<Expression>>,
    span: Span,
}

/// Compare-exchange attempts made in straight-line code before the loop.
///
/// A CPU driver runs a workgroup's invocations in SIMD lanes (lavapipe: 8
/// on AVX2) and their atomics one lane after another; lanes that add to the
/// same word (every sample of a batch adding to one MLP weight) all read it
/// before the first exchange, so the k-th of them succeeds only on its k-th
/// attempt. lavapipe also stops every loop of a shader invocation once they
/// have run 65535 iterations between them (Mesa's
/// `LP_MAX_TGSI_LOOP_ITERATIONS`, "shared between every loop in a shader"),
/// silently: measured here, the naive MLP backward at width 128 ran past
/// it with one loop iteration per attempt and got wrong gradients. Eight
/// attempts as nested `if`s serve a full SIMD batch without a loop
/// iteration; only longer contention (other threads) reaches the loop. On a
/// GPU the extra attempts are code size only.
const TRIES_BEFORE_LOOP: usize = 8;

/// `p op= v` on the u32 bits of an f32, as the loop in the module docs,
/// with its first [`TRIES_BEFORE_LOOP`] trips unrolled into nested `if`s:
///
/// ```text
/// var old = atomicLoad(p);
/// let r = atomicCompareExchangeWeak(p, old, bitcast<u32>(bitcast<f32>(old) + v));
/// if !r.exchanged {
///     old = r.old_value;
///     ... (the same, TRIES_BEFORE_LOOP times in all, then the loop)
/// }
/// ```
fn compare_exchange_loop(function: &mut Function, block: &mut Block, site: Site, types: Types) {
    let Site { pointer, op, value, result, span } = site;
    // The value carried between attempts lives in a local (naga's IR has no
    // phi nodes; spv-out writes it as an OpVariable that drivers promote).
    let local = function.local_variables.append(
        LocalVariable { name: Some("cas_old".into()), ty: types.u32, init: None },
        span,
    );
    // A local's pointer is never emitted (naga: "needs pre-emit").
    let old_ptr = function.expressions.append(Expression::LocalVariable(local), span);
    let first = emit(function, block, span, |e| e.append(Expression::Load { pointer }, span));
    block.push(Statement::Store { pointer: old_ptr, value: first }, span);

    let attempt = Attempt { pointer, op, value, old_ptr, span, types };
    // Innermost first: the loop, then each straight-line attempt around it.
    let mut body = Block::new();
    let (exchanged, seen) = attempt.write(function, &mut body, None);
    body.push(
        Statement::If { condition: exchanged, accept: Block::from_vec(vec![Statement::Break]), reject: Block::new() },
        span,
    );
    body.push(Statement::Store { pointer: old_ptr, value: seen }, span);
    let mut rest = Block::new();
    rest.push(Statement::Loop { body, continuing: Block::new(), break_if: None }, span);
    for i in 0..TRIES_BEFORE_LOOP {
        // The add's unused result (the front end's) is the outermost attempt's.
        let reuse = if i + 1 == TRIES_BEFORE_LOOP { result } else { None };
        let mut tried = Block::new();
        let (exchanged, seen) = attempt.write(function, &mut tried, reuse);
        let mut retry = Block::from_vec(vec![Statement::Store { pointer: old_ptr, value: seen }]);
        retry.extend_block(rest);
        tried.push(Statement::If { condition: exchanged, accept: Block::new(), reject: retry }, span);
        rest = tried;
    }
    block.extend_block(rest);
}

/// One compare-exchange attempt of a [`compare_exchange_loop`].
struct Attempt {
    pointer: Handle<Expression>,
    op: BinaryOperator,
    value: Handle<Expression>,
    /// The local holding the bits last seen.
    old_ptr: Handle<Expression>,
    span: Span,
    types: Types,
}

impl Attempt {
    /// Append to `block`: `r = atomicCompareExchangeWeak(p, old, bits(f32(old) op v))`,
    /// with `reuse` as `r` if given. Returns `r.exchanged` and `r.old_value`.
    fn write(
        &self,
        function: &mut Function,
        block: &mut Block,
        reuse: Option<Handle<Expression>>,
    ) -> (Handle<Expression>, Handle<Expression>) {
        let Attempt { pointer, op, value, old_ptr, span, types } = *self;
        let (old, bits) = emit(function, block, span, |e| {
            let old = e.append(Expression::Load { pointer: old_ptr }, span);
            let old_f = e.append(Expression::As { expr: old, kind: ScalarKind::Float, convert: None }, span);
            let new_f = e.append(Expression::Binary { op, left: old_f, right: value }, span);
            let bits = e.append(Expression::As { expr: new_f, kind: ScalarKind::Uint, convert: None }, span);
            (old, bits)
        });
        // An atomic's result is defined by its statement, never emitted. An
        // expression nothing refers to and no statement defines would not
        // validate, so the add's unused result is given to an exchange.
        let exchange = Expression::AtomicResult { ty: types.exchange_result, comparison: true };
        let result = match reuse {
            Some(h) => {
                *function.expressions.get_mut(h) = exchange;
                h
            }
            None => function.expressions.append(exchange, span),
        };
        block.push(
            Statement::Atomic {
                pointer,
                fun: AtomicFunction::Exchange { compare: Some(old) },
                value: bits,
                result: Some(result),
            },
            span,
        );
        emit(function, block, span, |e| {
            let exchanged = e.append(Expression::AccessIndex { base: result, index: 1 }, span);
            let seen = e.append(Expression::AccessIndex { base: result, index: 0 }, span);
            (exchanged, seen)
        })
    }
}

#[cfg(test)]
mod tests {
    use naga::valid::{Capabilities, ValidationFlags, Validator};
    use naga::{AtomicFunction, Block, Statement};

    use super::TRIES_BEFORE_LOOP;

    /// (compare-exchanges, loops, atomic adds) in a block, recursively.
    fn count(block: &Block) -> (usize, usize, usize) {
        let mut n = (0, 0, 0);
        let mut add = |m: (usize, usize, usize)| {
            n.0 += m.0;
            n.1 += m.1;
            n.2 += m.2;
        };
        for s in block.iter() {
            match s {
                Statement::Atomic { fun: AtomicFunction::Exchange { compare: Some(_) }, .. } => add((1, 0, 0)),
                Statement::Atomic { fun: AtomicFunction::Add, .. } => add((0, 0, 1)),
                Statement::Loop { body, continuing, .. } => {
                    add((0, 1, 0));
                    add(count(body));
                    add(count(continuing));
                }
                Statement::If { accept, reject, .. } => {
                    add(count(accept));
                    add(count(reject));
                }
                Statement::Block(b) => add(count(b)),
                _ => {}
            }
        }
        n
    }

    #[test]
    fn one_add_becomes_straight_line_attempts_then_one_loop() {
        let src = "@group(0) @binding(0) var<storage, read_write> s: array<atomic<f32>>;\n\
                   @compute @workgroup_size(1) fn main() { atomicAdd(&s[0], 2.0); }\n";
        let mut module = naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{e}"));
        let info = Validator::new(ValidationFlags::all(), Capabilities::SHADER_FLOAT32_ATOMIC)
            .validate(&module)
            .unwrap_or_else(|e| panic!("{e:?}"));
        let lowered = super::lower(&mut module, &info).unwrap_or_else(|e| panic!("{}", e.message));
        assert_eq!(lowered.len(), 1);
        let f = &module.entry_points[0].function;
        let (exchanges, loops, adds) = count(&f.body);
        assert_eq!((exchanges, loops, adds), (TRIES_BEFORE_LOOP + 1, 1, 0));
        // No float atomic is left: the module validates without them.
        Validator::new(ValidationFlags::all(), Capabilities::empty())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{e:?}"));
    }
}
