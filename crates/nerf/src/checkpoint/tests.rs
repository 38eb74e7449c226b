use super::*;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde_json::json;

/// A checkpoint shaped like the trainer's: matrices, a scalar, an empty
/// tensor, a U32 bitfield, and nested metadata.
fn sample(seed: u64) -> Checkpoint {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut ck = Checkpoint::new(json!({
        "config": {"encoding": {"otype": "HashGrid", "n_levels": 16}, "network": {"n_neurons": 64}},
        "dataset": {"aabb": [[-1.5, -1.5, -1.5], [1.5, 1.5, 1.5]], "scale": 0.33, "offset": [0.5, 0.5, 0.5]},
        "step": 1000 + seed,
        "optimizer": {"adam_step": 1000 + seed, "learning_rate": 0.01},
        "occupancy": {"resolution": 128, "cascades": 1},
        "backend": "cpu",
    }));
    ck.insert(
        "grid.params",
        Tensor::f32(vec![2, 3], (0..6).map(|_| rng.random::<f32>()).collect()),
    );
    ck.insert(
        "mlp.params",
        Tensor::f32(
            vec![4, 2, 2],
            (0..16).map(|_| rng.random::<f32>() - 0.5).collect(),
        ),
    );
    ck.insert("loss_scale", Tensor::f32(vec![], vec![128.0]));
    ck.insert("empty", Tensor::f32(vec![0, 3], vec![]));
    ck.insert(
        "occupancy.bits",
        Tensor::u32(vec![5], (0..5).map(|_| rng.random::<u32>()).collect()),
    );
    ck
}

fn dir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

/// A change made to a saved `checkpoint.json` before loading it.
type JsonEdit = Box<dyn Fn(&mut Value)>;

fn read_json(dir: &Path) -> Value {
    serde_json::from_slice(&fs::read(json_path(dir)).unwrap()).unwrap()
}

fn edit_json(dir: &Path, f: impl FnOnce(&mut Value)) {
    let mut doc = read_json(dir);
    f(&mut doc);
    fs::write(json_path(dir), serde_json::to_string_pretty(&doc).unwrap()).unwrap();
}

fn load_err(dir: &Path) -> CheckpointError {
    match Checkpoint::load(dir) {
        Ok(_) => panic!("loading {} succeeded", dir.display()),
        Err(e) => e,
    }
}

#[test]
fn fnv1a64_matches_the_reference_vectors() {
    // Test vectors from the FNV reference code (draft-eastlake-fnv, test suite).
    assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
    assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
    assert_eq!(fnv1a64(b"foobar"), 0x85944171f73967e8);
    assert_eq!(checksum_string(b"a"), "fnv1a64:af63dc4c8601ec8c");
}

#[test]
fn round_trip_keeps_tensors_meta_and_exact_bits() {
    let d = dir();
    let mut ck = sample(1);
    // Values whose bits a text format or a lossy conversion would change.
    let special = [
        -0.0f32,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MIN_POSITIVE / 4.0,
        f32::MAX,
        f32::NAN,
    ];
    ck.insert(
        "special",
        Tensor::f32(vec![special.len()], special.to_vec()),
    );
    ck.save(d.path()).unwrap();
    let back = Checkpoint::load(d.path()).unwrap();

    assert_eq!(back.meta, ck.meta);
    assert_eq!(
        back.tensors.keys().collect::<Vec<_>>(),
        ck.tensors.keys().collect::<Vec<_>>()
    );
    for (name, t) in &ck.tensors {
        let b = &back.tensors[name];
        assert_eq!(b.shape, t.shape, "{name}");
        match (&b.data, &t.data) {
            (TensorData::F32(x), TensorData::F32(y)) => {
                let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(x), bits(y), "{name}");
            }
            (TensorData::U32(x), TensorData::U32(y)) => assert_eq!(x, y, "{name}"),
            _ => panic!("{name}: dtype changed"),
        }
    }
    assert_eq!(
        back.u32("occupancy.bits", 5).unwrap(),
        ck.u32("occupancy.bits", 5).unwrap()
    );
    assert_eq!(back.f32("loss_scale", 1).unwrap(), &[128.0]);
}

