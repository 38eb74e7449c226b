//! Rendered frames (`frame_0000.png`, ...) made into a video: an MP4
//! through `ffmpeg` when it is on the `PATH`, an animated GIF otherwise or
//! when ffmpeg fails. The PNGs are written first and never removed, so a
//! missing or failing ffmpeg loses nothing.

use std::ffi::{OsStr, OsString};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use super::{Result, RunError};
use crate::eval;

/// The frames' file names, as ffmpeg's image2 demuxer reads them.
pub const FRAME_PATTERN: &str = "frame_%04d.png";

/// Frame `i`'s file name (the same as [`FRAME_PATTERN`] gives; `%04d`
/// and `{:04}` both widen past 9999).
pub fn frame_name(i: usize) -> String {
    format!("frame_{i:04}.png")
}

/// What [`encode`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub enum Video {
    Mp4(PathBuf),
    /// The GIF, and why it is not an MP4: `None` when ffmpeg is not on
    /// the `PATH`, else ffmpeg's failure in one line.
    Gif { path: PathBuf, ffmpeg_error: Option<String> },
}

/// `name` as an executable file in one of the folders of `path_var` (a
/// `PATH` value), the first found.
pub fn find_program(name: &str, path_var: Option<&OsStr>) -> Option<PathBuf> {
    use std::os::unix::fs::PermissionsExt;
    let path_var = path_var?;
    std::env::split_paths(path_var).map(|dir| dir.join(name)).find(|p| {
        std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
    })
}

/// ffmpeg's arguments to make `n_frames` frames `dir/frame_%04d.png` into
/// the H.264 MP4 `out` at `fps`, the encoding instant-ngp's `run.py`
/// uses (`-c:v libx264 -pix_fmt yuv420p`). 4:2:0 chroma needs even sides,
/// so odd ones are padded by a pixel. `-frames:v` stops at this render's
/// frames (an earlier, longer render's may still be in the folder); `%` in
/// the folder is escaped for the image2 pattern; `-f mp4` because `out`
/// is a temporary name.
pub fn ffmpeg_args(dir: &Path, n_frames: usize, fps: f64, out: &Path) -> Vec<OsString> {
    let mut input = OsString::from(dir.as_os_str().to_string_lossy().replace('%', "%%"));
    input.push("/");
    input.push(FRAME_PATTERN);
    let mut args: Vec<OsString> = [
        "-y", "-nostdin", "-loglevel", "error", "-framerate", &fps.to_string(), "-start_number", "0", "-i",
    ]
    .iter()
    .map(OsString::from)
    .collect();
    args.push(input);
    for a in ["-frames:v", &n_frames.to_string(), "-c:v", "libx264", "-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-f", "mp4"] {
        args.push(a.into());
    }
    args.push(out.as_os_str().to_owned());
    args
}

/// Makes the `n_frames` frames (`width x height`) in `dir` into
/// `dir/STEM.mp4` with `ffmpeg` (`ffmpeg`: its path, `None` when it is
/// not on the `PATH`), or `dir/STEM.gif` when there is no ffmpeg or it
/// fails.
pub fn encode(dir: &Path, stem: &str, n_frames: usize, fps: f64, width: u32, height: u32, ffmpeg: Option<&Path>) -> Result<Video> {
    let ffmpeg_error = match ffmpeg {
        None => None,
        Some(ffmpeg) => match run_ffmpeg(ffmpeg, dir, stem, n_frames, fps) {
            Ok(mp4) => return Ok(Video::Mp4(mp4)),
            Err(e) => Some(e),
        },
    };
    let path = dir.join(format!("{stem}.gif"));
    gif_from_frames(dir, &path, n_frames, width, height, (1000.0 / fps).round() as u32)?;
    Ok(Video::Gif { path, ffmpeg_error })
}

