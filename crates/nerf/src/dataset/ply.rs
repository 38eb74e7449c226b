//! The positions of a PLY point cloud (Turk's format, as
//! `ns-process-data` writes `sparse_pc.ply` and as Open3D, COLMAP's
//! `model_converter` and our own exports write theirs): `ascii 1.0`,
//! `binary_little_endian 1.0` or `binary_big_endian 1.0`; the `x y z`
//! properties of the `vertex` element, of any scalar type; every other
//! property and element is skipped (list properties included, so a mesh's
//! vertices read too). The points only choose the scene box, but a damaged
//! file is still a one-line error naming it and the header line or vertex.

use std::path::Path;

use super::{field_err, one_line, DatasetError, Result};

/// A scalar type of the format: its size in bytes and whether it is a
/// float, signed or unsigned integer.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    Int(usize),
    Uint(usize),
    Float(usize),
}

impl Scalar {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Scalar::Int(1),
            "uchar" | "uint8" => Scalar::Uint(1),
            "short" | "int16" => Scalar::Int(2),
            "ushort" | "uint16" => Scalar::Uint(2),
            "int" | "int32" => Scalar::Int(4),
            "uint" | "uint32" => Scalar::Uint(4),
            "float" | "float32" => Scalar::Float(4),
            "double" | "float64" => Scalar::Float(8),
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::Int(n) | Scalar::Uint(n) | Scalar::Float(n) => n,
        }
    }

    /// The value of `b` (exactly `size` bytes, little-endian order).
    fn value(self, b: &[u8]) -> f64 {
        let mut le = [0u8; 8];
        le[..b.len()].copy_from_slice(b);
        match self {
            Scalar::Float(4) => f64::from(f32::from_le_bytes([le[0], le[1], le[2], le[3]])),
            Scalar::Float(_) => f64::from_le_bytes(le),
            Scalar::Uint(_) => u64::from_le_bytes(le) as f64,
            Scalar::Int(n) => {
                // Sign-extend from n bytes.
                let shift = 64 - 8 * n as u32;
                ((u64::from_le_bytes(le) << shift) as i64 >> shift) as f64
            }
        }
    }
}

/// A property: a scalar, or a list (its count's type, its items' type).
#[derive(Clone, Debug)]
enum Property {
    Scalar(String, Scalar),
    List(Scalar, Scalar),
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Format {
    Ascii,
    Binary { big_endian: bool },
}

/// The header: the format, the elements in file order, and where the
/// data starts.
fn header(file: &Path, bytes: &[u8]) -> Result<(Format, Vec<Element>, usize)> {
    let err = |line: usize, msg: String| field_err(file, &format!("header line {line}"), msg);
    let mut at = 0;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut n = 0;
    loop {
        n += 1;
        let end = bytes[at..].iter().position(|&b| b == b'\n').ok_or_else(|| err(n, "the header has no `end_header` line".into()))?;
        let line = std::str::from_utf8(&bytes[at..at + end]).map_err(|_| err(n, "the header is not text".into()))?.trim_end_matches('\r');
        at += end + 1;
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["ply"] if n == 1 => {}
            _ if n == 1 => return Err(err(n, "not a PLY file (no `ply` first line)".into())),
            ["format", f, _version] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::Binary { big_endian: false },
                    "binary_big_endian" => Format::Binary { big_endian: true },
                    other => return Err(err(n, format!("unknown format `{other}`"))),
                })
            }
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => {
                let count = count.parse().map_err(|_| err(n, format!("element {name}: `{count}` is not a count")))?;
                elements.push(Element { name: name.to_string(), count, properties: Vec::new() });
            }
            ["property", "list", count, item, _name] => {
                let (c, i) = (Scalar::parse(count), Scalar::parse(item));
                let (Some(c @ (Scalar::Uint(_) | Scalar::Int(_))), Some(i)) = (c, i) else {
                    return Err(err(n, format!("list property of `{count}` / `{item}`: not an integer count and a scalar type")));
                };
                elements.last_mut().ok_or_else(|| err(n, "a property before any element".into()))?.properties.push(Property::List(c, i));
            }
            ["property", ty, name] => {
                let s = Scalar::parse(ty).ok_or_else(|| err(n, format!("property {name}: unknown type `{ty}`")))?;
                elements.last_mut().ok_or_else(|| err(n, "a property before any element".into()))?.properties.push(Property::Scalar(name.to_string(), s));
            }
            ["end_header"] => {
                let format = format.ok_or_else(|| err(n, "no `format` line".into()))?;
                return Ok((format, elements, at));
            }
            _ => return Err(err(n, format!("`{line}` is not a header line"))),
        }
    }
}

