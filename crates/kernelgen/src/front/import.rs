//! The import step: WGSL has no `#include`, so helpers shared by several
//! families (the PCG hash, the packed ray sample) live once under
//! `kernels/common/` and a family names them with a directive line
//!
//! ```wgsl
//! // #import common/random
//! ```
//!
//! The directive is a comment, so a family stays WGSL that any tool reads.
//! Expansion is textual and in place: the directive line is kept and the
//! module's text follows it, so the expanded WGSL is the family as written
//! plus the helpers, nothing renamed. WGSL declarations may come in any
//! order, so any place compiles; a directive stands where the helpers would
//! if the family wrote them out, because naga numbers types and functions
//! in declaration order and the SPIR-V ids follow: placed so, the generated
//! code is the same, word for word, as a family with its own copy. Each
//! module is pasted once per
//! family: a module imported again (directly, or through two modules that
//! both import it) adds nothing the second time. An import cycle or a module
//! not in the table is an error naming the directive's `file.wgsl:LINE`.
//!
//! Why not a crate: naga_oil 0.23 (naga 30) composes at the IR level, which
//! renames every imported item (`pcgX_naga_oil_mod_...X`) in all three
//! targets, hands wgpu naga-regenerated WGSL instead of the source, and keeps
//! its per-module span offsets private, so this crate's own `file:LINE`
//! errors could not be mapped; wesl 0.6 needs a newer rustc than the
//! project's. A directive and a [`SourceMap`] are all this needs.

use std::collections::HashSet;

use super::source_map::SourceMap;
use super::SourceLine;
use crate::families::CommonModule;
use crate::{Error, Result};

/// The directive's marker, after the comment's `//`.
const DIRECTIVE: &str = "#import";

/// A family's text with its imports pasted in, and where each byte came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Expanded {
    pub text: String,
    pub map: SourceMap,
    /// The imported modules' names, in the order they were pasted.
    pub imports: Vec<&'static str>,
}

/// Paste `modules` into `text` (the family `family`) wherever it imports them.
pub fn expand(family: &'static str, text: &'static str, modules: &[CommonModule]) -> Result<Expanded> {
    let mut out = Expander {
        modules,
        text: String::with_capacity(text.len()),
        map: SourceMap::default(),
        stack: Vec::new(),
        done: HashSet::new(),
        imports: Vec::new(),
    };
    let file = out.map.add_file(format!("{family}.wgsl"), text);
    out.paste(family, file, text)?;
    Ok(Expanded { text: out.text, map: out.map, imports: out.imports })
}

struct Expander<'m> {
    modules: &'m [CommonModule],
    text: String,
    map: SourceMap,
    /// Modules being pasted, outermost first (for cycles).
    stack: Vec<&'static str>,
    /// Modules pasted already.
    done: HashSet<&'static str>,
    imports: Vec<&'static str>,
}

impl Expander<'_> {
    /// Append `src` (file `file` of the map, named `name` in cycle messages),
    /// expanding its directives.
    fn paste(&mut self, name: &'static str, file: usize, src: &'static str) -> Result<()> {
        let mut offset = 0;
        for (index, line) in src.split_inclusive('\n').enumerate() {
            let start = offset;
            offset += line.len();
            self.map.push(self.text.len(), file, start..offset);
            self.text.push_str(line);
            let Some(target) = directive(line) else { continue };
            let at = || SourceLine {
                file: self.map.files()[file].name.clone(),
                line: u32::try_from(index + 1).unwrap_or(u32::MAX),
            };
            let target = target.map_err(|message| Error::Import { at: at(), message })?;
            let module = self.modules.iter().find(|m| m.name == target).ok_or_else(|| Error::Import {
                at: at(),
                message: if self.modules.is_empty() {
                    format!("unknown module `{target}` (no modules to import from)")
                } else {
                    format!(
                        "unknown module `{target}` (known: {})",
                        self.modules.iter().map(|m| m.name).collect::<Vec<_>>().join(", ")
                    )
                },
            })?;
            if self.stack.contains(&module.name) || module.name == name {
                let mut chain: Vec<&str> = self.stack.clone();
                chain.push(name);
                chain.push(module.name);
                let from = chain.iter().position(|m| *m == module.name).unwrap_or(0);
                return Err(Error::Import {
                    at: at(),
                    message: format!("import cycle: {}", chain[from..].join(" -> ")),
                });
            }
            if !self.done.insert(module.name) {
                continue;
            }
            if !line.ends_with('\n') {
                // A directive on the last line without a newline: the
                // module must not start on the comment's line.
                self.text.push('\n');
            }
            let module_file = self.map.add_file(format!("{}.wgsl", module.name), module.wgsl);
            self.imports.push(module.name);
            self.stack.push(name);
            self.paste(module.name, module_file, module.wgsl)?;
            self.stack.pop();
            if !self.text.ends_with('\n') {
                self.text.push('\n');
            }
        }
        Ok(())
    }
}

