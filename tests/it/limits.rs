//! Sizes beyond the documented limits and a policy map on a 1-D domain are
//! refused at load time with the file, field, value and limit named, instead of a
//! panic or an allocation abort (issue 16, item 5).

use std::process::Command;

const CHAIN: &str = r#"
id = "lim-chain"
title = "t"
trials = 2
episodes = 2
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

const PUDDLE_LSPI: &str = r#"
id = "lim-puddle"
title = "t"
trials = 1
episodes = 1
seed = 1
[measure]
kind = "return"
window = 2
[domain]
env = "puddle-world"
[[methods]]
method = "online-lspi"
[methods.params.rbf]
counts = [200]
"#;

/// Runs `emrl run FILE extra…` on `text`; returns (success, stderr, whether the out folder exists).
fn run(text: &str, extra: &[&str]) -> (bool, String, bool) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.path().join("out");
    let mut args = vec![
        "run",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args(&args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!err.contains("panicked"), "{err}");
    assert!(!err.contains("memory allocation"), "{err}");
    (o.status.success(), err, out.exists())
}

fn refused(text: &str, extra: &[&str], wants: &[&str]) {
    let (ok, err, wrote) = run(text, extra);
    assert!(!ok, "accepted: {err}");
    for w in wants {
        assert!(err.contains(w), "missing {w:?} in: {err}");
    }
    assert!(err.contains("e.toml"), "the file is not named: {err}");
    assert!(!wrote, "the refused run wrote results");
}

#[test]
fn a_policy_map_on_a_1d_domain_is_refused_before_training() {
    refused(
        &format!("{CHAIN}[policy_map]\ngrid = [5, 5]\n"),
        &[],
        &["policy_map", "2 or more", "has 1"],
    );
}

#[test]
fn an_rbf_grid_too_large_for_dense_matrices_is_refused() {
    refused(
        PUDDLE_LSPI,
        &[],
        &["rbf.counts", "160000 features", "at most 4096"],
    );
    // 20^8 kernels would overflow any allocation: refused by the kernel limit.
    let eight = PUDDLE_LSPI.replace("counts = [200]", "counts = [100000000]");
    refused(&eight, &[], &["counts", "at most 100000 kernels"]);
}

#[test]
fn trials_episodes_and_policy_grids_beyond_the_limits_are_refused() {
    refused(
        &CHAIN.replace("trials = 2", "trials = 100000000"),
        &[],
        &["`trials`", "found 100000000", "allowed 1..=100000"],
    );
    refused(
        CHAIN,
        &["--episodes", "1000000000"],
        &["`--episodes`", "found 1000000000", "allowed 1..=10000000"],
    );
    refused(
        CHAIN,
        &["--trials", "10000", "--episodes", "10000"],
        &["`--trials x --episodes`", "at most 10000000"],
    );
    refused(
        &format!(
            "{}[policy_map]\ngrid = [100000, 100000]\n",
            PUDDLE_LSPI.replace("counts = [200]", "counts = [4]")
        ),
        &[],
        &["policy_map.grid", "found [100000, 100000]", "2..=500"],
    );
}

/// Found by the `experiments` fuzz target: a huge chain and a huge Woodbury rank
/// aborted with an allocation failure; a wrong type gave a two-line message.
#[test]
fn fuzz_found_sizes_and_messages_are_refused_in_one_line() {
    refused(
        &CHAIN.replace("n = 13", "n = 100000000000"),
        &[],
        &["n", "at most 1000000 states"],
    );
    refused(
        &PUDDLE_LSPI
            .replace("counts = [200]", "counts = [4]")
            .replace(
                "[methods.params.rbf]",
                "[methods.params]\nrefresh_rank = 1000000000\n[methods.params.rbf]",
            ),
        &[],
        &["refresh_rank", "at most 4096"],
    );
    let (ok, err, _) = run(&PUDDLE_LSPI.replace("counts = [200]", "counts = 7"), &[]);
    assert!(!ok);
    let line = err
        .lines()
        .find(|l| l.contains("invalid type"))
        .unwrap_or("");
    assert!(
        line.contains("counts"),
        "the key is not on the error's line: {err}"
    );
}

/// Runs the binary with `args`; returns (success, stderr) and fails on a panic or an abort.
fn emrl(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!err.contains("panicked"), "{err}");
    assert!(!err.contains("memory allocation"), "{err}");
    assert!(
        o.status.success() || o.status.code() == Some(2),
        "killed or aborted ({:?}): {err}",
        o.status
    );
    (o.status.success(), err)
}

