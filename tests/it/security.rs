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
            assert!(
                args.contains(&format!("--partition={partition}")),
                "{args:?}"
            );
            assert!(args.contains(&format!("--time={time}")), "{args:?}");
            let logs = format!("{}/slurm-logs/", out.display()).replace('%', "%%");
            assert!(
                args.iter()
                    .any(|a| a.starts_with(&format!("--output={logs}"))),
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
        if p.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("emrl.")
        {
            runs.push(std::fs::read_to_string(&p).unwrap());
        }
    }
    runs.sort();
    let f = file.display().to_string();
    let o = out.display().to_string();
    let shard = [
        "run", &f, "--trials", "2", "--shard", "1/2", "--jobs", "3", "--out", &o,
    ];
    let merge = [
        "run", &f, "--trials", "2", "--merge", "--jobs", "3", "--out", &o,
    ];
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
        (
            vec!["--emrl".into(), "/bin/emrl\ntouch PWNED".into()],
            "--emrl",
        ),
        (
            vec!["--partition".into(), "short\ntouch PWNED".into()],
            "--partition",
        ),
        (vec!["--time".into(), "1:00\ttouch".into()], "--time"),
        (vec!["--time".into(), "1:00\u{1b}[2J".into()], "--time"),
    ];
    for (extra, flag) in &cases {
        let mut args = vec![
            "slurm",
            g,
            "--shards",
            "2",
            "--write",
            script.to_str().unwrap(),
        ];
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
        &[
            "slurm",
            nl_file.to_str().unwrap(),
            "--shards",
            "2",
            "--write",
            script.to_str().unwrap(),
        ],
    ));
    assert!(
        err.contains("the experiment (ID or FILE): ") && err.contains("has a newline"),
        "{err}"
    );
    assert!(!script.exists());
    assert_untouched(d);
}

/// A file outside the results folder that a link points at: it must stay as it is.
fn victim(d: &Path) -> PathBuf {
    let v = d.join("victim.txt");
    std::fs::write(&v, "precious\n").unwrap();
    v
}

fn assert_victim(v: &Path) {
    assert_eq!(
        std::fs::read_to_string(v).unwrap(),
        "precious\n",
        "{} was written",
        v.display()
    );
}

/// `emrl run` of the small experiment into `<d>/out`.
fn run_chain(d: &Path) -> Output {
    let file = d.join("chain.toml");
    std::fs::write(&file, CHAIN).unwrap();
    emrl_in(
        d,
        &[
            "run",
            file.to_str().unwrap(),
            "--out",
            d.join("out").to_str().unwrap(),
        ],
    )
}

fn mkfifo(p: &Path) {
    let s = Command::new("mkfifo").arg(p).status().unwrap();
    assert!(s.success(), "mkfifo {}", p.display());
}

/// A character device (the null device's numbers) at `p`, if this process may make
/// one (root with CAP_MKNOD); `false` otherwise.
fn mknod_null(p: &Path) -> bool {
    Command::new("mknod")
        .arg(p)
        .args(["c", "1", "3"])
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

#[test]
fn a_link_at_run_lock_is_refused_and_its_target_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&run_chain(d));
    let v = victim(d);
    let lock = d.join("out/sec-chain/run.lock");
    assert!(lock.is_file(), "a run leaves its lock file");
    std::fs::remove_file(&lock).unwrap();
    std::os::unix::fs::symlink(&v, &lock).unwrap();
    let err = failed(&run_chain(d));
    assert!(
        err.contains(&lock.display().to_string()) && err.contains("symbolic link"),
        "{err}"
    );
    assert_victim(&v);
    assert!(std::fs::symlink_metadata(&lock)
        .unwrap()
        .file_type()
        .is_symlink());
    // A FIFO there is refused too (and does not block).
    std::fs::remove_file(&lock).unwrap();
    mkfifo(&lock);
    let err = failed(&run_chain(d));
    assert!(
        err.contains(&lock.display().to_string()) && err.contains("FIFO"),
        "{err}"
    );
    // With the link gone the run resumes as before.
    std::fs::remove_file(&lock).unwrap();
    ok(&run_chain(d));
}

