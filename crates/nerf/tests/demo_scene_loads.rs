//! The built-in scene (written by the analytic ray tracer) is a valid
//! NeRF-synthetic dataset for the loader: every split loads, with the
//! cameras the scene wrote and both empty and covered pixels.

use yamata_nerf::dataset::{load_blender, Background, LoadOptions, Split};
use yamata_nerf::scene::{write_nerf_synthetic, SceneOptions};

#[test]
fn the_demo_scene_loads_as_nerf_synthetic() {
    let dir = tempfile::tempdir().expect("a temp dir");
    let opts = SceneOptions { width: 24, height: 16, n_train: 4, n_val: 1, n_test: 2, seed: 3 };
    write_nerf_synthetic(dir.path(), opts).unwrap_or_else(|e| panic!("{e}"));
    for (split, n) in [(Split::Train, 4), (Split::Val, 1), (Split::Test, 2)] {
        let ds = load_blender(dir.path(), split, LoadOptions::default()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((ds.width, ds.height, ds.images.len(), ds.cameras.len()), (24, 16, n, n));
        // Cameras at radius 4 around the origin (the scene's convention).
        for c in &ds.cameras {
            let eye = [c.c2w[0][3], c.c2w[1][3], c.c2w[2][3]];
            let r = (eye[0] * eye[0] + eye[1] * eye[1] + eye[2] * eye[2]).sqrt();
            assert!((r - 4.0).abs() < 1e-4, "camera radius {r}");
        }
        let alpha: Vec<f32> = ds.images.iter().flat_map(|im| (0..im.pixel_count()).map(|i| im.rgba(i)[3])).collect();
        assert!(alpha.contains(&0.0) && alpha.contains(&1.0));
        // Composited on white, empty pixels are exactly white.
        let white = Background::White.composite(&ds.images[0], 0);
        let first_empty = (0..ds.images[0].pixel_count()).position(|i| ds.images[0].rgba(i)[3] == 0.0);
        if let Some(i) = first_empty {
            assert_eq!(&white[3 * i..3 * i + 3], &[1.0, 1.0, 1.0]);
        }
    }
}
