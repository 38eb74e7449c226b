//! `checkpoint`: the files a trained model is saved as and read back from.
//!
//! A checkpoint is a manifest and one generation of weights in a folder `OUT`:
//!
//! ```text
//! OUT/checkpoint.json                 {"format_version": 2,
//!                                      "weights": {"file", "generation", "bytes", "checksum",
//!                                                  "tensors": [{name, dtype, shape}]},
//!                                      "meta": {...}}
//! OUT/checkpoint.000042.safetensors   the named tensors: F32 or U32, little-endian, C order
//! ```
//!
//! The tensors go to [safetensors](https://github.com/huggingface/safetensors)
//! so any tool (Python included) can read the weights; everything else the
//! trainer needs to resume or render (model and encoding config, dataset
//! normalisation, step, optimiser scalars, occupancy grid metadata, backend)
//! is free-form JSON in `meta`, readable and diffable by a person.
//!
//! **Every state on disk is the old checkpoint or the new one.** A save
//! never writes over a file the current manifest refers to:
//! 1. the weights go to a new generation's file, `checkpoint.G.safetensors`
//!    with G one more than any generation in the folder, written in full
//!    to a temp file, fsynced and renamed into place, and the folder is
//!    fsynced (the name is durable before anything refers to it);
//! 2. the manifest `checkpoint.json`, naming that file with its byte length
//!    and FNV-1a 64 checksum, is written the same way and renamed over the
//!    old manifest: one atomic `rename(2)` switches from the old checkpoint
//!    to the new one, and the folder is fsynced again;
//! 3. only then are the older generations' weights and any temp files a
//!    crashed save left behind removed ([`clean`]).
//!
//! A kill at any moment leaves the old manifest with its weights, or the
//! new manifest with its weights, plus at most an unreferenced weights
//! file and a temp file, which the next save (or a resume, through
//! [`clean`]) removes. The checksum also catches a manifest copied from
//! another save or a damaged weights file.
//!
//! Format 1 (a fixed `checkpoint.safetensors` beside the manifest, written
//! by earlier builds) is still read; the next save turns it into format 2.
//!
//! Reading never panics on a corrupt file: every field is checked and every
//! failure is a [`CheckpointError`] naming the file and the field.

#[cfg(test)]
mod tests;

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensorError, SafeTensors, View};
use serde::de::Error as _;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::io::{Staged, WriteError};
use crate::model::config::{self, ConfigErrorKind};

/// The version of the layout above; `load` also reads
/// [`LEGACY_FORMAT_VERSION`] and refuses any other.
pub const FORMAT_VERSION: u32 = 2;
/// Format 1: one fixed weights file, [`WEIGHTS_FILE`].
pub const LEGACY_FORMAT_VERSION: u32 = 1;
/// The manifest (metadata) file in a checkpoint folder.
pub const JSON_FILE: &str = "checkpoint.json";
/// What a checkpoint's weights are called in messages, and format 1's
/// weights file; format 2 names them [`generation_file`].
pub const WEIGHTS_FILE: &str = "checkpoint.safetensors";
/// Format 2's weights: `checkpoint.` + the generation + this.
const GENERATION_SUFFIX: &str = ".safetensors";
const GENERATION_PREFIX: &str = "checkpoint.";
/// `weights.checksum` is this prefix and 16 lower-case hex digits, so a
/// later version can name another hash.
const CHECKSUM_PREFIX: &str = "fnv1a64:";
/// safetensors keeps its own header metadata under this key, so no tensor
/// may be called that.
const SAFETENSORS_RESERVED: &str = "__metadata__";

/// The elements of one tensor.
#[derive(Clone, Debug, PartialEq)]
pub enum TensorData {
    F32(Vec<f32>),
    U32(Vec<u32>),
}

impl TensorData {
    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            TensorData::F32(v) => v.len(),
            TensorData::U32(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The safetensors dtype name: `"F32"` or `"U32"`.
    pub fn dtype_name(&self) -> &'static str {
        match self {
            TensorData::F32(_) => "F32",
            TensorData::U32(_) => "U32",
        }
    }

    fn dtype(&self) -> Dtype {
        match self {
            TensorData::F32(_) => Dtype::F32,
            TensorData::U32(_) => Dtype::U32,
        }
    }
}