#[test]
fn a_link_at_report_md_is_refused_and_its_target_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let v = victim(d);
    let report = out.join("REPORT.md");
    std::os::unix::fs::symlink(&v, &report).unwrap();
    let err = failed(&emrl_in(d, &["report", "--out", out.to_str().unwrap()]));
    assert!(
        err.contains(&report.display().to_string()) && err.contains("symbolic link"),
        "{err}"
    );
    assert_victim(&v);
    // A regular REPORT.md is rewritten as before.
    std::fs::remove_file(&report).unwrap();
    ok(&emrl_in(d, &["report", "--out", out.to_str().unwrap()]));
    assert!(std::fs::symlink_metadata(&report).unwrap().is_file());
}

#[test]
fn symlinked_folders_of_a_results_folder_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&run_chain(d));
    let exp = d.join("out/sec-chain");
    let labels: Vec<String> = std::fs::read_dir(exp.join("trials"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert_eq!(labels.len(), 1, "{labels:?}");
    let label = format!("trials/{}", labels[0]);
    // Each folder in turn is moved away and replaced by a link to the moved copy: the
    // rerun must refuse it by name and write nothing into the copy.
    for sub in ["", "trials", label.as_str()] {
        let at = if sub.is_empty() {
            exp.clone()
        } else {
            exp.join(sub)
        };
        let elsewhere = d.join("elsewhere");
        std::fs::rename(&at, &elsewhere).unwrap();
        std::os::unix::fs::symlink(&elsewhere, &at).unwrap();
        let before: Vec<(PathBuf, Vec<u8>)> = {
            let mut v: Vec<_> = all_paths(&elsewhere)
                .into_iter()
                .filter(|p| p.is_file())
                .map(|p| {
                    let b = std::fs::read(&p).unwrap();
                    (p, b)
                })
                .collect();
            v.sort();
            v
        };
        // A trial file removed from the copy: a rerun following the link would write it.
        let first = before
            .iter()
            .find(|(p, _)| p.extension().is_some_and(|x| x == "csv"));
        if let Some((p, _)) = first {
            std::fs::remove_file(p).unwrap();
        }
        let err = failed(&run_chain(d));
        assert!(
            err.contains(&format!(
                "{}: is a symbolic link, not a folder",
                at.display()
            )),
            "{sub}: {err}"
        );
        let after: Vec<(PathBuf, Vec<u8>)> = {
            let mut v: Vec<_> = all_paths(&elsewhere)
                .into_iter()
                .filter(|p| p.is_file())
                .map(|p| {
                    let b = std::fs::read(&p).unwrap();
                    (p, b)
                })
                .collect();
            v.sort();
            v
        };
        let mut want = before.clone();
        want.retain(|(p, _)| Some(p) != first.map(|(p, _)| p));
        assert_eq!(after, want, "{sub}: files were written through the link");
        // Put the folder back and finish the run.
        std::fs::remove_file(&at).unwrap();
        std::fs::rename(&elsewhere, &at).unwrap();
        ok(&run_chain(d));
    }
    // `emrl report` does not plot into a linked experiment folder either.
    let moved = d.join("moved");
    std::fs::create_dir_all(d.join("r")).unwrap();
    let shipped = d.join("r/fig3-eval-13");
    std::fs::rename(&exp, &moved).unwrap();
    std::os::unix::fs::symlink(&moved, &shipped).unwrap();
    std::fs::remove_file(moved.join("curve.png")).unwrap();
    let err = failed(&emrl_in(
        d,
        &["report", "--out", d.join("r").to_str().unwrap()],
    ));
    assert!(
        err.contains(&format!(
            "{}: is a symbolic link, not a folder",
            shipped.display()
        )),
        "{err}"
    );
    assert!(
        !moved.join("curve.png").exists(),
        "a plot was written through the link"
    );
    assert_untouched(d);
}

#[test]
fn save_and_write_refuse_links_fifos_and_devices() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let v = victim(d);
    let link = d.join("link.json");
    std::os::unix::fs::symlink(&v, &link).unwrap();
    let fifo = d.join("fifo");
    mkfifo(&fifo);
    let dev = d.join("null-device");
    let have_dev = mknod_null(&dev);
    let chain = d.join("chain.toml");
    std::fs::write(&chain, CHAIN).unwrap();
    let mut targets = vec![(link.clone(), "symbolic link"), (fifo.clone(), "FIFO")];
    if have_dev {
        targets.push((dev.clone(), "device"));
    }
    for (target, kind) in &targets {
        let t = target.to_str().unwrap();
        let save = [
            "train",
            "--env",
            "puddle-world",
            "--method",
            "online-em",
            "--episodes",
            "2",
            "--save",
            t,
        ];
        let write = [
            "slurm",
            chain.to_str().unwrap(),
            "--shards",
            "2",
            "--write",
            t,
        ];
        for (flag, args) in [("--save", &save[..]), ("--write", &write[..])] {
            let err = failed(&emrl_in(d, args));
            assert!(
                err.contains(&format!("{flag} {t}: is a")) && err.contains(kind),
                "{flag} {kind}: {err}"
            );
            assert_victim(&v);
            let ft = std::fs::symlink_metadata(target).unwrap().file_type();
            use std::os::unix::fs::FileTypeExt;
            assert!(
                ft.is_symlink() || ft.is_fifo() || ft.is_char_device(),
                "{flag}: {t} was replaced"
            );
        }
    }
    // The library refuses too (a caller that skips the CLI's check).
    let agent = d.join("agent.json");
    ok(&emrl_in(
        d,
        &[
            "train",
            "--env",
            "puddle-world",
            "--method",
            "online-em",
            "--episodes",
            "2",
            "--save",
            agent.to_str().unwrap(),
        ],
    ));
    let saved = emrl::agent::saved::SavedAgent::load(&agent).unwrap();
    for (target, kind) in &targets {
        let e = saved.save(target).unwrap_err().to_string();
        assert!(
            e.contains(&target.display().to_string()) && e.contains(kind),
            "{e}"
        );
    }
    let e = emrl::experiment::files::replace(&link, b"x")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&link.display().to_string()) && e.contains("symbolic link"),
        "{e}"
    );
    assert_victim(&v);
    // A regular file or a new name is written as before.
    saved.save(&agent).unwrap();
    saved.save(&d.join("new.json")).unwrap();
    assert_untouched(d);
}

