//! Long work off the interpreter: the library call runs on a worker thread without the GIL; the
//! calling thread waits for it, shows its progress (the caller's callback, or the CLI's bar on
//! standard error), turns its warnings into Python warnings, and checks for Ctrl-C every 50 ms.
//! On Ctrl-C (or an exception from the callback) the observer reports `cancelled`, so the
//! library starts and writes nothing more, and the caller gets `KeyboardInterrupt` within a
//! second; a trial already being fitted finishes on the worker and is thrown away.

use crate::error::Error;
use crate::observe::Observer;
use pyo3::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How progress is shown.
pub enum Progress {
    /// The CLI's observer on standard error (a bar on a terminal, else one line per item).
    Bar,
    /// Nothing.
    Silent,
    /// `callback(done, total, message)` on the calling thread.
    Callback(Py<PyAny>),
}

impl Progress {
    /// From the `progress` argument: `None`/`True` the bar, `False` nothing, a callable.
    pub fn from_arg(arg: Option<&Bound<'_, PyAny>>) -> PyResult<Progress> {
        match arg {
            None => Ok(Progress::Bar),
            Some(a) if a.is_none() => Ok(Progress::Bar),
            Some(a) if a.is_callable() => Ok(Progress::Callback(a.clone().unbind())),
            Some(a) => match a.extract::<bool>() {
                Ok(true) => Ok(Progress::Bar),
                Ok(false) => Ok(Progress::Silent),
                Err(_) => Err(pyo3::exceptions::PyTypeError::new_err("progress: expected None, a bool or a callable(done, total, message)")),
            },
        }
    }
}

enum Msg<T> {
    Start(String, u64),
    Item(String),
    Warning(String),
    Done(crate::Result<T>),
}

struct Relay<T> {
    tx: Mutex<Sender<Msg<T>>>,
    cancel: Arc<AtomicBool>,
    bar: Option<crate::cli::progress::Stderr>,
}

impl<T> Relay<T> {
    fn send(&self, m: Msg<T>) {
        if let Ok(tx) = self.tx.lock() {
            let _ = tx.send(m);
        }
    }
}

impl<T: Send> Observer for Relay<T> {
    fn start(&self, stage: &str, total: u64) {
        if let Some(b) = &self.bar {
            b.start(stage, total);
        }
        self.send(Msg::Start(stage.into(), total));
    }
    fn item_done(&self, message: &str) {
        if let Some(b) = &self.bar {
            b.item_done(message);
        }
        self.send(Msg::Item(message.into()));
    }
    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
    fn warning(&self, message: &str) {
        self.send(Msg::Warning(message.into()));
    }
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::SeqCst)
    }
}

fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| p.downcast_ref::<String>().cloned()).unwrap_or_else(|| "panic".into())
}

/// How long an interrupted call waits for the worker to stop before returning anyway.
const STOP_WAIT: Duration = Duration::from_millis(500);

/// Run `work` on a worker thread (GIL released), relaying its observer to `progress` and to
/// Python warnings; Ctrl-C raises `KeyboardInterrupt` within a second.
///
/// Errors: the library's errors as Python exceptions ([`super::to_py`]), a panic as
/// `OccufitError`, the callback's exception, `KeyboardInterrupt`.
pub fn run<T, F>(py: Python<'_>, progress: &Progress, work: F) -> PyResult<T>
where
    T: Send + 'static,
    F: FnOnce(&dyn Observer) -> crate::Result<T> + Send + 'static,
{
    let (tx, rx) = channel::<Msg<T>>();
    let cancel = Arc::new(AtomicBool::new(false));
    let bar = matches!(progress, Progress::Bar).then(|| crate::cli::progress::Stderr::new(false));
    let relay = Relay { tx: Mutex::new(tx.clone()), cancel: cancel.clone(), bar };
    std::thread::Builder::new()
        .name("occufit-work".into())
        .spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(&relay)));
            let r = r.unwrap_or_else(|p| Err(Error::Invalid(format!("internal error: {}", panic_text(p.as_ref())))));
            let _ = tx.send(Msg::Done(r));
        })
        .map_err(|e| super::OccufitError::new_err(format!("cannot start a worker thread: {e}")))?;
    let (mut done, mut total) = (0u64, 0u64);
    let mut rx: Receiver<Msg<T>> = rx;
    loop {
        let (got, back) = py.detach(move || (rx.recv_timeout(Duration::from_millis(50)), rx));
        rx = back;
        let step: PyResult<()> = match got {
            Ok(Msg::Done(r)) => return r.map_err(|e| super::to_py(py, e)),
            Ok(Msg::Start(stage, n)) => {
                (done, total) = (0, n);
                callback(py, progress, done, total, &stage)
            }
            Ok(Msg::Item(m)) => {
                done += 1;
                callback(py, progress, done, total, &m)
            }
            Ok(Msg::Warning(m)) => super::warn(py, &m),
            Err(RecvTimeoutError::Timeout) => Ok(()),
            Err(RecvTimeoutError::Disconnected) => Err(super::OccufitError::new_err("internal error: the worker ended without a result")),
        };
        if let Err(e) = step.and_then(|_| py.check_signals()) {
            cancel.store(true, Ordering::SeqCst);
            let start = Instant::now();
            while start.elapsed() < STOP_WAIT {
                let (got, back) = py.detach(move || (rx.recv_timeout(Duration::from_millis(20)), rx));
                rx = back;
                if matches!(got, Ok(Msg::Done(_)) | Err(RecvTimeoutError::Disconnected)) {
                    break;
                }
            }
            return Err(e);
        }
    }
}

fn callback(py: Python<'_>, progress: &Progress, done: u64, total: u64, message: &str) -> PyResult<()> {
    match progress {
        Progress::Callback(f) => f.call1(py, (done, total, message)).map(|_| ()),
        _ => Ok(()),
    }
}
