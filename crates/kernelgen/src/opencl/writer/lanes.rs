//! Lane structs: a struct of 8 or 16 `f32` members (the wide MLP's
//! `Rows16`, a tile's 16 rows of one feature) written as OpenCL's `float8`
//! / `float16`, and a struct value built lane by lane from the same
//! expression (`Rows16(a.r0 + w * x.r0, ..., a.r15 + w * x.r15)`) written as
//! that expression on whole vectors (`a + w * x`).
//!
//! Why: on a CPU driver each work-item's code is what runs, so the width of
//! its vector operations is the width of the arithmetic. Written as 16
//! scalar operations, LLVM's SLP vectoriser merges them, but only up to the
//! CPU tuning's preferred width (256 bits on PoCL's `skylake-avx512`
//! target), while an explicit 16-wide vector type is lowered to 512-bit
//! instructions on a CPU that has them (docs/design.md, "512-bit vectors
//! on PoCL"). The same bits either way: each lane's expression is the one
//! the scalar code evaluates (a contracted `a + w * x` is one fused
//! multiply-add per lane in both).
//!
//! Which structs: exactly 8 or 16 members, all `f32`, at byte offsets 0, 4,
//! 8, ... with nothing after them, and never a member of another struct, so
//! that the layout of nothing else depends on the struct's C alignment. The
//! vector type is declared with 4-byte alignment, so that an array of them
//! in a buffer needs no more alignment than the struct did (the loads and
//! stores are unaligned ones, which cost nothing on aligned addresses).
//!
//! Which composes: each lane must be the same tree of `+ - * /`, negation,
//! `min`, `max`, `abs`, `fma`, float comparisons under `select`, literals,
//! values common to all lanes, and lane i of a lane struct value (member i
//! of the same value, read in lane i). Anything else (a load, a call, a
//! member other than the lane's own) leaves the compose lane by lane.

use std::collections::HashMap;

use naga::proc::TypeResolution;
use naga::{BinaryOperator, Expression, Handle, Literal, MathFunction, Module, ScalarKind, Type, TypeInner};

use super::{FnCtx, Writer};
use crate::Result;

/// Lane counts a struct may be written as a vector of.
const LANES: [usize; 2] = [8, 16];

/// The module's lane structs and their lane counts.
pub(super) fn lane_structs(module: &Module) -> HashMap<Handle<Type>, u32> {
    let mut nested = std::collections::HashSet::new();
    for (_, ty) in module.types.iter() {
        if let TypeInner::Struct { ref members, .. } = ty.inner {
            for m in members {
                nested.insert(element_type(module, m.ty));
            }
        }
    }
    let mut out = HashMap::new();
    for (handle, ty) in module.types.iter() {
        let TypeInner::Struct { ref members, span } = ty.inner else {
            continue;
        };
        let n = members.len();
        let f32_at = |i: usize, m: &naga::StructMember| {
            m.offset as usize == 4 * i
                && matches!(module.types[m.ty].inner, TypeInner::Scalar(s) if s == naga::Scalar::F32)
        };
        if LANES.contains(&n)
            && span as usize == 4 * n
            && members.iter().enumerate().all(|(i, m)| f32_at(i, m))
            && !nested.contains(&handle)
        {
            out.insert(handle, n as u32);
        }
    }
    out
}

/// The type an array (of arrays) holds, or the type itself.
fn element_type(module: &Module, ty: Handle<Type>) -> Handle<Type> {
    match module.types[ty].inner {
        TypeInner::Array { base, .. } => element_type(module, base),
        _ => ty,
    }
}

/// OpenCL's name for lane `i`'s component (`.s0` .. `.s9`, `.sa` .. `.sf`).
pub(super) fn component(i: u32) -> String {
    format!("s{i:x}")
}

/// A lane-wise expression, as written.
#[derive(Clone, Debug, PartialEq)]
enum LaneValue {
    /// The same value in every lane (a scalar; OpenCL widens it where a
    /// vector operand stands beside it).
    Common(String),
    /// A vector of the lane type.
    Vector(String),
    /// A comparison's result, a vector of 0 / -1 (for `select`).
    Mask(String),
}

impl LaneValue {
    fn text(&self) -> String {
        match self {
            LaneValue::Common(s) | LaneValue::Vector(s) | LaneValue::Mask(s) => s.clone(),
        }
    }
}

