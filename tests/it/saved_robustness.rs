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

/// Runs emrl in `dir`: (success, stdout, stderr).
fn emrl_in(dir: &std::path::Path, args: &[&str]) -> (bool, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Copies the shipped map S1 (YAML + PGM) into `<dir>/m3/`.
fn copy_s1(dir: &std::path::Path) {
    let maps = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("maps");
    std::fs::create_dir_all(dir.join("m3")).unwrap();
    for f in ["s1.yaml", "s1.pgm"] {
        std::fs::copy(maps.join(f), dir.join("m3").join(f)).unwrap();
    }
}

/// #26 item 6: a saved agent did not record its map, so `evaluate` ran on whatever
/// `m3/s1.yaml` it found (an edited image, or another folder's map) and exited 0. The
/// map is now saved by absolute path with the SHA-256 of its YAML and of its image,
/// and a changed file is refused by name.
#[test]
fn a_saved_agent_refuses_a_changed_map_and_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    copy_s1(&a);
    copy_s1(&b);
    let (ok, _, err) = emrl_in(
        &a,
        &[
            "train",
            "--env",
            "robot-nav",
            "--set",
            "map=m3/s1.yaml",
            "--method",
            "sarsa-lambda",
            "--episodes",
            "2",
            "--save",
            "agent.json",
        ],
    );
    assert!(ok, "{err}");
    let agent = a.join("agent.json");
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&agent).unwrap()).unwrap();
    let yaml_abs = std::path::absolute(a.join("m3/s1.yaml")).unwrap();
    assert_eq!(
        saved["domain"]["map"],
        yaml_abs.to_str().unwrap(),
        "{saved}"
    );
    assert_eq!(saved["inputs"][0]["role"], "map YAML");
    assert_eq!(saved["inputs"][1]["role"], "map image");
    let agent_s = agent.to_str().unwrap();
    let eval = ["evaluate", "--agent", agent_s, "--episodes", "1"];

    // From another folder with its own (identical) m3/s1.yaml: the trained file is read.
    let (ok, _, err) = emrl_in(&b, &eval);
    assert!(ok, "{err}");

    // The same map with one pixel of its image changed.
    let pgm = a.join("m3/s1.pgm");
    let mut bytes = std::fs::read(&pgm).unwrap();
    let last = bytes.len() - 1;
    bytes[last] = bytes[last].wrapping_add(1);
    std::fs::write(&pgm, &bytes).unwrap();
    let (ok, out, err) = emrl_in(&b, &eval);
    assert!(!ok, "a changed map image was evaluated: {out}");
    let pgm_abs = std::path::absolute(&pgm).unwrap();
    for part in [
        agent_s,
        "the map image",
        pgm_abs.to_str().unwrap(),
        "domain.map",
        "has changed since the agent was trained",
        "train the agent again",
    ] {
        assert!(err.contains(part), "{part:?} not in: {err}");
    }
    assert_eq!(err.lines().count(), 1, "{err}");
    // policy-map loads the same way.
    let png = dir.path().join("p.png");
    let (ok, _, err) = emrl_in(
        &b,
        &[
            "policy-map",
            "--agent",
            agent_s,
            "--out",
            png.to_str().unwrap(),
        ],
    );
    assert!(!ok && err.contains("the map image"), "{err}");

    // A changed YAML is named as the YAML.
    std::fs::copy(b.join("m3/s1.pgm"), &pgm).unwrap();
    let yaml = a.join("m3/s1.yaml");
    let text = std::fs::read_to_string(&yaml).unwrap();
    std::fs::write(&yaml, format!("{text}\n# edited\n")).unwrap();
    let (ok, _, err) = emrl_in(&b, &eval);
    assert!(!ok && err.contains("the map YAML"), "{err}");
    std::fs::write(&yaml, &text).unwrap();
    let (ok, _, err) = emrl_in(&b, &eval);
    assert!(ok, "the restored map is the trained one: {err}");

    // The agent's domain pointed at another folder's map: the same content is that
    // map; another content is refused, naming both files.
    let mut moved = saved.clone();
    moved["domain"]["map"] = b.join("m3/s1.yaml").to_str().unwrap().into();
    let moved_path = dir.path().join("moved.json");
    std::fs::write(&moved_path, moved.to_string()).unwrap();
    let moved_eval = [
        "evaluate",
        "--agent",
        moved_path.to_str().unwrap(),
        "--episodes",
        "1",
    ];
    let (ok, _, err) = emrl_in(&a, &moved_eval);
    assert!(ok, "{err}");
    std::fs::write(b.join("m3/s1.pgm"), &bytes).unwrap();
    let (ok, _, err) = emrl_in(&a, &moved_eval);
    assert!(!ok, "another folder's map was evaluated");
    assert!(
        err.contains("is not the file the agent was trained on")
            && err.contains(
                std::path::absolute(b.join("m3/s1.pgm"))
                    .unwrap()
                    .to_str()
                    .unwrap()
            )
            && err.contains(pgm_abs.to_str().unwrap()),
        "{err}"
    );

    // A file saved before the digests were recorded (no `inputs`) still loads, with a
    // note that its map is not checked.
    let mut old = saved.clone();
    old.as_object_mut().unwrap().remove("inputs");
    let old_path = dir.path().join("old.json");
    std::fs::write(&old_path, old.to_string()).unwrap();
    let (ok, _, err) = emrl_in(
        &b,
        &[
            "evaluate",
            "--agent",
            old_path.to_str().unwrap(),
            "--episodes",
            "1",
        ],
    );
    assert!(ok, "{err}");
    assert!(err.contains("not checked"), "{err}");
}