#[test]
fn json_has_the_documented_layout() {
    let d = dir();
    let ck = sample(2);
    ck.save(d.path()).unwrap();
    let text = fs::read_to_string(json_path(d.path())).unwrap();
    assert!(
        text.contains("\n  \"weights\""),
        "not pretty-printed:\n{text}"
    );
    let doc = read_json(d.path());
    assert_eq!(doc["format_version"], json!(FORMAT_VERSION));
    assert_eq!(doc["weights"]["file"], json!(generation_file(1)));
    assert_eq!(doc["weights"]["generation"], json!(1));
    let weights = fs::read(weights_path(d.path()).unwrap()).unwrap();
    assert_eq!(doc["weights"]["bytes"], json!(weights.len()));
    assert_eq!(doc["weights"]["checksum"], json!(checksum_string(&weights)));
    assert_eq!(
        doc["weights"]["tensors"][0],
        json!({"name": "empty", "dtype": "F32", "shape": [0, 3]})
    );
    let names: Vec<&str> = doc["weights"]["tensors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "empty",
            "grid.params",
            "loss_scale",
            "mlp.params",
            "occupancy.bits"
        ]
    );
    assert_eq!(doc["meta"], ck.meta);
}

#[test]
fn weights_are_a_standard_safetensors_file() {
    // Any safetensors reader sees the tensors with their dtype and shape.
    let d = dir();
    let ck = sample(3);
    ck.save(d.path()).unwrap();
    let bytes = fs::read(weights_path(d.path()).unwrap()).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let grid = st.tensor("grid.params").unwrap();
    assert_eq!(grid.dtype(), Dtype::F32);
    assert_eq!(grid.shape(), &[2, 3]);
    let TensorData::F32(values) = &ck.tensors["grid.params"].data else {
        unreachable!()
    };
    let le: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    assert_eq!(grid.data(), &le[..]);
    assert_eq!(st.tensor("occupancy.bits").unwrap().dtype(), Dtype::U32);
}

#[test]
fn saving_twice_replaces_the_first_and_leaves_no_temp_files() {
    let d = dir();
    let first = sample(4);
    let mut second = sample(5);
    second.insert("extra", Tensor::u32(vec![2, 2], vec![1, 2, 3, 4]));
    first.save(d.path()).unwrap();
    second.save(d.path()).unwrap();
    assert_eq!(Checkpoint::load(d.path()).unwrap(), second);
    let mut names: Vec<String> = fs::read_dir(d.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, [generation_file(2), JSON_FILE.to_string()]);
}

#[test]
fn save_creates_missing_folders() {
    let d = dir();
    let out = d.path().join("a/b/c");
    assert!(!exists(&out));
    sample(6).save(&out).unwrap();
    assert!(exists(&out));
    assert_eq!(Checkpoint::load(&out).unwrap(), sample(6));
}

#[test]
fn unwritable_target_is_a_clean_error() {
    let d = dir();
    let file = d.path().join("a_file");
    fs::write(&file, b"not a folder").unwrap();
    // The parent of OUT is a regular file, and OUT is a regular file.
    for out in [file.join("out"), file.clone()] {
        let err = sample(7).save(&out).unwrap_err();
        assert!(matches!(err, CheckpointError::Io { .. }), "{err}");
        assert!(err.to_string().contains(&*out.to_string_lossy()), "{err}");
    }
    assert_eq!(fs::read(&file).unwrap(), b"not a folder");
}

#[test]
fn truncated_weights_are_an_error_never_a_panic() {
    let d = dir();
    sample(8).save(d.path()).unwrap();
    let full = fs::read(weights_path(d.path()).unwrap()).unwrap();
    let mut rng = Pcg64::seed_from_u64(8);
    let mut lengths: Vec<usize> = vec![0, 1, 7, 8, 9, full.len() - 1];
    lengths.extend((0..40).map(|_| rng.random_range(0..full.len())));
    for len in lengths {
        fs::write(weights_path(d.path()).unwrap(), &full[..len]).unwrap();
        let err = load_err(d.path());
        assert!(
            matches!(err, CheckpointError::Mismatch { what: "bytes", .. }),
            "length {len}: {err}"
        );
        assert!(
            err.to_string().contains("the pair is from different saves"),
            "{err}"
        );
        // Past the length check, the parser itself rejects every prefix.
        let err = parse_weights(&full[..len], &weights_path(d.path()).unwrap()).unwrap_err();
        assert!(
            matches!(err, CheckpointError::Safetensors { .. }),
            "length {len}: {err}"
        );
    }
}