impl Writer<'_> {
    /// The lane count of `ty` if it is a lane struct.
    pub(super) fn lanes_of(&self, ty: Handle<Type>) -> Option<u32> {
        self.lane_structs.get(&ty).copied()
    }

    /// `components` (one per lane of the lane struct `ty`) as one vector
    /// expression, if every lane is the same expression on its own lane.
    pub(super) fn lane_compose(
        &self,
        ctx: &FnCtx,
        ty: Handle<Type>,
        components: &[Handle<Expression>],
    ) -> Result<Option<String>> {
        let Some(n) = self.lanes_of(ty) else {
            return Ok(None);
        };
        if components.len() != n as usize {
            return Ok(None);
        }
        let name = self.type_name(ty)?;
        Ok(match self.lane_value(ctx, ty, components)? {
            Some(LaneValue::Vector(v)) => Some(v),
            Some(LaneValue::Common(s)) => Some(format!("(({name})({s}))")),
            Some(LaneValue::Mask(_)) | None => None,
        })
    }

    /// The lanes `hs` as one lane-wise value, or `None` if they differ in
    /// more than the lane they read.
    fn lane_value(&self, ctx: &FnCtx, ty: Handle<Type>, hs: &[Handle<Expression>]) -> Result<Option<LaneValue>> {
        let first = hs[0];
        let is_f32 = |h: Handle<Expression>| matches!(*self.resolve(ctx, h), TypeInner::Scalar(s) if s == naga::Scalar::F32);
        if !hs.iter().all(|&h| is_f32(h) || matches!(*self.resolve(ctx, h), TypeInner::Scalar(s) if s.kind == ScalarKind::Bool)) {
            return Ok(None);
        }
        let exprs = &ctx.function.expressions;
        // One value for every lane: the same expression, or equal literals.
        if hs.iter().all(|&h| h == first) {
            return Ok(is_f32(first).then(|| self.value(ctx, first)).transpose()?.map(LaneValue::Common));
        }
        if let Expression::Literal(lit) = exprs[first] {
            let same = |h: Handle<Expression>| matches!(exprs[h], Expression::Literal(l) if same_literal(l, lit));
            if hs.iter().all(|&h| same(h)) && is_f32(first) {
                return Ok(Some(LaneValue::Common(self.literal(lit)?)));
            }
            return Ok(None);
        }
        // Different expressions in different lanes: the same operation on
        // lane-wise operands (`operands` is None where a lane's operation
        // differs from lane 0's).
        Ok(match exprs[first] {
            Expression::AccessIndex { base, .. } => {
                let own_lane = hs.iter().enumerate().all(|(i, &h)| {
                    matches!(exprs[h], Expression::AccessIndex { base: b, index } if b == base && index as usize == i)
                });
                let base_is_lane_struct = matches!(ctx.info[base].ty, TypeResolution::Handle(t) if t == ty);
                (own_lane && base_is_lane_struct).then(|| self.value(ctx, base)).transpose()?.map(LaneValue::Vector)
            }
            Expression::Unary { op: naga::UnaryOperator::Negate, .. } => {
                let Some(operands) = operands(hs, exprs, |e| match *e {
                    Expression::Unary { op: naga::UnaryOperator::Negate, expr } => Some(vec![expr]),
                    _ => None,
                }) else {
                    return Ok(None);
                };
                match self.lane_value(ctx, ty, &operands[0])? {
                    Some(LaneValue::Common(s)) => Some(LaneValue::Common(format!("(-{s})"))),
                    Some(LaneValue::Vector(v)) => Some(LaneValue::Vector(format!("(-{v})"))),
                    _ => None,
                }
            }
            Expression::Binary { op, left, .. } => {
                if !is_f32(left) {
                    return Ok(None);
                }
                let Some(operands) = operands(hs, exprs, |e| match *e {
                    Expression::Binary { op: o, left, right } if o == op => Some(vec![left, right]),
                    _ => None,
                }) else {
                    return Ok(None);
                };
                let (Some(l), Some(r)) =
                    (self.lane_value(ctx, ty, &operands[0])?, self.lane_value(ctx, ty, &operands[1])?)
                else {
                    return Ok(None);
                };
                lane_binary(op, l, r)
            }
            Expression::Math { fun, .. } => {
                let name = match fun {
                    MathFunction::Max => "fmax",
                    MathFunction::Min => "fmin",
                    MathFunction::Abs => "fabs",
                    MathFunction::Fma => "fma",
                    _ => return Ok(None),
                };
                let Some(operands) = operands(hs, exprs, |e| match *e {
                    Expression::Math { fun: f, arg, arg1, arg2, arg3 } if f == fun => {
                        Some([Some(arg), arg1, arg2, arg3].into_iter().flatten().collect())
                    }
                    _ => None,
                }) else {
                    return Ok(None);
                };
                let mut args = Vec::new();
                for lanes in &operands {
                    match self.lane_value(ctx, ty, lanes)? {
                        Some(v @ (LaneValue::Common(_) | LaneValue::Vector(_))) => args.push(v),
                        _ => return Ok(None),
                    }
                }
                if args.iter().all(|a| matches!(a, LaneValue::Common(_))) {
                    // Lane-invariant: evaluated once, as the scalar code would.
                    let list: Vec<String> = args.iter().map(LaneValue::text).collect();
                    Some(LaneValue::Common(format!("{name}({})", list.join(", "))))
                } else {
                    let list: Vec<String> = args.iter().map(|a| self.lane_vector_text(ty, a)).collect::<Result<_>>()?;
                    Some(LaneValue::Vector(format!("{name}({})", list.join(", "))))
                }
            }
            Expression::Select { .. } => {
                let Some(operands) = operands(hs, exprs, |e| match *e {
                    Expression::Select { condition, accept, reject } => Some(vec![condition, accept, reject]),
                    _ => None,
                }) else {
                    return Ok(None);
                };
                let condition = self.lane_value(ctx, ty, &operands[0])?;
                let accept = self.lane_value(ctx, ty, &operands[1])?;
                let reject = self.lane_value(ctx, ty, &operands[2])?;
                match (condition, accept, reject) {
                    (Some(LaneValue::Mask(c)), Some(a), Some(r))
                        if !matches!(a, LaneValue::Mask(_)) && !matches!(r, LaneValue::Mask(_)) =>
                    {
                        // OpenCL's select(b, a, c) takes a where c's lane is
                        // true (-1): WGSL's select(reject, accept, c).
                        Some(LaneValue::Vector(format!(
                            "select({}, {}, {c})",
                            self.lane_vector_text(ty, &r)?,
                            self.lane_vector_text(ty, &a)?
                        )))
                    }
                    _ => None,
                }
            }
            _ => None,
        })
    }

    /// A value as a vector of the lane type (a common value splatted).
    fn lane_vector_text(&self, ty: Handle<Type>, v: &LaneValue) -> Result<String> {
        Ok(match v {
            LaneValue::Common(s) => format!("(({})({s}))", self.type_name(ty)?),
            LaneValue::Vector(s) | LaneValue::Mask(s) => s.clone(),
        })
    }
}

