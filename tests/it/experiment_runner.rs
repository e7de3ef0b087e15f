//! The runner on a small environment of the test's own: results do not depend on
//! the thread count, files have one row per (method, trial, episode), plots are valid.

use emrl::env::{Bounds, EnvError, Environment, Outcome};
use emrl::experiment::runner::{MapRaster, Setup, ValueReference};
use emrl::experiment::{registry, results, run_experiment, ExperimentSpec, RunOptions, Summary};
use emrl::seed::{rng_from_seed, Rng};
use rand::Rng as _;

/// A 2-d walk on [0, 4]²: 4 compass actions of length 1 with a random slip; the goal
/// is x ≥ 3, y ≥ 3; the cell [1, 2) × [1, 2) is an obstacle (set_state refuses it).
struct Walk {
    s: Vec<f64>,
    rng: Rng,
    bounds: Bounds,
    done: bool,
}

impl Walk {
    fn new() -> Self {
        Walk {
            s: vec![0.0, 0.0],
            rng: rng_from_seed(0),
            bounds: Bounds::new(vec![0.0, 0.0], vec![4.0, 4.0]),
            done: true,
        }
    }
}

impl Environment for Walk {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(s) = seed {
            self.rng = rng_from_seed(s);
        }
        self.s = vec![self.rng.gen_range(0.0..1.0), self.rng.gen_range(0.0..1.0)];
        self.done = false;
        self.s.clone()
    }
    fn step(&mut self, a: usize) -> Result<Outcome, EnvError> {
        if self.done {
            return Err(EnvError::NeedsReset);
        }
        let d = match a {
            0 => [1.0, 0.0],
            1 => [0.0, 1.0],
            2 => [-1.0, 0.0],
            3 => [0.0, -1.0],
            _ => {
                return Err(EnvError::InvalidAction {
                    action: a,
                    num_actions: 4,
                })
            }
        };
        let slip = self.rng.gen_range(-0.1..0.1);
        self.s[0] = (self.s[0] + d[0] + slip).clamp(0.0, 4.0);
        self.s[1] = (self.s[1] + d[1] - slip).clamp(0.0, 4.0);
        let terminated = self.s[0] >= 3.0 && self.s[1] >= 3.0;
        self.done = terminated;
        Ok(Outcome {
            observation: self.s.clone(),
            reward: if terminated { 0.0 } else { -1.0 },
            terminated,
            truncated: false,
            success: terminated,
        })
    }
    fn num_actions(&self) -> usize {
        4
    }
    fn bounds(&self) -> &Bounds {
        &self.bounds
    }
    fn time_limit(&self) -> Option<usize> {
        Some(50)
    }
    fn state(&self) -> &[f64] {
        &self.s
    }
    fn set_state(&mut self, s: &[f64]) -> Result<(), EnvError> {
        if !self.bounds.contains(s) || (1.0..2.0).contains(&s[0]) && (1.0..2.0).contains(&s[1]) {
            return Err(EnvError::InvalidState {
                state: s.to_vec(),
                reason: "obstacle".into(),
            });
        }
        self.s = s.to_vec();
        Ok(())
    }
    fn name(&self) -> &str {
        "walk"
    }
}

const FILE: &str = r#"
id = "walk"
title = "random walk"
claim = "a beats b"
trials = 4
episodes = 6
seed = 9
[measure]
kind = "return"
window = 3
[domain]
env = "walk"
[[methods]]
method = "random"
label = "a"
[[methods]]
method = "random"
label = "b"
[check]
better = "a"
than = "b"
[policy_map]
grid = [4, 4]
"#;

fn setup() -> Setup {
    Setup {
        make_env: Box::new(|_| Ok(Box::new(Walk::new()) as Box<dyn Environment>)),
        make_agent: registry::agent_factory(),
        reference: Some(ValueReference {
            states: vec![vec![0.5, 0.5]],
            values: vec![-2.0],
        }),
        directions: Some(vec![
            Some([1.0, 0.0]),
            Some([0.0, 1.0]),
            Some([-1.0, 0.0]),
            Some([0.0, -1.0]),
        ]),
        map: Some(MapRaster {
            bounds: Bounds::new(vec![0.0, 0.0], vec![4.0, 4.0]),
            blocked: vec![vec![false; 4]; 4],
            target: Some([3.0, 3.0, 4.0, 4.0]),
        }),
        inputs: Default::default(),
    }
}

fn without_wall(text: &str) -> Vec<String> {
    text.lines()
        .map(|l| {
            l.rsplit_once(',')
                .map(|(a, _)| a.to_string())
                .unwrap_or_default()
        })
        .collect()
}