/// A named array in a checkpoint: its shape (C order) and its elements.
/// The product of `shape` must equal the number of elements (`[]` is a
/// scalar holding one element); [`Checkpoint::save`] checks it.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: TensorData,
}

impl Tensor {
    pub fn f32(shape: Vec<usize>, data: Vec<f32>) -> Tensor {
        Tensor {
            shape,
            data: TensorData::F32(data),
        }
    }

    pub fn u32(shape: Vec<usize>, data: Vec<u32>) -> Tensor {
        Tensor {
            shape,
            data: TensorData::U32(data),
        }
    }
}

/// Everything a checkpoint holds: free-form metadata and named tensors.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    pub meta: Value,
    pub tensors: BTreeMap<String, Tensor>,
}

/// A failed write keeps the variant a reader matches on for every file
/// operation, naming the file.
impl From<WriteError> for CheckpointError {
    fn from(e: WriteError) -> Self {
        CheckpointError::Io { path: e.path, op: e.op, source: e.source }
    }
}

/// Why a checkpoint could not be saved, loaded or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{}: not found — train with --out {} first", path.display(), dir.display())]
    NotFound { path: PathBuf, dir: PathBuf },
    #[error("{}: not found, but {} refers to it — the weights were removed or moved; train with --out {} again", path.display(), json.display(), dir.display())]
    WeightsNotFound {
        path: PathBuf,
        json: PathBuf,
        dir: PathBuf,
    },
    #[error("{}: cannot {op}: {source}", path.display())]
    Io {
        path: PathBuf,
        op: &'static str,
        #[source]
        source: io::Error,
    },
    #[error("{}: not valid JSON: {source}", path.display())]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{}: field `{field}` is missing", path.display())]
    MissingField { path: PathBuf, field: String },
    #[error("{}: field `{field}` must be {expected}", path.display())]
    BadField {
        path: PathBuf,
        field: String,
        expected: String,
    },
    #[error("{}: field `format_version` is {found}, but this build reads only versions 1 and {expected}", path.display())]
    FormatVersion {
        path: PathBuf,
        found: String,
        expected: u32,
    },
    #[error("{} does not match {} ({what}: the JSON says {json_says}, the file has {file_has}): the pair is from different saves", weights.display(), json.display())]
    Mismatch {
        weights: PathBuf,
        json: PathBuf,
        what: &'static str,
        json_says: String,
        file_has: String,
    },
    #[error("{} and {} disagree on tensor `{name}`: the JSON lists {listed}, the weights hold {stored}", json.display(), weights.display())]
    TensorListMismatch {
        json: PathBuf,
        weights: PathBuf,
        name: String,
        listed: String,
        stored: String,
    },
    #[error("{}: not a valid safetensors file: {source}", path.display())]
    Safetensors {
        path: PathBuf,
        #[source]
        source: SafeTensorError,
    },
    #[error("{}: tensor `{name}` has dtype {dtype}; a checkpoint holds only F32 and U32", path.display())]
    UnsupportedDtype {
        path: PathBuf,
        name: String,
        dtype: String,
    },
    #[error("{WEIGHTS_FILE}: tensor `{name}` is missing")]
    TensorMissing { name: String },
    #[error("{WEIGHTS_FILE}: tensor `{name}` is {found}, expected {expected}")]
    WrongDtype {
        name: String,
        expected: &'static str,
        found: &'static str,
    },
    #[error("{WEIGHTS_FILE}: tensor `{name}` has {found} elements, expected {expected}")]
    WrongLength {
        name: String,
        expected: usize,
        found: usize,
    },
    #[error("{WEIGHTS_FILE}: tensor `{name}` has shape {shape:?} ({elements} elements) but {len} values")]
    ShapeMismatch {
        name: String,
        shape: Vec<usize>,
        elements: String,
        len: usize,
    },
    #[error(
        "{WEIGHTS_FILE}: tensor name `{name}` is reserved by safetensors for its header metadata"
    )]
    ReservedName { name: String },
    #[error("{}: cannot serialise the tensors: {source}", path.display())]
    Serialize {
        path: PathBuf,
        #[source]
        source: SafeTensorError,
    },
}

/// `OUT/checkpoint.json`.
pub fn json_path(dir: &Path) -> PathBuf {
    dir.join(JSON_FILE)
}

/// The weights file of generation `g`: `checkpoint.000042.safetensors`.
pub fn generation_file(g: u64) -> String {
    format!("{GENERATION_PREFIX}{g:06}{GENERATION_SUFFIX}")
}