/// `l op r` lane-wise: arithmetic stays common or a vector, a comparison
/// with a vector side is a mask.
fn lane_binary(op: BinaryOperator, l: LaneValue, r: LaneValue) -> Option<LaneValue> {
    use BinaryOperator as B;
    if matches!(l, LaneValue::Mask(_)) || matches!(r, LaneValue::Mask(_)) {
        return None;
    }
    let common = matches!(l, LaneValue::Common(_)) && matches!(r, LaneValue::Common(_));
    let (symbol, comparison) = match op {
        B::Add => ("+", false),
        B::Subtract => ("-", false),
        B::Multiply => ("*", false),
        B::Divide => ("/", false),
        B::Less => ("<", true),
        B::LessEqual => ("<=", true),
        B::Greater => (">", true),
        B::GreaterEqual => (">=", true),
        B::Equal => ("==", true),
        B::NotEqual => ("!=", true),
        _ => return None,
    };
    let e = format!("({} {symbol} {})", l.text(), r.text());
    Some(match (comparison, common) {
        // A lane-invariant condition would be a scalar bool, which
        // OpenCL's vector select does not take.
        (true, true) => return None,
        (true, false) => LaneValue::Mask(e),
        (false, true) => LaneValue::Common(e),
        (false, false) => LaneValue::Vector(e),
    })
}

/// The operands of each lane's expression, grouped by operand: `out[k][i]`
/// is lane i's k-th operand, or `None` if some lane's expression is of
/// another kind or arity.
fn operands(
    hs: &[Handle<Expression>],
    exprs: &naga::Arena<Expression>,
    of: impl Fn(&Expression) -> Option<Vec<Handle<Expression>>>,
) -> Option<Vec<Vec<Handle<Expression>>>> {
    let per_lane: Vec<Vec<Handle<Expression>>> = hs.iter().map(|&h| of(&exprs[h])).collect::<Option<_>>()?;
    let arity = per_lane[0].len();
    if per_lane.iter().any(|o| o.len() != arity) {
        return None;
    }
    Some((0..arity).map(|k| per_lane.iter().map(|o| o[k]).collect()).collect())
}

/// Literals equal bit for bit (so -0.0 and 0.0 differ, as they would in a
/// lane's own code).
fn same_literal(a: Literal, b: Literal) -> bool {
    match (a, b) {
        (Literal::F32(x), Literal::F32(y)) => x.to_bits() == y.to_bits(),
        (x, y) => x == y,
    }
}
