//! A long stepping-occupant session (the `occufit serve` occupant and the occupant FMU run on
//! it): a maneuver every 4 s, one advance per 1 ms sample, the time of every 10,000 advances and
//! the process' resident memory. Both stay flat however long it runs (docs/serve.md, "Long
//! sessions").
//!
//!     cargo run --release --example long_session -- combined 60
//!     cargo run --release --example long_session -- delayed 40
//!
//! Models: `combined` (`occufit model --example --plane combined`), `planar` (`occufit model
//! --example`), `delayed` (the planar example with a `delayed` feedforward).

use occufit::modelfile::{combined::CombinedFile, AnyModel, ModelFile};
use occufit::serve::component::{Accel, StepOptions};
use occufit::serve::stepper::occupant_from_any;

fn rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/statm").ok().and_then(|s| s.split_whitespace().nth(1)?.parse::<u64>().ok()).map_or(0, |p| p * 4)
}

fn main() {
    let which = std::env::args().nth(1).unwrap_or_else(|| "combined".into());
    let secs: usize = std::env::args().nth(2).and_then(|s| s.parse().ok()).unwrap_or(60);
    let model = match which.as_str() {
        "combined" => AnyModel::Combined(CombinedFile::example_model()),
        "planar" | "delayed" => {
            let mut m: ModelFile = occufit::modelfile::blocks::example_model(occufit::signal::Plane::Sagittal);
            if which == "delayed" {
                m.controller.feedforward = occufit::modelfile::Feedforward::Delayed;
            }
            AnyModel::Planar(m)
        }
        other => {
            eprintln!("unknown model `{other}`; expected combined, planar or delayed");
            std::process::exit(2);
        }
    };
    let mut occ = occupant_from_any(&model, &StepOptions { onset_s: Some(0.5), ..Default::default() }).expect("the example models are valid");
    let start = std::time::Instant::now();
    let mut last = start;
    for i in 0..secs * 1000 {
        let t = i as f64 * 0.001;
        let a = if (0.5..2.0).contains(&(t % 4.0)) { 3.0 } else { 0.0 };
        let s = occ.advance_to(t, Accel { x_mps2: -a, y_mps2: 0.7 * a }).expect("a finite motion");
        if (i + 1) % 10_000 == 0 {
            let now = std::time::Instant::now();
            println!(
                "t = {:6.1} s: the last 10,000 advances {:7.1} ms, resident memory {} kB, torso {:+.3} deg",
                t,
                (now - last).as_secs_f64() * 1e3,
                rss_kb(),
                s.relative_deg[0]
            );
            last = now;
        }
    }
}
