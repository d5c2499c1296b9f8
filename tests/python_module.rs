//! The Python module (`import occufit`, src/python/): its wheel is built with maturin (from the
//! test venv, `tools/pyenv/requirements.txt`) into `target/python/` (a target folder of its
//! own: a nested cargo must not wait on this one's lock, and the extension must not replace
//! `target/release/liboccufit.so`), installed into the venv, and `tests/python/` run by pytest
//! against this build's `occufit` binary.

mod common;

use std::path::PathBuf;
use std::process::Command;

#[test]
fn python_module_pytest() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let py = common::pyenv::python();
    let target = root.join("target/python");
    let wheels = target.join("wheels");
    let _ = std::fs::remove_dir_all(&wheels);
    let out = Command::new(&py)
        .args(["-m", "maturin", "build", "--quiet", "--interpreter"])
        .arg(&py)
        .arg("--out")
        .arg(&wheels)
        .env("CARGO_TARGET_DIR", &target)
        .current_dir(&root)
        .output()
        .unwrap();
    assert!(out.status.success(), "maturin build failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let wheel = std::fs::read_dir(&wheels).unwrap().map(|e| e.unwrap().path()).find(|p| p.extension().is_some_and(|x| x == "whl")).expect("a wheel");
    let out = Command::new(&py)
        .args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check", "--no-cache-dir", "--no-deps", "--force-reinstall"])
        .arg(&wheel)
        .output()
        .unwrap();
    assert!(out.status.success(), "pip install of the wheel failed:\n{}", String::from_utf8_lossy(&out.stderr));
    // The crate's cdylib: beside the binary after `cargo build`, in `deps/` where `cargo test`
    // leaves it (a fresh clone's `make test` has only that one); the most recently built.
    let bin_dir = PathBuf::from(env!("CARGO_BIN_EXE_occufit")).parent().unwrap().to_path_buf();
    let lib = [bin_dir.join("liboccufit.so"), bin_dir.join("deps").join("liboccufit.so")]
        .into_iter()
        .filter(|p| p.is_file())
        .max_by_key(|p| std::fs::metadata(p).and_then(|m| m.modified()).ok())
        .expect("the crate's cdylib liboccufit.so (built by cargo test --release --all-targets)");
    let out = Command::new(&py)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/python"])
        .env("OCCUFIT_BIN", env!("CARGO_BIN_EXE_occufit"))
        .env("OCCUFIT_FMU_LIBRARY", &lib)
        .current_dir(&root)
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    // Exit 5 is "no tests collected": a failure too.
    assert!(out.status.success(), "pytest failed ({:?}):\n{text}", out.status.code());
    let passed: usize =
        text.split_whitespace().collect::<Vec<_>>().windows(2).find(|w| w[1].starts_with("passed")).and_then(|w| w[0].parse().ok()).unwrap_or(0);
    assert!(passed >= 9, "expected the whole suite to pass, found {passed} passed:\n{text}");
}
