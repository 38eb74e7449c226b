//! Element-wise comparison of a backend's output with the reference.

/// The outcome of comparing one output array with its reference under
/// per-element bounds.
#[derive(Clone, Debug, Default)]
pub struct Comparison {
    pub elements: usize,
    /// Largest |got - want|.
    pub max_abs: f64,
    /// Largest |got - want| / |want| over elements with want != 0.
    pub max_rel: f64,
    /// The element with the largest err / bound: its bound, and that ratio
    /// (pass means ratio <= 1).
    pub bound_at_worst: f64,
    pub worst_ratio: f64,
    /// Elements outside their bound (NaN where a number was expected counts).
    pub failures: usize,
    /// First failing element, for the report.
    pub first_failure: Option<String>,
}

impl Comparison {
    pub fn passed(&self) -> bool {
        self.failures == 0
    }

    /// Compare `got` against `want` with per-element `bound`.
    /// NaN is equal to NaN (propagation is checked that way); a NaN on one
    /// side only always fails.
    pub fn new(got: &[f64], want: &[f64], bound: &[f64]) -> Self {
        assert_eq!(got.len(), want.len(), "comparison of arrays of different lengths");
        assert_eq!(got.len(), bound.len(), "one bound per element");
        let mut c = Comparison { elements: got.len(), ..Default::default() };
        for i in 0..got.len() {
            let (g, w, b) = (got[i], want[i], bound[i]);
            if g.is_nan() && w.is_nan() {
                continue;
            }
            let err = if g == w { 0.0 } else { (g - w).abs() };
            // A NaN bound is a bug in the model, never a free pass.
            let bad = err.is_nan() || b.is_nan() || err > b;
            if !err.is_nan() {
                c.max_abs = c.max_abs.max(err);
                if w != 0.0 {
                    c.max_rel = c.max_rel.max(err / w.abs());
                }
            }
            let ratio = if err == 0.0 { 0.0 } else if b > 0.0 { err / b } else { f64::INFINITY };
            if ratio > c.worst_ratio || (ratio.is_nan() && !c.worst_ratio.is_nan()) {
                c.worst_ratio = if ratio.is_nan() { f64::INFINITY } else { ratio };
                c.bound_at_worst = b;
            }
            if bad {
                c.failures += 1;
                if c.first_failure.is_none() {
                    c.first_failure = Some(format!("element {i}: got {g:e}, want {w:e}, bound {b:e}"));
                }
            }
        }
        if c.worst_ratio == 0.0 && !bound.is_empty() {
            c.bound_at_worst = bound.iter().cloned().fold(f64::INFINITY, f64::min);
        }
        c
    }

    /// Same with one bound for every element.
    pub fn uniform(got: &[f64], want: &[f64], bound: f64) -> Self {
        Self::new(got, want, &vec![bound; got.len()])
    }

    /// Merge another comparison of more outputs of the same kernel.
    pub fn merge(mut self, other: Comparison) -> Self {
        self.elements += other.elements;
        self.max_abs = self.max_abs.max(other.max_abs);
        self.max_rel = self.max_rel.max(other.max_rel);
        if other.worst_ratio > self.worst_ratio {
            self.worst_ratio = other.worst_ratio;
            self.bound_at_worst = other.bound_at_worst;
        }
        self.failures += other.failures;
        if self.first_failure.is_none() {
            self.first_failure = other.first_failure;
        }
        self
    }
}

pub fn to_f64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

pub fn u32_to_f64(v: &[u32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detects_errors_outside_bounds_and_lone_nans() {
        let c = Comparison::uniform(&[1.0, 2.0 + 1e-3], &[1.0, 2.0], 1e-4);
        assert_eq!(c.failures, 1);
        assert!(c.worst_ratio > 1.0);
        let c = Comparison::uniform(&[f64::NAN], &[1.0], 1.0);
        assert_eq!(c.failures, 1);
        let c = Comparison::uniform(&[f64::NAN, 1.0], &[f64::NAN, 1.0], 0.0);
        assert!(c.passed());
        let c = Comparison::uniform(&[1.0], &[1.0 + 1e-9], 0.0);
        assert!(!c.passed(), "an exact bound admits no error");
    }
}
