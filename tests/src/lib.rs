//! The cross-backend conformance suite: every kernel on every available
//! backend, on the same seeded inputs, against the plain-Rust reference
//! (f64), with tolerances from a stated error model ([`tolerance`]).
//!
//! [`workloads`]: the same kernels on representative inputs at bench sizes,
//! timed by `yamata bench` and checked with the cases' compare functions.
//!
//! One library, two drivers: `cargo test` (tests/conformance.rs, one test per
//! case per backend) and `yamata conformance [--json]` (one table).

pub mod captures;
pub mod cases;
pub mod compare;
pub mod inputs;
pub mod report;
pub mod tiny;
pub mod tolerance;
pub mod workloads;

pub use cases::{Case, CASES};
pub use compare::Comparison;
pub use report::{Report, Row};
