//! From the expanded text naga parses back to the file and line a person
//! wrote. The import step pastes `kernels/common/*.wgsl` into a family, so
//! a byte of the expanded text belongs to one of several files; every error
//! that names a place (naga's parse and validation errors, the OpenCL C
//! writer's refusals) goes through [`SourceMap`] to name that file's line.

use std::fmt;
use std::ops::Range;

/// A line of a source file, for messages: `ray_march.wgsl:42` or
/// `common/random.wgsl:10` (paths relative to `kernels/`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourceLine {
    pub file: String,
    /// 1-based; 0 when the IR carries no span for the construct.
    pub line: u32,
}

impl fmt::Display for SourceLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}", self.file)
        } else {
            write!(f, "{}:{}", self.file, self.line)
        }
    }
}

/// One file that contributed text: the family, or an imported module.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourceFile {
    /// Path relative to `kernels/`, with the extension (`common/random.wgsl`).
    pub name: String,
    pub text: &'static str,
}

/// A run of the expanded text copied verbatim from one file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Piece {
    /// Where the run starts in the expanded text.
    expanded: usize,
    /// Index into [`SourceMap::files`].
    file: usize,
    /// Where the run starts in that file.
    start: usize,
    len: usize,
}

/// The expanded text's provenance: which byte came from which file.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SourceMap {
    files: Vec<SourceFile>,
    /// Sorted by `expanded`, not overlapping.
    pieces: Vec<Piece>,
}

impl SourceMap {
    /// Register a file; returns its index for [`Self::push`].
    pub(crate) fn add_file(&mut self, name: String, text: &'static str) -> usize {
        self.files.push(SourceFile { name, text });
        self.files.len() - 1
    }

    /// Record that `range` of file `file` was appended to the expanded text
    /// at byte `expanded`.
    pub(crate) fn push(&mut self, expanded: usize, file: usize, range: Range<usize>) {
        let len = range.end - range.start;
        if len == 0 {
            return;
        }
        // Consecutive runs of one file coalesce, so a family without
        // imports is one piece.
        if let Some(last) = self.pieces.last_mut() {
            if last.file == file && last.expanded + last.len == expanded && last.start + last.len == range.start {
                last.len += len;
                return;
            }
        }
        self.pieces.push(Piece { expanded, file, start: range.start, len });
    }

    /// The files, the family first, then the modules in import order.
    pub fn files(&self) -> &[SourceFile] {
        &self.files
    }

    /// The file and the offset in it of byte `offset` of the expanded text.
    /// Bytes the import step wrote itself (none today but a newline closing
    /// a module that lacks one) belong to the run before them.
    pub fn locate(&self, offset: usize) -> Option<(usize, usize)> {
        let i = self.pieces.partition_point(|p| p.expanded <= offset).checked_sub(1)?;
        let p = self.pieces[i];
        Some((p.file, p.start + (offset - p.expanded).min(p.len)))
    }

    /// `range` of the expanded text as a range of one file: the file its
    /// start is in, the end clipped to the end of that run.
    pub fn locate_range(&self, range: Range<usize>) -> Option<(usize, Range<usize>)> {
        let i = self.pieces.partition_point(|p| p.expanded <= range.start).checked_sub(1)?;
        let p = self.pieces[i];
        let start = p.start + (range.start - p.expanded).min(p.len);
        let end = p.start + range.end.saturating_sub(p.expanded).min(p.len);
        Some((p.file, start..end.max(start)))
    }

    /// The source line of a naga span of the expanded text.
    pub fn line_of(&self, span: naga::Span) -> SourceLine {
        let located = span.to_range().and_then(|r| self.locate(r.start));
        match located {
            Some((file, offset)) => {
                let f = &self.files[file];
                let line = f.text[..offset.min(f.text.len())].matches('\n').count() + 1;
                SourceLine { file: f.name.clone(), line: u32::try_from(line).unwrap_or(u32::MAX) }
            }
            None => SourceLine { file: self.files.first().map(|f| f.name.clone()).unwrap_or_default(), line: 0 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_map_back_to_their_file_and_line() {
        let mut map = SourceMap::default();
        let fam = map.add_file("fam.wgsl".into(), "a\n// #import m\nb\n");
        let m = map.add_file("common/m.wgsl".into(), "x\ny\n");
        // Expanded: "a\n// #import m\n" + "x\ny\n" + "b\n"
        map.push(0, fam, 0..15);
        map.push(15, m, 0..4);
        map.push(19, fam, 15..17);
        let at = |o: u32| map.line_of(naga::Span::new(o, o + 1)).to_string();
        assert_eq!(at(0), "fam.wgsl:1");
        assert_eq!(at(2), "fam.wgsl:2");
        assert_eq!(at(15), "common/m.wgsl:1");
        assert_eq!(at(17), "common/m.wgsl:2");
        assert_eq!(at(19), "fam.wgsl:3");
        assert_eq!(map.line_of(naga::Span::UNDEFINED).to_string(), "fam.wgsl");
        assert_eq!(map.locate_range(16..25), Some((m, 1..4)));
    }

    #[test]
    fn adjacent_runs_of_one_file_coalesce() {
        let mut map = SourceMap::default();
        let fam = map.add_file("fam.wgsl".into(), "abcdef");
        map.push(0, fam, 0..3);
        map.push(3, fam, 3..6);
        assert_eq!(map.pieces.len(), 1);
    }
}