/// The `x y z` of every vertex of the PLY file `file`.
pub(crate) fn read_points(file: &Path) -> Result<Vec<[f64; 3]>> {
    let bytes = std::fs::read(file).map_err(|e| DatasetError::Io { file: file.to_path_buf(), msg: one_line(e) })?;
    let (format, elements, start) = header(file, &bytes)?;
    let vertex = elements.iter().position(|e| e.name == "vertex").ok_or_else(|| field_err(file, "header", "no `element vertex`"))?;
    let axes = ["x", "y", "z"].map(|a| elements[vertex].properties.iter().position(|p| matches!(p, Property::Scalar(n, _) if n == a)));
    let [Some(ix), Some(iy), Some(iz)] = axes else {
        return Err(field_err(file, "header", "the vertex element has no `x`, `y` and `z` properties"));
    };
    // A damaged count cannot allocate the world: every record takes at
    // least a byte (two in ASCII).
    if elements.iter().map(|e| e.count).try_fold(0usize, |a, c| a.checked_add(c)).is_none_or(|n| n > bytes.len() - start) {
        return Err(field_err(file, "header", format!("the element counts do not fit in the {} bytes after the header", bytes.len() - start)));
    }
    let mut points = Vec::with_capacity(elements[vertex].count);
    match format {
        Format::Ascii => {
            let text = std::str::from_utf8(&bytes[start..]).map_err(|_| field_err(file, "data", "an ASCII file whose data is not text"))?;
            let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
            // Scalars before any list are at fixed word positions; x, y
            // and z come before any list in every writer.
            if elements[vertex].properties[..ix.max(iy).max(iz)].iter().any(|p| matches!(p, Property::List(..))) {
                return Err(field_err(file, "header", "a list property before x, y or z in an ASCII file"));
            }
            for (e, el) in elements.iter().enumerate().take(vertex + 1) {
                for i in 0..el.count {
                    let what = format!("{} {i}", el.name);
                    let line = lines.next().ok_or_else(|| field_err(file, &what, "the file ends before it (truncated)"))?;
                    if e < vertex {
                        continue;
                    }
                    let words: Vec<&str> = line.split_whitespace().collect();
                    let word = |k: usize| -> Result<f64> {
                        let w = words.get(k).ok_or_else(|| field_err(file, &what, format!("{} values, property {k} missing", words.len())))?;
                        w.parse::<f64>().map_err(|_| field_err(file, &what, format!("`{w}` is not a number")))
                    };
                    points.push(check(file, &what, [word(ix)?, word(iy)?, word(iz)?])?);
                }
            }
        }
        Format::Binary { big_endian } => {
            let mut at = start;
            let mut take = |what: &str, n: usize| -> Result<Vec<u8>> {
                let end = at.checked_add(n).filter(|&e| e <= bytes.len()).ok_or_else(|| field_err(file, what, format!("the file ends at byte {} (truncated)", bytes.len())))?;
                let mut b = bytes[at..end].to_vec();
                if big_endian {
                    b.reverse();
                }
                at = end;
                Ok(b)
            };
            for (e, el) in elements.iter().enumerate().take(vertex + 1) {
                for i in 0..el.count {
                    let what = format!("{} {i}", el.name);
                    let mut xyz = [0.0; 3];
                    for (k, p) in el.properties.iter().enumerate() {
                        match p {
                            Property::Scalar(_, s) => {
                                let v = s.value(&take(&what, s.size())?);
                                if let Some(a) = [ix, iy, iz].iter().position(|&j| j == k) {
                                    xyz[a] = v;
                                }
                            }
                            Property::List(c, s) => {
                                let n = c.value(&take(&what, c.size())?);
                                if !(0.0..=(bytes.len() as f64)).contains(&n) {
                                    return Err(field_err(file, &what, format!("a list of {n} items")));
                                }
                                take(&what, n as usize * s.size())?;
                            }
                        }
                    }
                    if e == vertex {
                        points.push(check(file, &what, xyz)?);
                    }
                }
            }
        }
    }
    Ok(points)
}

