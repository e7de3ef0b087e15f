//! Saved agents: exact Q round trips per method, clear errors for bad files, and the
//! CLI `train → evaluate → policy-map` at tiny scale.

use emrl::agent::run_episode;
use emrl::agent::saved::{SavedAgent, SavedError, TrainingInfo};
use emrl::agent::Agent;
use emrl::env::{DomainSpec, Environment, TimeLimit, UniformPolicy};
use emrl::experiment::build_agent;
#[cfg(all(feature = "cli", feature = "png"))]
use std::process::Command;

fn table(text: &str) -> toml::Table {
    text.parse().unwrap()
}

/// Trains `method` on the domain for `episodes`, saves to JSON text, loads it, and
/// returns (trained agent, environment, reloaded saved agent).
fn train_and_reload(
    env_name: &str,
    set: &str,
    policy: Option<&str>,
    method: &str,
    params: &str,
    episodes: usize,
) -> (Box<dyn Agent>, Box<dyn Environment>, SavedAgent) {
    let domain = DomainSpec::from_table(env_name, &table(set)).unwrap();
    let mut env = domain.build().unwrap();
    if policy.is_some() {
        env = Box::new(UniformPolicy::new(env, 3));
    }
    let params = table(params);
    let mut agent = build_agent(method, &params, env.bounds(), env.num_actions(), 11).unwrap();
    let max = env.time_limit().unwrap_or(10_000);
    for ep in 0..episodes {
        run_episode(
            agent.as_mut(),
            &mut TimeLimit::new(env.as_mut(), max),
            (ep == 0).then_some(5),
        )
        .unwrap();
    }
    let saved = SavedAgent::new(
        agent.as_ref(),
        params,
        domain,
        policy.map(str::to_string),
        TrainingInfo {
            episodes,
            seed: 5,
            total_steps: agent.diagnostics().total_steps,
        },
    )
    .unwrap();
    let text = saved.to_json();
    let back = SavedAgent::from_json("mem.json", &text).unwrap();
    assert_eq!(
        back.to_json(),
        saved.to_json(),
        "the saved agent round-trips as a value"
    );
    assert_eq!(back.source, "mem.json");
    (agent, env, back)
}

/// Q of the loaded agent equals the trained agent's bit for bit on a grid of states
/// (inside and just outside the bounds), and the greedy actions agree.
fn assert_exact_q(agent: &dyn Agent, env: &dyn Environment, saved: &SavedAgent) {
    let policy = saved.policy_agent().unwrap();
    assert_eq!(policy.num_actions(), agent.num_actions());
    assert_eq!(policy.method(), agent.method());
    let b = env.bounds();
    let m = agent.num_actions();
    let (mut q1, mut q2) = (vec![0.0; m], vec![0.0; m]);
    let mut states = 0;
    let mut nonzero = 0;
    for i in 0..9 {
        for j in 0..9 {
            let mut s: Vec<f64> = b
                .low
                .iter()
                .zip(&b.high)
                .map(|(l, h)| 0.5 * (l + h))
                .collect();
            s[0] = b.low[0] + (i as f64 - 0.5) / 7.0 * b.range(0);
            if s.len() > 1 {
                s[1] = b.low[1] + (j as f64 - 0.5) / 7.0 * b.range(1);
            } else if j > 0 {
                continue;
            }
            agent.q_values(&s, &mut q1);
            policy.q_values(&s, &mut q2);
            for a in 0..m {
                assert_eq!(
                    q1[a].to_bits(),
                    q2[a].to_bits(),
                    "Q({s:?}, {a}): trained {} vs loaded {}",
                    q1[a],
                    q2[a]
                );
                nonzero += usize::from(q1[a] != 0.0);
            }
            assert_eq!(agent.greedy_action(&s), policy.greedy_action(&s));
            states += 1;
        }
    }
    assert!(states >= 9);
    assert!(
        nonzero > states / 2,
        "the test needs a learned (non-zero) Q: {nonzero} non-zero of {states}×{m}"
    );
}

