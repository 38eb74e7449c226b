use yamata::ops::scan::ExclusiveScan;
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_reference as reference;

use super::{CaseResult, Outcome};
use crate::compare::{u32_to_f64, Comparison};
use crate::{inputs, tolerance};

/// Sizes around block boundaries, and one that needs three levels.
const SIZES: &[usize] = &[1, 255, 256, 257, 65_537, 300_001];

pub fn exclusive(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("scan.exclusive");
    let scan = ExclusiveScan::new(device, *SIZES.iter().max().unwrap_or(&1) as u32)?;
    let mut all = Comparison::default();
    for &n in SIZES {
        let values = inputs::uniform_u32(&mut rng, n, 4);
        let input = TypedBuffer::from_slice(device, &values)?;
        let output = TypedBuffer::<u32>::new(device, n)?;
        let mut rec = Recording::new();
        scan.record(&mut rec, &input, &output, n as u32)?;
        rec.submit(device, SubmitOptions::default())?;
        let got = output.read(device)?;
        let want = reference::scan::exclusive_scan(&values);
        all = all.merge(Comparison::uniform(&u32_to_f64(&got), &u32_to_f64(&want), tolerance::EXACT));
    }
    Ok(vec![Outcome::new("scan.exclusive", all).with_note(format!("exact; n in {SIZES:?}"))])
}
