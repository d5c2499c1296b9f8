//! How library code tells its caller what is going on: progress of long stages and warnings go
//! to an [`Observer`] that the caller passes in; the library never prints. The CLI's observer
//! (`cli::progress`) draws a bar on a terminal or writes plain lines; [`Silent`] drops all;
//! [`Collect`] keeps everything (tests, servers that stream progress). An observer can also ask
//! the work to stop ([`Observer::cancelled`]).

use std::sync::Mutex;

/// Receives progress and warnings from library code. Every method has a do-nothing default, so
/// an observer implements only what it shows. Calls may come from several threads at once.
pub trait Observer: Sync {
    /// A stage of `total` items begins (`stage` names it, e.g. "fitting"; a `total` of 0: not
    /// known ahead).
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
    fn cancelled(&self) -> bool {
        self.inner.cancelled()
    }
}

/// One of several fits that run at once under one stage of their caller's (a comparison's step
/// fits its candidate structures concurrently): each item and warning reaches the inner observer
/// with `prefix` before its message (`"lag+neck: V03 (combined): cost ..."`); the fits' own
/// stages do not start or end anything (the caller started one stage for all of them).
pub struct Grouped<'a> {
    /// The observer told.
    pub inner: &'a dyn Observer,
    /// What stands before each message (the fit's name).
    pub prefix: String,
}

impl Observer for Grouped<'_> {
    fn item_done(&self, message: &str) {
        self.inner.item_done(&format!("{}: {message}", self.prefix));
    }
    fn warning(&self, message: &str) {
        self.inner.warning(&format!("{}: {message}", self.prefix));
    }
    fn cancelled(&self) -> bool {
        self.inner.cancelled()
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};

    /// Collects, and asks the work to stop once `stop` is set.
    #[derive(Default)]
    struct Stoppable {
        seen: Collect,
        stop: AtomicBool,
    }

    impl Observer for Stoppable {
        fn start(&self, stage: &str, total: u64) {
            self.seen.start(stage, total);
        }
        fn item_done(&self, message: &str) {
            self.seen.item_done(message);
        }
        fn finish(&self) {
            self.seen.finish();
        }
        fn warning(&self, message: &str) {
            self.seen.warning(message);
        }
        fn cancelled(&self) -> bool {
            self.stop.load(Ordering::Relaxed)
        }
    }

    #[test]
    fn wrappers_pass_a_cancellation_on_and_grouped_fits_share_their_callers_stage() {
        let outer = Stoppable::default();
        let p = Prefixed { inner: &outer, prefix: "step 1".into() };
        let g = Grouped { inner: &p, prefix: "lag".into() };
        assert!(!p.cancelled() && !g.cancelled());
        // A fit under the group: its stage is swallowed, its items named after it.
        g.start("fitting", 22);
        g.item_done("V01: cost 0.1");
        g.warning("V02: at a bound");
        g.finish();
        p.start("fitting", 3);
        assert_eq!(
            outer.seen.events(),
            vec![Event::ItemDone("lag: V01: cost 0.1".into()), Event::Warning("lag: V02: at a bound".into()), Event::Start("step 1: fitting".into(), 3),]
        );
        outer.stop.store(true, Ordering::Relaxed);
        assert!(p.cancelled(), "Prefixed must ask its inner observer");
        assert!(g.cancelled(), "Grouped must ask its inner observer");
    }
}