#[test]
fn online_em_q_round_trips_exactly_on_puddle_world() {
    let (agent, env, saved) = train_and_reload("puddle-world", "", None, "online-em", "", 3);
    assert!(saved.policy_agent().unwrap().diagnostics().basis_size > 10);
    assert_exact_q(agent.as_ref(), env.as_ref(), &saved);
}

#[test]
fn online_em_q_round_trips_exactly_on_mountain_car_with_stepwise_updates() {
    let (agent, env, saved) = train_and_reload(
        "mountain-car",
        "",
        None,
        "online-em",
        "update = \"stepwise\"\nk_min = 0.5",
        2,
    );
    assert_exact_q(agent.as_ref(), env.as_ref(), &saved);
}

#[test]
fn online_em_normalised_readout_round_trips_exactly() {
    let (agent, env, saved) = train_and_reload(
        "puddle-world",
        "",
        None,
        "online-em",
        "readout = \"normalised\"",
        3,
    );
    assert_exact_q(agent.as_ref(), env.as_ref(), &saved);
    // the clusters' values are part of the file, and required by it
    let good: serde_json::Value = serde_json::from_str(&saved.to_json()).unwrap();
    let k = good["state"]["mixture"]["k"].as_u64().unwrap() as usize;
    assert_eq!(
        good["state"]["cluster_values"].as_array().map(|a| a.len()),
        Some(k)
    );
    let mut v = good.clone();
    v["state"].as_object_mut().unwrap().remove("cluster_values");
    assert_field(&load_err(&v), "state.cluster_values", "nothing", "numbers");
    let mut v = good;
    v["state"]["cluster_values"]
        .as_array_mut()
        .unwrap()
        .push(1.0.into());
    assert_field(
        &load_err(&v),
        "state.cluster_values",
        &format!("{} numbers", k + 1),
        "one per cluster",
    );
}

#[test]
fn online_lspi_q_round_trips_exactly_woodbury_and_dense() {
    let (agent, env, saved) = train_and_reload(
        "puddle-world",
        "",
        None,
        "online-lspi",
        "[rbf]\ncounts = [6]",
        3,
    );
    assert_exact_q(agent.as_ref(), env.as_ref(), &saved);
    let (agent, env, saved) = train_and_reload(
        "mountain-car",
        "",
        None,
        "online-lspi",
        "solver = \"dense\"\n[rbf]\ncounts = [5]\nbias = true",
        2,
    );
    assert_exact_q(agent.as_ref(), env.as_ref(), &saved);
}

#[test]
fn sarsa_lambda_q_round_trips_exactly_and_checks_its_weights() {
    let (agent, env, saved) = train_and_reload(
        "mountain-car",
        "",
        None,
        "sarsa-lambda",
        "[tiles]\nlow = [-1.2, -0.07]\nhigh = [0.5, 0.07]",
        3,
    );
    assert_eq!(saved.method, "sarsa-lambda");
    assert_exact_q(agent.as_ref(), env.as_ref(), &saved);
    let (agent, env, saved) = train_and_reload(
        "puddle-world",
        "",
        None,
        "sarsa-lambda",
        "epsilon = { initial = 0.1, decay = 1.0 }\n[tiles]\ntilings = 4\ntiles = [6, 5]",
        3,
    );
    assert_eq!(
        saved.policy_agent().unwrap().diagnostics().basis_size,
        4 * 4 * 7 * 6
    );
    assert_exact_q(agent.as_ref(), env.as_ref(), &saved);
    // The weights' length and values are checked, and the tiling's parameters by field.
    let good: serde_json::Value = serde_json::from_str(&saved.to_json()).unwrap();
    assert_eq!(good["state"]["kind"], "tiles");
    let mut v = good.clone();
    v["state"]["weights"].as_array_mut().unwrap().pop();
    assert_field(&load_err(&v), "state.weights", "671 numbers", "672 numbers");
    let mut v = good.clone();
    v["state"]["tiles"]["tilings"] = 0.into();
    assert_field(&load_err(&v), "state.tiles.tilings", "0", ">= 1");
    let mut v = good;
    v["method"] = "online-lspi".into();
    assert_field(&load_err(&v), "state.kind", "tiles", "linear");
}

