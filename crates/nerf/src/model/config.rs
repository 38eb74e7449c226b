//! Reading the components' JSON configs (tiny-cuda-nn's layout: an object
//! per component, its kind in `"otype"`) through serde, with errors that
//! name the field's path, e.g. `encoding.n_levels: invalid value: integer
//! `0`, expected an integer in 1..=32`.
//!
//! Each config type derives (or hand-writes) `Deserialize` with
//! `deny_unknown_fields` and validates every field where it is read, so
//! `serde_path_to_error` knows the path of whatever is wrong. A check that
//! needs several fields runs once the object is read and reports the field
//! it blames through [`ConfigError::to_serde`], which this module turns back
//! into a path segment.

use std::fmt;

use serde::de::{self, DeserializeOwned, Deserializer};
use serde::Deserialize;
use serde_json::Value;

/// What is wrong, for callers that tell the cases apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfigErrorKind {
    /// Not JSON at all.
    Syntax,
    /// A required field is absent.
    Missing,
    /// A field the config does not have.
    Unknown,
    /// A field (or the whole value) of the wrong type or out of range.
    Invalid,
}

/// A component config that could not be read. One line; `path` is the
/// dotted path of the field (`""` for the whole value).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub struct ConfigError {
    pub path: String,
    pub kind: ConfigErrorKind,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.path.is_empty() {
            write!(f, "{}", self.message)
        } else {
            write!(f, "{}: {}", self.path, self.message)
        }
    }
}

/// How a check over several fields names the field it blames inside a
/// serde error message (read back by [`ConfigError::from_serde`]).
const BLAME: &str = "field `";

impl ConfigError {
    /// `field` (a dotted path relative to the config) holds a bad value.
    pub fn invalid(field: &str, message: impl Into<String>) -> Self {
        Self { path: field.to_string(), kind: ConfigErrorKind::Invalid, message: message.into() }
    }

    /// The last segment of the path: the field itself.
    pub fn field(&self) -> &str {
        self.path.rsplit('.').next().unwrap_or("")
    }

    /// The same error for a config found at `prefix` in an enclosing one.
    pub fn within(mut self, prefix: &str) -> Self {
        self.path = if self.path.is_empty() { prefix.to_string() } else { format!("{prefix}.{}", self.path) };
        self
    }

    /// As a serde error raised where the enclosing object is read, so the
    /// path to that object is added in front of this one's.
    pub fn to_serde<E: de::Error>(&self) -> E {
        let kind = match self.kind {
            ConfigErrorKind::Missing => "missing ",
            ConfigErrorKind::Unknown => "unknown ",
            ConfigErrorKind::Syntax | ConfigErrorKind::Invalid => "",
        };
        E::custom(format!("{kind}{BLAME}{}`: {}", self.path, self.message))
    }

    fn from_serde(e: serde_path_to_error::Error<serde_json::Error>) -> Self {
        use serde_path_to_error::Segment;
        let mut path: Vec<String> = Vec::new();
        for segment in e.path().iter() {
            match segment {
                Segment::Seq { index } => match path.last_mut() {
                    Some(last) => last.push_str(&format!("[{index}]")),
                    None => path.push(format!("[{index}]")),
                },
                Segment::Map { key } => path.push(key.clone()),
                Segment::Enum { variant } => path.push(variant.clone()),
                Segment::Unknown => path.push("?".into()),
            }
        }
        let inner = e.into_inner();
        let syntax = matches!(inner.classify(), serde_json::error::Category::Syntax | serde_json::error::Category::Eof);
        let text = inner.to_string();
        // serde's own "missing field `x`" / "unknown field `x`, expected
        // ...", and [`Self::to_serde`]'s "[missing |unknown ]field `x`: ...".
        let (kind, rest) = if syntax {
            (ConfigErrorKind::Syntax, None)
        } else if let Some(rest) = text.strip_prefix("missing field `") {
            (ConfigErrorKind::Missing, Some(rest))
        } else if let Some(rest) = text.strip_prefix("unknown field `") {
            (ConfigErrorKind::Unknown, Some(rest))
        } else if let Some(rest) = text.strip_prefix(BLAME) {
            (ConfigErrorKind::Invalid, Some(rest))
        } else {
            (ConfigErrorKind::Invalid, None)
        };
        let mut message = text.clone();
        if let Some((field, tail)) = rest.and_then(|r| r.split_once('`')) {
            // serde_path_to_error may record an unknown key itself; an
            // element (`[i]`) belongs to the last segment.
            let repeats = path.last().is_some_and(|last| last == field);
            match path.last_mut() {
                Some(last) if field.starts_with('[') => last.push_str(field),
                _ if !field.is_empty() && !repeats => path.push(field.to_string()),
                _ => {}
            }
            message = match (tail.strip_prefix(':'), kind) {
                (Some(ours), _) => ours.trim_start().to_string(),
                (None, ConfigErrorKind::Missing) => format!("missing field{tail}"),
                (None, ConfigErrorKind::Unknown) => format!("unknown field{tail}"),
                (None, _) => tail.trim_start().to_string(),
            };
        }
        Self { path: path.join("."), kind, message: message.replace(['\n', '\r'], " ") }
    }
}