/// Issue 26, item 4: `train` and `evaluate --episodes` beyond the experiment files'
/// limit were a capacity-overflow panic, a 34 GB allocation abort and unbounded growth.
#[test]
fn train_and_evaluate_episodes_beyond_the_limit_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let save = dir.path().join("agent.json");
    for n in ["18446744073709551615", "4294967296", "10000001"] {
        let (ok, err) = emrl(&[
            "train",
            "--env",
            "boyan-chain",
            "--method",
            "lstd",
            "--policy",
            "uniform-random",
            "--episodes",
            n,
            "--save",
            save.to_str().unwrap(),
        ]);
        assert!(!ok, "accepted: {err}");
        assert!(
            err.contains(&format!("--episodes: found {n}, allowed 1..=10000000")),
            "{err}"
        );
        assert!(!save.exists());
        let (ok, err) = emrl(&["evaluate", "--agent", "no-such.json", "--episodes", n]);
        assert!(!ok, "accepted: {err}");
        assert!(
            err.contains(&format!("--episodes: found {n}, allowed 1..=10000000")),
            "{err}"
        );
    }
}

/// Issue 26, item 4: `emrl slurm` wrote a script for `--trials 18446744073709551615`;
/// it checks the limits of the runs it schedules, and `--cpus`.
#[test]
fn slurm_checks_the_limits_of_the_runs_it_schedules() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, CHAIN).unwrap();
    let script = dir.path().join("s.sh");
    let cases: &[(&[&str], &str)] = &[
        (
            &["--trials", "18446744073709551615"],
            "`--trials`: found 18446744073709551615, allowed 1..=100000",
        ),
        (
            &["--episodes", "4294967296"],
            "`--episodes`: found 4294967296, allowed 1..=10000000",
        ),
        (
            &["--trials", "10000", "--episodes", "10000"],
            "`--trials x --episodes`",
        ),
        (
            &["--cpus", "100000"],
            "--cpus: found 100000, allowed 1..=256",
        ),
    ];
    for target in [file.to_str().unwrap(), "fig3-eval-13", "all"] {
        for (extra, want) in cases {
            let mut args = vec![
                "slurm",
                target,
                "--shards",
                "2",
                "--write",
                script.to_str().unwrap(),
            ];
            args.extend_from_slice(extra);
            let (ok, err) = emrl(&args);
            assert!(!ok, "{target} {extra:?}: accepted: {err}");
            assert!(
                err.contains(want),
                "{target} {extra:?}: missing {want:?} in: {err}"
            );
            assert!(!script.exists(), "{target} {extra:?}: a script was written");
        }
    }
    // `reproduce all` refuses before it runs (or reports) any experiment.
    let out = dir.path().join("out");
    let (ok, err) = emrl(&[
        "reproduce",
        "all",
        "--trials",
        "18446744073709551615",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        !ok && err.contains("`--trials`: found 18446744073709551615"),
        "{err}"
    );
    assert!(!out.exists(), "reproduce all wrote results");
    // Within the limits, the script is written.
    let (ok, err) = emrl(&[
        "slurm",
        file.to_str().unwrap(),
        "--shards",
        "2",
        "--trials",
        "3",
        "--write",
        script.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(script.exists());
}

/// #26 item 11: a 300-character id or label failed with "File name too long" only after
/// run.json was written; it is refused when the file is loaded, naming the field.
#[test]
fn ids_and_labels_too_long_for_a_file_name_are_refused_at_load() {
    let long = "x".repeat(300);
    refused(
        &CHAIN.replace("id = \"lim-chain\"", &format!("id = \"{long}\"")),
        &[],
        &["field `id`", "found 300 characters", "at most 100"],
    );
    refused(
        &CHAIN.replace(
            "method = \"random\"",
            &format!("method = \"random\"\nlabel = \"{long}\""),
        ),
        &[],
        &[
            "field `methods[0].label`",
            "found 300 characters",
            "at most 100",
        ],
    );
    // 100 characters are fine.
    let (ok, err, _) = run(
        &CHAIN.replace(
            "method = \"random\"",
            &format!("method = \"random\"\nlabel = \"{}\"", "y".repeat(100)),
        ),
        &[],
    );
    assert!(ok, "{err}");
}

/// #26 item 10: `grid = [5, 5, 999999]` was read as `[5, 5]`; a list of any length
/// but 2 is refused.
#[test]
fn a_policy_map_grid_of_three_values_is_refused() {
    let puddle = PUDDLE_LSPI.replace("counts = [200]", "counts = [4]");
    for grid in ["[5, 5, 999999]", "[5]", "[]"] {
        refused(
            &format!("{puddle}[policy_map]\ngrid = {grid}\n"),
            &[],
            &["policy_map", "grid", "exactly 2 values"],
        );
    }
}