/// The generation a file name belongs to: `Some(g)` for
/// [`generation_file`]`(g)`, `Some(0)` for format 1's [`WEIGHTS_FILE`].
fn generation_of(name: &str) -> Option<u64> {
    if name == WEIGHTS_FILE {
        return Some(0);
    }
    let digits = name.strip_prefix(GENERATION_PREFIX)?.strip_suffix(GENERATION_SUFFIX)?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// The weights file the manifest in `dir` names (without validating it).
pub fn weights_path(dir: &Path) -> Result<PathBuf, CheckpointError> {
    let json_file = json_path(dir);
    let bytes = read_manifest(dir, &json_file)?;
    let doc: Value = serde_json::from_slice(&bytes).map_err(|source| CheckpointError::Json { path: json_file.clone(), source })?;
    Ok(dir.join(Header::parse(doc, &json_file)?.file))
}

/// Whether `dir` holds a checkpoint manifest and the weights it names.
/// Cheap: it does not validate them; [`Checkpoint::load`] does.
pub fn exists(dir: &Path) -> bool {
    json_path(dir).is_file() && weights_path(dir).is_ok_and(|w| w.is_file())
}

/// Whether `name` is a temp file [`Staged`] leaves while writing a
/// checkpoint file (`.checkpoint.json.tmp-…`, `.checkpoint.000042.safetensors.tmp-…`).
fn is_checkpoint_temp(name: &str) -> bool {
    name.starts_with(".checkpoint.") && name.contains(".tmp-")
}

/// The highest generation any weights file in `dir` has (0 if none).
fn newest_generation(dir: &Path) -> Result<u64, CheckpointError> {
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(0),
        Err(source) => return Err(CheckpointError::Io { path: dir.to_path_buf(), op: "list the checkpoint folder", source }),
    };
    let mut newest = 0;
    for entry in entries.flatten() {
        if let Some(g) = entry.file_name().to_str().and_then(generation_of) {
            newest = newest.max(g);
        }
    }
    Ok(newest)
}

/// Remove what is not part of the checkpoint whose weights are `keep`:
/// other generations' weights (older ones, and a newer one a killed save
/// wrote but never referred to) and temp files of interrupted saves. A
/// file that cannot be removed is left (the next save tries again); the
/// number removed is returned.
///
/// Run after every save and when a run resumes. Not safe while another
/// process saves into the same folder (one run owns a folder).
pub fn clean(dir: &Path, keep: &Path) -> usize {
    let Ok(entries) = fs::read_dir(dir) else { return 0 };
    let keep = keep.file_name();
    let mut removed = 0;
    for entry in entries.flatten() {
        let name = entry.file_name();
        if Some(name.as_os_str()) == keep {
            continue;
        }
        let Some(text) = name.to_str() else { continue };
        if (generation_of(text).is_some() || is_checkpoint_temp(text)) && fs::remove_file(entry.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// Remove every checkpoint file in `dir` (the manifest, all generations,
/// temp files): a fresh run into a folder that held another. Returns how
/// many were removed.
pub fn remove(dir: &Path) -> Result<usize, CheckpointError> {
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(0),
        Err(source) => return Err(CheckpointError::Io { path: dir.to_path_buf(), op: "list the checkpoint folder", source }),
    };
    let mut removed = 0;
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(text) = name.to_str() else { continue };
        if text == JSON_FILE || generation_of(text).is_some() || is_checkpoint_temp(text) {
            fs::remove_file(entry.path()).map_err(|source| CheckpointError::Io { path: entry.path(), op: "remove the old run's checkpoint file", source })?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// The manifest's bytes, or [`CheckpointError::NotFound`].
fn read_manifest(dir: &Path, json_file: &Path) -> Result<Vec<u8>, CheckpointError> {
    fs::read(json_file).map_err(|source| {
        if source.kind() == io::ErrorKind::NotFound {
            CheckpointError::NotFound { path: json_file.to_path_buf(), dir: dir.to_path_buf() }
        } else {
            CheckpointError::Io { path: json_file.to_path_buf(), op: "read", source }
        }
    })
}

/// FNV-1a, 64 bit (Fowler, Noll, Vo; IETF draft-eastlake-fnv, section 2):
/// for each byte, `h = (h ^ byte) * prime`. Not cryptographic: it detects a
/// safetensors file from another save or a damaged one, not an adversary.
pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
    fnv1a64_continue(FNV_OFFSET_BASIS, bytes)
}

pub(crate) const FNV_OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;

/// [`fnv1a64`] of the bytes hashed into `h` so far followed by `bytes`.
pub(crate) fn fnv1a64_continue(h: u64, bytes: &[u8]) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    bytes.iter().fold(h, |h, &b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}

fn checksum_string(bytes: &[u8]) -> String {
    format!("{CHECKSUM_PREFIX}{:016x}", fnv1a64(bytes))
}

/// Product of a shape, `None` if it overflows `usize`.
fn shape_elements(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d))
}

/// `F32 [2, 3]`, the way tensor-list mismatches are reported.
fn describe(dtype: &str, shape: &[usize]) -> String {
    format!("{dtype} {shape:?}")
}

/// A tensor as safetensors serialises it.
struct TensorBytes<'a>(&'a Tensor);

