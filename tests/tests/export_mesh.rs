//! Exports of a trained run against the built-in scene's analytic surfaces
//! (issue 12): the built-in scene is trained on opencl (PoCL in CI) with
//! the CLI's CPU-driver defaults, then
//! - `export::field_mesh`: the mesh's vertices that a training camera can
//!   see (the analytic tracer decides what is visible) lie within one voxel
//!   of the true surface on average, and no triangle is degenerate;
//! - `export::surface_points`: the training pixels' expected surface
//!   points lie within one voxel of the true surface on average.
//!
//! Vertices no camera sees are left out of the distance: the field has
//! never been told what is inside a solid or under the pedestal, and any
//! density there is as good as any other (instant-ngp's meshes have the
//! same insides). Floaters in free space are visible and count.
//! The watertightness of the extraction itself is tested on an analytic
//! sphere beside the marching cubes (`nerf::export::marching_cubes`).

use yamata::BackendKind;
use yamata_conformance::cases::device_or_skip;
use yamata_nerf::dataset::Split;
use yamata_nerf::export::{self, MeshOptions, PointOptions};
use yamata_nerf::run::{self, Budget, TrainJob};
use yamata_nerf::scene::tracer::Scene;
use yamata_nerf::scene::{write_nerf_synthetic, SceneOptions};
use yamata_nerf::train::MachineDefaults;

const SCENE: SceneOptions = SceneOptions { width: 64, height: 64, n_train: 32, n_val: 1, n_test: 2, seed: 11 };
const STEPS: u64 = 800;
/// Lattice points per axis: a voxel is 3.03 / 64 = 0.047 world units, about
/// a pixel of the 64-pixel training views at the object's distance.
const RES: u32 = 64;

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

#[test]
fn a_trained_field_exports_its_surfaces() {
    let Some(device) = device_or_skip(BackendKind::OpenCl, "export_mesh") else { return };
    let data = tempfile::tempdir().unwrap();
    write_nerf_synthetic(data.path(), SCENE).unwrap();
    let out = tempfile::tempdir().unwrap();
    let m = MachineDefaults::for_device(device.info());
    let train = run::load_split(data.path(), Split::Train, 1).unwrap();
    let job = TrainJob {
        curve_points: 2,
        curve_rays: 256,
        ..TrainJob::new(
            data.path(),
            out.path(),
            Budget::Steps(STEPS),
            m.settings(),
            Some(m.network(f64::from(train.aabb_scale))),
            device.info(),
        )
    };
    let metrics = run::train(device.clone(), &job, &mut |_| {}).unwrap();
    let (field, _) = run::load_field(device, out.path()).unwrap();
    let scene = Scene::builtin();
    let eyes: Vec<[f64; 3]> = train.cameras.iter().map(|c| [0, 1, 2].map(|a| f64::from(c.c2w[a][3]))).collect();

    let e = export::field_mesh(&field, MeshOptions { res: RES, ..MeshOptions::default() }, &mut |_, _| {}).unwrap();
    let voxel = f64::from(e.voxel[0]);
    let mesh = &e.mesh;
    assert!(mesh.triangles.len() > 1000, "{} triangles", mesh.triangles.len());
    let mut visible = Vec::new();
    for p in &mesh.positions {
        let p = p.map(f64::from);
        if eyes.iter().any(|&eye| scene.visible_from(eye, p, 2.0 * voxel)) {
            visible.push(scene.surface_distance(p));
        }
    }
    let degenerate = mesh
        .triangles
        .iter()
        .filter(|t| t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || mesh.triangle_area(**t) <= 0.0)
        .count();
    let within = visible.iter().filter(|&&d| d < voxel).count() as f64 / visible.len().max(1) as f64;
    println!(
        "trained {} steps to {:.2} dB; mesh {} vertices ({} visible), {} triangles; visible vertices: mean distance {:.4} \
         ({:.2} voxels), {:.1}% within a voxel; {} degenerate triangles",
        metrics.steps,
        metrics.psnr,
        mesh.positions.len(),
        visible.len(),
        mesh.triangles.len(),
        mean(&visible),
        mean(&visible) / voxel,
        100.0 * within,
        degenerate
    );
    assert!(visible.len() * 2 > mesh.positions.len(), "most of the mesh is visible: {} of {}", visible.len(), mesh.positions.len());
    assert!(mean(&visible) < voxel, "visible vertices lie {:.4} from the surface on average, a voxel is {voxel:.4}", mean(&visible));
    assert_eq!(degenerate, 0);
    // The colours come from the network: the scene is not one colour.
    let distinct: std::collections::HashSet<[u8; 3]> = mesh.colors.iter().copied().collect();
    assert!(distinct.len() > 100, "{} distinct vertex colours", distinct.len());

    let (cloud, empty) = export::surface_points(&field, &train, PointOptions { downscale: 1, ..PointOptions::default() }, &mut |_, _| {}).unwrap();
    let d: Vec<f64> = cloud.positions.iter().map(|p| scene.surface_distance(p.map(f64::from))).collect();
    println!("points: {} ({} background pixels): mean distance {:.4} ({:.2} voxels)", cloud.positions.len(), empty, mean(&d), mean(&d) / voxel);
    assert_eq!(cloud.positions.len() as u64 + empty, SCENE.n_train as u64 * u64::from(SCENE.width * SCENE.height));
    assert!(cloud.positions.len() as u64 > empty / 4, "the object covers a good part of the views");
    assert!(mean(&d) < voxel, "surface points lie {:.4} from the surface on average", mean(&d));
}
