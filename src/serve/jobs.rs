//! Fit jobs: a bounded queue and a fixed number of worker threads. A job runs the trials of its
//! dataset one after another with the library's `fit::jobs` and `fit::fit_job` (the numbers of
//! `occufit fit` with the same settings: per-trial seeds depend only on seed, trial and plane),
//! streaming `trial_started` / `trial_done` (with the fit file) events to its session.

use super::protocol::{DatasetRef, FitRequestSettings, ProtoError, Submit};
use crate::fit::{self, FitSettings, RunOptions};
use crate::modelfile::ModelFile;
use serde_json::{json, Value};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// Where a session's lines go: returns `false` once the connection is gone.
pub type Sink = Arc<dyn Fn(&Value) -> bool + Send + Sync>;

/// One submitted job.
pub struct FitJob {
    id: u64,
    session: u64,
    submit: Submit,
    template: Option<ModelFile>,
    cancel: AtomicBool,
    sink: Sink,
}

struct QState {
    queue: VecDeque<Arc<FitJob>>,
    running: Vec<Arc<FitJob>>,
    next_id: u64,
}

/// The queue of fit jobs and its settings.
pub struct FitQueue {
    state: Mutex<QState>,
    cv: Condvar,
    max_queued: usize,
    data_root: Option<PathBuf>,
    work_dir: PathBuf,
    shutdown: Arc<AtomicBool>,
}

