//! Controller step round trip over loopback, JSON form, one session: the client writes a `step`
//! line and reads the `torques` line (target: median <= 100 us), for the base model and for the
//! model with every extension block (`occufit model --example`: delay, two lags, reference
//! weights). Also an occupant `advance` with every block at the 200th sample of a 100 Hz pulse
//! (a re-evaluation there: from the checkpoint at the 199th, one 10 ms interval).

use criterion::{criterion_group, criterion_main, Criterion};
use occufit::serve::{ServeConfig, Server};
use occufit::signal::Plane;
use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::sync::atomic::Ordering;

struct Conn {
    w: TcpStream,
    r: BufReader<TcpStream>,
    line: String,
}

impl Conn {
    fn open(addr: std::net::SocketAddr, hello: &str) -> Conn {
        let s = TcpStream::connect(addr).unwrap();
        s.set_nodelay(true).unwrap();
        let mut c = Conn { w: s.try_clone().unwrap(), r: BufReader::new(s), line: String::new() };
        c.rq(hello);
        assert!(c.line.contains("\"ready\""), "{}", c.line);
        c
    }
    fn rq(&mut self, msg: &str) {
        self.w.write_all(msg.as_bytes()).unwrap();
        self.w.write_all(b"\n").unwrap();
        self.line.clear();
        self.r.read_line(&mut self.line).unwrap();
    }
}

fn step_round_trip(c: &mut Criterion) {
    let server = Server::bind(ServeConfig { listen: "127.0.0.1:0".into(), ..ServeConfig::default() }).unwrap();
    let addr = server.local_addr().unwrap();
    let stop = server.shutdown_handle();
    let handle = std::thread::spawn(move || server.run().unwrap());
    let mut example = occufit::modelfile::blocks::example_model(Plane::Sagittal);
    example.controller.onset_s = Some(0.0);
    let example = serde_json::to_string(&example).unwrap();
    for (name, hello) in [
        (
            "serve controller step round trip (JSON, loopback)",
            r#"{"type":"hello","version":1,"mode":"controller","default_model":"sagittal","onset_s":0.0}"#.to_string(),
        ),
        ("serve controller step round trip, every block (JSON, loopback)", format!(r#"{{"type":"hello","version":1,"mode":"controller","model":{example}}}"#)),
    ] {
        let mut conn = Conn::open(addr, &hello);
        let mut t = 0.0f64;
        c.bench_function(name, |b| {
            b.iter(|| {
                t += 1e-4;
                conn.rq(&format!(r#"{{"type":"step","t_s":{t},"accel_x_mps2":-7.5,"angles_rad":[-0.2517,-0.1633],"rates_radps":[0.0312,-0.0871]}}"#));
                assert!(conn.line.contains("torques"), "{}", conn.line);
            })
        });
    }
    // Occupant, every block: 199 samples of a 0.9 g ramp at 100 Hz, then the 200th re-evaluated
    // (the same time again costs what a new advance there costs).
    let mut conn = Conn::open(addr, &format!(r#"{{"type":"hello","version":1,"mode":"occupant","model":{example}}}"#));
    let a = |t: f64| if t <= 0.0 { 0.0 } else { -0.9 * 9.80665 * (t / 0.15).min(1.0) };
    let ts: Vec<f64> = (0..200).map(|i| -0.2 + i as f64 * 0.01).collect();
    for &t in &ts {
        conn.rq(&format!(r#"{{"type":"advance","t_s":{t},"accel_x_mps2":{}}}"#, a(t)));
    }
    let last = format!(r#"{{"type":"advance","t_s":{},"accel_x_mps2":{}}}"#, ts[199], a(ts[199]));
    c.bench_function("serve occupant advance, every block, 200th sample (JSON, loopback)", |b| {
        b.iter(|| {
            conn.rq(&last);
            assert!(conn.line.contains("\"state\""), "{}", conn.line);
        })
    });
    stop.store(true, Ordering::SeqCst);
    drop(conn);
    handle.join().unwrap();
}

criterion_group!(benches, step_round_trip);
criterion_main!(benches);
