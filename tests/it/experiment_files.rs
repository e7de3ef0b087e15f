//! The shipped experiment files parse, and their domains and the methods built
//! into this version validate.

use emrl::experiment::spec::{all_ids, shipped_ids, shipped_spec};

#[test]
fn every_shipped_file_parses_with_its_id_and_paper_scale() {
    let ids = all_ids();
    for id in [
        "fig3-eval-13",
        "fig3-control-13",
        "fig3-eval-98",
        "fig3-control-98",
        "fig4-puddle",
        "fig4-mountain-car",
        "fig5-s1",
        "fig5-s2",
        "fig6-s1",
        "fig7-s2",
    ] {
        assert!(ids.contains(&id), "{id} is not shipped");
        let s = shipped_spec(id).unwrap();
        assert_eq!(s.id, id);
        if s.policy_map.is_none() {
            assert_eq!(s.trials, 30, "{id}: the paper averages 30 trials");
        }
        assert!(!s.claim.is_empty(), "{id}: no claim");
        assert!(s.quick.is_some(), "{id}: no [quick] scale");
    }
    for id in shipped_ids() {
        let s = shipped_spec(id).unwrap();
        let setup = emrl::experiment::registry::validate(&s, &format!("experiments/{id}.toml"));
        assert!(setup.is_ok(), "{id}: {}", setup.err().unwrap());
    }
}

#[test]
fn robot_experiments_run_500_episodes_and_record_policies() {
    for id in ["fig5-s1", "fig5-s2", "fig6-s1", "fig7-s2"] {
        assert_eq!(shipped_spec(id).unwrap().episodes, 500);
    }
    assert!(shipped_spec("fig6-s1").unwrap().policy_map.is_some());
    assert!(shipped_spec("fig7-s2").unwrap().policy_map.is_some());
}

#[test]
fn every_control_figure_runs_sarsa_lambda_then_cluster_rmax_and_mountain_car_tiles_end_at_the_goal()
{
    for id in [
        "fig3-control-13",
        "fig3-control-98",
        "fig4-puddle",
        "fig4-mountain-car",
        "fig5-s1",
        "fig5-s2",
        "fig6-s1",
        "fig7-s2",
        "validate-sarsa-mountain-car",
    ] {
        let s = shipped_spec(id).unwrap();
        // Methods are appended, never inserted: the rows before keep their trial seeds
        // (Sarsa(λ) after the paper's methods, then the planner of issue #25).
        let at = s
            .methods
            .iter()
            .position(|m| m.method == "sarsa-lambda")
            .unwrap_or_else(|| panic!("{id}: no sarsa-lambda"));
        let after: Vec<&str> = s.methods[at + 1..].iter().map(|m| m.label()).collect();
        let expected: &[&str] = if id.starts_with("validate") {
            &[]
        } else {
            &["cluster-rmax"]
        };
        assert_eq!(after, expected, "{id}");
        let m = &s.methods[at];
        let p: emrl::agent::SarsaLambdaParams =
            toml::Value::Table(m.params.clone()).try_into().unwrap();
        assert_eq!((p.alpha, p.lambda, p.gamma), (0.5, 0.9, 1.0), "{id}");
        if id.contains("mountain-car") {
            assert_eq!((p.tiles.tilings, p.tiles.tiles.clone()), (8, vec![8, 8]));
            assert_eq!(p.tiles.low, Some(vec![-1.2, -0.07]), "{id}");
            assert_eq!(p.tiles.high, Some(vec![0.5, 0.07]), "{id}");
        }
        if let Some(c) = &s.check {
            assert_ne!(c.than, m.label(), "{id}: the claim checks stay the paper's");
        }
    }
}

/// The runnable files of `evidence/` parse and build every method, as the
/// shipped experiments do (an online-EM key a file's solver or readout does not
/// read would be refused here).
#[test]
fn every_evidence_file_parses_and_builds_its_methods() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("evidence");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() > 40, "{} evidence files", files.len());
    for f in files {
        let name = f.to_str().unwrap();
        let spec = emrl::experiment::spec::ExperimentSpec::parse(
            name,
            &std::fs::read_to_string(&f).unwrap(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let setup = emrl::experiment::registry::validate(&spec, name);
        assert!(setup.is_ok(), "{name}: {}", setup.err().unwrap());
    }
}