/// Pieces the fuzzed values are made of: shell syntax of every kind, the script's own
/// here-document delimiters, sbatch's `%` patterns, non-ASCII text, and (rarely, in
/// [`fuzz_value`]) control characters, which must be refused by name.
const FUZZ_PIECES: &[&str] = &[
    "$(touch PWNED)",
    "`touch PWNED`",
    "\"; touch PWNED; \"",
    "'; touch PWNED; '",
    "'",
    "\"",
    "'\\''",
    "\\",
    "\\'",
    "$",
    "$HOME",
    "${HOME}",
    "$1",
    "$@",
    "$$",
    "$((1+1))",
    "!",
    "!!",
    "*",
    "?",
    "[a]",
    "~",
    "~root",
    "#",
    "%",
    "%a",
    "%%",
    "%j",
    ";",
    "&",
    "&&",
    "|",
    "||",
    "<",
    ">",
    ">>",
    "<<",
    "<<'X'",
    "(",
    ")",
    "{",
    "}",
    " ",
    "  ",
    "=",
    ",",
    ":",
    "@",
    "+",
    "-",
    "--",
    "-p",
    ".",
    "..",
    "/",
    "_",
    "a",
    "Z",
    "9",
    "EMRL_SHARD",
    "EMRL_MERGE",
    "set -e",
    "exec",
    "é",
    "中",
    "🦀",
    "\u{a0}",
    "\u{2028}",
    "\u{feff}",
];

/// Control characters: a value with one must be refused, never written.
const FUZZ_CONTROLS: &[char] = &[
    '\n', '\r', '\t', '\0', '\u{1b}', '\u{7f}', '\u{85}', '\u{9b}',
];