fn check(file: &Path, what: &str, p: [f64; 3]) -> Result<[f64; 3]> {
    if p.iter().all(|v| v.is_finite()) {
        Ok(p)
    } else {
        Err(field_err(file, what, format!("the position {p:?} is not finite")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const POINTS: [[f64; 3]; 3] = [[0.5, -1.25, 3.0], [1e3, 0.0, -2.5], [-0.125, 7.0, 0.25]];

    fn ascii() -> Vec<u8> {
        // As ns-process-data writes it (`create_ply_from_colmap`).
        let mut s = String::from("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty uint8 red\nproperty uint8 green\nproperty uint8 blue\nend_header\n");
        for p in POINTS {
            s += &format!("{:8} {:8} {:8} 255 0 7\n", p[0], p[1], p[2]);
        }
        s.into_bytes()
    }

    /// Binary: a leading element to skip, double positions between other
    /// properties, a list on each vertex.
    fn binary(big_endian: bool) -> Vec<u8> {
        let order = if big_endian { "binary_big_endian" } else { "binary_little_endian" };
        let mut b = format!("ply\r\nformat {order} 1.0\r\ncomment made by hand\r\nelement camera 1\r\nproperty short id\r\nelement vertex 3\r\nproperty uchar red\r\nproperty double x\r\nproperty double y\r\nproperty int flags\r\nproperty double z\r\nproperty list uchar int faces\r\nend_header\r\n").into_bytes();
        let put = |b: &mut Vec<u8>, mut v: Vec<u8>| {
            if big_endian {
                v.reverse();
            }
            b.extend(v);
        };
        put(&mut b, (-3i16).to_le_bytes().to_vec());
        for p in POINTS {
            b.push(200);
            put(&mut b, p[0].to_le_bytes().to_vec());
            put(&mut b, p[1].to_le_bytes().to_vec());
            put(&mut b, (-1i32).to_le_bytes().to_vec());
            put(&mut b, p[2].to_le_bytes().to_vec());
            b.push(2);
            put(&mut b, 5i32.to_le_bytes().to_vec());
            put(&mut b, 6i32.to_le_bytes().to_vec());
        }
        b
    }

    fn read(bytes: &[u8]) -> Result<Vec<[f64; 3]>> {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("sparse_pc.ply");
        std::fs::write(&f, bytes).unwrap();
        read_points(&f)
    }

    #[test]
    fn ascii_and_binary_read_the_same_points() {
        assert_eq!(read(&ascii()).unwrap(), POINTS);
        assert_eq!(read(&binary(false)).unwrap(), POINTS);
        assert_eq!(read(&binary(true)).unwrap(), POINTS);
        // Our own exports read back too (float positions).
        let cloud = crate::export::PointCloud { positions: vec![[1.0, 2.0, 3.0], [-4.0, 0.5, 0.0]], colors: vec![[0; 3]; 2] };
        let ours = crate::export::ply::points_ply(&cloud, "test");
        assert_eq!(read(&ours).unwrap(), vec![[1.0, 2.0, 3.0], [-4.0, 0.5, 0.0]]);
        assert_eq!(Scalar::Int(2).value(&(-300i16).to_le_bytes()), -300.0);
        assert_eq!(Scalar::Uint(2).value(&(65000u16).to_le_bytes()), 65000.0);
    }

    #[test]
    fn damaged_files_are_one_line_errors_naming_the_file() {
        let full = binary(false);
        let data = full.windows(12).position(|w| w == b"end_header\r\n").unwrap() + 12;
        for len in 0..full.len() {
            let e = read(&full[..len]).unwrap_err().to_string();
            assert!(e.contains("sparse_pc.ply") && !e.contains('\n'), "{len}: {e}");
            if len > data {
                assert!(e.contains("truncated") || e.contains("do not fit"), "{len}: {e}");
            }
        }
        let text = String::from_utf8(ascii()).unwrap();
        for (bad, want) in [
            (text.replace("ply\n", "plx\n"), "header line 1"),
            (text.replace("float y", "quad y"), "header line 5"),
            (text.replace("property float z\n", ""), "no `x`, `y` and `z`"),
            (text.replace("element vertex 3", "element vertex 99999"), "do not fit"),
            (text.replace("1000 ", "1e999 "), "vertex 1"),
            (text.replace("-0.125", "abc"), "vertex 2"),
            (text.replace("format ascii 1.0\n", ""), "no `format` line"),
        ] {
            let e = read(bad.as_bytes()).unwrap_err().to_string();
            assert!(e.contains("sparse_pc.ply") && e.contains(want) && !e.contains('\n'), "{want}: {e}");
        }
    }
}
