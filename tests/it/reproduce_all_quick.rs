//! `emrl reproduce all --quick` (at an even smaller scale): every shipped
//! experiment runs, writes its files, and the report covers them all.

use std::process::Command;

#[test]
fn reproduce_all_quick_writes_every_experiment_and_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    let r = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args([
            "reproduce",
            "all",
            "--quick",
            "--episodes",
            "2",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{stderr}");
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(report.contains("--quick smoke scale"));
    for id in emrl::experiment::spec::all_ids() {
        let d = out.join(id);
        let spec = emrl::experiment::spec::shipped_spec(id).unwrap();
        let (trials, episodes) = spec.scale(true, None, Some(2));
        let recs = emrl::experiment::results::read_records(&d.join("episodes.csv")).unwrap();
        assert_eq!(recs.len(), spec.methods.len() * trials * episodes, "{id}");
        let summary = emrl::experiment::Summary::read(&d.join("summary.json")).unwrap();
        assert_eq!(summary.methods.len(), spec.methods.len(), "{id}");
        assert!(
            summary.methods.values().all(|m| m.final_mean.is_finite()),
            "{id}"
        );
        image::load_from_memory(&std::fs::read(d.join("curve.png")).unwrap()).unwrap();
        assert!(std::fs::read_to_string(d.join("curve.svg"))
            .unwrap()
            .starts_with("<svg"));
        assert!(report.contains(&format!("## {id}")), "report lacks {id}");
        assert!(
            stderr.contains(&format!("{id}: {trials} trials x {episodes} episodes")),
            "{stderr}"
        );
        if spec.policy_map.is_some() {
            for m in &spec.methods {
                let l = m.label();
                let pts = emrl::experiment::runner::read_policy(&d.join(format!("policy-{l}.csv")))
                    .unwrap();
                assert_eq!(pts.len(), 20 * 15);
                assert!(
                    pts.iter().any(|p| p.action.is_none())
                        && pts.iter().any(|p| p.action.is_some()),
                    "{id}: obstacles and free cells"
                );
                image::load_from_memory(&std::fs::read(d.join(format!("policy-{l}.png"))).unwrap())
                    .unwrap();
                assert!(report.contains(&format!("{id}/policy-{l}.png")));
            }
            assert!(d.join("map.csv").exists());
        }
    }
    // `emrl report` rebuilds the report from the summaries alone.
    std::fs::remove_file(out.join("REPORT.md")).unwrap();
    std::fs::remove_dir_all(out.join("fig5-s2")).unwrap();
    let r = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args(["report", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rebuilt = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(
        rebuilt.contains("## fig4-puddle") && rebuilt.contains("| fig5-s2 | — | not run yet |"),
        "{rebuilt}"
    );
}
