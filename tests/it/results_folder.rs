//! A results folder that cannot be corrupted (issue 16): damaged or edited trial
//! files are detected and their trials rerun, final outputs are replaced only
//! whole, and two runs cannot share one experiment folder.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const FILE: &str = r#"
id = "rf-puddle"
title = "Puddle World, for the results-folder tests"
trials = 2
episodes = 3
seed = 3
[measure]
kind = "return"
window = 2
[domain]
env = "puddle-world"
[[methods]]
method = "random"
[policy_map]
grid = [6, 5]
trial = 0
"#;

/// Runs emrl, killing it (and failing the test) if it has not ended within `secs`.
fn emrl_within(secs: u64, args: &[&str]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(secs) {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!("emrl {args:?} still running after {secs} s (a hang)");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

struct Run {
    _dir: tempfile::TempDir,
    file: String,
    out: PathBuf,
}

impl Run {
    fn new(text: &str) -> Run {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("e.toml");
        std::fs::write(&file, text).unwrap();
        let out = dir.path().join("out");
        Run {
            file: file.to_str().unwrap().to_string(),
            out,
            _dir: dir,
        }
    }
    fn run(&self) -> Output {
        emrl_within(
            120,
            &[
                "run",
                &self.file,
                "--jobs",
                "1",
                "--out",
                self.out.to_str().unwrap(),
            ],
        )
    }
    fn exp(&self) -> PathBuf {
        self.out.join("rf-puddle")
    }
}

fn ok(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    err
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn without_wall(text: &str) -> Vec<String> {
    text.lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

/// The trial files of trial 0 of `random`: (records, policy grid).
fn trial0(exp: &Path) -> (PathBuf, PathBuf) {
    (
        exp.join("trials/random/0.csv"),
        exp.join("trials/random/policy.0.csv"),
    )
}

#[test]
fn a_damaged_policy_grid_is_rerun_and_the_good_output_is_kept() {
    let r = Run::new(FILE);
    ok(&r.run());
    let exp = r.exp();
    let good = read(&exp.join("policy-random.csv"));
    assert_eq!(good.lines().count(), 1 + 6 * 5);
    let (_, grid) = trial0(&exp);
    let short: String = good.lines().take(5).map(|l| format!("{l}\n")).collect();
    for damage in ["", "x,y,action,dx,dy\n", "garbage\n", short.as_str()] {
        std::fs::write(&grid, damage).unwrap();
        let err = ok(&r.run());
        assert!(
            err.contains("random/policy.0.csv") && err.contains("rerunning trial 0 of random"),
            "damage {damage:?}: {err}"
        );
        assert_eq!(
            read(&exp.join("policy-random.csv")),
            good,
            "damage {damage:?}"
        );
        assert_eq!(
            read(&grid),
            good,
            "damage {damage:?}: the trial file is rewritten"
        );
    }
}

#[test]
fn a_damaged_records_file_is_rerun() {
    let r = Run::new(FILE);
    ok(&r.run());
    let exp = r.exp();
    let episodes = read(&exp.join("episodes.csv"));
    let (records, _) = trial0(&exp);
    let text = read(&records);
    let short: String = text.lines().take(2).map(|l| format!("{l}\n")).collect();
    for damage in ["", "garbage\n", short.as_str()] {
        std::fs::write(&records, damage).unwrap();
        let err = ok(&r.run());
        assert!(
            err.contains("random/0.csv") && err.contains("rerunning trial 0 of random"),
            "damage {damage:?}: {err}"
        );
        assert_eq!(
            without_wall(&read(&exp.join("episodes.csv"))),
            without_wall(&episodes),
            "damage {damage:?}"
        );
    }
}

#[test]
fn an_empty_policy_grid_is_an_error_not_a_hang() {
    let dir = tempfile::tempdir().unwrap();
    let e = emrl::plot::plot_policy(&dir.path().join("p"), "t", None, &[]).unwrap_err();
    assert!(e.to_string().contains("no grid points"), "{e}");
    assert!(!dir.path().join("p.png").exists());
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let bytes = std::fs::read(&p).unwrap();
                out.push((p, bytes));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn a_second_run_on_a_held_folder_fails_fast_and_changes_nothing() {
    let r = Run::new(FILE);
    ok(&r.run());
    let exp = r.exp();
    // Another run holds the folder (this process, as a stand-in for it).
    let lock = emrl::experiment::files::lock_folder(&exp).unwrap();
    let before = snapshot(&exp);
    for extra in [&[][..], &["--episodes", "4"][..]] {
        let mut args = vec![
            "run",
            &r.file,
            "--jobs",
            "1",
            "--out",
            r.out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let t0 = Instant::now();
        let o = emrl_within(60, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success());
        assert!(
            err.contains(&format!(
                "another emrl run holds {} (pid {})",
                exp.display(),
                std::process::id()
            )),
            "{err}"
        );
        assert!(t0.elapsed() < Duration::from_secs(20), "not fast");
        assert_eq!(snapshot(&exp), before, "the losing run changed the folder");
    }
    drop(lock);
    ok(&r.run());
}

fn manifest_path(exp: &Path) -> PathBuf {
    exp.join("manifest.json")
}

/// Replaces field `col` of the first data row of a trial's records file.
fn edit_first_row(path: &Path, col: usize, value: &str) -> String {
    let text = read(path);
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut fields: Vec<String> = lines[1].split(',').map(str::to_string).collect();
    fields[col] = value.to_string();
    lines[1] = fields.join(",");
    let edited = lines.join("\n") + "\n";
    std::fs::write(path, &edited).unwrap();
    edited
}

/// Makes the manifest's digest of trial 0 of `random` match the file as it is now
/// (an edit that also forges the digest).
fn forge_digest(exp: &Path, records: &Path) {
    let m = manifest_path(exp);
    let mut json: serde_json::Value = serde_json::from_str(&read(&m)).unwrap();
    let d = emrl::experiment::files::digest(&std::fs::read(records).unwrap());
    json["trials"]["random/0"]["records"] = serde_json::Value::String(d);
    std::fs::write(&m, serde_json::to_string(&json).unwrap()).unwrap();
}

#[test]
fn an_edited_trial_file_is_detected_by_its_digest_keys_or_values_and_rerun() {
    let r = Run::new(FILE);
    ok(&r.run());
    let exp = r.exp();
    let episodes = read(&exp.join("episodes.csv"));
    let summary = read(&exp.join("summary.json"));
    let (records, _) = trial0(&exp);
    let check = |forge: bool, col: usize, value: &str, expect: &str| {
        edit_first_row(&records, col, value);
        if forge {
            forge_digest(&exp, &records);
        }
        let err = ok(&r.run());
        assert!(
            err.contains("random/0.csv")
                && err.contains(expect)
                && err.contains("rerunning trial 0 of random"),
            "{value:?}: {err}"
        );
        assert_eq!(
            without_wall(&read(&exp.join("episodes.csv"))),
            without_wall(&episodes),
            "{value:?}"
        );
        let s: serde_json::Value = serde_json::from_str(&read(&exp.join("summary.json"))).unwrap();
        let s0: serde_json::Value = serde_json::from_str(&summary).unwrap();
        assert_eq!(
            s["methods"]["random"]["final_mean"], s0["methods"]["random"]["final_mean"],
            "{value:?}"
        );
    };
    // method,trial,episode,return,…
    check(false, 3, "-999", "does not match the digest");
    check(false, 3, "NaN", "expected finite numbers");
    check(true, 3, "NaN", "expected finite numbers");
    check(true, 3, "inf", "expected finite numbers");
    check(true, 1, "1", "expected method 'random', trial 0");
    check(true, 0, "other", "expected method 'random', trial 0");
    check(true, 2, "2", "episodes not 1..=3 each once");

    // A trial file the manifest does not know (e.g. killed between the two writes) is rerun.
    std::fs::remove_file(manifest_path(&exp)).unwrap();
    let err = ok(&r.run());
    assert!(err.contains("not recorded as finished"), "{err}");
    let err = ok(&r.run());
    assert!(!err.contains("rerunning"), "{err}");
}

/// Labels `x` and `policy-x` (and `x.0`, and ones differing in case) cannot share a
/// trial file: each label has its own folder.
#[test]
fn labels_cannot_share_trial_files() {
    let text = FILE.replace(
        "[[methods]]\nmethod = \"random\"\n",
        "[[methods]]\nmethod = \"random\"\nlabel = \"x\"\n\
         [[methods]]\nmethod = \"random\"\nlabel = \"policy-x\"\n\
         [[methods]]\nmethod = \"random\"\nlabel = \"x.0\"\n",
    );
    let r = Run::new(&text);
    ok(&r.run());
    let err = ok(&r.run());
    assert!(err.contains("(6 trials resumed"), "{err}");
    assert!(!err.contains("rerunning"), "{err}");
    let exp = r.exp();
    for l in ["x", "policy-x", "x.0"] {
        assert!(exp.join(format!("trials/{l}/0.csv")).is_file(), "{l}");
        assert!(
            exp.join(format!("trials/{l}/policy.0.csv")).is_file(),
            "{l}"
        );
        assert!(exp.join(format!("policy-{l}.csv")).is_file(), "{l}");
    }
    for bad in [
        ".x",
        "..",
        "X\"\n[[methods]]\nmethod = \"random\"\nlabel = \"x",
    ] {
        let text = FILE.replace(
            "method = \"random\"\n",
            &format!("method = \"random\"\nlabel = \"{bad}\"\n"),
        );
        let r = Run::new(&text);
        let o = r.run();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(".label"),
            "{bad}: {err}"
        );
    }
}

/// A results folder of the layout before per-label folders is refused with a
/// message that says so, and left as it was.
#[test]
fn a_folder_of_the_old_layout_is_refused_saying_so() {
    let r = Run::new(FILE);
    let trials = r.exp().join("trials");
    std::fs::create_dir_all(&trials).unwrap();
    std::fs::write(trials.join("run.json"), "{\"version\": \"0.1.0\"}").unwrap();
    std::fs::write(trials.join("random.0.csv"), "x").unwrap();
    let o = r.run();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("older version of emrl") && err.contains("trials/run.json"),
        "{err}"
    );
    assert!(!r.exp().join("run.json").exists());
    // A run record without a layout (as older versions wrote) is refused the same way.
    std::fs::remove_dir_all(&trials).unwrap();
    std::fs::write(r.exp().join("run.json"), "{\"version\":\"0.1.0\",\"experiment\":\"rf-puddle\",\"seed\":3,\"episodes\":3,\"domain\":null,\"policy\":null,\"methods\":null,\"policy_map\":null}").unwrap();
    let o = r.run();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("older version of emrl"),
        "{err}"
    );
}

/// A manifest left from another run (run.json removed and the run started anew
/// with other settings) is not trusted.
#[test]
fn a_manifest_of_another_run_is_not_trusted() {
    let r = Run::new(FILE);
    ok(&r.run());
    std::fs::remove_file(r.exp().join("run.json")).unwrap();
    let o = emrl_within(
        120,
        &[
            "run",
            &r.file,
            "--jobs",
            "1",
            "--seed",
            "4",
            "--out",
            r.out.to_str().unwrap(),
        ],
    );
    let err = ok(&o);
    assert!(err.contains("written for another run record"), "{err}");
    assert!(!err.contains("resumed"), "{err}");
}

/// The content of a custom map (YAML and image) is part of the run record: a
/// changed map is not resumed with the old trials.
#[test]
fn a_changed_map_is_not_resumed() {
    let text = r#"
id = "rf-map"
title = "t"
trials = 1
episodes = 1
seed = 1
[measure]
kind = "return"
window = 1
[domain]
env = "robot-nav"
map = "m.yaml"
time_limit = 5
[[methods]]
method = "random"
"#;
    let r = Run::new(text);
    let folder = Path::new(&r.file).parent().unwrap().to_path_buf();
    let maps = Path::new(env!("CARGO_MANIFEST_DIR")).join("maps");
    let yaml = read(&maps.join("s1.yaml")).replace("image: s1.pgm", "image: m.pgm");
    std::fs::write(folder.join("m.yaml"), &yaml).unwrap();
    let mut pgm = std::fs::read(maps.join("s1.pgm")).unwrap();
    std::fs::write(folder.join("m.pgm"), &pgm).unwrap();
    ok(&r.run());
    let json: serde_json::Value =
        serde_json::from_str(&read(&r.out.join("rf-map/run.json"))).unwrap();
    assert!(json["inputs"]["domain.map"].is_string(), "{json}");
    let err = ok(&r.run());
    assert!(err.contains("(1 trials resumed"), "{err}");

    // One pixel of the image changed (still occupied): refused, naming the map.
    let i = pgm.iter().rposition(|&b| b == 0).unwrap();
    pgm[i] = 1;
    std::fs::write(folder.join("m.pgm"), &pgm).unwrap();
    let o = r.run();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("different `inputs` (the content of domain.map changed)"),
        "{err}"
    );
    // Back as it was: resumed again; the YAML changed: refused.
    pgm[i] = 0;
    std::fs::write(folder.join("m.pgm"), &pgm).unwrap();
    ok(&r.run());
    std::fs::write(folder.join("m.yaml"), yaml + "# edited\n").unwrap();
    let o = r.run();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("domain.map"));
}