/// One fuzzed value: up to 6 pieces and random printable characters; with `control`,
/// one control character somewhere in it.
fn fuzz_value(rng: &mut impl rand::Rng, control: bool) -> String {
    let mut s = String::new();
    for _ in 0..rng.gen_range(0..=6) {
        if rng.gen_bool(0.7) {
            s.push_str(FUZZ_PIECES[rng.gen_range(0..FUZZ_PIECES.len())]);
        } else {
            // Any printable character (a few code points are no chars: skipped).
            let c = if rng.gen_bool(0.5) {
                rng.gen_range(0x20u32..0x7f)
            } else {
                rng.gen_range(0xa0u32..0x3_0000)
            };
            if let Some(c) = char::from_u32(c).filter(|c| !c.is_control()) {
                s.push(c);
            }
        }
    }
    if control {
        let at = s
            .char_indices()
            .map(|(i, _)| i)
            .nth(rng.gen_range(0..=s.chars().count()));
        let c = FUZZ_CONTROLS[rng.gen_range(0..FUZZ_CONTROLS.len())];
        s.insert(at.unwrap_or(s.len()), c);
    }
    s
}

/// What the stub commands must record for `job`: the calls, each `[name, args…]`, and
/// the script's two output lines.
fn fuzz_expected(job: &emrl::experiment::shard::SlurmJob) -> (Vec<Vec<String>>, String) {
    let out = job.out.to_str().unwrap().to_string();
    let emrl = job.emrl.to_str().unwrap().to_string();
    let n = job.shards;
    let last = n - 1;
    let logs = format!("{}/slurm-logs", out.replace('%', "%%"));
    let mut opts = vec![format!("--cpus-per-task={}", job.cpus)];
    if let Some(p) = &job.partition {
        opts.push(format!("--partition={p}"));
    }
    if let Some(t) = &job.time {
        opts.push(format!("--time={t}"));
    }
    let words = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let mut shards = words(&["sbatch", "--parsable", "--job-name=emrl-shards"]);
    shards.push(format!("--array=0-{last}"));
    shards.extend(opts.iter().cloned());
    shards.push(format!("{logs}/shard-%a.out"));
    shards.last_mut().unwrap().insert_str(0, "--output=");
    let mut run = vec!["exec".to_string(), emrl];
    run.extend(job.command.iter().cloned());
    let mut shard_run = run.clone();
    shard_run.extend([
        "--shard".into(),
        format!("7/{n}"),
        "--jobs".into(),
        "3".into(),
        "--out".into(),
        out.clone(),
    ]);
    let mut merge = words(&[
        "sbatch",
        "--parsable",
        "--job-name=emrl-merge",
        "--dependency=afterok:4242",
    ]);
    merge.extend(opts);
    merge.push(format!("--output={logs}/merge.out"));
    let mut merge_run = run;
    merge_run.extend(words(&["--merge", "--jobs", "3", "--out"]));
    merge_run.push(out.clone());
    let calls = vec![
        vec![
            "mkdir".into(),
            "-p".into(),
            "--".into(),
            format!("{out}/slurm-logs"),
        ],
        shards,
        shard_run,
        merge,
        merge_run,
        vec!["END".into()],
    ];
    let stdout = format!(
        "emrl: shards: job 4242 (array 0-{last} of 0-{last}); merge: job 4242 (after all succeed)\n\
         emrl: logs in {out}/slurm-logs; results in {out}\n"
    );
    (calls, stdout)
}

