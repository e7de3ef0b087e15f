//! #26 item 12: messages that were unclear, each now one plain sentence naming the
//! file or field and the fix (run through the binary, as a user sees them).

use std::process::{Command, Output};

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

/// A small chain experiment; `extra` is spliced in before `[measure]`.
fn chain(id: &str, extra: &str, params: &str) -> String {
    format!(
        r#"
id = "{id}"
title = "t"
trials = 2
episodes = 3
seed = 1
{extra}
[measure]
kind = "return"
window = 1
[domain]
env = "boyan-chain"
n = 13
[[methods]]
method = "random"
label = "r"
{params}
"#
    )
}

#[test]
fn a_misspelt_key_gets_a_did_you_mean() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("a.toml"),
        chain("a", "trails = 2", "").replace("trials = 2\n", ""),
    )
    .unwrap();
    let o = emrl(d, &["run", "a.toml", "--out", "o"]);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("a.toml: line")
            && err.contains("unknown field `trails` (did you mean `trials`?)"),
        "{err}"
    );
    // A method parameter, in a file and on the command line.
    let em = chain("b", "", "[methods.params]\ngama = 0.9")
        .replace("method = \"random\"", "method = \"online-em\"");
    std::fs::write(d.join("b.toml"), em).unwrap();
    let err = stderr(&emrl(d, &["run", "b.toml", "--out", "o"]));
    assert!(
        err.contains("unknown field `gama` (did you mean `gamma`?)") && err.contains("b.toml"),
        "{err}"
    );
    assert!(!err.contains("in `gama`"), "the key is named twice: {err}");
    let err = stderr(&emrl(
        d,
        &[
            "train",
            "--env",
            "puddle-world",
            "--method",
            "online-em",
            "--param",
            "gama=1",
            "--episodes",
            "1",
            "--save",
            "x.json",
        ],
    ));
    assert!(err.contains("(did you mean `gamma`?)"), "{err}");
}

#[test]
fn a_params_table_on_random_says_it_takes_none() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("r.toml"),
        chain("r", "", "[methods.params]\nx = 1"),
    )
    .unwrap();
    let o = emrl(dir.path(), &["run", "r.toml", "--out", "o"]);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("r.toml")
            && err.contains("methods[0]")
            && err.contains("this table takes no keys: leave it out"),
        "{err}"
    );
    assert!(!err.contains("there are no fields"), "{err}");
}

#[test]
fn a_number_out_of_range_is_named_as_one() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = emrl(
        d,
        &[
            "rollout",
            "--env",
            "boyan-chain",
            "--set",
            "n=18446744073709551616",
            "--actions",
            "0",
        ],
    );
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("--set n=18446744073709551616: the number is out of range"),
        "{err}"
    );
    assert!(!err.contains("invalid type: string"), "{err}");
    let err = stderr(&emrl(
        d,
        &[
            "train",
            "--env",
            "boyan-chain",
            "--policy",
            "uniform-random",
            "--method",
            "lstd",
            "--param",
            "gamma=1e400",
            "--episodes",
            "1",
            "--save",
            "x.json",
        ],
    ));
    assert!(
        err.contains("--param gamma=1e400: the number is out of range"),
        "{err}"
    );
}

#[test]
fn a_huge_sigma0_is_named_by_its_value_not_as_inf() {
    let dir = tempfile::tempdir().unwrap();
    let o = emrl(
        dir.path(),
        &[
            "train",
            "--env",
            "puddle-world",
            "--method",
            "online-em",
            "--param",
            "sigma0=1e308",
            "--episodes",
            "1",
            "--save",
            "x.json",
        ],
    );
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("sigma0: found 1e308") && err.contains("finite"),
        "{err}"
    );
    assert!(!err.contains("found inf"), "{err}");
}

#[test]
fn report_of_a_missing_folder_names_the_folder() {
    let dir = tempfile::tempdir().unwrap();
    let o = emrl(dir.path(), &["report", "--out", "nonexist"]);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(err.contains("--out nonexist: no such folder"), "{err}");
    assert!(!err.contains("REPORT.md"), "{err}");
}

#[test]
fn a_failed_write_names_the_path_not_the_temporary_file() {
    let dir = tempfile::tempdir().unwrap();
    let o = emrl(
        dir.path(),
        &[
            "slurm",
            "fig3-eval-13",
            "--shards",
            "2",
            "--write",
            "nofolder/x.sh",
        ],
    );
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(err.contains("nofolder/x.sh"), "{err}");
    assert!(!err.contains(".tmp"), "{err}");
}

