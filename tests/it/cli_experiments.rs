//! `emrl run` and `emrl reproduce` through the binary: files written, thread-count
//! independence, and clear errors.

use std::path::Path;
use std::process::Command;

const USER_FILE: &str = r#"
id = "my-chain"
title = "LSTD vs random on a 13-state chain"
claim = "LSTD is closer to the true V than V = 0"
trials = 3
episodes = 8
seed = 11
policy = "uniform-random"
[measure]
kind = "rmse"
[domain]
env = "boyan-chain"
n = 13
[check]
better = "lstd"
than = "random"
[[methods]]
method = "lstd"
[methods.params.rbf]
centres = [[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0]]
width = 1.0
[[methods]]
method = "random"
"#;

fn emrl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args(args)
        .output()
        .unwrap()
}

fn without_wall(text: &str) -> Vec<String> {
    text.lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

fn check_png_svg(stem: &Path) {
    let png = std::fs::read(stem.with_extension("png")).unwrap();
    image::load_from_memory(&png).unwrap();
    let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
}

#[test]
fn run_writes_results_independent_of_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("my.toml");
    std::fs::write(&file, USER_FILE).unwrap();
    let (o1, o2) = (dir.path().join("j1"), dir.path().join("j2"));
    for (out, jobs) in [(&o1, "1"), (&o2, "2")] {
        let r = emrl(&[
            "run",
            file.to_str().unwrap(),
            "--jobs",
            jobs,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(
            err.contains("my-chain: 3 trials x 8 episodes") && err.contains("claim holds"),
            "{err}"
        );
    }
    let e1 = std::fs::read_to_string(o1.join("my-chain/episodes.csv")).unwrap();
    let e2 = std::fs::read_to_string(o2.join("my-chain/episodes.csv")).unwrap();
    assert_eq!(without_wall(&e1), without_wall(&e2));
    assert_eq!(e1.lines().count(), 1 + 2 * 3 * 8);
    assert_eq!(
        e1.lines().next().unwrap(),
        "method,trial,episode,return,steps,terminated,basis_size,rmse,value_p10,value_p90,unknown_share,wall_s"
    );
    // LSTD's basis is the 13 RBFs; every row has an RMSE.
    assert!(e1
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("lstd,"))
        .all(|l| l.split(',').nth(6) == Some("13")));
    assert!(e1
        .lines()
        .skip(1)
        .all(|l| !l.split(',').nth(7).unwrap().is_empty()));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(o1.join("my-chain/summary.json")).unwrap())
            .unwrap();
    // V ≡ 0 against V(s) = −2(s−1): RMSE = 2·sqrt(mean of (s−1)²) = 2·sqrt(50).
    assert!(
        (s["methods"]["random"]["final_mean"].as_f64().unwrap() - 2.0 * 50f64.sqrt()).abs() < 1e-9
    );
    assert_eq!(s["check"]["verdict"], "holds");
    check_png_svg(&o1.join("my-chain/curve"));
}

#[test]
fn errors_name_the_file_and_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.toml");
    std::fs::write(&file, USER_FILE.replace("n = 13", "n = 13\nnoise = 1")).unwrap();
    let r = emrl(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("bad.toml") && err.contains("noise"), "{err}");
    std::fs::write(&file, USER_FILE.replace("width = 1.0", "widht = 1.0")).unwrap();
    let err = String::from_utf8_lossy(&emrl(&["run", file.to_str().unwrap()]).stderr).to_string();
    assert!(err.contains("bad.toml") && err.contains("widht"), "{err}");
    let err = String::from_utf8_lossy(&emrl(&["reproduce", "fig4-pudle"]).stderr).to_string();
    assert!(err.contains("did you mean 'fig4-puddle'"), "{err}");
}

/// #26 item 7: one trial gives no confidence interval, so no verdict: `reproduce
/// fig3-control-13 --trials 1` printed "claim holds" and summary.json said "holds" while
/// REPORT.md said "n/a (one trial)". Now it is "not resolved" on stderr, in summary.json
/// and in REPORT.md.
#[test]
fn a_check_on_one_trial_is_not_resolved_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    // A user file whose check holds clearly with 3 trials; and a shipped one, for REPORT.md.
    let file = dir.path().join("my.toml");
    std::fs::write(&file, USER_FILE).unwrap();
    let runs: [&[&str]; 2] = [
        &["run", file.to_str().unwrap(), "--trials", "1", "--out", o],
        &[
            "reproduce",
            "fig3-eval-13",
            "--trials",
            "1",
            "--episodes",
            "5",
            "--out",
            o,
        ],
    ];
    for args in runs {
        let r = emrl(args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(r.status.success(), "{err}");
        assert!(err.contains("; claim not resolved"), "{err}");
    }
    for id in ["my-chain", "fig3-eval-13"] {
        let s: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(id).join("summary.json")).unwrap(),
        )
        .unwrap();
        let c = &s["check"];
        assert_eq!(c["verdict"], "not-resolved", "{id}: {c}");
        assert_eq!(c["other"][1], "not-resolved", "{id}: {c}");
        assert!(
            c["explanation"]
                .as_str()
                .unwrap()
                .contains("fewer than 2 trials"),
            "{id}: {c}"
        );
    }
    let r = emrl(&["report", "--out", o]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    let row = report
        .lines()
        .find(|l| l.starts_with("| [fig3-eval-13]"))
        .unwrap();
    assert!(
        row.contains("| not resolved (mean over episodes) (final: not resolved) |"),
        "{row}"
    );
    let section = report.split("## fig3-eval-13").nth(1).unwrap();
    assert!(
        section.contains("— **not resolved** in this run"),
        "{section}"
    );
}