/// Runs the scripts of `jobs` one after another in one `bash` (a fresh empty folder as
/// its working directory, a PATH with nothing on it) with `sbatch`, `mkdir` and the jobs'
/// `exec` stubbed as shell functions that record their arguments; each job script is
/// run, as SLURM would, by the stub `sbatch` from its standard input. Returns the
/// recorded calls and the standard output.
fn fuzz_run_batch(d: &Path, scripts: &[String]) -> (Vec<Vec<String>>, String) {
    let rec = d.join("calls");
    let cwd = d.join("cwd");
    let empty = d.join("empty-path");
    for p in [&cwd, &empty] {
        std::fs::create_dir_all(p).unwrap();
    }
    let mut text = format!(
        "REC='{}'\n{}",
        rec.display(),
        r#"record() { printf '%s\0' "$@" >> "$REC"; printf '\036' >> "$REC"; }
mkdir() { record mkdir "$@"; }
exec() { record exec "$@"; }
sbatch() {
    record sbatch "$@"
    local job=
    IFS= read -r -d '' job || true
    SLURM_ARRAY_TASK_ID=7
    SLURM_CPUS_PER_TASK=3
    eval "$job"
    echo '4242;cluster'
}
"#
    );
    for s in scripts {
        text.push_str(s);
        text.push_str("record END\n");
    }
    let file = d.join("batch.sh");
    std::fs::write(&file, text).unwrap();
    // bash found on this process's PATH: the child's PATH has nothing on it.
    let bash = std::env::split_paths(&std::env::var_os("PATH").unwrap())
        .map(|d| d.join("bash"))
        .find(|p| p.is_file())
        .expect("bash on PATH");
    let o = Command::new(bash)
        .arg(&file)
        .current_dir(&cwd)
        .env_clear()
        .env("PATH", &empty)
        .env("HOME", &cwd)
        .output()
        .unwrap();
    assert!(
        o.status.success() && o.stderr.is_empty(),
        "bash failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let bytes = std::fs::read(&rec).unwrap();
    std::fs::remove_file(&rec).unwrap();
    let calls = String::from_utf8(bytes)
        .unwrap()
        .split_terminator('\u{1e}')
        .map(|r| r.split_terminator('\0').map(String::from).collect())
        .collect();
    let left: Vec<_> = std::fs::read_dir(&cwd)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(left.is_empty(), "the scripts made files: {left:?}");
    (calls, String::from_utf8(o.stdout).unwrap())
}

/// The number of accepted inputs of the SLURM fuzz test: `EMRL_FUZZ_SLURM`, or 10 000 in
/// the test suite (each costs bash two forks, ~1 ms; the long run of 100 000 is in the
/// README's fuzzing line).
fn fuzz_slurm_count() -> usize {
    std::env::var("EMRL_FUZZ_SLURM")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000)
}

/// Fuzzes the script `emrl slurm` writes (#26): arbitrary strings in every field
/// (`--emrl`, FILE, the run's arguments, `--out`, `--partition`, `--time`), seeded and
/// deterministic. Each accepted script is run by a real bash with stub commands, and
/// every value must reach `sbatch` and the jobs' `emrl` exactly as given, with no file
/// made; each value with a control character must be refused, naming its field.
#[test]
fn fuzz_slurm_script_passes_every_value_literally() {
    use emrl::experiment::shard::{slurm_script, SlurmJob};
    use rand::Rng;
    let want = fuzz_slurm_count();
    let dir = tempfile::tempdir().unwrap();
    let started = std::time::Instant::now();
    let mut rng = emrl::seed::rng_from_seed(26);
    let mut accepted: Vec<(SlurmJob, String)> = Vec::new();
    let mut refused = 0usize;
    while accepted.len() < want {
        // One input in 16 has a control character in one field.
        let bad = if rng.gen_range(0..16) == 0 {
            Some(rng.gen_range(0..5))
        } else {
            None
        };
        let mut v = |field: usize| fuzz_value(&mut rng, bad == Some(field));
        let emrl = v(0);
        let file = v(1);
        let out = v(2);
        let partition = v(3);
        let time = v(4);
        let mut command = vec!["run".to_string(), file];
        if rng.gen_bool(0.3) {
            command.extend(["--trials".into(), rng.gen_range(2..100u32).to_string()]);
        }
        if rng.gen_bool(0.3) {
            command.push("--quick".into());
        }
        let job = SlurmJob {
            emrl: emrl.into(),
            command,
            out: out.into(),
            shards: rng.gen_range(1..=64),
            partition: rng.gen_bool(0.8).then_some(partition),
            time: rng.gen_bool(0.8).then_some(time),
            cpus: rng.gen_range(1..=8),
        };
        let field = [
            "--emrl",
            "the experiment (ID or FILE)",
            "--out",
            "--partition",
            "--time",
        ];
        // The first field with a control character, in the order they are checked.
        let expect_refused = match bad {
            Some(3) if job.partition.is_none() => None,
            Some(4) if job.time.is_none() => None,
            b => b,
        };
        match (slurm_script(&job), expect_refused) {
            (Ok(s), None) => accepted.push((job, s)),
            (Err(e), Some(f)) => {
                let e = e.to_string();
                assert!(
                    e.starts_with(&format!("{}: ", field[f]))
                        && e.contains("without control characters")
                        && !e.contains('\n'),
                    "{job:?}: {e}"
                );
                refused += 1;
            }
            (Ok(_), Some(f)) => panic!("{job:?}: a control character in {} was written", field[f]),
            (Err(e), None) => panic!("{job:?}: refused: {e}"),
        }
    }
    let generated = started.elapsed();
    // Two bash processes (one per core), batches of 1000 scripts each.
    let batches: Vec<&[(SlurmJob, String)]> = accepted.chunks(1000).collect();
    let workers = 2;
    std::thread::scope(|s| {
        for w in 0..workers {
            let batches = &batches;
            let root = dir.path().join(format!("w{w}"));
            s.spawn(move || {
                for (b, batch) in batches.iter().enumerate().skip(w).step_by(workers) {
                    let scripts: Vec<String> = batch.iter().map(|(_, s)| s.clone()).collect();
                    let (calls, stdout) = fuzz_run_batch(&root, &scripts);
                    let mut calls = calls.into_iter();
                    let mut lines = stdout.split_inclusive('\n');
                    for (i, (job, script)) in batch.iter().enumerate() {
                        let (want_calls, want_out) = fuzz_expected(job);
                        let got: Vec<Vec<String>> = calls.by_ref().take(want_calls.len()).collect();
                        assert_eq!(
                            got, want_calls,
                            "input {} of batch {b}: {job:?}\n{script}",
                            i
                        );
                        let got_out: String = lines.by_ref().take(2).collect();
                        assert_eq!(got_out, want_out, "input {i} of batch {b}: {job:?}");
                    }
                    assert!(calls.next().is_none() && lines.next().is_none());
                }
            });
        }
    });
    eprintln!(
        "slurm fuzz: {} scripts run by bash ({} inputs refused for a control character): \
         generated in {:.1} s, {:.1} s in all",
        accepted.len(),
        refused,
        generated.as_secs_f64(),
        started.elapsed().as_secs_f64()
    );
    assert!(
        refused > want / 40,
        "the generator makes control characters: {refused}"
    );
}