#[test]
fn cluster_rmax_q_round_trips_exactly_and_checks_its_table() {
    for (env_name, episodes) in [("mountain-car", 4), ("puddle-world", 3)] {
        let (agent, env, saved) =
            train_and_reload(env_name, "", None, "cluster-rmax", "", episodes);
        assert_eq!(saved.method, "cluster-rmax");
        assert!(saved.policy_agent().unwrap().diagnostics().basis_size > 20);
        assert_exact_q(agent.as_ref(), env.as_ref(), &saved);
    }
    let (_, _, saved) = train_and_reload("puddle-world", "", None, "cluster-rmax", "", 2);
    let good: serde_json::Value = serde_json::from_str(&saved.to_json()).unwrap();
    assert_eq!(good["state"]["kind"], "planner");
    let k = good["state"]["centres"].as_array().unwrap().len() / 2;
    let mut v = good.clone();
    v["state"]["q"].as_array_mut().unwrap().pop();
    assert_field(
        &load_err(&v),
        "state.q",
        &format!("{} entries", 4 * k - 1),
        &format!("{} ({k} clusters × 4 actions)", 4 * k),
    );
    let mut v = good.clone();
    v["state"]["centres"].as_array_mut().unwrap().pop();
    assert_field(
        &load_err(&v),
        "state.centres",
        "numbers",
        "a multiple of the state dimension 2",
    );
    let mut v = good;
    v["method"] = "online-em".into();
    assert_field(&load_err(&v), "state.kind", "planner", "clusters");
}

#[test]
fn lstd_q_round_trips_exactly_on_the_chain() {
    let (agent, env, saved) = train_and_reload(
        "boyan-chain",
        "",
        Some("uniform-random"),
        "lstd",
        "[rbf]\ncentres = [[1,2,3,4,5,6,7,8,9,10,11,12,13]]",
        20,
    );
    assert_eq!(saved.policy.as_deref(), Some("uniform-random"));
    assert_exact_q(agent.as_ref(), env.as_ref(), &saved);
    // The rebuilt environment is the chain with the policy folded in.
    let env2 = saved.build_env(0).unwrap();
    assert_eq!((env2.num_actions(), env2.bounds()), (1, env.bounds()));
}

#[test]
fn a_file_round_trips_through_disk() {
    let (agent, env, saved) =
        train_and_reload("puddle-world", "", None, "online-em", "k_min = 0.6", 1);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("agent.json");
    saved.save(&path).unwrap();
    let back = SavedAgent::load(&path).unwrap();
    assert_eq!(back.to_json(), saved.to_json());
    assert_exact_q(agent.as_ref(), env.as_ref(), &back);
}

fn good_json() -> serde_json::Value {
    let (_, _, saved) = train_and_reload(
        "puddle-world",
        "",
        None,
        "online-lspi",
        "[rbf]\ncounts = [3]",
        1,
    );
    serde_json::from_str(&saved.to_json()).unwrap()
}

fn load_err(v: &serde_json::Value) -> SavedError {
    SavedAgent::from_json("bad.json", &v.to_string()).unwrap_err()
}

fn assert_field(e: &SavedError, field: &str, found_has: &str, expected_has: &str) {
    let msg = e.to_string();
    match e {
        SavedError::Field {
            file,
            field: f,
            found,
            expected,
        } => {
            assert_eq!(file, "bad.json", "{msg}");
            assert_eq!(f, field, "{msg}");
            assert!(
                found.contains(found_has),
                "found '{found}' should contain '{found_has}' ({msg})"
            );
            assert!(
                expected.contains(expected_has),
                "expected '{expected}' should contain '{expected_has}' ({msg})"
            );
        }
        other => panic!("expected a field error, got {other:?}"),
    }
    assert!(msg.starts_with("bad.json: field '"), "{msg}");
}

