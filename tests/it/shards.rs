//! Sharded runs through the binary: shards run concurrently into one folder and merge
//! into the files of an unsharded run (but `wall_s`); a partial shard resumes; shards
//! with other settings are refused; a merge with missing trials names them.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A small experiment of one's own (`emrl run FILE`): 2 methods x 4 trials x 5 episodes.
const CHAIN: &str = r#"
id = "shard-chain"
title = "LSTD vs random on a 13-state chain"
trials = 4
episodes = 5
seed = 11
policy = "uniform-random"
[measure]
kind = "rmse"
[domain]
env = "boyan-chain"
n = 13
[[methods]]
method = "lstd"
[methods.params.rbf]
centres = [[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0]]
width = 1.0
[[methods]]
method = "random"
"#;

fn emrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_emrl"))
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
    err
}

fn files_under(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

fn strip_wall(v: serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    match v {
        Value::Object(m) => Value::Object(
            m.into_iter()
                .filter(|(k, _)| k != "wall_s")
                .map(|(k, v)| (k, strip_wall(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.into_iter().map(strip_wall).collect()),
        v => v,
    }
}

/// A file's content without what depends on the wall clock: the last column (`wall_s`)
/// of records, the `wall_s` fields of summaries, run times and the wall s and µs/step
/// columns of REPORT.md.
fn normalised(rel: &Path, bytes: &[u8]) -> Vec<u8> {
    let name = rel.file_name().unwrap().to_string_lossy().to_string();
    let text = || String::from_utf8_lossy(bytes).to_string();
    if name == "summary.json" {
        let v: serde_json::Value = serde_json::from_slice(bytes).unwrap();
        return serde_json::to_vec(&strip_wall(v)).unwrap();
    }
    let records = name == "episodes.csv"
        || (rel.components().any(|c| c.as_os_str() == "trials")
            && name.ends_with(".csv")
            && !name.starts_with("policy."));
    if records {
        return text()
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0)
            .collect::<Vec<_>>()
            .join("\n")
            .into_bytes();
    }
    if name == "REPORT.md" {
        return text()
            .lines()
            .map(|l| {
                let l = l.split("run time").next().unwrap();
                // a method row ends in "| wall s | µs/step |" (µs/step "—" without steps)
                let cells: Vec<&str> = l.trim_end().split('|').collect();
                let n = cells.len();
                let number = |c: &str| c.trim().parse::<f64>().is_ok();
                if n >= 4
                    && cells[n - 1].is_empty()
                    && number(cells[n - 3])
                    && (number(cells[n - 2]) || cells[n - 2].trim() == "—")
                {
                    cells[..n - 3].join("|")
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n")
            .into_bytes();
    }
    bytes.to_vec()
}

/// Every file of the unsharded run `whole` is in `sharded` with the same content but
/// for wall times; lock files, manifests (digests of files with wall_s) and the shards'
/// own records are not compared. Returns how many files were compared.
fn assert_same_but_wall(whole: &Path, sharded: &Path) -> usize {
    let skip = |p: &Path| {
        let n = p.file_name().unwrap().to_string_lossy();
        n.ends_with(".lock") || n == "manifest.json" || n == "shards.json"
    };
    let mut n = 0;
    for rel in files_under(whole).into_iter().filter(|p| !skip(p)) {
        let a = std::fs::read(whole.join(&rel)).unwrap();
        let b = std::fs::read(sharded.join(&rel))
            .unwrap_or_else(|e| panic!("{}: {e} in the sharded run", rel.display()));
        let exact = !matches!(
            rel.extension().and_then(|e| e.to_str()),
            Some("json") | Some("md")
        ) && !rel.ends_with("episodes.csv")
            && !rel.components().any(|c| c.as_os_str() == "trials");
        if exact {
            assert!(a == b, "{} differs", rel.display());
        } else {
            assert!(
                normalised(&rel, &a) == normalised(&rel, &b),
                "{} differs (beyond wall_s)",
                rel.display()
            );
        }
        n += 1;
    }
    // The sharded run has no result file the unsharded one lacks.
    for rel in files_under(sharded).into_iter().filter(|p| !skip(p)) {
        assert!(
            whole.join(&rel).exists(),
            "{} only in the sharded run",
            rel.display()
        );
    }
    n
}

#[test]
fn two_concurrent_shards_of_reproduce_all_merge_into_the_unsharded_files() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, sharded) = (dir.path().join("whole"), dir.path().join("sharded"));
    let scale = ["--quick", "--episodes", "2", "--jobs", "1"];
    let mut args = vec!["reproduce", "all", "--out", whole.to_str().unwrap()];
    args.extend(scale);
    ok(&emrl(&args));
    // Two shards at once into one folder.
    let spawn = |k: &str| {
        Command::new(env!("CARGO_BIN_EXE_emrl"))
            .args(["reproduce", "all", "--shard", k, "--out"])
            .arg(&sharded)
            .args(scale)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn("0/2"), spawn("1/2"));
    for (k, child) in [(0, a), (1, b)] {
        let err = ok(&child.wait_with_output().unwrap());
        assert!(err.contains(&format!("shard {k}/2: done")), "{err}");
    }
    // Shards write trial files only: nothing assembled yet.
    assert!(!sharded.join("REPORT.md").exists());
    assert!(!sharded.join("fig4-puddle/episodes.csv").exists());
    let mut args = vec![
        "reproduce",
        "all",
        "--merge",
        "--out",
        sharded.to_str().unwrap(),
    ];
    args.extend(scale);
    let err = ok(&emrl(&args));
    assert!(
        err.contains(&format!(
            "all: {} experiments",
            emrl::experiment::spec::all_ids().len()
        )) && err.contains("(0 failed)"),
        "{err}"
    );
    let n = assert_same_but_wall(&whole, &sharded);
    assert!(n > 200, "{n} files compared");
    // `emrl report` merges the sharded experiments again, to the same files.
    std::fs::remove_file(sharded.join("REPORT.md")).unwrap();
    std::fs::remove_file(sharded.join("fig5-s1/episodes.csv")).unwrap();
    ok(&emrl(&["report", "--out", sharded.to_str().unwrap()]));
    assert_same_but_wall(&whole, &sharded);
}

/// Writes the chain experiment file and returns its path.
fn chain_file(dir: &Path, text: &str) -> String {
    let f = dir.join("chain.toml");
    std::fs::write(&f, text).unwrap();
    f.to_str().unwrap().to_string()
}

/// The `(label, trial)` units of shard `k` of `n` of the chain file, as the split deals them.
fn units(k: usize, n: usize) -> Vec<(String, usize)> {
    let spec = emrl::experiment::ExperimentSpec::parse("chain.toml", CHAIN).unwrap();
    let a = emrl::experiment::shard::assignment(
        &[(&spec, 4, 5)],
        emrl::experiment::shard::Shard { index: k, count: n },
    );
    a.get("shard-chain")
        .map(|s| s.iter().cloned().collect())
        .unwrap_or_default()
}

#[test]
fn a_partial_shard_resumes_and_a_merge_names_the_missing_trials() {
    let dir = tempfile::tempdir().unwrap();
    let file = chain_file(dir.path(), CHAIN);
    let (whole, out) = (dir.path().join("whole"), dir.path().join("out"));
    let (w, o) = (whole.to_str().unwrap(), out.to_str().unwrap());
    ok(&emrl(&["run", &file, "--out", w]));
    let err = ok(&emrl(&["run", &file, "--shard", "0/2", "--out", o]));
    let mine = units(0, 2);
    let theirs = units(1, 2);
    assert_eq!(mine.len() + theirs.len(), 8);
    assert!(
        err.contains(&format!(
            "shard 0/2: {} trials ({} run, 0 resumed)",
            mine.len(),
            mine.len()
        )),
        "{err}"
    );
    // Merging now names exactly shard 1's trials, and writes nothing.
    let err = failed(&emrl(&["run", &file, "--merge", "--out", o]));
    assert!(
        err.contains("experiment shard-chain: 4 trials not finished"),
        "{err}"
    );
    assert!(
        err.contains("they belong to shard 1 of 2 (on SLURM: resubmit array index 1)"),
        "{err}"
    );
    for label in ["lstd", "random"] {
        let ts: Vec<String> = theirs
            .iter()
            .filter(|(l, _)| l == label)
            .map(|(_, t)| t.to_string())
            .collect();
        if !ts.is_empty() {
            let s = if ts.len() == 1 { "" } else { "s" };
            let want = format!("method {label} trial{s} {}", ts.join(", "));
            assert!(err.contains(&want), "{want} in {err}");
        }
    }
    assert!(!out.join("shard-chain/episodes.csv").exists());
    // Shard 0 "killed" partway: one trial file lost, another left half-written.
    let (l0, t0) = &mine[0];
    let (l1, t1) = &mine[1];
    std::fs::remove_file(out.join(format!("shard-chain/trials/{l0}/{t0}.csv"))).unwrap();
    let half = out.join(format!("shard-chain/trials/{l1}/{t1}.csv"));
    let text = std::fs::read_to_string(&half).unwrap();
    std::fs::write(&half, &text[..text.len() / 2]).unwrap();
    // Rerun shard 0 only: it reruns those two and keeps the rest.
    let err = ok(&emrl(&["run", &file, "--shard", "0/2", "--out", o]));
    assert!(
        err.contains(&format!("({} run, {} resumed)", 2, mine.len() - 2)),
        "{err}"
    );
    ok(&emrl(&["run", &file, "--shard", "1/2", "--out", o]));
    ok(&emrl(&["run", &file, "--merge", "--out", o]));
    assert_same_but_wall(&whole, &out);
}

#[test]
fn shards_with_other_settings_are_refused_naming_the_setting() {
    let dir = tempfile::tempdir().unwrap();
    let file = chain_file(dir.path(), CHAIN);
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    ok(&emrl(&["run", &file, "--shard", "0/3", "--out", o]));
    let record = out.join("shard-chain/shards.json");
    let before = std::fs::read(&record).unwrap();
    for (extra, field) in [
        (vec!["--shard", "1/3", "--trials", "3"], "`trials`"),
        (vec!["--shard", "1/3", "--episodes", "4"], "`episodes`"),
        (vec!["--shard", "1/3", "--seed", "12"], "`seed`"),
        (
            vec![
                "--shard",
                "1/3",
                "--quick",
                "--trials",
                "4",
                "--episodes",
                "5",
            ],
            "`quick`",
        ),
        (vec!["--shard", "1/2"], "`shards`"),
        (vec!["--trials", "3"], "`trials`"),
        (vec!["--merge", "--seed", "12"], "`seed`"),
    ] {
        let mut args = vec!["run", &file, "--out", o];
        args.extend(extra.iter().copied());
        let err = failed(&emrl(&args));
        assert!(err.contains(field), "{extra:?}: {err}");
    }
    // Other method parameters (another file with the same id).
    let other = chain_file(dir.path(), &CHAIN.replace("width = 1.0", "width = 2.0"));
    let err = failed(&emrl(&["run", &other, "--shard", "1/3", "--out", o]));
    assert!(
        err.contains("`methods`") && err.contains("run.json"),
        "{err}"
    );
    // Nothing the first shard wrote was changed.
    assert_eq!(std::fs::read(&record).unwrap(), before);
    // Bad --shard values are named.
    let err = failed(&emrl(&["run", &file, "--shard", "3/3", "--out", o]));
    assert!(err.contains("--shard: found '3/3'"), "{err}");
}

#[test]
fn slurm_writes_an_array_and_a_dependent_merge() {
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("submit.sh");
    ok(&emrl(&[
        "slurm",
        "all",
        "--shards",
        "8",
        "--partition",
        "short",
        "--time",
        "01:00:00",
        "--cpus",
        "4",
        "--quick",
        "--out",
        "/shared/results",
        "--write",
        script.to_str().unwrap(),
    ]));
    let s = std::fs::read_to_string(&script).unwrap();
    assert!(s.starts_with("#!/usr/bin/env bash"));
    assert!(s.contains(r#"indices="${1:-0-7}""#) && s.contains("sbatch --parsable"));
    assert!(s.contains(
        r#"reproduce all --quick --shard "$SLURM_ARRAY_TASK_ID/8" --jobs "${SLURM_CPUS_PER_TASK:-1}" --out /shared/results"#
    ));
    assert!(s.contains(r#"--dependency="afterok:$array""#) && s.contains("--merge --jobs"));
    assert!(s.contains("--cpus-per-task=4 --partition=short --time=01:00:00"));
    // Printed without --write; an unknown id fails here, not on the cluster.
    let o = emrl(&["slurm", "fig4-puddle", "--shards", "2"]);
    assert!(String::from_utf8_lossy(&ok_out(&o)).contains("reproduce fig4-puddle --shard"));
    let err = failed(&emrl(&["slurm", "fig4-pudle", "--shards", "2"]));
    assert!(err.contains("did you mean 'fig4-puddle'"), "{err}");
    let err = failed(&emrl(&["slurm", "all", "--shards", "0"]));
    assert!(err.contains("--shards: found 0"), "{err}");
}

fn ok_out(o: &Output) -> Vec<u8> {
    ok(o);
    o.stdout.clone()
}

#[test]
fn a_killed_shard_resumes_where_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, out) = (dir.path().join("whole"), dir.path().join("out"));
    let scale = ["--trials", "3", "--episodes", "40", "--jobs", "1"];
    let mut args = vec![
        "reproduce",
        "fig3-control-98",
        "--out",
        whole.to_str().unwrap(),
    ];
    args.extend(scale);
    ok(&emrl(&args));
    let mut child = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args(["reproduce", "fig3-control-98", "--shard", "0/1", "--out"])
        .arg(&out)
        .args(scale)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it (SIGKILL: no cleanup) once two trials are recorded in the manifest.
    let manifest = out.join("fig3-control-98/manifest.json");
    let recorded = || {
        std::fs::read_to_string(&manifest)
            .map(|t| t.matches("\"records\"").count())
            .unwrap_or(0)
    };
    let t0 = std::time::Instant::now();
    while recorded() < 2 && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let killed = child.try_wait().unwrap().is_none();
    let _ = child.kill();
    child.wait().unwrap();
    let done = recorded();
    assert!(done >= 2, "{done} trials recorded");
    // Rerun the same shard: the recorded trials are kept, the rest run.
    let mut args = vec!["reproduce", "fig3-control-98", "--shard", "0/1", "--out"];
    args.push(out.to_str().unwrap());
    args.extend(scale);
    let err = ok(&emrl(&args));
    // Every method of the file, 3 trials each.
    let units = 3 * emrl::experiment::spec::shipped_spec("fig3-control-98")
        .unwrap()
        .methods
        .len();
    let counts = err
        .split(&format!("{units} trials ("))
        .nth(1)
        .and_then(|r| r.split_once(" resumed)"))
        .map(|(c, _)| c.to_string())
        .unwrap_or_else(|| panic!("{err}"));
    let (ran, resumed) = counts.split_once(" run, ").unwrap();
    let (ran, resumed): (usize, usize) = (ran.parse().unwrap(), resumed.parse().unwrap());
    eprintln!("killed: {killed}, {done} trials recorded before; then {ran} run, {resumed} resumed");
    assert_eq!(ran + resumed, units, "{err}");
    assert!(resumed >= done, "{err}");
    if killed && done < units {
        assert!(ran >= 1, "{err}");
    }
    let mut args = vec!["reproduce", "fig3-control-98", "--merge", "--out"];
    args.push(out.to_str().unwrap());
    args.extend(scale);
    ok(&emrl(&args));
    assert_same_but_wall(&whole, &out);
}
