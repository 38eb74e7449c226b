//! Typed reads of OpenCL `clGet*Info` results.
//!
//! cl3's `get_*_info` return an `InfoType` whose conversions panic when the
//! variant is not the one asked for; these helpers decode the raw bytes of
//! cl3's `get_*_data` instead and report a short answer as an error.

use cl3::types::{cl_device_id, cl_device_info, cl_platform_id, cl_platform_info};
use yamata_compute::{BackendKind, Error, Result};

use crate::error::ClResultExt;

fn short(what: &str, got: usize, want: usize) -> Error {
    Error::Driver {
        backend: BackendKind::OpenCl,
        message: format!("{what}: the driver returned {got} bytes, expected {want}"),
    }
}

/// A NUL-terminated string.
pub(crate) fn string(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).trim().to_string()
}

/// An unsigned integer of the size the driver wrote (`cl_uint`, `cl_ulong`,
/// `size_t`, `cl_bitfield`), native endian.
pub(crate) fn unsigned(what: &str, bytes: &[u8]) -> Result<u64> {
    match bytes.len() {
        4 => Ok(u64::from(u32::from_ne_bytes([
            bytes[0], bytes[1], bytes[2], bytes[3],
        ]))),
        8 => {
            let mut b = [0u8; 8];
            b.copy_from_slice(bytes);
            Ok(u64::from_ne_bytes(b))
        }
        n => Err(short(what, n, 8)),
    }
}

/// A signed `cl_int`.
pub(crate) fn int(what: &str, bytes: &[u8]) -> Result<i32> {
    match bytes {
        [a, b, c, d] => Ok(i32::from_ne_bytes([*a, *b, *c, *d])),
        _ => Err(short(what, bytes.len(), 4)),
    }
}

/// An array of `size_t`.
pub(crate) fn sizes(what: &str, bytes: &[u8]) -> Result<Vec<u64>> {
    let width = std::mem::size_of::<usize>();
    if !bytes.len().is_multiple_of(width) {
        return Err(short(
            what,
            bytes.len(),
            bytes.len().next_multiple_of(width),
        ));
    }
    bytes
        .chunks_exact(width)
        .map(|c| unsigned(what, c))
        .collect()
}

pub(crate) fn device_bytes(
    device: cl_device_id,
    param: cl_device_info,
    what: &str,
) -> Result<Vec<u8>> {
    cl3::device::get_device_data(device, param).cl(&format!("clGetDeviceInfo({what})"))
}

pub(crate) fn device_string(
    device: cl_device_id,
    param: cl_device_info,
    what: &str,
) -> Result<String> {
    Ok(string(&device_bytes(device, param, what)?))
}

pub(crate) fn device_unsigned(
    device: cl_device_id,
    param: cl_device_info,
    what: &str,
) -> Result<u64> {
    unsigned(what, &device_bytes(device, param, what)?)
}

pub(crate) fn platform_string(
    platform: cl_platform_id,
    param: cl_platform_info,
    what: &str,
) -> Result<String> {
    let bytes = cl3::platform::get_platform_data(platform, param)
        .cl(&format!("clGetPlatformInfo({what})"))?;
    Ok(string(&bytes))
}

/// `major.minor` from a version string such as `OpenCL C 1.2 PoCL` after `prefix`.
pub(crate) fn version_after(text: &str, prefix: &str) -> Option<(u32, u32)> {
    let rest = text.strip_prefix(prefix)?.trim_start();
    let number = rest.split_whitespace().next()?;
    let (major, minor) = number.split_once('.')?;
    Some((major.parse().ok()?, minor.parse().ok()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes() {
        assert_eq!(string(b"PoCL\0junk"), "PoCL");
        assert_eq!(unsigned("x", &7u32.to_ne_bytes()).ok(), Some(7));
        assert_eq!(
            unsigned("x", &(1u64 << 40).to_ne_bytes()).ok(),
            Some(1 << 40)
        );
        assert!(unsigned("x", &[1, 2]).is_err());
        assert_eq!(version_after("OpenCL C 1.2 PoCL", "OpenCL C"), Some((1, 2)));
        assert_eq!(
            version_after("OpenCL 3.0 PoCL HSTR", "OpenCL"),
            Some((3, 0))
        );
        assert_eq!(version_after("garbage", "OpenCL"), None);
    }
}