#[test]
fn results_do_not_depend_on_jobs_and_files_are_complete() {
    let spec = ExperimentSpec::parse("walk.toml", FILE).unwrap();
    let s = setup();
    let d1 = tempfile::tempdir().unwrap();
    let d2 = tempfile::tempdir().unwrap();
    let o1 = RunOptions {
        jobs: Some(1),
        out: d1.path().to_path_buf(),
        ..RunOptions::default()
    };
    let o2 = RunOptions {
        jobs: Some(2),
        out: d2.path().to_path_buf(),
        ..RunOptions::default()
    };
    run_experiment(&spec, &s, &o1).unwrap();
    run_experiment(&spec, &s, &o2).unwrap();
    let e1 = std::fs::read_to_string(d1.path().join("walk/episodes.csv")).unwrap();
    let e2 = std::fs::read_to_string(d2.path().join("walk/episodes.csv")).unwrap();
    assert_eq!(without_wall(&e1), without_wall(&e2));
    assert_eq!(
        std::fs::read(d1.path().join("walk/policy-a.csv")).unwrap(),
        std::fs::read(d2.path().join("walk/policy-a.csv")).unwrap()
    );

    // One row per (method, trial, episode), sorted.
    let recs = results::read_records(&d1.path().join("walk/episodes.csv")).unwrap();
    assert_eq!(recs.len(), 2 * 4 * 6);
    let keys: Vec<(String, usize, usize)> = recs
        .iter()
        .map(|r| (r.method.clone(), r.trial, r.episode))
        .collect();
    let mut want = Vec::new();
    for m in ["a", "b"] {
        for t in 0..4 {
            for e in 1..=6 {
                want.push((m.to_string(), t, e));
            }
        }
    }
    assert_eq!(keys, want);
    // Random agents give Q = 0, so the RMSE against V = -2 at one state is exactly 2.
    assert!(recs.iter().all(|r| r.rmse == Some(2.0)));
    // Common random numbers: labels a and b (the same method and parameters) meet the
    // same trial streams, so their records agree trial by trial.
    assert_eq!(
        recs[..24].iter().map(|r| r.ret).collect::<Vec<_>>(),
        recs[24..].iter().map(|r| r.ret).collect::<Vec<_>>()
    );
    // Returns are -(steps - 1) when the goal is reached, -steps at the time limit.
    for r in &recs {
        let want = if r.terminated {
            -(r.steps as f64 - 1.0)
        } else {
            -(r.steps as f64)
        };
        assert_eq!(r.ret, want);
        assert!(r.terminated || r.steps == 50);
    }

    // The summary's final mean is the mean over trials of the last 3 episodes' mean return.
    let sm = Summary::read(&d1.path().join("walk/summary.json")).unwrap();
    assert_eq!((sm.trials, sm.episodes, sm.seed), (4, 6, 9));
    let want_final: f64 = (0..4)
        .map(|t| {
            recs.iter()
                .filter(|r| r.method == "a" && r.trial == t && r.episode > 3)
                .map(|r| r.ret)
                .sum::<f64>()
                / 3.0
        })
        .sum::<f64>()
        / 4.0;
    assert!((sm.methods["a"].final_mean - want_final).abs() < 1e-9);
    assert!(sm.methods["a"].final_ci95.is_some());
    assert!(sm.check.is_some());
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(d1.path().join("walk/summary.json")).unwrap(),
    )
    .unwrap();
    for k in [
        "experiment",
        "measure",
        "trials",
        "episodes",
        "seed",
        "version",
        "methods",
    ] {
        assert!(json.get(k).is_some(), "summary.json lacks {k}");
    }
    assert!(json["methods"]["a"]["final_ci95"].is_array());

    // The policy grid marks the obstacle cell as not free and draws arrows elsewhere.
    let pol = emrl::experiment::runner::read_policy(&d1.path().join("walk/policy-a.csv")).unwrap();
    assert_eq!(pol.len(), 16);
    let blocked: Vec<_> = pol.iter().filter(|p| p.action.is_none()).collect();
    assert_eq!(blocked.len(), 1);
    assert_eq!((blocked[0].x, blocked[0].y), (1.5, 1.5));
    assert!(
        pol.iter()
            .filter(|p| p.action.is_some())
            .all(|p| p.dx == Some(1.0) && p.dy == Some(0.0)),
        "Q = 0 gives action 0 everywhere"
    );

    // Plots from the files.
    #[cfg(all(feature = "cli", feature = "png"))]
    check_plots(&d1.path().join("walk"));
}

/// The plots of an experiment's folder are written and valid (PNG and SVG).
#[cfg(all(feature = "cli", feature = "png"))]
fn check_plots(dir: &std::path::Path) {
    let written = emrl::plot::plot_results(dir).unwrap();
    if let Ok(k) = std::env::var("EMRL_KEEP_PLOTS") {
        for p in &written {
            std::fs::copy(p, std::path::Path::new(&k).join(p.file_name().unwrap())).unwrap();
        }
    }
    assert_eq!(written.len(), 6);
    for p in written {
        let bytes = std::fs::read(&p).unwrap();
        if p.extension().unwrap() == "png" {
            image::load_from_memory(&bytes).unwrap();
        } else {
            let t = String::from_utf8(bytes).unwrap();
            assert!(t.starts_with("<svg") && t.trim_end().ends_with("</svg>"));
        }
    }
}

#[test]
fn per_trial_files_are_written_and_scale_overrides_apply() {
    let spec = ExperimentSpec::parse("walk.toml", FILE).unwrap();
    let d = tempfile::tempdir().unwrap();
    let o = RunOptions {
        trials: Some(2),
        episodes: Some(3),
        seed: Some(1),
        out: d.path().to_path_buf(),
        ..RunOptions::default()
    };
    let out = run_experiment(&spec, &setup(), &o).unwrap();
    assert_eq!(
        (out.summary.trials, out.summary.episodes, out.summary.seed),
        (2, 3, 1)
    );
    for f in ["a/0.csv", "a/1.csv", "b/0.csv", "b/1.csv"] {
        assert_eq!(
            results::read_records(&d.path().join("walk/trials").join(f))
                .unwrap()
                .len(),
            3
        );
    }
    // No temporary file is left behind.
    for l in ["a", "b"] {
        let names: Vec<String> = std::fs::read_dir(d.path().join("walk/trials").join(l))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
    }
}
