//! The CLI's observer: progress on standard error as an indicatif bar when it is a terminal,
//! otherwise one plain line per finished item; `--quiet` keeps only the warnings, which always
//! go to standard error as `occufit: warning: ...`.

use crate::observe::Observer;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;

/// Progress and warnings on standard error.
pub struct Stderr {
    quiet: bool,
    terminal: bool,
    bar: Mutex<Option<ProgressBar>>,
}

impl Stderr {
    /// `quiet`: show warnings only.
    pub fn new(quiet: bool) -> Stderr {
        Stderr { quiet, terminal: std::io::stderr().is_terminal(), bar: Mutex::new(None) }
    }
}

impl Observer for Stderr {
    fn start(&self, stage: &str, total: u64) {
        if self.quiet || !self.terminal {
            return;
        }
        let bar = ProgressBar::new(total);
        // A total of 0: not known ahead (a count without a bar).
        let template = if total == 0 { "{prefix} {pos} done {elapsed_precise} {msg}" } else { "{prefix} [{bar:30}] {pos}/{len} {elapsed_precise} {msg}" };
        bar.set_style(ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()).progress_chars("=> "));
        bar.set_prefix(stage.to_string());
        if let Ok(mut b) = self.bar.lock() {
            *b = Some(bar);
        }
    }

    fn item_done(&self, message: &str) {
        if self.quiet {
            return;
        }
        match self.bar.lock().ok().as_deref().and_then(|b| b.clone()) {
            Some(b) => {
                b.set_message(message.to_string());
                b.inc(1);
            }
            None => eprintln!("{message}"),
        }
    }

    fn finish(&self) {
        if let Ok(mut b) = self.bar.lock() {
            if let Some(b) = b.take() {
                b.finish_and_clear();
            }
        }
    }

    fn warning(&self, message: &str) {
        match self.bar.lock().ok().as_deref().and_then(|b| b.clone()) {
            Some(b) => b.println(format!("occufit: warning: {message}")),
            None => eprintln!("occufit: warning: {message}"),
        }
    }
}
