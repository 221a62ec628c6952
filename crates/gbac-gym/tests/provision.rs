//! The managed Python environment: a failed provisioning is never mistaken for a good
//! one, a good one is reused, a half-made one is rebuilt.

use std::process::Command;

use gbac_gym::{Provisioner, Requirements};

const BROKEN: Requirements = Requirements {
    name: "broken",
    text: "gbac-no-such-package-for-tests==0.0.1\n",
    check: "import sys",
};

const TINY: Requirements = Requirements {
    name: "tiny",
    text: "# nothing to install\n",
    check: "import json",
};

fn have_python3() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import venv, ensurepip"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        eprintln!("skipped: no python3 with venv and ensurepip to provision with");
    }
    ok
}

#[test]
fn provisioning_is_all_or_nothing_and_reused() {
    if !have_python3() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let provisioner = Provisioner::in_dir(dir.path()).with_base_python("python3");

    let err = provisioner.ensure(&[BROKEN]).unwrap_err().to_string();
    assert!(err.contains("setting up gbac's Python failed"), "{err}");
    assert!(
        err.contains("-m pip install -r"),
        "the command to run by hand: {err}"
    );
    assert!(err.contains("broken.txt"), "{err}");
    assert!(
        provisioner.ready(&[BROKEN]).is_none(),
        "a failed set is not ready"
    );
    assert!(
        !dir.path()
            .join("python")
            .join("gbac-ready-broken.txt")
            .exists(),
        "no marker for a failed set"
    );

    // The venv itself was made; another set completes it.
    let python = provisioner.ensure(&[TINY]).unwrap();
    assert!(python.executable().starts_with(dir.path()));
    assert!(provisioner.ready(&[TINY]).is_some());
    let marker = dir.path().join("python").join("gbac-ready-tiny.txt");
    let made = std::fs::metadata(&marker).unwrap().modified().unwrap();
    let again = provisioner.ensure(&[TINY]).unwrap();
    assert_eq!(again, python);
    assert_eq!(
        std::fs::metadata(&marker).unwrap().modified().unwrap(),
        made,
        "reused as is"
    );
    let out = Command::new(python.executable())
        .args(["-c", "import sys; print(sys.prefix)"])
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&out.stdout)
            .trim()
            .ends_with("python"),
        "a real venv"
    );

    // A venv without its own marker (a crash while it was made) is rebuilt from scratch.
    std::fs::remove_file(dir.path().join("python").join("gbac-venv-ready")).unwrap();
    assert!(provisioner.ready(&[TINY]).is_none());
    provisioner.ensure(&[TINY]).unwrap();
    assert!(provisioner.ready(&[TINY]).is_some());
    assert!(
        std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .all(|e| !e.file_name().to_string_lossy().contains("partial")),
        "no half-made venv left behind"
    );
}

#[test]
fn no_base_python_says_what_to_install() {
    let dir = tempfile::tempdir().unwrap();
    let err = Provisioner::in_dir(dir.path())
        .with_base_python("/no/such/python3")
        .ensure(&[TINY])
        .unwrap_err()
        .to_string();
    assert!(err.contains("Python 3.10 or newer"), "{err}");
    assert!(err.contains("GBAC_PYTHON"), "{err}");
    assert!(!dir.path().join("python").exists());
}