#[test]
fn flipped_weight_bytes_fail_the_checksum_and_never_panic_the_parser() {
    let d = dir();
    let ck = sample(9);
    ck.save(d.path()).unwrap();
    let full = fs::read(weights_path(d.path()).unwrap()).unwrap();
    let mut rng = Pcg64::seed_from_u64(9);
    // Header length, header JSON, and tensor data.
    let mut positions: Vec<usize> = vec![0, 3, 7, 8, 20, full.len() - 1];
    positions.extend((0..200).map(|_| rng.random_range(0..full.len())));
    for (k, pos) in positions.into_iter().enumerate() {
        let mut bytes = full.clone();
        bytes[pos] ^= 1 << (k % 8);
        if k < 20 {
            fs::write(weights_path(d.path()).unwrap(), &bytes).unwrap();
            let err = load_err(d.path());
            assert!(
                matches!(
                    err,
                    CheckpointError::Mismatch {
                        what: "checksum",
                        ..
                    }
                ),
                "byte {pos}: {err}"
            );
        }
        // Straight into the parser, past the checksum: a flip may still parse
        // (a changed value or name), but must not panic, and whatever parses
        // keeps the invariant the accessors rely on: shape product = length.
        if let Ok(tensors) = parse_weights(&bytes, &weights_path(d.path()).unwrap()) {
            for (name, t) in &tensors {
                assert_eq!(
                    shape_elements(&t.shape),
                    Some(t.data.len()),
                    "byte {pos}: {name}"
                );
            }
        }
    }
}

#[test]
fn json_from_another_save_is_a_mismatch() {
    let (a, b) = (dir(), dir());
    // Same shapes, other values: same length, so the checksum catches it.
    sample(10).save(a.path()).unwrap();
    sample(11).save(b.path()).unwrap();
    fs::copy(json_path(b.path()), json_path(a.path())).unwrap();
    let err = load_err(a.path());
    assert!(
        matches!(
            err,
            CheckpointError::Mismatch {
                what: "checksum",
                ..
            }
        ),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains(&format!("{} does not match", generation_file(1)))
            && err.to_string().contains("the pair is from different saves"),
        "{err}"
    );

    // Other shapes: the length differs.
    let c = dir();
    let mut bigger = sample(11);
    bigger.insert("extra", Tensor::f32(vec![3], vec![1.0, 2.0, 3.0]));
    bigger.save(c.path()).unwrap();
    fs::copy(json_path(c.path()), json_path(a.path())).unwrap();
    let err = load_err(a.path());
    assert!(
        matches!(err, CheckpointError::Mismatch { what: "bytes", .. }),
        "{err}"
    );
}

#[test]
fn missing_files_say_what_to_do() {
    let d = dir();
    let err = load_err(d.path());
    assert!(matches!(err, CheckpointError::NotFound { .. }), "{err}");
    let expected = format!(
        "{}: not found — train with --out {} first",
        json_path(d.path()).display(),
        d.path().display()
    );
    assert_eq!(err.to_string(), expected);
    assert!(matches!(
        load_err(&d.path().join("never/created")),
        CheckpointError::NotFound { .. }
    ));

    sample(12).save(d.path()).unwrap();
    fs::remove_file(weights_path(d.path()).unwrap()).unwrap();
    assert!(!exists(d.path()));
    let err = load_err(d.path());
    assert!(
        matches!(err, CheckpointError::WeightsNotFound { .. }),
        "{err}"
    );
    assert!(err.to_string().contains(&generation_file(1)), "{err}");
}

#[test]
fn exists_needs_both_files() {
    let d = dir();
    assert!(!exists(d.path()));
    sample(13).save(d.path()).unwrap();
    assert!(exists(d.path()));
    fs::remove_file(json_path(d.path())).unwrap();
    assert!(!exists(d.path()));
}

#[test]
fn wrong_or_missing_format_version_is_refused() {
    let d = dir();
    for (version, shown) in [
        (json!(3), "3"),
        (json!("2"), "\"2\""),
        (json!(1.5), "1.5"),
        (json!(null), "null"),
    ] {
        sample(14).save(d.path()).unwrap();
        edit_json(d.path(), |doc| doc["format_version"] = version);
        let err = load_err(d.path());
        assert!(
            matches!(err, CheckpointError::FormatVersion { .. }),
            "{err}"
        );
        assert!(
            err.to_string().contains(&format!(
                "field `format_version` is {shown}, but this build reads only versions 1 and 2"
            )),
            "{err}"
        );
    }
    edit_json(d.path(), |doc| {
        doc.as_object_mut().unwrap().remove("format_version");
    });
    let err = load_err(d.path());
    assert!(
        matches!(&err, CheckpointError::MissingField { field, .. } if field == "format_version"),
        "{err}"
    );
}

