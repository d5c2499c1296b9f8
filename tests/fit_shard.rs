//! `--shard K/N` and `--merge`: the shards of a job array together fit every trial once, and the
//! merge builds the summary an unsharded run writes (wall times aside).

use std::path::Path;
use std::process::Command;

fn fit(out: &Path, extra: &[&str]) -> std::process::Output {
    let ds = Path::new(env!("CARGO_MANIFEST_DIR")).join("volunteer_data/seriesA-braking12-matched");
    let mut args = vec!["fit", ds.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet", "--trials", "V01,V02,V03,V04,V05"];
    args.extend(["--particles", "8", "--iterations", "3", "--polish-iterations", "40"]);
    args.extend(extra);
    Command::new(env!("CARGO_BIN_EXE_occufit")).args(&args).output().unwrap()
}

/// summary.csv without its wall-time column.
fn summary(p: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(p).unwrap();
    let rows: Vec<Vec<String>> = text.lines().map(|l| l.split(',').map(String::from).collect()).collect();
    let wall = rows[0].iter().position(|h| h == "wall_time_s").unwrap();
    rows.into_iter()
        .map(|mut r| {
            r.remove(wall);
            r
        })
        .collect()
}

#[test]
fn shards_then_merge_equal_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let (one, sharded) = (dir.path().join("one"), dir.path().join("sharded"));
    assert!(fit(&one, &[]).status.success());
    // Merging before every shard has run names the missing trials and writes nothing.
    let r = fit(&sharded, &["--shard", "1/2"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let files: Vec<String> = std::fs::read_dir(&sharded).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    for id in ["V01", "V03", "V05"] {
        assert!(files.contains(&format!("{id}.json")), "{files:?}");
    }
    assert!(!files.contains(&"V02.json".to_string()) && files.contains(&"summary.shard-1-of-2.csv".to_string()), "{files:?}");
    let r = fit(&sharded, &["--merge"]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("V02 (sagittal)") && err.contains("V04 (sagittal)") && !err.contains("V01"), "{err}");
    assert!(!sharded.join("summary.csv").exists());
    assert!(fit(&sharded, &["--shard", "2/2"]).status.success());
    let r = fit(&sharded, &["--merge"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(summary(&sharded.join("summary.csv")), summary(&one.join("summary.csv")));
    for bad in ["0/2", "3/2", "2", "a/b"] {
        let r = fit(&sharded, &["--shard", bad]);
        assert_eq!(r.status.code(), Some(2), "--shard {bad}");
        assert!(String::from_utf8_lossy(&r.stderr).contains("expected K/N"), "--shard {bad}");
    }
}

/// Cancels once `after` trials are done.
struct CancelAfter {
    after: usize,
    done: std::sync::atomic::AtomicUsize,
}

impl occufit::observe::Observer for CancelAfter {
    fn item_done(&self, _: &str) {
        self.done.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    }
    fn cancelled(&self) -> bool {
        self.done.load(std::sync::atomic::Ordering::SeqCst) >= self.after
    }
}

#[test]
fn a_cancelled_fit_starts_and_writes_no_further_trial() {
    let dir = tempfile::tempdir().unwrap();
    let ds = occufit::data::load_dataset(&Path::new(env!("CARGO_MANIFEST_DIR")).join("volunteer_data/seriesA-braking12-matched")).unwrap();
    let mut settings = occufit::fit::FitSettings::default();
    (settings.optimizer.particles, settings.optimizer.iterations) = (8, 3);
    let opts = occufit::fit::RunOptions {
        out_dir: dir.path().to_path_buf(),
        template: None,
        template_path: None,
        settings,
        threads: Some(1),
        trials: None,
        force: false,
        shard: None,
        merge: false,
        planes: None,
    };
    let obs = CancelAfter { after: 2, done: Default::default() };
    let r = occufit::fit::fit_dataset(&ds, &opts, &obs);
    assert!(matches!(r, Err(occufit::Error::Cancelled)), "{:?}", r.map(|f| f.len()));
    let mut files: Vec<String> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    files.sort();
    assert_eq!(files, ["V01.json", "V02.json"]);
}
