//! Saved agents (issue 16, items 7 and 8): `train --save` is checked before
//! training, and loading checks a saved agent's meaning, not only its shape.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn emrl(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Runs emrl and fails the test if it is still running after 10 s (it is training).
fn emrl_fails_fast(args: &[&str]) -> String {
    let mut child = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(10) {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!("emrl {args:?} still running after 10 s: it trains before checking --save");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = child.wait_with_output().unwrap();
    assert!(!o.status.success());
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Training that would take minutes: a failure within seconds shows it came first.
const LONG: [&str; 6] = [
    "train",
    "--env",
    "puddle-world",
    "--method",
    "online-em",
    "--episodes=100000",
];

#[test]
fn train_save_to_a_folder_or_an_unwritable_place_fails_before_training() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let mut args = LONG.to_vec();
    args.extend(["--save", d]);
    let err = emrl_fails_fast(&args);
    assert!(err.contains("is a folder") && err.contains(d), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);

    // A place no one can create files in, even root (procfs).
    #[cfg(target_os = "linux")]
    {
        let mut args = LONG.to_vec();
        args.extend(["--save", "/proc/emrl-agent.json"]);
        let err = emrl_fails_fast(&args);
        assert!(err.contains("cannot write in /proc"), "{err}");
    }
}

/// Trains a tiny agent with the CLI and returns its JSON.
fn train(dir: &std::path::Path, args: &[&str]) -> serde_json::Value {
    let path = dir.join("agent.json");
    let mut a = vec!["train"];
    a.extend_from_slice(args);
    a.extend(["--episodes", "2", "--save", path.to_str().unwrap()]);
    let (ok, err) = emrl(&a);
    assert!(ok, "{err}");
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// Loads `json` as a saved agent, through the library and through `emrl evaluate`;
/// both must refuse it with every one of `wants` in the message.
fn refused(dir: &std::path::Path, json: &serde_json::Value, wants: &[&str]) {
    let text = serde_json::to_string(json).unwrap();
    let e = emrl::agent::saved::SavedAgent::from_json("bad.json", &text)
        .err()
        .unwrap_or_else(|| panic!("accepted; wanted {wants:?}"))
        .to_string();
    for w in wants {
        assert!(e.contains(w), "missing {w:?} in: {e}");
    }
    let path = dir.join("bad.json");
    std::fs::write(&path, &text).unwrap();
    let (ok, err) = emrl(&[
        "evaluate",
        "--agent",
        path.to_str().unwrap(),
        "--episodes",
        "1",
    ]);
    assert!(!ok, "evaluate accepted it: {err}");
    assert!(err.contains(wants[0]), "{err}");
}

#[test]
fn a_saved_mixture_must_mean_a_mixture() {
    let dir = tempfile::tempdir().unwrap();
    let good = train(
        dir.path(),
        &["--env", "puddle-world", "--method", "online-em"],
    );
    let text = serde_json::to_string(&good).unwrap();
    emrl::agent::saved::SavedAgent::from_json("good.json", &text).unwrap();
    let (ok, err) = emrl(&[
        "evaluate",
        "--agent",
        dir.path().join("agent.json").to_str().unwrap(),
        "--episodes",
        "1",
    ]);
    assert!(ok, "{err}");

    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut j = good.clone();
        f(&mut j["state"]["mixture"]);
        j
    };
    let negated = edit(&|m| {
        for v in m["sigma"].as_array_mut().unwrap() {
            *v = serde_json::json!(-v.as_f64().unwrap());
        }
    });
    refused(dir.path(), &negated, &["sigma", "not positive definite"]);
    let negative_pi = edit(&|m| {
        let p = m["pi"].as_array_mut().unwrap();
        p[0] = serde_json::json!(-p[0].as_f64().unwrap());
    });
    refused(dir.path(), &negative_pi, &["pi", "sum to 1"]);
    let scaled_pi = edit(&|m| {
        for v in m["pi"].as_array_mut().unwrap() {
            *v = serde_json::json!(2.0 * v.as_f64().unwrap());
        }
    });
    refused(dir.path(), &scaled_pi, &["pi", "summing to 2.000000000"]);
    let other_chol = edit(&|m| {
        let c = m["chol"].as_array_mut().unwrap();
        c[0] = serde_json::json!(2.0 * c[0].as_f64().unwrap());
    });
    refused(
        dir.path(),
        &other_chol,
        &["chol", "not the Cholesky factor"],
    );
}

#[test]
fn a_saved_agent_on_another_domain_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    // An 8-action robot agent with its domain swapped for Puddle World's (4 actions).
    let mut robot = train(
        dir.path(),
        &[
            "--env",
            "robot-nav",
            "--set",
            "map=s1",
            "--method",
            "online-em",
        ],
    );
    robot["domain"] = serde_json::json!({"env": "puddle-world", "noise": 0.01, "time_limit": 1000});
    refused(dir.path(), &robot, &["domain", "4 actions", "8 actions"]);
    // LSTD on the 13-state chain, its domain swapped for the 98-state one (other bounds).
    let mut chain = train(
        dir.path(),
        &[
            "--env",
            "boyan-chain",
            "--set",
            "n=13",
            "--policy",
            "uniform-random",
            "--method",
            "lstd",
        ],
    );
    chain["domain"]["n"] = serde_json::json!(98);
    refused(dir.path(), &chain, &["domain", "state bounds"]);
}

