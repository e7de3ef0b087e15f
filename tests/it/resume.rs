//! A run killed midway (SIGKILL) resumes from its finished trials, and the final
//! files equal an unbroken run's (apart from `wall_s`); a rerun with different
//! settings is refused instead of mixing results.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const FILE: &str = r#"
id = "resume-puddle"
title = "LSPI on Puddle World, for the resume test"
trials = 10
episodes = 6
seed = 5
[measure]
kind = "return"
window = 3
[domain]
env = "puddle-world"
[[methods]]
method = "online-lspi"
[methods.params.rbf]
counts = [6]
width = 1.0
[[methods]]
method = "random"
[policy_map]
grid = [6, 6]
trial = 7
"#;

fn emrl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args(args)
        .output()
        .unwrap()
}

fn without_wall(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

/// The trials the run has recorded as finished: those in `manifest.json`, as
/// `<label>/<trial>.csv`. A trial file can exist before its digest is recorded
/// (the files first, then the manifest), and a kill between the two leaves a
/// trial that is rightly rerun, so only the recorded ones must survive a resume.
fn finished_trials(dir: &Path) -> Vec<String> {
    let Ok(text) = std::fs::read_to_string(dir.join("manifest.json")) else {
        return Vec::new();
    };
    // The manifest is replaced whole (write then rename), so it always parses.
    let m: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut names: Vec<String> = m["trials"]
        .as_object()
        .unwrap()
        .keys()
        .map(|k| format!("{k}.csv"))
        .collect();
    names.sort();
    names
}

#[test]
fn a_killed_run_resumes_and_equals_an_unbroken_run() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("resume.toml");
    std::fs::write(&file, FILE).unwrap();
    let file = file.to_str().unwrap();
    let (whole, broken) = (dir.path().join("whole"), dir.path().join("broken"));

    let r = emrl(&["run", file, "--jobs", "2", "--out", whole.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));

    // Start the same run, kill it once some (not all) trials are written.
    let run_dir = broken.join("resume-puddle");
    let trials_dir = run_dir.join("trials");
    let mut child = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args([
            "run",
            file,
            "--jobs",
            "1",
            "--out",
            broken.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while finished_trials(&run_dir).len() < 3 && t0.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    let survivors = finished_trials(&run_dir);
    assert!(
        survivors.len() >= 3,
        "no trial finished before the kill: {survivors:?}"
    );
    assert!(
        survivors.len() < 20,
        "the run finished before it could be killed; make it longer"
    );
    assert!(!broken.join("resume-puddle/episodes.csv").exists());
    let before: Vec<_> = survivors
        .iter()
        .map(|n| {
            std::fs::metadata(trials_dir.join(n))
                .unwrap()
                .modified()
                .unwrap()
        })
        .collect();

    // Resume: the finished trials are read back, the rest run; the result equals the unbroken run.
    let r = emrl(&[
        "run",
        file,
        "--jobs",
        "2",
        "--out",
        broken.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(err.contains("trials resumed from an earlier run"), "{err}");
    for (n, t) in survivors.iter().zip(&before) {
        assert_eq!(
            std::fs::metadata(trials_dir.join(n))
                .unwrap()
                .modified()
                .unwrap(),
            *t,
            "{n} was rewritten"
        );
    }
    let a = whole.join("resume-puddle");
    let b = broken.join("resume-puddle");
    assert_eq!(
        without_wall(&a.join("episodes.csv")),
        without_wall(&b.join("episodes.csv"))
    );
    assert_eq!(without_wall(&a.join("episodes.csv")).len(), 1 + 2 * 10 * 6);
    for f in ["curve.csv", "policy-online-lspi.csv", "policy-random.csv"] {
        assert_eq!(
            std::fs::read_to_string(a.join(f)).unwrap(),
            std::fs::read_to_string(b.join(f)).unwrap(),
            "{f}"
        );
    }
    let summary = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
    };
    let (sa, sb) = (summary(&a), summary(&b));
    for m in ["online-lspi", "random"] {
        assert_eq!(
            sa["methods"][m]["final_mean"], sb["methods"][m]["final_mean"],
            "{m}"
        );
        assert_eq!(
            sa["methods"][m]["final_ci95"], sb["methods"][m]["final_ci95"],
            "{m}"
        );
    }

    // A rerun of a finished run reads every trial back.
    let r = emrl(&["run", file, "--out", broken.to_str().unwrap()]);
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("(20 trials resumed"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );

    // Different settings into the same folder are refused; nothing is overwritten.
    let r = emrl(&[
        "run",
        file,
        "--episodes",
        "4",
        "--out",
        broken.to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("different `episodes`") && err.contains("run.json"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert_eq!(
        without_wall(&a.join("episodes.csv")),
        without_wall(&b.join("episodes.csv"))
    );
}