impl View for TensorBytes<'_> {
    fn dtype(&self) -> Dtype {
        self.0.data.dtype()
    }

    fn shape(&self) -> &[usize] {
        &self.0.shape
    }

    /// safetensors is little-endian: on a little-endian host the elements
    /// are already those bytes and are borrowed, elsewhere they are swapped.
    fn data(&self) -> Cow<'_, [u8]> {
        #[cfg(target_endian = "little")]
        {
            match &self.0.data {
                TensorData::F32(v) => Cow::Borrowed(bytemuck::cast_slice(v)),
                TensorData::U32(v) => Cow::Borrowed(bytemuck::cast_slice(v)),
            }
        }
        #[cfg(not(target_endian = "little"))]
        {
            match &self.0.data {
                TensorData::F32(v) => Cow::Owned(v.iter().flat_map(|x| x.to_le_bytes()).collect()),
                TensorData::U32(v) => Cow::Owned(v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            }
        }
    }

    fn data_len(&self) -> usize {
        self.0.data.len() * 4
    }
}

/// One entry of `weights.tensors` in the JSON.
#[derive(Serialize)]
struct TensorEntry<'a> {
    name: &'a str,
    dtype: &'static str,
    shape: &'a [usize],
}

#[derive(Serialize)]
struct WeightsEntry<'a> {
    file: String,
    generation: u64,
    bytes: usize,
    checksum: String,
    tensors: Vec<TensorEntry<'a>>,
}

/// The JSON document as written; borrowed so `meta` is not copied.
#[derive(Serialize)]
struct JsonDoc<'a> {
    format_version: u32,
    weights: WeightsEntry<'a>,
    meta: &'a Value,
}

impl Checkpoint {
    /// A checkpoint with this metadata and no tensors yet.
    pub fn new(meta: Value) -> Checkpoint {
        Checkpoint {
            meta,
            tensors: BTreeMap::new(),
        }
    }

    /// Adds (or replaces) a tensor.
    pub fn insert(&mut self, name: impl Into<String>, tensor: Tensor) {
        self.tensors.insert(name.into(), tensor);
    }

