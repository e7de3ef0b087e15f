//! The small things of issue 16 (item 9): io causes printed once, policy-map's
//! --out checked, --quick without [quick] said, capped reads of input files, and a
//! closed pipe ending `rollout` quietly.

use std::io::Read;
use std::process::{Command, Output, Stdio};

fn emrl(dir: &std::path::Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_emrl"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const FILE: &str = r#"
id = "small"
title = "t"
trials = 3
episodes = 20
seed = 1
[measure]
kind = "return"
window = 2
[domain]
env = "boyan-chain"
n = 13
[[methods]]
method = "random"
"#;

#[test]
fn an_io_error_prints_its_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("e.toml"), FILE).unwrap();
    std::fs::write(dir.path().join("afile"), "").unwrap();
    let o = emrl(dir.path(), &["run", "e.toml", "--out", "afile/out"]);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert_eq!(err.matches("os error").count(), 1, "{err}");
}

#[test]
fn quick_without_a_quick_table_says_what_it_runs() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("e.toml"), FILE).unwrap();
    let o = emrl(dir.path(), &["run", "e.toml", "--quick", "--out", "out"]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("no [quick] table; --quick runs 2 trials x 10 episodes"),
        "{err}"
    );
}

#[cfg(unix)]
#[test]
fn devices_are_not_read_without_end() {
    let dir = tempfile::tempdir().unwrap();
    let o = emrl(dir.path(), &["run", "/dev/zero"]);
    let err = stderr(&o);
    assert!(
        !o.status.success() && err.contains("/dev/zero: is a device, not a regular file"),
        "{err}"
    );
    let o = emrl(
        dir.path(),
        &["evaluate", "--agent", "/dev/zero", "--episodes", "1"],
    );
    let err = stderr(&o);
    assert!(
        !o.status.success() && err.contains("is a device, not a regular file"),
        "{err}"
    );
}

#[test]
fn policy_map_out_is_checked_before_work() {
    let dir = tempfile::tempdir().unwrap();
    let o = emrl(
        dir.path(),
        &[
            "train",
            "--env",
            "puddle-world",
            "--method",
            "online-em",
            "--episodes",
            "1",
            "--save",
            "a.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = emrl(
        dir.path(),
        &["policy-map", "--agent", "a.json", "--out", "missing/x.png"],
    );
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(err.contains("the folder missing does not exist"), "{err}");
    assert!(!err.contains("Os {") && !err.contains("IoError("), "{err}");
    std::fs::create_dir(dir.path().join("pics")).unwrap();
    let o = emrl(
        dir.path(),
        &["policy-map", "--agent", "a.json", "--out", "pics"],
    );
    let err = stderr(&o);
    assert!(!o.status.success() && err.contains("is a folder"), "{err}");
    assert!(!dir.path().join("pics.png").exists());
    let o = emrl(
        dir.path(),
        &["policy-map", "--agent", "a.json", "--out", "pics/p.png"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.path().join("pics/p.png").is_file());
}

#[test]
fn rollout_into_a_closed_pipe_ends_quietly() {
    let actions = vec!["0"; 20_000].join(",");
    let mut child = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args(["rollout", "--env", "puddle-world", "--actions", &actions])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read one byte, then close the pipe (as `| head -c 1` does).
    let mut out = child.stdout.take().unwrap();
    let mut one = [0u8; 1];
    out.read_exact(&mut one).unwrap();
    drop(out);
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.is_empty(), "{err}");
}