#[test]
fn bad_files_give_errors_naming_the_file_field_found_and_expected() {
    let good = good_json();
    // Corrupt: truncated JSON.
    let text = good.to_string();
    let e = SavedAgent::from_json("bad.json", &text[..text.len() / 2]).unwrap_err();
    assert!(matches!(e, SavedError::Corrupt { .. }), "{e:?}");
    assert!(
        e.to_string()
            .starts_with("bad.json: not a valid JSON file: "),
        "{e}"
    );
    // Not an object / another format.
    assert_field(
        &load_err(&serde_json::json!([1, 2])),
        "(top level)",
        "array",
        "object",
    );
    let mut v = good.clone();
    v["format"] = "something-else".into();
    assert_field(&load_err(&v), "format", "something-else", "emrl-agent");
    // An incompatible version (whatever else the file holds).
    let mut v = good.clone();
    v["format_version"] = 2.into();
    v["emrl_version"] = "9.0.0".into();
    v["state"] = serde_json::json!({"new": "layout"});
    assert_field(
        &load_err(&v),
        "format_version",
        "2 (written by emrl 9.0.0)",
        "1",
    );
    // A method that cannot be loaded, and a state of another method.
    let mut v = good.clone();
    v["method"] = "random".into();
    assert_field(
        &load_err(&v),
        "method",
        "random",
        "online-em, lstd, online-lspi",
    );
    let mut v = good.clone();
    v["method"] = "online-em".into();
    assert_field(&load_err(&v), "state.kind", "linear", "clusters");
    // θ of the wrong length; a missing field; a wrong type.
    let mut v = good.clone();
    v["state"]["theta"].as_array_mut().unwrap().pop();
    assert_field(&load_err(&v), "state.theta", "35 numbers", "36 numbers");
    let mut v = good.clone();
    v.as_object_mut().unwrap().remove("training");
    assert_field(
        &load_err(&v),
        "training",
        "missing field `training`",
        "layout",
    );
    let mut v = good.clone();
    v["state"]["theta"][0] = "x".into();
    assert_field(
        &load_err(&v),
        "state.theta",
        "invalid type: string \"x\", expected f64",
        "layout",
    );
    let mut v = good.clone();
    v["training"]["episodes"] = (-3).into();
    assert_field(
        &load_err(&v),
        "training",
        "invalid value: integer `-3`",
        "layout",
    );
    // A domain that is not valid.
    let mut v = good.clone();
    v["domain"]["noise"] = (-1.0).into();
    let e = load_err(&v);
    assert!(e.to_string().contains("noise"), "{e}");
    // A missing file names the file.
    let e = SavedAgent::load(std::path::Path::new("/nonexistent/agent.json")).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("/nonexistent/agent.json: cannot read the saved agent"),
        "{e}"
    );
}

#[test]
fn bad_cluster_state_is_named() {
    let (_, _, saved) = train_and_reload("puddle-world", "", None, "online-em", "", 1);
    let good: serde_json::Value = serde_json::from_str(&saved.to_json()).unwrap();
    let k = good["state"]["mixture"]["k"].as_u64().unwrap();
    let mut v = good.clone();
    v["state"]["mixture"]["mu"].as_array_mut().unwrap().pop();
    assert_field(
        &load_err(&v),
        "state.mixture.mu",
        &format!("{} numbers", 2 * k - 1),
        &format!("{} numbers", 2 * k),
    );
    let mut v = good.clone();
    v["state"]["weights"]
        .as_array_mut()
        .unwrap()
        .push(1.0.into());
    assert_field(
        &load_err(&v),
        "state.weights",
        &format!("{} numbers", k + 1),
        "one per cluster",
    );
    let mut v = good.clone();
    v["state"]["mixture"]["chol"][0] = (-1.0).into();
    assert_field(
        &load_err(&v),
        "state.mixture.chol",
        "diagonal -1",
        "positive",
    );
    let mut v = good;
    v["params"]["k_min"] = 2.0.into();
    assert_field(&load_err(&v), "params.k_min", "2", "(0, 1)");
}