    /// Writes a new generation's weights, then the manifest naming them,
    /// each atomically, then removes the older generation (see the module
    /// docs), creating `dir` if needed. Every tensor's shape is checked
    /// before anything is written. Returns the new generation.
    pub fn save(&self, dir: &Path) -> Result<u64, CheckpointError> {
        // `--out ""` means the current folder, which `sync_dir` must open.
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        for (name, tensor) in &self.tensors {
            if name == SAFETENSORS_RESERVED {
                return Err(CheckpointError::ReservedName { name: name.clone() });
            }
            let elements = shape_elements(&tensor.shape);
            if elements != Some(tensor.data.len()) {
                return Err(CheckpointError::ShapeMismatch {
                    name: name.clone(),
                    shape: tensor.shape.clone(),
                    elements: elements
                        .map_or_else(|| "more than usize::MAX".to_string(), |n| n.to_string()),
                    len: tensor.data.len(),
                });
            }
        }

        let generation = newest_generation(dir)? + 1;
        let weights_name = generation_file(generation);
        let weights_file = dir.join(&weights_name);
        let json_file = json_path(dir);
        // Self-description for tools that see only the safetensors file.
        let header_meta = HashMap::from([
            ("format".to_string(), "yamata-nerf checkpoint".to_string()),
            ("format_version".to_string(), FORMAT_VERSION.to_string()),
        ]);
        let bytes = safetensors::serialize(
            self.tensors
                .iter()
                .map(|(name, t)| (name.as_str(), TensorBytes(t))),
            Some(header_meta),
        )
        .map_err(|source| CheckpointError::Serialize {
            path: weights_file.clone(),
            source,
        })?;

        let doc = JsonDoc {
            format_version: FORMAT_VERSION,
            weights: WeightsEntry {
                file: weights_name,
                generation,
                bytes: bytes.len(),
                checksum: checksum_string(&bytes),
                tensors: self
                    .tensors
                    .iter()
                    .map(|(name, t)| TensorEntry {
                        name,
                        dtype: t.data.dtype_name(),
                        shape: &t.shape,
                    })
                    .collect(),
            },
            meta: &self.meta,
        };
        let mut text =
            serde_json::to_string_pretty(&doc).map_err(|source| CheckpointError::Json {
                path: json_file.clone(),
                source,
            })?;
        text.push('\n');

        fs::create_dir_all(dir).map_err(|source| CheckpointError::Io {
            path: dir.to_path_buf(),
            op: "create the checkpoint folder",
            source,
        })?;
        // The new weights under a name nothing refers to yet, durable
        // before the manifest that will refer to them.
        Staged::write(&weights_file, &bytes)?.commit()?;
        crate::io::sync_dir(dir)?;
        // The switch: one rename of a complete, fsynced manifest.
        Staged::write(&json_file, text.as_bytes())?.commit()?;
        crate::io::sync_dir(dir)?;
        clean(dir, &weights_file);
        Ok(generation)
    }

    /// Reads and validates `dir/checkpoint.json` and the safetensors it
    /// names: format version, every field, the weights' length and
    /// checksum, the safetensors structure, dtypes, and that the JSON's
    /// tensor list matches the file.
    pub fn load(dir: &Path) -> Result<Checkpoint, CheckpointError> {
        Ok(Self::load_generation(dir)?.0)
    }

    /// [`Checkpoint::load`], also returning the weights file it read
    /// (what [`clean`] keeps) and its generation (0: format 1).
    pub fn load_generation(dir: &Path) -> Result<(Checkpoint, PathBuf, u64), CheckpointError> {
        let json_file = json_path(dir);
        let json_bytes = read_manifest(dir, &json_file)?;
        let doc: Value =
            serde_json::from_slice(&json_bytes).map_err(|source| CheckpointError::Json {
                path: json_file.clone(),
                source,
            })?;
        let header = Header::parse(doc, &json_file)?;
        let weights_file = dir.join(&header.file);
        let generation = header.generation;

        // Compare the length before reading, so a wrong multi-gigabyte file
        // is not read in full only to be rejected.
        let on_disk = fs::metadata(&weights_file).map_err(|source| {
            if source.kind() == io::ErrorKind::NotFound {
                CheckpointError::WeightsNotFound {
                    path: weights_file.clone(),
                    json: json_file.clone(),
                    dir: dir.to_path_buf(),
                }
            } else {
                CheckpointError::Io {
                    path: weights_file.clone(),
                    op: "stat",
                    source,
                }
            }
        })?;
        let bytes_mismatch = |file_has: u64| CheckpointError::Mismatch {
            weights: weights_file.clone(),
            json: json_file.clone(),
            what: "bytes",
            json_says: header.bytes.to_string(),
            file_has: file_has.to_string(),
        };
        if on_disk.len() != header.bytes {
            return Err(bytes_mismatch(on_disk.len()));
        }
        let bytes = fs::read(&weights_file).map_err(|source| CheckpointError::Io {
            path: weights_file.clone(),
            op: "read",
            source,
        })?;
        // Checked again: the file may have been replaced since the stat.
        if bytes.len() as u64 != header.bytes {
            return Err(bytes_mismatch(bytes.len() as u64));
        }
        let checksum = checksum_string(&bytes);
        if checksum != header.checksum {
            return Err(CheckpointError::Mismatch {
                weights: weights_file,
                json: json_file,
                what: "checksum",
                json_says: header.checksum,
                file_has: checksum,
            });
        }

        let tensors = parse_weights(&bytes, &weights_file)?;
        for (name, (dtype, shape)) in &header.tensors {
            let stored = tensors.get(name).map(|t| (t.data.dtype_name(), &t.shape));
            if stored != Some((dtype.as_str(), shape)) {
                return Err(CheckpointError::TensorListMismatch {
                    json: json_file,
                    weights: weights_file,
                    name: name.clone(),
                    listed: describe(dtype, shape),
                    stored: stored
                        .map_or_else(|| "no such tensor".to_string(), |(d, s)| describe(d, s)),
                });
            }
        }
        if let Some((name, t)) = tensors
            .iter()
            .find(|(name, _)| !header.tensors.contains_key(*name))
        {
            return Err(CheckpointError::TensorListMismatch {
                json: json_file,
                weights: weights_file,
                name: name.clone(),
                listed: "no such tensor".to_string(),
                stored: describe(t.data.dtype_name(), &t.shape),
            });
        }

        Ok((Checkpoint { meta: header.meta, tensors }, weights_file, generation))
    }