/// ffmpeg into a temporary file renamed into place on success; its error
/// (or its last line of stderr) as one line otherwise.
fn run_ffmpeg(ffmpeg: &Path, dir: &Path, stem: &str, n_frames: usize, fps: f64) -> std::result::Result<PathBuf, String> {
    let out = dir.join(format!("{stem}.mp4"));
    let partial = dir.join(format!(".{stem}.mp4.partial"));
    let result = Command::new(ffmpeg)
        .args(ffmpeg_args(dir, n_frames, fps, &partial))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output();
    let done = match result {
        Err(e) => Err(format!("cannot run {}: {e}", ffmpeg.display())),
        Ok(o) if !o.status.success() => {
            let stderr = String::from_utf8_lossy(&o.stderr);
            let last = stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no message");
            Err(format!("{} exited with {}: {}", ffmpeg.display(), o.status, last.trim()))
        }
        Ok(_) if !std::fs::metadata(&partial).is_ok_and(|m| m.len() > 0) => Err(format!("{} succeeded but wrote no video", ffmpeg.display())),
        Ok(_) => match std::fs::rename(&partial, &out) {
            Ok(()) => Ok(out),
            Err(e) => Err(format!("{}: {e}", out.display())),
        },
    };
    if done.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    done
}

/// The frames read back from `dir` as an animated GIF at `path`
/// ([`eval::save_gif`], `delay_ms` per frame).
pub fn gif_from_frames(dir: &Path, path: &Path, n_frames: usize, width: u32, height: u32, delay_ms: u32) -> Result<()> {
    let mut frames = Vec::with_capacity(n_frames);
    for i in 0..n_frames {
        let file = dir.join(frame_name(i));
        let img = image::open(&file).map_err(|e| RunError::File { path: file.clone(), msg: crate::io::one_line(e) })?.to_rgb8();
        if img.dimensions() != (width, height) {
            return Err(RunError::File { path: file, msg: format!("is {}x{}, expected {width}x{height}", img.width(), img.height()) });
        }
        frames.push(img.into_raw().into_iter().map(|v| f32::from(v) / 255.0).collect());
    }
    eval::save_gif(path, width, height, &frames, delay_ms)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strings(args: &[OsString]) -> Vec<String> {
        args.iter().map(|a| a.to_string_lossy().into_owned()).collect()
    }

    #[test]
    fn ffmpeg_gets_an_h264_yuv420p_mp4_of_exactly_the_rendered_frames() {
        let a = strings(&ffmpeg_args(Path::new("/r/100%"), 3, 24.0, Path::new("/r/100%/.v.mp4.partial")));
        let after = |flag: &str| a.iter().position(|x| x == flag).and_then(|i| a.get(i + 1)).cloned().unwrap_or_default();
        assert_eq!(after("-framerate"), "24");
        assert_eq!(after("-start_number"), "0");
        assert_eq!(after("-i"), "/r/100%%/frame_%04d.png", "the folder's % escaped, the pattern's kept");
        assert_eq!(after("-frames:v"), "3");
        assert_eq!(after("-c:v"), "libx264");
        assert_eq!(after("-pix_fmt"), "yuv420p");
        assert_eq!(after("-f"), "mp4");
        assert!(after("-vf").contains("ceil(iw/2)*2"), "odd sides padded to even");
        // The output is last (a %-pattern is only for inputs), and the
        // input comes before every output option.
        assert_eq!(a.last().map(String::as_str), Some("/r/100%/.v.mp4.partial"));
        let i = a.iter().position(|x| x == "-i").unwrap_or(usize::MAX);
        assert!(i < a.iter().position(|x| x == "-c:v").unwrap_or(0));
        assert!(a.contains(&"-y".to_string()) && a.contains(&"-nostdin".to_string()));
        assert_eq!(after("-framerate").parse::<f64>().ok(), Some(24.0));
        let frac = strings(&ffmpeg_args(Path::new("d"), 1, 12.5, Path::new("o")));
        assert!(frac.contains(&"12.5".to_string()), "{frac:?}");
        assert_eq!(frame_name(7), "frame_0007.png");
        assert_eq!(frame_name(12345), "frame_12345.png");
    }

    #[test]
    fn programs_are_found_only_as_executable_files_on_the_path() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::fs::create_dir_all(&a).unwrap();
        std::fs::create_dir_all(&b).unwrap();
        std::fs::write(a.join("tool"), "not executable").unwrap();
        std::fs::create_dir_all(a.join("dir_tool")).unwrap();
        let exe = b.join("tool");
        std::fs::write(&exe, "#!/bin/sh\n").unwrap();
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
        let path = std::env::join_paths([&a, &b]).unwrap();
        assert_eq!(find_program("tool", Some(&path)), Some(exe));
        assert_eq!(find_program("dir_tool", Some(&path)), None);
        assert_eq!(find_program("missing", Some(&path)), None);
        assert_eq!(find_program("tool", None), None);
    }

    fn frames(dir: &Path, n: usize, w: u32, h: u32) {
        for i in 0..n {
            let rgb: Vec<f32> = (0..w * h * 3).map(|k| ((k as usize + i) % 7) as f32 / 7.0).collect();
            eval::save_png(&dir.join(frame_name(i)), w, h, &rgb).unwrap();
        }
    }

    fn script(dir: &Path, body: &str) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let p = dir.join("ffmpeg");
        std::fs::write(&p, format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
        // A process another test thread forks while the script is open for
        // writing holds that descriptor until its own exec, and running the
        // script meanwhile fails with ETXTBSY ("Text file busy", seen once in
        // CI). Run it until that window has passed; without arguments the
        // scripts write nothing.
        for _ in 0..500 {
            match std::process::Command::new(&p).output() {
                Err(e) if e.raw_os_error() == Some(26) => std::thread::sleep(std::time::Duration::from_millis(2)),
                _ => break,
            }
        }
        p
    }

    #[test]
    fn without_ffmpeg_the_frames_become_a_gif() {
        let dir = tempfile::tempdir().unwrap();
        frames(dir.path(), 3, 5, 4);
        let v = encode(dir.path(), "path", 3, 10.0, 5, 4, None).unwrap();
        let gif = dir.path().join("path.gif");
        assert_eq!(v, Video::Gif { path: gif.clone(), ffmpeg_error: None });
        let decoded = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(std::fs::File::open(&gif).unwrap())).unwrap();
        use image::AnimationDecoder;
        let n = decoded.into_frames().count();
        assert_eq!(n, 3);
        assert!(dir.path().join(frame_name(2)).is_file(), "the PNGs are kept");
    }

    #[test]
    fn a_failing_ffmpeg_is_one_line_and_falls_back_to_a_gif_keeping_the_frames() {
        let dir = tempfile::tempdir().unwrap();
        frames(dir.path(), 2, 4, 4);
        let bin = tempfile::tempdir().unwrap();
        let ffmpeg = script(bin.path(), "echo 'Unknown encoder libx264' >&2\necho 'second line' >&2\nexit 1");
        let v = encode(dir.path(), "orbit", 2, 25.0, 4, 4, Some(&ffmpeg)).unwrap();
        let Video::Gif { path, ffmpeg_error: Some(e) } = v else { panic!("expected the GIF fallback: {v:?}") };
        assert!(path.is_file() && !e.contains('\n') && e.contains("second line"), "{e}");
        assert!(!dir.path().join("orbit.mp4").exists() && !dir.path().join(".orbit.mp4.partial").exists());
        assert!(dir.path().join(frame_name(0)).is_file() && dir.path().join(frame_name(1)).is_file());
        // One that "succeeds" without writing a video fails too.
        let silent = script(bin.path(), "exit 0");
        let v = encode(dir.path(), "orbit", 2, 25.0, 4, 4, Some(&silent)).unwrap();
        assert!(matches!(&v, Video::Gif { ffmpeg_error: Some(e), .. } if e.contains("wrote no video")), "{v:?}");
    }

    #[test]
    fn a_working_ffmpeg_gives_the_mp4_under_its_final_name() {
        let dir = tempfile::tempdir().unwrap();
        frames(dir.path(), 2, 4, 4);
        let bin = tempfile::tempdir().unwrap();
        // Writes its last argument (the output), as ffmpeg does.
        let ffmpeg = script(bin.path(), "for last; do :; done\nprintf 'mp4' > \"$last\"");
        let v = encode(dir.path(), "path", 2, 30.0, 4, 4, Some(&ffmpeg)).unwrap();
        let mp4 = dir.path().join("path.mp4");
        assert_eq!(v, Video::Mp4(mp4.clone()));
        assert_eq!(std::fs::read_to_string(&mp4).unwrap(), "mp4");
        assert!(!dir.path().join("path.gif").exists());
    }

    #[test]
    fn a_frame_of_the_wrong_size_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        frames(dir.path(), 1, 4, 4);
        let e = encode(dir.path(), "x", 1, 10.0, 8, 4, None).unwrap_err().to_string();
        assert!(e.contains("frame_0000.png") && e.contains("expected 8x4"), "{e}");
        let e = encode(dir.path(), "x", 2, 10.0, 4, 4, None).unwrap_err().to_string();
        assert!(e.contains("frame_0001.png"), "{e}");
    }
}
