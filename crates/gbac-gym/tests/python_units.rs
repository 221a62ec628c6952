//! Runs the worker script's own unit tests (python/test_worker.py) on the bridge's Python.

mod common;

use std::process::Command;

use gbac_gym::Backend;

#[test]
fn the_worker_wrappers_pass_their_python_tests() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    // Where cargo runs the test from now (a binary built in another checkout keeps its
    // compile-time path).
    let dir = std::path::PathBuf::from(
        std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or(env!("CARGO_MANIFEST_DIR").into()),
    )
    .join("python");
    let out = Command::new(py.executable())
        .args(["-m", "unittest", "-v", "test_worker"])
        .current_dir(dir)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{report}");
    assert!(report.contains("OK"), "{report}");
}