/// `Some(Ok(module))` for a directive line, `Some(Err(why))` for a
/// malformed one, `None` for any other line.
fn directive(line: &str) -> Option<std::result::Result<&str, String>> {
    let rest = line.trim_start().strip_prefix("//")?.trim_start().strip_prefix(DIRECTIVE)?;
    if rest.starts_with(|c: char| !c.is_whitespace()) {
        // `// #importance ...`: a comment, not a directive.
        return None;
    }
    let mut words = rest.split_whitespace();
    match (words.next(), words.next()) {
        (Some(module), None) => Some(Ok(module)),
        _ => Some(Err(format!(
            "malformed directive `{}`: expected `// {DIRECTIVE} common/NAME`",
            line.trim()
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: CommonModule =
        CommonModule { name: "common/a", wgsl: "// #import common/d\nfn a() -> u32 { return d(); }\n" };
    const B: CommonModule =
        CommonModule { name: "common/b", wgsl: "// #import common/d\nfn b() -> u32 { return d(); }\n" };
    const D: CommonModule = CommonModule { name: "common/d", wgsl: "fn d() -> u32 { return 1u; }" };

    fn err(e: Result<Expanded>) -> String {
        match e {
            Ok(x) => panic!("expected an error, got:\n{}", x.text),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_diamond_pastes_the_shared_module_once() {
        let x = expand("fam", "// #import common/a\n// #import common/b\nfn f() {}\n", &[A, B, D]).unwrap();
        assert_eq!(x.text.matches("fn d()").count(), 1, "{}", x.text);
        assert_eq!(x.imports, ["common/a", "common/d", "common/b"]);
        // Every line still maps to where it was written.
        let line = |needle: &str| {
            let o = x.text.find(needle).unwrap() as u32;
            x.map.line_of(naga::Span::new(o, o + 1)).to_string()
        };
        assert_eq!(line("fn d()"), "common/d.wgsl:1");
        assert_eq!(line("fn b()"), "common/b.wgsl:2");
        assert_eq!(line("fn f()"), "fam.wgsl:3");
    }

    #[test]
    fn a_family_without_directives_is_unchanged() {
        let text = "fn f() {}\n// #importance of comments\n// import common/a\n";
        let x = expand("fam", text, &[A]).unwrap();
        assert_eq!(x.text, text);
        assert!(x.imports.is_empty());
    }

    #[test]
    fn unknown_modules_name_the_directive_line() {
        let e = err(expand("fam", "fn f() {}\n  // #import common/nope\n", &[A, D]));
        assert!(e.contains("fam.wgsl:2: unknown module `common/nope` (known: common/a, common/d)"), "{e}");
        let e = err(expand("fam", "// #import common/a extra\n", &[A, D]));
        assert!(e.contains("fam.wgsl:1: malformed directive"), "{e}");
        let e = err(expand("fam", "fn f() {}\n// #import\n", &[A, D]));
        assert!(e.contains("fam.wgsl:2: malformed directive"), "{e}");
    }

    #[test]
    fn cycles_name_the_directive_that_closes_them() {
        let x = CommonModule { name: "common/x", wgsl: "fn x() {}\n// #import common/y\n" };
        let y = CommonModule { name: "common/y", wgsl: "// #import common/x\nfn y() {}\n" };
        let e = err(expand("fam", "// #import common/x\n", &[x, y]));
        assert!(e.contains("common/y.wgsl:1: import cycle: common/x -> common/y -> common/x"), "{e}");
        let selfish = CommonModule { name: "common/s", wgsl: "// #import common/s\n" };
        let e = err(expand("fam", "// #import common/s\n", &[selfish]));
        assert!(e.contains("common/s.wgsl:1: import cycle: common/s -> common/s"), "{e}");
    }

    #[test]
    fn a_directive_on_an_unterminated_last_line_still_gets_its_own_line() {
        let x = expand("fam", "fn f() {}\n// #import common/d", &[D]).unwrap();
        assert_eq!(x.text, "fn f() {}\n// #import common/d\nfn d() -> u32 { return 1u; }\n");
    }
}