    /// The tensor called `name`.
    pub fn tensor(&self, name: &str) -> Result<&Tensor, CheckpointError> {
        self.tensors
            .get(name)
            .ok_or_else(|| CheckpointError::TensorMissing {
                name: name.to_string(),
            })
    }

    /// The F32 tensor `name`, which must hold exactly `expected_len` values.
    pub fn f32(&self, name: &str, expected_len: usize) -> Result<&[f32], CheckpointError> {
        match &self.tensor(name)?.data {
            TensorData::F32(v) => check_len(name, v, expected_len),
            other => Err(CheckpointError::WrongDtype {
                name: name.to_string(),
                expected: "F32",
                found: other.dtype_name(),
            }),
        }
    }

    /// The U32 tensor `name`, which must hold exactly `expected_len` values.
    pub fn u32(&self, name: &str, expected_len: usize) -> Result<&[u32], CheckpointError> {
        match &self.tensor(name)?.data {
            TensorData::U32(v) => check_len(name, v, expected_len),
            other => Err(CheckpointError::WrongDtype {
                name: name.to_string(),
                expected: "U32",
                found: other.dtype_name(),
            }),
        }
    }
}

fn check_len<'a, T>(name: &str, v: &'a [T], expected: usize) -> Result<&'a [T], CheckpointError> {
    if v.len() == expected {
        Ok(v)
    } else {
        Err(CheckpointError::WrongLength {
            name: name.to_string(),
            expected,
            found: v.len(),
        })
    }
}

/// The validated content of `checkpoint.json`.
struct Header {
    /// The weights' file name (no folder: a checkpoint never points
    /// outside its folder).
    file: String,
    generation: u64,
    bytes: u64,
    checksum: String,
    /// name -> (dtype, shape) as listed.
    tensors: BTreeMap<String, (String, Vec<usize>)>,
    meta: Value,
}

/// `checkpoint.json` after its version, as serde reads it: every field
/// checked where it is read, so the error names its path.
#[derive(Deserialize)]
struct HeaderJson {
    weights: WeightsJson,
    meta: Value,
}

#[derive(Deserialize)]
struct WeightsJson {
    file: WeightsFileName,
    /// Format 2 only.
    generation: Option<u64>,
    bytes: u64,
    checksum: Checksum,
    tensors: Vec<TensorJson>,
}

#[derive(Deserialize)]
struct TensorJson {
    name: String,
    dtype: String,
    shape: Shape,
}

/// `weights.file`: a generation's file name, [`generation_file`] (format
/// 2) or [`WEIGHTS_FILE`] (format 1); never a path, so a checkpoint never
/// points outside its folder.
struct WeightsFileName(String, u64);

impl<'de> Deserialize<'de> for WeightsFileName {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match Value::deserialize(d)? {
            Value::String(s) => match generation_of(&s) {
                Some(g) => Ok(WeightsFileName(s, g)),
                None => Err(D::Error::custom(format!("\"{}\" (a generation's file in the checkpoint folder)", generation_file(1)))),
            },
            _ => Err(D::Error::custom(format!("a string such as \"{}\"", generation_file(1)))),
        }
    }
}

/// `weights.checksum`: [`CHECKSUM_PREFIX`] and the digits.
struct Checksum(String);

impl<'de> Deserialize<'de> for Checksum {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match Value::deserialize(d)? {
            Value::String(s) if s.starts_with(CHECKSUM_PREFIX) => Ok(Checksum(s)),
            _ => Err(D::Error::custom(format!("a string \"{CHECKSUM_PREFIX}<16 hex digits>\""))),
        }
    }
}