#[test]
fn unsaveable_agents_are_refused() {
    let domain = DomainSpec::from_table("puddle-world", &toml::Table::new()).unwrap();
    let env = domain.build().unwrap();
    let agent = build_agent("random", &toml::Table::new(), env.bounds(), 4, 0).unwrap();
    let e = SavedAgent::new(
        agent.as_ref(),
        toml::Table::new(),
        domain,
        None,
        TrainingInfo {
            episodes: 0,
            seed: 0,
            total_steps: 0,
        },
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("cannot save a 'random' agent"),
        "{e}"
    );
}

#[cfg(all(feature = "cli", feature = "png"))]
fn emrl(dir: &std::path::Path, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[cfg(all(feature = "cli", feature = "png"))]
fn check_images(stem: &std::path::Path) {
    let png = std::fs::read(stem.with_extension("png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let img = image::load_from_memory(&png).unwrap();
    assert!(img.width() > 100 && img.height() > 100);
    let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
    assert!(svg.contains("<svg") && svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("greedy actions"));
}

#[test]
#[cfg(all(feature = "cli", feature = "png"))]
fn cli_train_evaluate_policy_map_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Robot navigation with online-EM.
    let (ok, out, err) = emrl(
        d,
        &[
            "train",
            "--env",
            "robot-nav",
            "--set",
            "map=s2",
            "--method",
            "online-em",
            "--param",
            "k_min=0.6",
            "--episodes",
            "3",
            "--seed",
            "4",
            "--save",
            "robot.json",
        ],
    );
    assert!(ok, "{err}");
    let line: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(line["episodes"], 3);
    let (ok, out, err) = emrl(
        d,
        &[
            "evaluate",
            "--agent",
            "robot.json",
            "--episodes",
            "3",
            "--seed",
            "1",
        ],
    );
    assert!(ok, "{err}");
    let ev: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(
        (
            ev["method"].as_str(),
            ev["env"].as_str(),
            ev["episodes"].as_u64()
        ),
        (Some("online-em"), Some("robot-nav"), Some(3))
    );
    let (mean, ci) = (
        ev["mean_return"].as_f64().unwrap(),
        ev["return_ci95"].as_array().unwrap(),
    );
    assert!(ci[0].as_f64().unwrap() <= mean && mean <= ci[1].as_f64().unwrap());
    let g = ev["goal_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&g) && ev["mean_steps"].as_f64().unwrap() >= 1.0);
    // Greedy evaluation is deterministic given the seed.
    let (_, out2, _) = emrl(
        d,
        &[
            "evaluate",
            "--agent",
            "robot.json",
            "--episodes",
            "3",
            "--seed",
            "1",
        ],
    );
    assert_eq!(out, out2);
    let (ok, _, err) = emrl(
        d,
        &[
            "evaluate",
            "--agent",
            "robot.json",
            "--episodes",
            "2",
            "--table",
        ],
    );
    assert!(ok, "{err}");
    let (ok, out, err) = emrl(
        d,
        &[
            "policy-map",
            "--agent",
            "robot.json",
            "--out",
            "robot.png",
            "--grid",
            "12,8",
        ],
    );
    assert!(ok, "{err}");
    assert!(out.contains("\"points\":96"), "{out}");
    check_images(&d.join("robot"));
    // Puddle World with online LSPI (dotted params).
    let (ok, _, err) = emrl(
        d,
        &[
            "train",
            "--env",
            "puddle-world",
            "--method",
            "online-lspi",
            "--param",
            "rbf.counts=[4]",
            "--param",
            "rbf.width=1.5",
            "--episodes",
            "2",
            "--save",
            "pw.json",
        ],
    );
    assert!(ok, "{err}");
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("pw.json")).unwrap()).unwrap();
    assert_eq!(saved["params"]["rbf"]["width"], 1.5);
    let (ok, _, err) = emrl(
        d,
        &[
            "policy-map",
            "--agent",
            "pw.json",
            "--out",
            "pw.png",
            "--grid",
            "5,5",
        ],
    );
    assert!(ok, "{err}");
    check_images(&d.join("pw"));
    // A corrupt file: exit code 2 and the file named.
    std::fs::write(d.join("bad.json"), "{\"format\": \"emrl-agent\", ").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_emrl"))
        .current_dir(d)
        .args(["evaluate", "--agent", "bad.json", "--episodes", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.starts_with("emrl: bad.json: not a valid JSON file"),
        "{err}"
    );
    // A 1-d domain has no policy map; lstd without a folded policy is refused by the method.
    let (ok, _, err) = emrl(
        d,
        &[
            "train",
            "--env",
            "boyan-chain",
            "--policy",
            "uniform-random",
            "--method",
            "lstd",
            "--episodes",
            "2",
            "--save",
            "c.json",
        ],
    );
    assert!(ok, "{err}");
    let (ok, _, err) = emrl(d, &["policy-map", "--agent", "c.json", "--out", "c.png"]);
    assert!(!ok && err.contains("1 state dimension"), "{err}");
    let (ok, _, err) = emrl(
        d,
        &[
            "train",
            "--env",
            "boyan-chain",
            "--method",
            "lstd",
            "--episodes",
            "1",
            "--save",
            "x.json",
        ],
    );
    assert!(!ok && err.contains("num_actions"), "{err}");
    let (ok, _, err) = emrl(
        d,
        &[
            "train",
            "--env",
            "puddle-world",
            "--method",
            "random",
            "--episodes",
            "1",
            "--save",
            "x.json",
        ],
    );
    assert!(!ok && err.contains("cannot be saved"), "{err}");
}

#[test]
fn per_agent_to_saved_and_from_saved_check_the_method() {
    use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams};
    let domain = DomainSpec::from_table("puddle-world", &toml::Table::new()).unwrap();
    let mut env = domain.build().unwrap();
    let params = OnlineEmParams {
        k_min: 0.65,
        ..Default::default()
    };
    let mut agent = OnlineEmAgent::new(&params, env.bounds(), 4, 2).unwrap();
    run_episode(&mut agent, &mut TimeLimit::new(env.as_mut(), 300), Some(1)).unwrap();
    let saved = SavedAgent::with_params(
        &agent,
        &params,
        domain,
        None,
        TrainingInfo {
            episodes: 1,
            seed: 1,
            total_steps: 300,
        },
    )
    .unwrap();
    assert_eq!(saved.params["k_min"].as_float(), Some(0.65));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("em.json");
    saved.save(&path).unwrap();
    let back = SavedAgent::load(&path).unwrap();
    let policy = back.policy_agent_for("online-em").unwrap();
    let mut q = [[0.0; 4]; 2];
    agent.q_values(&[0.3, 0.7], &mut q[0]);
    policy.q_values(&[0.3, 0.7], &mut q[1]);
    assert_eq!(q[0].map(f64::to_bits), q[1].map(f64::to_bits));
    let e = back.policy_agent_for("lstd").unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "{}: field 'method': found 'online-em', expected 'lstd'",
            path.display()
        )
    );
    assert!(back.policy_agent_for("online-lspi").is_err());
}

#[test]
fn online_em_q_round_trips_exactly_on_robot_nav() {
    let (agent, env, saved) =
        train_and_reload("robot-nav", "map = \"s1\"", None, "online-em", "", 30);
    assert_exact_q(agent.as_ref(), env.as_ref(), &saved);
}
