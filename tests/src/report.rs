//! The conformance table: kernel x backend x max abs err x max rel err x
//! bound x pass.

use serde::Serialize;

use crate::Comparison;

#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub kernel: String,
    pub backend: String,
    pub device: String,
    pub elements: usize,
    pub max_abs_err: f64,
    pub max_rel_err: f64,
    /// The bound at the element closest to (or furthest past) its bound.
    pub bound: f64,
    /// Largest error / bound over all elements (pass: <= 1).
    pub worst_ratio: f64,
    pub pass: bool,
    /// The first failure, an error, or what else was checked.
    pub note: String,
}

impl Row {
    pub fn from_comparison(kernel: &str, backend: &str, device: &str, c: &Comparison, note: &str) -> Self {
        let mut note = note.to_string();
        if let Some(f) = &c.first_failure {
            note = if note.is_empty() { f.clone() } else { format!("{note}; {f}") };
        }
        Row {
            kernel: kernel.into(),
            backend: backend.into(),
            device: device.into(),
            elements: c.elements,
            max_abs_err: c.max_abs,
            max_rel_err: c.max_rel,
            bound: c.bound_at_worst,
            worst_ratio: c.worst_ratio,
            pass: c.passed(),
            note,
        }
    }

    pub fn failure(kernel: &str, backend: &str, device: &str, why: String) -> Self {
        Row {
            kernel: kernel.into(),
            backend: backend.into(),
            device: device.into(),
            elements: 0,
            max_abs_err: f64::NAN,
            max_rel_err: f64::NAN,
            bound: f64::NAN,
            worst_ratio: f64::NAN,
            pass: false,
            note: why,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Unavailable {
    pub backend: String,
    pub reason: String,
    /// In CI every backend must run: a missing one fails the suite.
    pub required: bool,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct Report {
    pub rows: Vec<Row>,
    pub unavailable: Vec<Unavailable>,
}

impl Report {
    /// Every row passed, no required backend is missing, and something was
    /// checked at all: a suite of zero rows (a `--filter` matching no case,
    /// no device) fails rather than passing on nothing.
    pub fn passed(&self) -> bool {
        self.failures() == 0
    }

    pub fn failures(&self) -> usize {
        self.rows.iter().filter(|r| !r.pass).count()
            + self.unavailable.iter().filter(|u| u.required).count()
            + usize::from(self.rows.is_empty())
    }

    /// The table, one row per kernel x backend.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<40} {:<8} {:>9} {:>11} {:>11} {:>11} {:>9}  pass",
            "kernel", "backend", "elements", "max abs err", "max rel err", "bound", "err/bound"
        );
        for r in &self.rows {
            let _ = writeln!(
                s,
                "{:<40} {:<8} {:>9} {:>11.3e} {:>11.3e} {:>11.3e} {:>9.3}  {}{}",
                r.kernel,
                r.backend,
                r.elements,
                r.max_abs_err,
                r.max_rel_err,
                r.bound,
                r.worst_ratio,
                if r.pass { "ok" } else { "FAIL" },
                if r.note.is_empty() { String::new() } else { format!("  ({})", r.note) }
            );
        }
        for u in &self.unavailable {
            let _ = writeln!(
                s,
                "{:<40} {:<8} unavailable: {}{}",
                "*",
                u.backend,
                u.reason,
                if u.required { "  FAIL (CI requires every backend)" } else { "  (skipped)" }
            );
        }
        if self.rows.is_empty() {
            let _ = writeln!(s, "no rows: nothing was checked (a --filter that matches no case, or no device)  FAIL");
        }
        let passed = self.rows.iter().filter(|r| r.pass).count();
        let _ = writeln!(s, "\n{passed} passed, {} failed", self.failures());
        s
    }
}