#[test]
fn rollout_says_when_actions_are_left_after_the_episode_ends() {
    let dir = tempfile::tempdir().unwrap();
    // The 13-state chain ends after at most 12 steps: 20 actions leave some unrun.
    let actions = vec!["0"; 20].join(",");
    let o = emrl(
        dir.path(),
        &[
            "rollout",
            "--env",
            "boyan-chain",
            "--seed",
            "1",
            "--actions",
            &actions,
        ],
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let lines = String::from_utf8_lossy(&o.stdout).lines().count();
    assert!(lines < 20, "{lines}");
    assert!(
        err.contains(&format!(
            "--actions: the episode terminated after action {lines} of 20; the {} action(s) after it were not run",
            20 - lines
        )),
        "{err}"
    );
    // All actions used: nothing said.
    let few = emrl(
        dir.path(),
        &[
            "rollout",
            "--env",
            "boyan-chain",
            "--seed",
            "1",
            "--actions",
            "0",
        ],
    );
    assert!(stderr(&few).is_empty(), "{}", stderr(&few));
}

/// A merge whose manifest is damaged said "every trial is rerun"; a merge runs none.
/// And a failed merge in `report` named the experiment twice.
#[test]
fn a_merge_says_what_it_does_and_names_the_experiment_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = emrl(
        d,
        &[
            "reproduce",
            "fig3-eval-13",
            "--quick",
            "--shard",
            "0/2",
            "--out",
            "o",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::write(d.join("o/fig3-eval-13/manifest.json"), "{").unwrap();
    let o = emrl(
        d,
        &[
            "reproduce",
            "fig3-eval-13",
            "--quick",
            "--merge",
            "--out",
            "o",
        ],
    );
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("manifest.json: not a manifest written by emrl")
            && err.contains("a merge runs no trials: rerun the shards, then merge"),
        "{err}"
    );
    assert!(!err.contains("every trial is rerun"), "{err}");
    let o = emrl(d, &["report", "--out", "o"]);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(err.contains("experiment fig3-eval-13:"), "{err}");
    assert!(
        !err.contains("fig3-eval-13: experiment fig3-eval-13"),
        "the id is said twice: {err}"
    );
}

/// A plot that cannot be written said `ImageError(IoError(Os { … }))`: now the path
/// and the system's reason. (A file size limit makes the write of the PNG fail.)
#[cfg(unix)]
#[test]
fn a_plot_that_cannot_be_written_is_one_plain_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = emrl(d, &["reproduce", "fig3-eval-13", "--quick", "--out", "o"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = Command::new("bash")
        .current_dir(d)
        .arg("-c")
        .arg(format!(
            "trap '' XFSZ; ulimit -f 8; exec '{}' report --out o",
            env!("CARGO_BIN_EXE_emrl")
        ))
        .output()
        .unwrap();
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("plot o/fig3-eval-13/curve.png: File too large"),
        "{err}"
    );
    for debug in ["Os {", "IoError", "ImageError", ".tmp"] {
        assert!(!err.contains(debug), "{debug:?} in: {err}");
    }
}

/// #26 item 9: a file of one's own with a shipped experiment's id was listed in
/// REPORT.md as that experiment's result. It is run (the evidence files reuse the
/// figures' ids for their seeds), but the report and the run's summary line say
/// plainly that it is not the shipped experiment, naming the file.
#[test]
fn a_file_posing_as_a_shipped_experiment_is_marked_in_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let shipped = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/fig3-eval-13.toml"),
    )
    .unwrap();
    assert!(shipped.contains("seed = 3\n"));
    std::fs::create_dir(d.join("mine")).unwrap();
    std::fs::write(
        d.join("mine/x.toml"),
        shipped.replace("seed = 3\n", "seed = 4\n"),
    )
    .unwrap();
    let o = emrl(d, &["run", "mine/x.toml", "--quick", "--out", "o"]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let mark = "fig3-eval-13 (from mine/x.toml — not the shipped experiment fig3-eval-13: settings differ)";
    assert!(err.contains(mark), "{err}");
    let o = emrl(d, &["report", "--out", "o"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = std::fs::read_to_string(d.join("o/REPORT.md")).unwrap();
    assert!(
        report.contains("| [fig3-eval-13](#fig3-eval-13) (from mine/x.toml — not the shipped experiment fig3-eval-13: settings differ) |"),
        "{report}"
    );
    assert!(
        report.contains(
            "**Not the shipped experiment fig3-eval-13.** This result comes from mine/x.toml"
        ),
        "{report}"
    );
    let summary = std::fs::read_to_string(d.join("o/fig3-eval-13/summary.json")).unwrap();
    assert!(
        summary.contains("\"not_shipped_from\": \"mine/x.toml\""),
        "{summary}"
    );

    // The shipped file itself, copied elsewhere and run by path, is the shipped
    // experiment: no mark.
    std::fs::write(d.join("mine/same.toml"), &shipped).unwrap();
    let o = emrl(d, &["run", "mine/same.toml", "--quick", "--out", "o2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("not the shipped"), "{}", stderr(&o));
    let o = emrl(d, &["report", "--out", "o2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = std::fs::read_to_string(d.join("o2/REPORT.md")).unwrap();
    assert!(!report.contains("not the shipped"), "{report}");
}