/// Read `T` from JSON text.
pub fn from_json<T: DeserializeOwned>(text: &str) -> Result<T, ConfigError> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value = serde_path_to_error::deserialize(&mut de).map_err(ConfigError::from_serde)?;
    de.end().map_err(|e| ConfigError { path: String::new(), kind: ConfigErrorKind::Syntax, message: e.to_string() })?;
    Ok(value)
}

/// Read `T` from a parsed JSON value.
pub fn from_value<T: DeserializeOwned>(value: &Value) -> Result<T, ConfigError> {
    serde_path_to_error::deserialize(value).map_err(ConfigError::from_serde)
}

/// Case-insensitive names (tiny-cuda-nn matches `otype` and activation
/// names ignoring case): an enum that reads any casing of its variants'
/// names and writes the canonical one.
macro_rules! config_names {
    ($(#[$m:meta])* $vis:vis enum $name:ident { $($(#[$vm:meta])* $variant:ident),* $(,)? }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        $vis enum $name { $($(#[$vm])* $variant),* }

        impl $name {
            /// The canonical names, as configs write them.
            pub const NAMES: &'static [&'static str] = &[$(stringify!($variant)),*];

            pub fn name(self) -> &'static str {
                match self { $($name::$variant => stringify!($variant)),* }
            }
        }

        impl serde::Serialize for $name {
            fn serialize<S: serde::Serializer>(&self, s: S) -> ::std::result::Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> serde::Deserialize<'de> for $name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> ::std::result::Result<Self, D::Error> {
                let s = <String as serde::Deserialize>::deserialize(d)?;
                $(if s.eq_ignore_ascii_case(stringify!($variant)) {
                    return Ok($name::$variant);
                })*
                Err(serde::de::Error::invalid_value(
                    serde::de::Unexpected::Str(&s),
                    &$crate::model::config::OneOf(Self::NAMES),
                ))
            }
        }
    };
}
pub(crate) use config_names;

/// "one of \"A\", \"B\"" for a name error.
pub struct OneOf(pub &'static [&'static str]);

impl de::Expected for OneOf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<String> = self.0.iter().map(|n| format!("\"{n}\"")).collect();
        write!(f, "{}", names.join(" or "))
    }
}

/// A bad value of `field`, named in the message itself, so a plain serde
/// error (without the path) still says which field it is.
fn bad_value<E: de::Error>(field: &str, got: impl fmt::Display, expected: &str) -> E {
    E::custom(format!("{BLAME}{field}`: invalid value: {got}, expected {expected}"))
}

/// A `u32` field that must pass `ok`; `expected` says what passes.
pub(crate) fn u32_where<'de, D: Deserializer<'de>>(
    d: D,
    field: &str,
    ok: impl Fn(u32) -> bool,
    expected: &str,
) -> Result<u32, D::Error> {
    let n = u64::deserialize(d)?;
    match u32::try_from(n) {
        Ok(v) if ok(v) => Ok(v),
        _ => Err(bad_value(field, n, expected)),
    }
}

