//! Shared test helpers: find a Python with the packages, or skip.

use gbac_gym::{Backend, Python};

/// The Python to run bridge tests on, or `None` (after printing why) to skip them.
///
/// With `GBAC_REQUIRE_PYTHON=1` (as CI sets it) a missing Python fails the test instead.
pub fn python(backend: Backend) -> Option<Python> {
    let found = Python::find(backend).filter(|p| p.check(backend).is_ok());
    if found.is_none() {
        let why = format!(
            "no Python with the {backend} packages: set GBAC_PYTHON, or run \
             `cargo run -p gbac-gym --example gym_setup` once"
        );
        if std::env::var_os("GBAC_REQUIRE_PYTHON").is_some_and(|v| v != "0") {
            panic!("{why} (GBAC_REQUIRE_PYTHON is set)");
        }
        eprintln!("skipped: {why}");
    }
    found
}
