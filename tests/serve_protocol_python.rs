//! The check a third party makes: `tests/serve_support/protocol_client.py`, a Python client
//! written from docs/protocol.md and the specs only, against the `occufit serve` binary, both
//! modes, models with every extension block, compared with the `occufit simulate` binary; and
//! the base model coupled across the gain switch with the law's left limit (docs/protocol.md,
//! "Coupling a body by Runge-Kutta").

mod common;

use occufit::modelfile::blocks::example_model;
use occufit::signal::Plane;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

struct Serve(Child);

impl Drop for Serve {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `occufit serve --listen 127.0.0.1:0` and its port (from its first line).
fn serve() -> (Serve, u16) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_occufit")).args(["serve", "--listen", "127.0.0.1:0"]).stdout(Stdio::piped()).spawn().unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let addr = line.trim().rsplit(' ').next().unwrap().to_string();
    let port = addr.rsplit(':').next().unwrap().parse().unwrap_or_else(|_| panic!("no port in {line:?}"));
    (Serve(child), port)
}

fn write_pulse(path: &Path, plane: Plane) {
    let p = match plane {
        Plane::Sagittal => common::ramp_pulse(-0.2, 1.5, 0.01, 0.0, -0.9),
        Plane::Lateral => common::ramp_pulse(-0.2, 1.5, 0.01, 0.0, 0.6),
    };
    let mut csv = String::from("time_s,accel_x_mps2,accel_y_mps2\n");
    for (t, a) in p.time_s.iter().zip(&p.a_h_mps2) {
        let (x, y) = if plane == Plane::Sagittal { (*a, 0.0) } else { (0.0, -*a) };
        csv.push_str(&format!("{t:?},{x:?},{y:?}\n"));
    }
    std::fs::write(path, csv).unwrap();
}

fn simulate_cli(model: &Path, pulse: &Path, out: &Path) {
    let o =
        Command::new(env!("CARGO_BIN_EXE_occufit")).arg("simulate").arg("--model").arg(model).arg("--pulse").arg(pulse).arg("--out").arg(out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn client(port: u16, model: &Path, pulse: &Path, sim: &Path, mode: &str, extra: &[&str]) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/serve_support/protocol_client.py");
    let o = Command::new(common::pyenv::python())
        .arg(script)
        .args(["--port", &port.to_string(), "--mode", mode, "--model"])
        .arg(model)
        .arg("--pulse")
        .arg(pulse)
        .arg("--sim")
        .arg(sim)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "protocol_client.py {mode}: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn independent_python_client_in_both_modes_matches_simulate() {
    let (_server, port) = serve();
    for plane in [Plane::Sagittal, Plane::Lateral] {
        let dir = tempfile::tempdir().unwrap();
        let pulse = dir.path().join("pulse.csv");
        write_pulse(&pulse, plane);

        // Occupant: the model as `occufit model --example` prints it (onset detected online).
        let model = dir.path().join("example.json");
        std::fs::write(&model, serde_json::to_string_pretty(&example_model(plane)).unwrap()).unwrap();
        let sim = dir.path().join("sim.csv");
        simulate_cli(&model, &pulse, &sim);
        let r = client(port, &model, &pulse, &sim, "occupant", &[]);
        eprintln!("python occupant {plane:?}: {r}");
        // The CSV of `occufit simulate` has 6 decimals: 5e-7 deg and 5e-7 kN of rounding.
        assert!(r["max_deg"].as_f64().unwrap() < 2e-6, "{r}");
        assert!(r["peak_belt_kN"].as_f64().unwrap() > 0.05, "{r}");
        assert!(r["max_belt_kN"].as_f64().unwrap() < 2e-6, "{r}");

        // Controller: the client's body is the chain with the passive joints (it has no contacts
        // and no belt); the controller has the delay, both lags and the reference weights; the
        // onset given, as a fit file has it. RK4 at 0.5 ms: the coupled scheme's error is about
        // 1.5e-4 deg at that step (tests/serve_blocks.rs), simulate's own below 1e-4 deg.
        let mut m = example_model(plane);
        m.contacts = None;
        m.belt = None;
        m.controller.onset_s = Some(0.0);
        let model = dir.path().join("controller.json");
        std::fs::write(&model, serde_json::to_string_pretty(&m).unwrap()).unwrap();
        simulate_cli(&model, &pulse, &sim);
        let r = client(port, &model, &pulse, &sim, "controller", &[]);
        eprintln!("python controller {plane:?}: {r}");
        assert!(r["max_deg"].as_f64().unwrap() < 1e-3, "{r}");
        assert!(r["steps"].as_u64().unwrap() > 10_000, "{r}");
    }
}

#[test]
fn python_client_couples_the_base_model_across_tp_with_the_left_limit() {
    // The base model (no delay, no lags: the law jumps at tp), the onset given as a fit file has
    // it; the client's RK4 at 1 ms with a step boundary on tp. With `"side": "left"` on the stage
    // at each step's end the step ending at tp integrates the low-gain law up to its end, as
    // `occufit simulate` does; without it that one stage takes the high gains.
    let (_server, port) = serve();
    let dir = tempfile::tempdir().unwrap();
    // Sample times as a recording writes them (0.1, not -0.2 + 30 * 0.01): one is tp itself.
    let pulse = dir.path().join("pulse.csv");
    let p = common::ramp_pulse(-0.2, 1.5, 0.01, 0.0, -0.9);
    let mut csv = String::from("time_s,accel_x_mps2,accel_y_mps2\n");
    for (t, a) in p.time_s.iter().zip(&p.a_h_mps2) {
        csv.push_str(&format!("{t:.2},{a:?},0\n"));
    }
    std::fs::write(&pulse, csv).unwrap();
    let mut m = occufit::modelfile::ModelFile::default_for(Plane::Sagittal);
    m.controller.onset_s = Some(0.0);
    let model = dir.path().join("base.json");
    std::fs::write(&model, serde_json::to_string_pretty(&m).unwrap()).unwrap();
    let sim = dir.path().join("sim.csv");
    simulate_cli(&model, &pulse, &sim);
    let left = client(port, &model, &pulse, &sim, "controller", &["--h", "0.001"]);
    let right = client(port, &model, &pulse, &sim, "controller", &["--h", "0.001", "--no-left-limit"]);
    eprintln!("python controller, base model, RK4 at 1 ms: left limit {left}; without {right}");
    // The CSV of `occufit simulate` has 6 decimals (5e-7 deg).
    assert!(left["max_deg"].as_f64().unwrap() < 1e-5, "{left}");
    assert!(right["max_deg"].as_f64().unwrap() > 5e-3, "without the left limit the step ending at tp is wrong: {right}");
}