/// A tensor's shape; a bad dimension is an error of the whole shape.
struct Shape(Vec<usize>);

impl<'de> Deserialize<'de> for Shape {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Value::deserialize(d)?
            .as_array()
            .and_then(|dims| dims.iter().map(|d| d.as_u64().and_then(|d| usize::try_from(d).ok())).collect())
            .map(Shape)
            .ok_or_else(|| D::Error::custom("an array of non-negative integers"))
    }
}

impl Header {
    fn parse(doc: Value, path: &Path) -> Result<Header, CheckpointError> {
        let bad = |field: &str, expected: &str| CheckpointError::BadField {
            path: path.to_path_buf(),
            field: field.to_string(),
            expected: expected.to_string(),
        };
        let Value::Object(top) = &doc else {
            return Err(bad("(document)", "a JSON object"));
        };

        // The version first: a later layout may differ in every other field,
        // and "wrong version" is the useful message then.
        let version = top.get("format_version").ok_or_else(|| CheckpointError::MissingField {
            path: path.to_path_buf(),
            field: "format_version".to_string(),
        })?;
        let legacy = version.as_u64() == Some(u64::from(LEGACY_FORMAT_VERSION));
        if !legacy && version.as_u64() != Some(u64::from(FORMAT_VERSION)) {
            return Err(CheckpointError::FormatVersion {
                path: path.to_path_buf(),
                found: version.to_string(),
                expected: FORMAT_VERSION,
            });
        }

        let json: HeaderJson = config::from_value(&doc).map_err(|e| match e.kind {
            ConfigErrorKind::Missing => CheckpointError::MissingField { path: path.to_path_buf(), field: e.path },
            _ => CheckpointError::BadField { path: path.to_path_buf(), field: e.path, expected: e.message },
        })?;
        let mut tensors = BTreeMap::new();
        for (i, t) in json.weights.tensors.into_iter().enumerate() {
            if tensors.contains_key(&t.name) {
                return Err(bad(
                    &format!("weights.tensors[{i}].name"),
                    &format!("unique, but `{}` is listed twice", t.name),
                ));
            }
            tensors.insert(t.name, (t.dtype, t.shape.0));
        }
        let WeightsFileName(file, file_generation) = json.weights.file;
        // Format 1 has one fixed file; format 2 a generation's, which the
        // `generation` field repeats.
        let generation = match (legacy, json.weights.generation) {
            (true, None) if file_generation == 0 => 0,
            (true, _) => return Err(bad("weights.file", &format!("\"{WEIGHTS_FILE}\" with no `generation` (format 1)"))),
            (false, Some(g)) if g == file_generation && g > 0 => g,
            (false, _) => {
                return Err(bad("weights.generation", &format!("the generation in `weights.file` (\"{file}\")")))
            }
        };
        Ok(Header {
            file,
            generation,
            bytes: json.weights.bytes,
            checksum: json.weights.checksum.0,
            tensors,
            meta: json.meta,
        })
    }
}

/// Decodes a safetensors buffer into F32/U32 tensors; any other dtype is an
/// error. Separate from `load` so it can be fed damaged bytes directly,
/// past the checksum.
fn parse_weights(bytes: &[u8], path: &Path) -> Result<BTreeMap<String, Tensor>, CheckpointError> {
    let file = SafeTensors::deserialize(bytes).map_err(|source| CheckpointError::Safetensors {
        path: path.to_path_buf(),
        source,
    })?;
    let mut tensors = BTreeMap::new();
    for (name, view) in file.iter() {
        // `deserialize` has checked that every tensor's byte range is
        // exactly product(shape) * 4 bytes and lies inside the buffer, so
        // `chunks_exact(4)` leaves no remainder and yields product(shape)
        // values.
        let raw = view.data();
        let data = match view.dtype() {
            Dtype::F32 => TensorData::F32(
                raw.chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            ),
            Dtype::U32 => TensorData::U32(
                raw.chunks_exact(4)
                    .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            ),
            other => {
                return Err(CheckpointError::UnsupportedDtype {
                    path: path.to_path_buf(),
                    name: name.to_string(),
                    dtype: other.to_string(),
                })
            }
        };
        tensors.insert(
            name.to_string(),
            Tensor {
                shape: view.shape().to_vec(),
                data,
            },
        );
    }
    Ok(tensors)
}