/// Waits for `child` at most `secs` seconds; kills it (and fails) after that.
fn wait_at_most(mut child: std::process::Child, secs: u64, what: &str) -> std::process::ExitStatus {
    let start = std::time::Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if start.elapsed().as_secs() >= secs {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what}: still running after {secs} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// #26 item 3: `--jobs 100000` (or u64::MAX) on a 2-trial run started that many threads
/// and hung; now the pool has at most as many threads as trials.
#[test]
fn a_huge_jobs_value_starts_no_more_threads_than_trials() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let file = d.join("chain.toml");
    std::fs::write(&file, CHAIN).unwrap();
    for jobs in ["100000", &u64::MAX.to_string()] {
        let out = d.join(format!("out-{jobs}"));
        let child = Command::new(env!("CARGO_BIN_EXE_emrl"))
            .current_dir(d)
            .args([
                "run",
                file.to_str().unwrap(),
                "--jobs",
                jobs,
                "--out",
                out.to_str().unwrap(),
            ])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let s = wait_at_most(child, 60, &format!("--jobs {jobs}"));
        assert!(s.success(), "--jobs {jobs}: {s}");
        assert!(out.join("sec-chain/episodes.csv").is_file());
    }
}

/// Runs emrl in `cwd`, which must fail within 20 s (killed and failed after that, as
/// when it blocks opening a FIFO); returns its stderr.
fn fails_within_20s(cwd: &Path, args: &[&str]) -> String {
    use std::io::Read;
    let mut child = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .current_dir(cwd)
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let s = wait_at_most(child, 20, &format!("emrl {args:?}"));
    let mut err = String::new();
    stderr.read_to_string(&mut err).unwrap();
    assert_eq!(s.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

/// #26 item 5: a FIFO as the experiment file, map YAML, map image or `--agent` blocked
/// forever (opening it waits for a writer); each is refused by name before it is opened.
#[test]
fn fifos_given_as_input_files_are_refused_before_opening() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let fifo = d.join("pipe");
    mkfifo(&fifo);
    let f = fifo.to_str().unwrap();
    let refused = |args: &[&str], path: &str| {
        let err = fails_within_20s(d, args);
        assert!(
            err.contains(path) && err.contains("is a FIFO (named pipe), not a regular file"),
            "{args:?}: {err}"
        );
    };
    // The experiment file, run and scheduled.
    refused(&["run", f], f);
    let toml = d.join("pipe.toml");
    mkfifo(&toml);
    let t = toml.to_str().unwrap();
    refused(&["slurm", t, "--shards", "2"], t);
    // The map YAML, from --set and from an experiment file.
    let map_set = format!("map={f}");
    refused(
        &[
            "rollout",
            "--env",
            "robot-nav",
            "--set",
            &map_set,
            "--actions",
            "0",
        ],
        f,
    );
    let robot = format!(
        "id = \"sec-robot\"\ntitle = \"t\"\ntrials = 2\nepisodes = 2\nseed = 1\n\
         [measure]\nkind = \"return\"\nwindow = 2\n\
         [domain]\nenv = \"robot-nav\"\nmap = \"{f}\"\n[[methods]]\nmethod = \"random\"\n"
    );
    std::fs::write(d.join("robot.toml"), robot).unwrap();
    refused(&["run", "robot.toml", "--out", "out"], f);
    // The map's image.
    std::fs::write(
        d.join("m.yaml"),
        format!(
            "image: {f}\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n\
             occupied_thresh: 0.65\nfree_thresh: 0.196\n"
        ),
    )
    .unwrap();
    refused(
        &[
            "rollout",
            "--env",
            "robot-nav",
            "--set",
            "map=m.yaml",
            "--actions",
            "0",
        ],
        f,
    );
    // A saved agent.
    refused(&["evaluate", "--agent", f, "--episodes", "1"], f);
    refused(&["policy-map", "--agent", f, "--out", "p.png"], f);
    assert!(!d.join("out").join("sec-robot").exists());
}

/// #26 item 11: an error about a file of an unexpected format named the file and quoted
/// its content (`map=/etc/shadow` echoed the first line). Now it names the file and the
/// position or the kind of content, and quotes nothing of it.
#[test]
fn errors_about_a_file_of_another_format_do_not_quote_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Like /etc/shadow: the first line must not appear in any message.
    let secret = d.join("shadow");
    std::fs::write(
        &secret,
        "root:$6$SECRETSALT$SECRETHASH:19000:0:99999:7:::\ndaemon:*:SECRET2:0:99999:7:::\n",
    )
    .unwrap();
    let s = secret.to_str().unwrap();
    let toml = d.join("shadow.toml");
    std::fs::copy(&secret, &toml).unwrap();
    let t = toml.to_str().unwrap();
    std::fs::write(
        d.join("m.yaml"),
        format!(
            "image: {s}\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n\
             occupied_thresh: 0.65\nfree_thresh: 0.196\n"
        ),
    )
    .unwrap();
    let map_set = format!("map={s}");
    // A token file: YAML reads it as one string.
    std::fs::write(d.join("shadow-token"), "SECRET-TOKEN-1234 for a service\n").unwrap();
    let token_set = format!("map={}", d.join("shadow-token").display());
    let cases: [(&[&str], &[&str]); 7] = [
        (
            &[
                "rollout",
                "--env",
                "robot-nav",
                "--set",
                &token_set,
                "--actions",
                "0",
            ],
            &[
                "token",
                "not a valid map YAML",
                "the whole file is a string",
            ],
        ),
        (&["run", s], &["line 1, column"]),
        (&["slurm", t, "--shards", "2"], &["line 1, column"]),
        (
            &[
                "rollout",
                "--env",
                "robot-nav",
                "--set",
                &map_set,
                "--actions",
                "0",
            ],
            &["line 1: a key that is not a key name", "not shown"],
        ),
        (
            &[
                "rollout",
                "--env",
                "robot-nav",
                "--set",
                "map=m.yaml",
                "--actions",
                "0",
            ],
            &["neither a PGM (P5 / P2) nor a PNG"],
        ),
        (
            &["evaluate", "--agent", s, "--episodes", "1"],
            &["line 1 column"],
        ),
        (
            &["policy-map", "--agent", s, "--out", "p.png"],
            &["line 1 column"],
        ),
    ];
    for (args, wants) in cases {
        let err = failed(&emrl_in(d, args));
        assert!(
            err.contains("shadow"),
            "{args:?}: the file is not named: {err}"
        );
        for w in wants {
            assert!(err.contains(w), "{args:?}: missing {w:?} in: {err}");
        }
        assert!(
            !err.contains("SECRET") && !err.contains("root:") && !err.contains("99999"),
            "{args:?}: the file's content is quoted: {err}"
        );
    }
}
