//! Whether this process runs in CI, decided in one place: in CI every
//! backend, driver and validation layer the project tests with must be
//! there, and a missing one is a failure instead of a skip.

/// `CI` set to anything but empty, `0`, `false` or `no` (any case): what
/// GitHub Actions (`true`), GitLab (`true`), Buildkite (`true`) and
/// `.ci/run` (`true`) set, and what a person types (`1`, `yes`).
pub fn is_ci() -> bool {
    means_ci(std::env::var("CI").ok().as_deref())
}

fn means_ci(value: Option<&str>) -> bool {
    match value.map(str::trim) {
        None => false,
        Some(v) => !(v.is_empty() || v == "0" || v.eq_ignore_ascii_case("false") || v.eq_ignore_ascii_case("no")),
    }
}

#[cfg(test)]
mod tests {
    use super::means_ci;

    #[test]
    fn every_common_spelling_is_read_the_same_way() {
        for yes in ["true", "TRUE", "1", "yes", "on", " true "] {
            assert!(means_ci(Some(yes)), "{yes}");
        }
        for no in ["", "0", "false", "False", "no", "NO"] {
            assert!(!means_ci(Some(no)), "{no:?}");
        }
        assert!(!means_ci(None));
    }
}