#[test]
fn missing_and_malformed_fields_are_named() {
    let d = dir();
    let cases: Vec<(&str, JsonEdit)> = vec![
        (
            "weights",
            Box::new(|doc| {
                doc.as_object_mut().unwrap().remove("weights");
            }),
        ),
        (
            "weights.checksum",
            Box::new(|doc| {
                doc["weights"].as_object_mut().unwrap().remove("checksum");
            }),
        ),
        (
            "weights.bytes",
            Box::new(|doc| {
                doc["weights"].as_object_mut().unwrap().remove("bytes");
            }),
        ),
        (
            "weights.tensors",
            Box::new(|doc| {
                doc["weights"].as_object_mut().unwrap().remove("tensors");
            }),
        ),
        (
            "weights.tensors[1].shape",
            Box::new(|doc| {
                doc["weights"]["tensors"][1]
                    .as_object_mut()
                    .unwrap()
                    .remove("shape");
            }),
        ),
        (
            "meta",
            Box::new(|doc| {
                doc.as_object_mut().unwrap().remove("meta");
            }),
        ),
    ];
    for (field, edit) in &cases {
        sample(15).save(d.path()).unwrap();
        edit_json(d.path(), edit);
        let err = load_err(d.path());
        assert!(
            matches!(&err, CheckpointError::MissingField { field: f, .. } if f == field),
            "{field}: {err}"
        );
        assert!(
            err.to_string().contains(&format!("`{field}` is missing")),
            "{err}"
        );
        assert!(err.to_string().contains(JSON_FILE), "{err}");
    }

    let bad: Vec<(&str, JsonEdit)> = vec![
        (
            "weights.bytes",
            Box::new(|doc| doc["weights"]["bytes"] = json!(-3)),
        ),
        (
            "weights.checksum",
            Box::new(|doc| doc["weights"]["checksum"] = json!("crc32:1234")),
        ),
        (
            "weights.file",
            Box::new(|doc| doc["weights"]["file"] = json!("../elsewhere.safetensors")),
        ),
        (
            "weights.file",
            Box::new(|doc| doc["weights"]["file"] = json!("/tmp/checkpoint.000001.safetensors")),
        ),
        (
            "weights.generation",
            Box::new(|doc| doc["weights"]["generation"] = json!(7)),
        ),
        (
            "weights.generation",
            Box::new(|doc| {
                doc["weights"].as_object_mut().unwrap().remove("generation");
            }),
        ),
        (
            // Format 1 has one fixed file name.
            "weights.file",
            Box::new(|doc| doc["format_version"] = json!(1)),
        ),
        (
            "weights.tensors[0].shape",
            Box::new(|doc| doc["weights"]["tensors"][0]["shape"] = json!([1, -1])),
        ),
        (
            "weights.tensors[2].name",
            Box::new(|doc| doc["weights"]["tensors"][2]["name"] = json!("empty")),
        ),
    ];
    for (field, edit) in &bad {
        sample(15).save(d.path()).unwrap();
        edit_json(d.path(), edit);
        let err = load_err(d.path());
        assert!(
            matches!(&err, CheckpointError::BadField { field: f, .. } if f == field),
            "{field}: {err}"
        );
    }

    fs::write(json_path(d.path()), "[1, 2]").unwrap();
    assert!(matches!(
        load_err(d.path()),
        CheckpointError::BadField { .. }
    ));
    fs::write(json_path(d.path()), "{\"format_version\": 1,").unwrap();
    let err = load_err(d.path());
    assert!(matches!(err, CheckpointError::Json { .. }), "{err}");
    assert!(err.to_string().contains(JSON_FILE), "{err}");
}

#[test]
fn hand_edited_tensor_list_is_a_mismatch() {
    let d = dir();
    let edits: Vec<JsonEdit> = vec![
        Box::new(|doc| doc["weights"]["tensors"][1]["shape"] = json!([3, 2])),
        Box::new(|doc| doc["weights"]["tensors"][1]["dtype"] = json!("U32")),
        Box::new(|doc| doc["weights"]["tensors"][1]["name"] = json!("renamed")),
        Box::new(|doc| {
            doc["weights"]["tensors"].as_array_mut().unwrap().pop();
        }),
    ];
    for edit in &edits {
        sample(16).save(d.path()).unwrap();
        edit_json(d.path(), edit);
        let err = load_err(d.path());
        assert!(
            matches!(err, CheckpointError::TensorListMismatch { .. }),
            "{err}"
        );
    }
}

