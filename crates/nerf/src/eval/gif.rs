//! Animated GIF of rendered frames (e.g. an orbit around the scene).

use std::path::Path;

use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, RgbaImage};

use super::images::to_rgb8;
use crate::io::{one_line, write_atomic};
use super::{check_rgb, OutputError};

/// NeuQuant sampling factor for the per-frame palette (1 = best and slowest,
/// 30 = fastest); 10 is the `gif` crate's suggested balance.
const QUANT_SPEED: i32 = 10;

/// Writes `frames` (each `width x height` RGB) as an animated GIF that loops
/// forever, atomically. Each frame gets its own 256-colour palette. GIF stores
/// delays in 10 ms units, so `delay_ms` is truncated to a multiple of 10
/// (browsers show delays under 20 ms as 100 ms). Sides are limited to 65535
/// px by the format.
pub fn save_gif(
    path: &Path,
    width: u32,
    height: u32,
    frames: &[Vec<f32>],
    delay_ms: u32,
) -> Result<(), OutputError> {
    let bad = |field: String, msg: String| OutputError::Input {
        path: path.to_path_buf(),
        field,
        msg,
    };
    if frames.is_empty() {
        return Err(bad("frames".into(), "no frames to write".into()));
    }
    if width > u32::from(u16::MAX) || height > u32::from(u16::MAX) {
        return Err(bad(
            "size".into(),
            format!("{width}x{height} exceeds the GIF limit of 65535 px"),
        ));
    }
    for (i, f) in frames.iter().enumerate() {
        check_rgb(path, &format!("frames[{i}]"), width, height, f)?;
    }
    let enc_err = |e: image::ImageError| OutputError::Encode {
        path: path.to_path_buf(),
        msg: one_line(e),
    };
    let mut bytes = Vec::new();
    {
        let mut encoder = GifEncoder::new_with_speed(&mut bytes, QUANT_SPEED);
        encoder.set_repeat(Repeat::Infinite).map_err(enc_err)?;
        for f in frames {
            let rgba: Vec<u8> = to_rgb8(f)
                .chunks_exact(3)
                .flat_map(|p| [p[0], p[1], p[2], 255])
                .collect();
            let buffer =
                RgbaImage::from_raw(width, height, rgba).ok_or_else(|| OutputError::Encode {
                    path: path.to_path_buf(),
                    msg: "frame buffer size mismatch".into(),
                })?;
            let delay = Delay::from_numer_denom_ms(delay_ms, 1);
            encoder
                .encode_frame(Frame::from_parts(buffer, 0, 0, delay))
                .map_err(enc_err)?;
        }
        // Dropping the encoder writes the GIF trailer into `bytes`.
    }
    Ok(write_atomic(path, &bytes)?)
}