/// An `f32` field (read as JSON's f64, then rounded, as tiny-cuda-nn
/// does) that must pass `ok`.
pub(crate) fn f32_where<'de, D: Deserializer<'de>>(
    d: D,
    field: &str,
    ok: impl Fn(f32) -> bool,
    expected: &str,
) -> Result<f32, D::Error> {
    let v = f64::deserialize(d)? as f32;
    if ok(v) {
        Ok(v)
    } else {
        Err(bad_value(field, v, expected))
    }
}

/// `deserialize_with` readers, one per field, each checking its range:
/// `name: reader -> type, ok, expected;` defines `fn name(d)` calling
/// `reader(d, "name", ok, expected)` ([`u32_where`] or [`f32_where`]).
macro_rules! field_readers {
    ($($field:ident: $reader:ident -> $ty:ty, $ok:expr, $expected:expr;)*) => {$(
        pub fn $field<'de, D: serde::Deserializer<'de>>(d: D) -> ::std::result::Result<$ty, D::Error> {
            $crate::model::config::$reader(d, stringify!($field), $ok, $expected)
        }
    )*};
}
pub(crate) use field_readers;

/// Check a value built in code as its field's reader checks JSON.
pub(crate) fn check<T: Copy + fmt::Display>(field: &str, v: T, ok: fn(T) -> bool, expected: &str) -> Result<(), ConfigError> {
    if ok(v) {
        Ok(())
    } else {
        Err(ConfigError::invalid(field, format!("{v}; expected {expected}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        #[serde(deserialize_with = "small")]
        n: u32,
    }

    fn small<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
        u32_where(d, "n", |n| n < 4, "an integer below 4")
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        inner: Inner,
    }

    #[test]
    fn errors_name_the_path_and_the_kind() {
        let e = from_json::<Outer>(r#"{"inner": {"n": 9}}"#).unwrap_err();
        assert_eq!((e.path.as_str(), e.kind), ("inner.n", ConfigErrorKind::Invalid), "{e}");
        assert!(e.to_string().starts_with("inner.n: invalid value: 9, expected an integer below 4"), "{e}");
        let e = from_json::<Outer>(r#"{"inner": {}}"#).unwrap_err();
        assert_eq!((e.path.as_str(), e.kind), ("inner.n", ConfigErrorKind::Missing), "{e}");
        let e = from_json::<Outer>(r#"{"inner": {"n": 1, "m": 2}}"#).unwrap_err();
        assert_eq!((e.path.as_str(), e.kind), ("inner.m", ConfigErrorKind::Unknown), "{e}");
        let e = from_json::<Outer>("{").unwrap_err();
        assert_eq!(e.kind, ConfigErrorKind::Syntax, "{e}");
        let e = from_json::<Outer>(r#"{"inner": {"n": 1}} x"#).unwrap_err();
        assert_eq!(e.kind, ConfigErrorKind::Syntax, "{e}");
        let e = from_json::<Outer>("[1]").unwrap_err();
        assert_eq!(e.kind, ConfigErrorKind::Invalid, "{e}");
    }

    /// Always fails, blaming its field `b`.
    struct Blames;

    impl<'de> Deserialize<'de> for Blames {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            let _ = Value::deserialize(d)?;
            Err(ConfigError::invalid("b", "too big for a").to_serde())
        }
    }

    #[derive(Deserialize)]
    #[allow(dead_code)]
    struct Holder {
        a: Blames,
    }

    #[test]
    fn a_check_over_several_fields_blames_its_field_under_the_path() {
        let e = from_json::<Holder>(r#"{"a": 1}"#).err().unwrap();
        assert_eq!(e.path, "a.b", "{e}");
        assert!(e.message.starts_with("too big for a"), "{e}");
        assert_eq!(ConfigError::invalid("b", "x").within("a").path, "a.b");
    }
}