#[test]
fn damaged_json_is_an_error_or_loads_the_same_weights() {
    let d = dir();
    let ck = sample(17);
    ck.save(d.path()).unwrap();
    let full = fs::read(json_path(d.path())).unwrap();
    let mut rng = Pcg64::seed_from_u64(17);
    // Every prefix short of the trailing newline is incomplete JSON.
    for len in (0..40).map(|_| rng.random_range(0..full.len() - 1)) {
        fs::write(json_path(d.path()), &full[..len]).unwrap();
        load_err(d.path());
    }
    // A flip inside `meta` may still load, but the checksum still ties the
    // tensors to the safetensors file, so they can never come back changed.
    for k in 0..200 {
        let mut bytes = full.clone();
        bytes[rng.random_range(0..full.len())] ^= 1 << (k % 8);
        fs::write(json_path(d.path()), &bytes).unwrap();
        if let Ok(back) = Checkpoint::load(d.path()) {
            assert_eq!(back.tensors, ck.tensors);
        }
    }
}

#[test]
fn other_dtypes_are_refused() {
    let d = dir();
    let mut ck = Checkpoint::new(json!({}));
    ck.insert("x", Tensor::f32(vec![2], vec![1.0, 2.0]));
    ck.save(d.path()).unwrap();
    // Same name and size, but I32, with a JSON that matches it byte for byte.
    let raw = [1i32, 2]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect::<Vec<u8>>();
    let view = safetensors::tensor::TensorView::new(Dtype::I32, vec![2], &raw).unwrap();
    let bytes = safetensors::serialize([("x", view)], None).unwrap();
    fs::write(weights_path(d.path()).unwrap(), &bytes).unwrap();
    edit_json(d.path(), |doc| {
        doc["weights"]["bytes"] = json!(bytes.len());
        doc["weights"]["checksum"] = json!(checksum_string(&bytes));
    });
    let err = load_err(d.path());
    assert!(
        matches!(err, CheckpointError::UnsupportedDtype { .. }),
        "{err}"
    );
    assert!(
        err.to_string().contains("tensor `x` has dtype I32"),
        "{err}"
    );
}

#[test]
fn accessors_check_name_dtype_and_length() {
    let ck = sample(18);
    assert_eq!(ck.f32("grid.params", 6).unwrap().len(), 6);
    let err = ck.f32("density.params", 6).unwrap_err();
    assert!(matches!(err, CheckpointError::TensorMissing { .. }));
    assert_eq!(
        err.to_string(),
        "checkpoint.safetensors: tensor `density.params` is missing"
    );
    let err = ck.f32("grid.params", 7).unwrap_err();
    assert!(matches!(
        err,
        CheckpointError::WrongLength {
            expected: 7,
            found: 6,
            ..
        }
    ));
    assert_eq!(
        err.to_string(),
        "checkpoint.safetensors: tensor `grid.params` has 6 elements, expected 7"
    );
    let err = ck.u32("grid.params", 6).unwrap_err();
    assert_eq!(
        err.to_string(),
        "checkpoint.safetensors: tensor `grid.params` is F32, expected U32"
    );
    assert!(ck.f32("occupancy.bits", 5).is_err());
    assert_eq!(ck.u32("occupancy.bits", 5).unwrap().len(), 5);
}

#[test]
fn save_refuses_inconsistent_tensors_before_writing() {
    let d = dir();
    let out = d.path().join("out");
    let mut ck = sample(19);
    ck.insert("bad", Tensor::f32(vec![2, 2], vec![1.0; 3]));
    let err = ck.save(&out).unwrap_err();
    assert!(
        matches!(err, CheckpointError::ShapeMismatch { len: 3, .. }),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains("`bad` has shape [2, 2] (4 elements) but 3 values"),
        "{err}"
    );
    assert!(!out.exists());

    let mut ck = sample(19);
    ck.insert("huge", Tensor::u32(vec![usize::MAX, 2], vec![]));
    let err = ck.save(&out).unwrap_err();
    assert!(err.to_string().contains("more than usize::MAX"), "{err}");

    let mut ck = sample(19);
    ck.insert(SAFETENSORS_RESERVED, Tensor::f32(vec![1], vec![0.0]));
    assert!(matches!(
        ck.save(&out).unwrap_err(),
        CheckpointError::ReservedName { .. }
    ));
    assert!(!out.exists());
}

fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn a_format_1_checkpoint_still_loads_and_the_next_save_upgrades_it() {
    let d = dir();
    let ck = sample(20);
    ck.save(d.path()).unwrap();
    // Format 1, as earlier builds wrote it: the fixed weights name.
    fs::rename(d.path().join(generation_file(1)), d.path().join(WEIGHTS_FILE)).unwrap();
    edit_json(d.path(), |doc| {
        doc["format_version"] = json!(1);
        doc["weights"]["file"] = json!(WEIGHTS_FILE);
        doc["weights"].as_object_mut().unwrap().remove("generation");
    });
    let (back, weights, generation) = Checkpoint::load_generation(d.path()).unwrap();
    assert_eq!((back, generation), (ck.clone(), 0));
    assert_eq!(weights, d.path().join(WEIGHTS_FILE));
    // The next save is generation 1 of format 2 and removes the old file.
    sample(21).save(d.path()).unwrap();
    assert_eq!(names(d.path()), [generation_file(1), JSON_FILE.to_string()]);
    assert_eq!(read_json(d.path())["format_version"], json!(FORMAT_VERSION));
    assert_eq!(Checkpoint::load(d.path()).unwrap(), sample(21));
}

#[test]
fn an_interrupted_save_leaves_the_old_or_the_new_checkpoint_and_the_next_save_cleans_up() {
    let d = dir();
    let (first, second, third) = (sample(22), sample(23), sample(24));
    first.save(d.path()).unwrap();
    // Killed after step 1 (new weights renamed into place, manifest not
    // yet): an unreferenced generation and the temp files of the manifest
    // and of a second writer's weights.
    second.save(&d.path().join("elsewhere")).unwrap();
    fs::copy(d.path().join("elsewhere").join(generation_file(1)), d.path().join(generation_file(2))).unwrap();
    fs::write(d.path().join(".checkpoint.json.tmp-123-0-456"), b"{\"half").unwrap();
    fs::write(d.path().join(".checkpoint.000003.safetensors.tmp-9-1-2"), b"partial").unwrap();
    assert_eq!(Checkpoint::load(d.path()).unwrap(), first, "the old checkpoint is intact");
    // The next save goes past the orphan and removes everything stale.
    third.save(d.path()).unwrap();
    assert_eq!(names(d.path()), [generation_file(3), JSON_FILE.to_string(), "elsewhere".to_string()]);
    assert_eq!(Checkpoint::load(d.path()).unwrap(), third);

    // Killed after step 2 (manifest switched, old weights not removed yet).
    let e = dir();
    first.save(e.path()).unwrap();
    let old = fs::read(e.path().join(generation_file(1))).unwrap();
    second.save(e.path()).unwrap();
    fs::write(e.path().join(generation_file(1)), old).unwrap();
    let (back, weights, generation) = Checkpoint::load_generation(e.path()).unwrap();
    assert_eq!((back, generation), (second, 2), "the new checkpoint is complete");
    assert_eq!(clean(e.path(), &weights), 1);
    assert_eq!(names(e.path()), [generation_file(2), JSON_FILE.to_string()]);
}

#[test]
fn remove_deletes_every_checkpoint_file_and_nothing_else() {
    let d = dir();
    sample(25).save(d.path()).unwrap();
    fs::write(d.path().join(generation_file(7)), b"orphan").unwrap();
    fs::write(d.path().join(".checkpoint.json.tmp-1-2-3"), b"x").unwrap();
    fs::write(d.path().join("metrics.json"), b"{}").unwrap();
    fs::write(d.path().join("checkpoint.notes.txt"), b"mine").unwrap();
    assert_eq!(remove(d.path()).unwrap(), 4);
    assert_eq!(names(d.path()), ["checkpoint.notes.txt", "metrics.json"]);
    assert!(!exists(d.path()));
    assert_eq!(remove(&d.path().join("never/created")).unwrap(), 0);
}

#[test]
fn generation_names_round_trip_and_nothing_else_is_a_generation() {
    assert_eq!(generation_of(&generation_file(42)), Some(42));
    assert_eq!(generation_of(WEIGHTS_FILE), Some(0));
    for name in ["checkpoint.json", "checkpoint..safetensors", "checkpoint.4a.safetensors", "xcheckpoint.1.safetensors", "checkpoint.1.safetensors.tmp-1", "../checkpoint.1.safetensors"] {
        assert_eq!(generation_of(name), None, "{name}");
    }
}
