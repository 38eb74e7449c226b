//! The fit-a-batch check across backends: every available backend fits the
//! same batch from the same initial weights, and their loss curves must
//! agree with the reference's over the first steps.
//!
//! Tolerance model: each backend evaluates the same f32 operations in its
//! own order (atomics, fused multiply-adds, exp), so after the first step the
//! parameters differ by rounding (~1e-7 relative), and Adam's normalised
//! steps amplify such differences only slowly at first (measured here: at
//! most 3e-7 relative over 10 steps between lavapipe, PoCL and the f64
//! reference). Over the first AGREE_STEPS steps the losses must agree to
//! AGREE_REL relative, 30x above that; later the
//! trajectories may drift apart (training is chaotic), which is why only
//! the fall of the loss is asserted there (tests/src/cases/network.rs).

use yamata::BackendKind;
use yamata_conformance::cases::{every_backend_required, network};

const AGREE_STEPS: usize = 10;
const AGREE_REL: f64 = 1e-5;

#[test]
fn early_loss_curves_agree_across_backends() {
    let mut curves = Vec::new();
    for backend in BackendKind::ALL {
        match yamata::probe(backend) {
            Ok(ds) if !ds.is_empty() => {
                let curve = network::fit_batch_curve(ds[0].as_ref(), AGREE_STEPS)
                    .unwrap_or_else(|e| panic!("{backend}: {e}"));
                curves.push((backend, curve));
            }
            other => {
                let why = other.err().map_or("no device".to_string(), |e| e.to_string());
                assert!(!every_backend_required(), "{backend} is required in CI: {why}");
                eprintln!("skipping {backend}: {why}");
            }
        }
    }
    let Some((_, reference)) = curves.iter().find(|(b, _)| *b == BackendKind::Cpu).cloned() else {
        panic!("the cpu reference is always available");
    };
    for (backend, curve) in &curves {
        println!("{backend:<7} {:?}", curve.iter().map(|v| format!("{v:.6e}")).collect::<Vec<_>>());
        for (step, (a, b)) in curve.iter().zip(&reference).enumerate() {
            let rel = (a - b).abs() / b.abs();
            assert!(rel <= AGREE_REL, "{backend} step {step}: loss {a:e} vs cpu {b:e} (rel {rel:.2e} > {AGREE_REL:e})");
        }
    }
}
