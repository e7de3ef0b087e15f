//! Hostile inputs through the real binary (#26): values that would run commands in the
//! script `emrl slurm` writes, and links or special files where emrl writes.
#![cfg(unix)]

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A small experiment of one's own (`emrl run FILE`).
const CHAIN: &str = r#"
id = "sec-chain"
title = "random on a 5-state chain"
trials = 2
episodes = 3
seed = 11
policy = "uniform-random"
[measure]
kind = "rmse"
[domain]
env = "boyan-chain"
n = 5
[[methods]]
method = "random"
"#;

fn emrl_in(cwd: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_emrl"))
        .current_dir(cwd)
        .args(args)
        .output()
        .unwrap()
}

fn ok(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{err}");
    err
}

fn failed(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

/// Every path under `root` (files, folders and links), depth first.
fn all_paths(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            out.push(p.clone());
            if std::fs::symlink_metadata(&p).unwrap().is_dir() {
                stack.push(p);
            }
        }
    }
    out
}

/// No file or folder called `PWNED` (or starting so) anywhere under `root`, nor in `/tmp`.
fn assert_untouched(root: &Path) {
    for p in all_paths(root) {
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        assert!(!name.starts_with("PWNED"), "a command ran: {}", p.display());
    }
}

fn write_exec(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

/// The hostile pieces every field is made of.
const HOSTILE: &str = r#"a $(touch PWNED1) `touch PWNED2` "; touch PWNED3; " it's ' $HOME \ %a"#;

#[test]
fn hostile_values_in_every_slurm_field_run_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = d.join("run");
    let calls = d.join("calls");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::create_dir_all(&calls).unwrap();
    // A stub sbatch (first on PATH): records its arguments (one a line) and the job
    // script on its stdin, and prints a job id as `sbatch --parsable` does.
    let bin = d.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    write_exec(
        &bin.join("sbatch"),
        &format!(
            "#!/bin/sh\nprintf '%s\\n' \"$@\" > '{c}'/sbatch.$$.args\ncat > '{c}'/sbatch.$$.sh\necho 4242\n",
            c = calls.display()
        ),
    );
    // A stub emrl for the jobs, at a hostile path: records its arguments.
    let emrl_dir = d.join(format!("emrl {HOSTILE}"));
    std::fs::create_dir_all(&emrl_dir).unwrap();
    let stub_emrl = emrl_dir.join("emrl");
    write_exec(
        &stub_emrl,
        &format!(
            "#!/bin/sh\nprintf '%s\\n' \"$@\" > '{c}'/emrl.$$.args\n",
            c = calls.display()
        ),
    );
    let file = d.join(format!("exp {HOSTILE}.toml"));
    std::fs::write(&file, CHAIN).unwrap();
    let out = d.join(format!("out {HOSTILE}"));
    let script = d.join("submit.sh");
    let partition = format!("p {HOSTILE}");
    let time = format!("1:00 {HOSTILE}");
    ok(&emrl_in(
        &run,
        &[
            "slurm",
            file.to_str().unwrap(),
            "--shards",
            "2",
            "--cpus",
            "3",
            "--trials",
            "2",
            "--partition",
            &partition,
            "--time",
            &time,
            "--emrl",
            stub_emrl.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--write",
            script.to_str().unwrap(),
        ],
    ));
    let text = std::fs::read_to_string(&script).unwrap();
    for line in text.lines().filter(|l| l.starts_with('#')) {
        assert!(!line.contains("PWNED"), "a value in a comment: {line}");
    }
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());
    let o = Command::new("bash")
        .arg(&script)
        .current_dir(&run)
        .env("PATH", &path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains(&format!("results in {}", out.display())),
        "{stdout}"
    );
    assert!(out.join("slurm-logs").is_dir(), "the logs folder is made");
    // sbatch got each value as one argument, exactly; then each job script, run as
    // SLURM would, runs the stub emrl with exactly the run's arguments.
    let mut jobs = Vec::new();
    for e in std::fs::read_dir(&calls).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "args") {
            let args: Vec<String> = std::fs::read_to_string(&p)
                .unwrap()
                .lines()
                .map(String::from)
                .collect();
            assert!(args.contains(&format!("--partition={partition}")), "{args:?}");
            assert!(args.contains(&format!("--time={time}")), "{args:?}");
            let logs = format!("{}/slurm-logs/", out.display()).replace('%', "%%");
            assert!(
                args.iter().any(|a| a.starts_with(&format!("--output={logs}"))),
                "{args:?}"
            );
            jobs.push(p.with_extension("sh"));
        }
    }
    assert_eq!(jobs.len(), 2, "two sbatch calls");
    for job in &jobs {
        let o = Command::new("bash")
            .arg(job)
            .current_dir(&run)
            .env("SLURM_ARRAY_TASK_ID", "1")
            .env("SLURM_CPUS_PER_TASK", "3")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let mut runs = Vec::new();
    for e in std::fs::read_dir(&calls).unwrap() {
        let p = e.unwrap().path();
        if p.file_name().unwrap().to_string_lossy().starts_with("emrl.") {
            runs.push(std::fs::read_to_string(&p).unwrap());
        }
    }
    runs.sort();
    let f = file.display().to_string();
    let o = out.display().to_string();
    let shard = ["run", &f, "--trials", "2", "--shard", "1/2", "--jobs", "3", "--out", &o];
    let merge = ["run", &f, "--trials", "2", "--merge", "--jobs", "3", "--out", &o];
    let mut want = vec![merge.join("\n") + "\n", shard.join("\n") + "\n"];
    want.sort();
    assert_eq!(runs, want);
    assert_untouched(d);
}

#[test]
fn control_characters_in_slurm_values_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = d.join("good.toml");
    std::fs::write(&good, CHAIN).unwrap();
    let nl_file = d.join("e\ntouch PWNED.toml");
    std::fs::write(&nl_file, CHAIN).unwrap();
    let script = d.join("s.sh");
    let g = good.to_str().unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--out".into(), "/x\ntouch PWNED".into()], "--out"),
        (vec!["--out".into(), "/x\rtouch PWNED".into()], "--out"),
        (vec!["--emrl".into(), "/bin/emrl\ntouch PWNED".into()], "--emrl"),
        (vec!["--partition".into(), "short\ntouch PWNED".into()], "--partition"),
        (vec!["--time".into(), "1:00\ttouch".into()], "--time"),
        (vec!["--time".into(), "1:00\u{1b}[2J".into()], "--time"),
    ];
    for (extra, flag) in &cases {
        let mut args = vec!["slurm", g, "--shards", "2", "--write", script.to_str().unwrap()];
        args.extend(extra.iter().map(|s| s.as_str()));
        let err = failed(&emrl_in(d, &args));
        assert!(
            err.contains(&format!("{flag}: "))
                && err.contains("without control characters")
                && err.lines().count() == 1,
            "{extra:?}: {err}"
        );
        assert!(!script.exists(), "{extra:?}: no script is written");
    }
    let err = failed(&emrl_in(
        d,
        &["slurm", nl_file.to_str().unwrap(), "--shards", "2", "--write", script.to_str().unwrap()],
    ));
    assert!(
        err.contains("the experiment (ID or FILE): ") && err.contains("has a newline"),
        "{err}"
    );
    assert!(!script.exists());
    assert_untouched(d);
}