/// #26 item 10: saved LSTD / LSPI / Sarsa(λ) agents accepted any `params` table
/// (`{"gamma": 5.0}`, `{"junk": 1}`) while online-EM's was checked, and a saved mixture
/// accepted `s0 = -1` and `stat_scale = 0`. Every method's table now goes through the
/// checks its agent's constructor makes.
#[test]
fn saved_params_and_statistics_are_checked_for_every_method() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let em = train(d, &["--env", "puddle-world", "--method", "online-em"]);
    let mut bad = em.clone();
    bad["state"]["mixture"]["s0"][0] = serde_json::json!(-1.0);
    refused(d, &bad, &["state.mixture.s0", "found -1", "numbers >= 0"]);
    for scale in [0.0, -1.0, 2.0] {
        let mut bad = em.clone();
        bad["state"]["mixture"]["stat_scale"] = serde_json::json!(scale);
        refused(d, &bad, &["state.mixture.stat_scale", "(0, 1]"]);
    }
    let lstd: &[&str] = &[
        "--env",
        "boyan-chain",
        "--policy",
        "uniform-random",
        "--method",
        "lstd",
    ];
    let lspi: &[&str] = &[
        "--env",
        "puddle-world",
        "--method",
        "online-lspi",
        "--param",
        "rbf.counts=[3]",
    ];
    let sarsa: &[&str] = &["--env", "puddle-world", "--method", "sarsa-lambda"];
    for (args, method) in [
        (lstd, "lstd"),
        (lspi, "online-lspi"),
        (sarsa, "sarsa-lambda"),
    ] {
        let good = train(d, args);
        let text = serde_json::to_string(&good).unwrap();
        emrl::agent::saved::SavedAgent::from_json("good.json", &text).unwrap();
        let with = |key: &str, v: serde_json::Value| {
            let mut j = good.clone();
            j["params"][key] = v;
            j
        };
        refused(
            d,
            &with("gamma", serde_json::json!(5.0)),
            &["params.gamma", "found 5", "[0, 1]"],
        );
        refused(
            d,
            &with("junk", serde_json::json!(1)),
            &["field 'params'", "unknown field `junk`", method],
        );
    }
    // A value checked against the domain: LSTD's grid on the chain.
    let mut bad = train(d, lstd);
    bad["params"]["rbf"] = serde_json::json!({"width": -1.0});
    refused(d, &bad, &["params.rbf.width", "found -1"]);
}