impl FitQueue {
    /// A queue holding at most `max_queued` waiting jobs; inline datasets are unpacked under
    /// `work_dir`; folders are resolved under `data_root` (none: folder jobs are refused).
    pub fn new(max_queued: usize, data_root: Option<PathBuf>, work_dir: PathBuf, shutdown: Arc<AtomicBool>) -> Self {
        FitQueue {
            state: Mutex::new(QState { queue: VecDeque::new(), running: Vec::new(), next_id: 1 }),
            cv: Condvar::new(),
            max_queued,
            data_root,
            work_dir,
            shutdown,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, QState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Queue a job and send its `queued` reply (with the request's `id`) through the job's sink
    /// before any of the job's events can be sent.
    pub fn submit(&self, session: u64, submit: Submit, template: Option<ModelFile>, sink: Sink, id: Option<&Value>) -> Result<(), ProtoError> {
        check_settings(&submit.settings)?;
        if let DatasetRef::Folder(f) = &submit.dataset {
            self.resolve_folder(f)?;
        }
        let mut st = self.lock();
        if st.queue.len() >= self.max_queued {
            return Err(ProtoError::new(
                "queue_full",
                format!("{} jobs are waiting already (the server's --max-queued-jobs); try again later", st.queue.len()),
            ));
        }
        let job = st.next_id;
        st.next_id += 1;
        let mut reply = json!({"type": "queued", "job": job, "position": st.queue.len()});
        if let Some(id) = id {
            reply["id"] = id.clone();
        }
        sink(&reply);
        st.queue.push_back(Arc::new(FitJob { id: job, session, submit, template, cancel: AtomicBool::new(false), sink }));
        drop(st);
        self.cv.notify_one();
        Ok(())
    }

    /// Cancel a job of this session: `"queued"` (removed at once, `job_cancelled` sent) or
    /// `"running"` (stops at the next trial boundary).
    pub fn cancel(&self, session: u64, job: u64) -> Result<&'static str, ProtoError> {
        let mut st = self.lock();
        if let Some(i) = st.queue.iter().position(|j| j.id == job && j.session == session) {
            let j = st.queue.remove(i).expect("index from position");
            drop(st);
            (j.sink)(&json!({"type": "job_cancelled", "job": job, "fits_done": 0}));
            return Ok("queued");
        }
        if let Some(j) = st.running.iter().find(|j| j.id == job && j.session == session) {
            j.cancel.store(true, Ordering::SeqCst);
            return Ok("running");
        }
        Err(ProtoError::new("unknown_job", format!("no queued or running job {job} in this session")).field("job"))
    }

    /// The session is gone: drop its queued jobs, stop its running ones.
    pub fn cancel_session(&self, session: u64) {
        let mut st = self.lock();
        st.queue.retain(|j| j.session != session);
        for j in st.running.iter().filter(|j| j.session == session) {
            j.cancel.store(true, Ordering::SeqCst);
        }
    }

    /// Wake the workers (at shutdown).
    pub fn wake_all(&self) {
        self.cv.notify_all();
    }

    /// A worker: run jobs until shutdown.
    pub fn worker_loop(&self) {
        loop {
            let job = {
                let mut st = self.lock();
                loop {
                    if self.shutdown.load(Ordering::SeqCst) {
                        return;
                    }
                    if let Some(j) = st.queue.pop_front() {
                        st.running.push(j.clone());
                        break j;
                    }
                    st = self.cv.wait_timeout(st, Duration::from_millis(200)).map(|r| r.0).unwrap_or_else(|p| p.into_inner().0);
                }
            };
            let id = job.id;
            self.run(&job);
            self.lock().running.retain(|j| j.id != id);
        }
    }

    fn resolve_folder(&self, rel: &str) -> Result<PathBuf, ProtoError> {
        let field = "dataset.folder";
        let Some(root) = &self.data_root else {
            return Err(ProtoError::new("forbidden", "this server has no --data-root; send the dataset inline").field(field));
        };
        let p = Path::new(rel);
        if rel.is_empty() || p.is_absolute() {
            return Err(ProtoError::new("forbidden", format!("`{rel}`: expected a folder relative to the server's data root")).field(field));
        }
        let root = root.canonicalize().map_err(|e| ProtoError::new("forbidden", format!("the server's data root cannot be read: {e}")).field(field))?;
        let full = root.join(p).canonicalize().map_err(|e| ProtoError::new("not_found", format!("`{rel}` under the data root: {e}")).field(field))?;
        if !full.starts_with(&root) || !full.is_dir() {
            return Err(ProtoError::new("forbidden", format!("`{rel}` is not a folder inside the server's data root")).field(field));
        }
        Ok(full)
    }

    fn run(&self, job: &FitJob) {
        let send = |v: Value| (job.sink)(&v);
        let tmp = self.work_dir.join(format!("job-{}", job.id));
        let res = self.run_inner(job, &tmp, &send);
        let _ = std::fs::remove_dir_all(&tmp);
        match res {
            Ok(Outcome::Done(n, summary)) => {
                send(json!({"type": "job_done", "job": job.id, "fits": n, "summary_csv": summary}));
            }
            Ok(Outcome::Cancelled(n)) => {
                send(json!({"type": "job_cancelled", "job": job.id, "fits_done": n}));
            }
            Err(e) => {
                let mut v = e.reply(None);
                v["type"] = json!("job_failed");
                v["job"] = json!(job.id);
                send(v);
            }
        }
    }

    fn run_inner(&self, job: &FitJob, tmp: &Path, send: &dyn Fn(Value) -> bool) -> Result<Outcome, ProtoError> {
        let dir = match &job.submit.dataset {
            DatasetRef::Folder(f) => self.resolve_folder(f)?,
            DatasetRef::Inline(d) => {
                let name = d.name.clone().unwrap_or_else(|| "inline".into());
                check_name(&name, "dataset.inline.name")?;
                let dir = tmp.join(&name);
                let io = |e: std::io::Error| ProtoError::new("internal", format!("cannot unpack the inline dataset: {e}"));
                std::fs::create_dir_all(&dir).map_err(io)?;
                let meta = serde_json::to_string_pretty(&d.dataset_json)
                    .map_err(|e| ProtoError::new("bad_field", e.to_string()).field("dataset.inline.dataset_json"))?;
                std::fs::write(dir.join("dataset.json"), meta).map_err(io)?;
                for (f, text) in &d.files {
                    check_name(f, &format!("dataset.inline.files.{f}"))?;
                    if f == "dataset.json" {
                        return Err(ProtoError::new("bad_field", "dataset.json goes in dataset_json, not in files").field("dataset.inline.files"));
                    }
                    std::fs::write(dir.join(f), text).map_err(io)?;
                }
                dir
            }
        };
        let ds = crate::data::load_dataset(&dir).map_err(|e| ProtoError::new("bad_dataset", e.to_string()).field("dataset"))?;
        let settings = fit_settings(&job.submit.settings, job.template.as_ref())?;
        let opts = RunOptions {
            out_dir: tmp.join("out"),
            template: job.template.clone(),
            template_path: None,
            settings: settings.clone(),
            threads: None,
            trials: job.submit.settings.trials.clone(),
            force: true,
            shard: None,
            merge: false,
            planes: None,
        };
        let jobs = fit::jobs(&ds, &opts).map_err(|e| ProtoError::new("bad_dataset", e.to_string()).field("settings"))?;
        let name = ds.dir.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let total = jobs.len();
        if !send(json!({"type": "job_started", "job": job.id, "dataset": name, "trials": total})) {
            return Ok(Outcome::Cancelled(0));
        }
        let mut fits = Vec::new();
        for (i, j) in jobs.iter().enumerate() {
            if job.cancel.load(Ordering::SeqCst) || self.shutdown.load(Ordering::SeqCst) {
                return Ok(Outcome::Cancelled(fits.len()));
            }
            if !send(json!({"type": "trial_started", "job": job.id, "index": i, "of": total, "trial_id": j.trial.id, "plane": j.plane.as_str()})) {
                return Ok(Outcome::Cancelled(fits.len()));
            }
            let f = fit::fit_job(j, &settings, &name).map_err(|e| ProtoError::new("fit_failed", format!("{} ({}): {e}", j.trial.id, j.plane.as_str())))?;
            let file = j.file.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let model = serde_json::to_value(&f.model).map_err(|e| ProtoError::new("internal", e.to_string()))?;
            let sent = send(json!({
                "type": "trial_done", "job": job.id, "index": i, "of": total, "trial_id": j.trial.id, "plane": j.plane.as_str(),
                "cost": f.record.cost, "file": file, "fit": model,
            }));
            fits.push(f);
            if !sent {
                return Ok(Outcome::Cancelled(fits.len()));
            }
        }
        Ok(Outcome::Done(fits.len(), fit::summary_csv(&fits)))
    }
}

enum Outcome {
    Done(usize, String),
    Cancelled(usize),
}

/// A plain file or folder name: no separators, not `.`/`..`, printable.
fn check_name(name: &str, field: &str) -> Result<(), ProtoError> {
    let ok = !name.is_empty() && name != "." && name != ".." && name.len() <= 200 && name.chars().all(|c| c.is_ascii_alphanumeric() || "._- ".contains(c));
    if ok {
        Ok(())
    } else {
        Err(ProtoError::new("bad_field", format!("`{name}`: expected a plain file name (letters, digits, . _ - and spaces; no folders)")).field(field))
    }
}

fn check_settings(s: &FitRequestSettings) -> Result<(), ProtoError> {
    if let Some(w) = s.window_s {
        if !(w.is_finite() && w > 0.0) {
            return Err(ProtoError::new("bad_field", "expected a positive number of seconds").field("settings.window_s"));
        }
    }
    Ok(())
}

/// The settings of `occufit fit` for the same options (`fit::settings::fit_settings`, which the
/// command uses too).
fn fit_settings(s: &FitRequestSettings, template: Option<&ModelFile>) -> Result<FitSettings, ProtoError> {
    let opts = fit::settings::FitOptions {
        window_s: s.window_s,
        seed: s.seed.unwrap_or(0),
        particles: s.particles,
        iterations: s.iterations,
        polish_starts: s.polish_starts,
        polish_iterations: s.polish_iterations,
        // A fit job fits the angles (and a belt force only through the template's belt weight).
        fit_belt_force: false,
    };
    fit::settings::fit_settings(&opts, template.map(|t| (t, Path::new("hello.model"))))
        .map_err(|e| ProtoError::new("bad_model", e.to_string()).field("model.fit"))
}
