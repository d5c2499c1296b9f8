//! How library code tells its caller what is going on: progress of long stages and warnings go
//! to an [`Observer`] that the caller passes in; the library never prints. The CLI's observer
//! (`cli::progress`) draws a bar on a terminal or writes plain lines; [`Silent`] drops all;
//! [`Collect`] keeps everything (tests, servers that stream progress). An observer can also ask
//! the work to stop ([`Observer::cancelled`]).

use std::sync::Mutex;

/// Receives progress and warnings from library code. Every method has a do-nothing default, so
/// an observer implements only what it shows. Calls may come from several threads at once.
pub trait Observer: Sync {
    /// A stage of `total` items begins (`stage` names it, e.g. "fitting").
    fn start(&self, stage: &str, total: u64) {
        let _ = (stage, total);
    }
    /// One item of the current stage is done; `message` says what came of it.
    fn item_done(&self, message: &str) {
        let _ = message;
    }
    /// The current stage is over.
    fn finish(&self) {}
    /// Something the user should know that does not stop the work.
    fn warning(&self, message: &str) {
        let _ = message;
    }
    /// `true` once the caller wants the work stopped (Ctrl-C in the Python module). Long stages
    /// poll it between items, start no new item and write no more files, and return
    /// `Error::Cancelled`; the default never cancels.
    fn cancelled(&self) -> bool {
        false
    }
}

/// An observer that passes everything on to another, with its stage names prefixed (one fit of
/// many: `"lag+backrest (step 2): fitting"`).
pub struct Prefixed<'a> {
    /// The observer told.
    pub inner: &'a dyn Observer,
    /// What stands before each stage's name.
    pub prefix: String,
}

impl Observer for Prefixed<'_> {
    fn start(&self, stage: &str, total: u64) {
        self.inner.start(&format!("{}: {stage}", self.prefix), total);
    }
    fn item_done(&self, message: &str) {
        self.inner.item_done(message);
    }
    fn finish(&self) {
        self.inner.finish();
    }
    fn warning(&self, message: &str) {
        self.inner.warning(message);
    }
}

/// An observer that ignores everything.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Observer for Silent {}

/// One thing an observer was told.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// [`Observer::start`].
    Start(String, u64),
    /// [`Observer::item_done`].
    ItemDone(String),
    /// [`Observer::finish`].
    Finish,
    /// [`Observer::warning`].
    Warning(String),
}

/// An observer that records every event in order.
#[derive(Debug, Default)]
pub struct Collect(pub Mutex<Vec<Event>>);

impl Collect {
    /// The events so far.
    pub fn events(&self) -> Vec<Event> {
        self.0.lock().map(|v| v.clone()).unwrap_or_default()
    }
    fn push(&self, e: Event) {
        if let Ok(mut v) = self.0.lock() {
            v.push(e);
        }
    }
}

impl Observer for Collect {
    fn start(&self, stage: &str, total: u64) {
        self.push(Event::Start(stage.into(), total));
    }
    fn item_done(&self, message: &str) {
        self.push(Event::ItemDone(message.into()));
    }
    fn finish(&self) {
        self.push(Event::Finish);
    }
    fn warning(&self, message: &str) {
        self.push(Event::Warning(message.into()));
    }
}
