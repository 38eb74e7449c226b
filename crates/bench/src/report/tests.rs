use super::*;
use crate::kernels::KernelRow;
use crate::timing::Timing;
use yamata_conformance::workloads::Limit;

fn kernel_row(backend: &str, variant: &str, within: bool) -> KernelRow {
    KernelRow {
        family: "reduce".into(),
        variant: variant.into(),
        backend: backend.into(),
        device: "dev".into(),
        unit: "floats".into(),
        items: 16,
        timing: Some(Timing { runs: 3, median_s: 1e-3, best_s: 9e-4 }),
        items_per_s: Some(1.6e4),
        gflops: Some(1.6e-5),
        gbs: Some(6.4e-5),
        limit: Limit::Memory,
        fraction_of_limit: Some(1e-5),
        vs_fastest: Some(1.0),
        max_rel_error: Some(1e-7),
        max_abs_error: Some(1e-7),
        bound_at_worst: Some(1e-6),
        worst_error_over_bound: Some(if within { 0.1 } else { 2.0 }),
        elements_checked: 1,
        within_bounds: within,
        prepare_s: 0.1,
        check_s: 0.1,
        error: None,
    }
}

fn report(backends: &[&str]) -> Report {
    Report {
        format: FORMAT,
        date: utc_now(),
        command: "yamata bench --quick".into(),
        host_cpu: host_cpu(),
        plan: Plan::new(&BenchOptions { seconds: 1.0, quick: true, data: None, out: "x".into(), command: String::new() }),
        seconds: 1.0,
        limits: Limits { sgemm_gflops: 100.0, sgemm_n: 512, copy_gbs: 10.0, update_gbs: 12.0, copy_mib: 64, threads: 2 },
        backends: backends.iter().map(|b| BackendRow { backend: b.to_string(), device: "dev".into(), device_type: "Cpu".into() }).collect(),
        unavailable: Vec::new(),
        kernels: Vec::new(),
        data: "scene".into(),
        end_to_end: Vec::new(),
        step_profiles: Vec::new(),
        tradeoff_backend: None,
        training_tradeoffs: Vec::new(),
        rendering_tradeoffs: Vec::new(),
    }
}

#[test]
fn an_empty_report_misses_every_section_for_every_backend() {
    let r = report(&["cpu", "opencl"]);
    let missing = r.missing();
    for want in ["kernels: no rows", "end to end: no row for cpu", "end to end: no row for opencl", "trade-offs: no backend", "skipping: no training row `default`"] {
        assert!(missing.iter().any(|m| m.starts_with(want)), "{want} not in {missing:?}");
    }
}

#[test]
fn a_kernel_row_missing_for_one_backend_or_outside_its_bound_is_reported() {
    let mut r = report(&["cpu", "opencl"]);
    r.kernels = vec![kernel_row("cpu", "sum", true), kernel_row("cpu", "max", true), kernel_row("opencl", "max", false)];
    let missing = r.missing();
    assert!(missing.contains(&"kernels: reduce sum: no row for opencl".to_string()), "{missing:?}");
    assert!(missing.iter().any(|m| m.starts_with("kernels: reduce max on opencl: error outside its bound")), "{missing:?}");
    assert!(!missing.iter().any(|m| m.contains("on cpu")), "{missing:?}");
}

#[test]
fn the_json_reads_back_and_a_bad_field_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let mut r = report(&["cpu"]);
    r.kernels = vec![kernel_row("cpu", "sum", true)];
    r.write(dir.path()).unwrap();
    let back = Report::read(&dir.path().join("report.json")).unwrap();
    assert_eq!(back.kernels.len(), 1);
    assert_eq!(back.missing(), r.missing());
    for plot in [PSNR_PLOT, TRAINING_PLOT, RENDERING_PLOT] {
        let svg = std::fs::read_to_string(dir.path().join(plot)).unwrap();
        assert!(svg.contains("<svg"), "{plot}");
    }
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    for section in ["## 1.", "## 2.", "### reduce", "## 3.", "## 4.", "## 5.", "## Incomplete"] {
        assert!(md.contains(section), "{section} not in report.md");
    }
    let text = std::fs::read_to_string(dir.path().join("report.json")).unwrap().replace("\"sgemm_gflops\": 100.0", "\"sgemm_gflops\": \"fast\"");
    std::fs::write(dir.path().join("bad.json"), text).unwrap();
    let e = Report::read(&dir.path().join("bad.json")).unwrap_err().to_string();
    assert!(e.contains("bad.json") && e.contains("limits.sgemm_gflops"), "{e}");
}

#[test]
fn utc_dates_are_civil() {
    let d = utc_now();
    assert_eq!(d.len(), 16, "{d}");
    assert!(d.starts_with("20"), "{d}");
}
