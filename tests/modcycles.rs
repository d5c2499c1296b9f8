//! `tools/modcycles.py`, which `make lint` runs: it finds a circle of files inside a module
//! folder (and passes the crate itself), so the check can fail.

use std::path::Path;
use std::process::Command;

fn run(src: &Path) -> (bool, String) {
    let tool = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/modcycles.py");
    let o = Command::new("python3").arg(tool).arg(src).output().expect("python3");
    (o.status.success(), String::from_utf8_lossy(&o.stdout).trim().to_string())
}

#[test]
fn a_circle_of_files_inside_a_module_fails_and_the_crate_passes() {
    let (ok, out) = run(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(ok && out == "none", "{out}");

    let dir = tempfile::tempdir().unwrap();
    let m = dir.path().join("m");
    std::fs::create_dir(&m).unwrap();
    std::fs::write(dir.path().join("lib.rs"), "pub mod m;\n").unwrap();
    // mod.rs re-exports from a; a and b use each other (b through the re-export and a use tree);
    // c uses a only, and mod.rs's own items are no node.
    std::fs::write(m.join("mod.rs"), "pub mod a;\npub mod b;\npub mod c;\npub use a::A;\npub struct Face;\n").unwrap();
    std::fs::write(m.join("a.rs"), "use super::b::B;\nuse super::Face;\npub struct A(B, Face);\n").unwrap();
    std::fs::write(m.join("b.rs"), "use crate::m::{A, c::C};\npub struct B;\nfn f(_: A, _: C) {}\n").unwrap();
    std::fs::write(m.join("c.rs"), "pub struct C;\n").unwrap();
    let (ok, out) = run(dir.path());
    assert!(!ok && out == "m/{a,b}", "{out}");

    // Without b's use of A (through the re-export) there is no circle.
    std::fs::write(m.join("b.rs"), "use crate::m::c::C;\npub struct B;\nfn f(_: C) {}\n").unwrap();
    let (ok, out) = run(dir.path());
    assert!(ok && out == "none", "{out}");
}
