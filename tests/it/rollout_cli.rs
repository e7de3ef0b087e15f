//! `emrl rollout` against a direct library run, and its errors on bad input.

use emrl::env::{rollout, DomainSpec, StepRecord};
use std::process::Command;

fn emrl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_emrl"))
        .arg("rollout")
        .args(args)
        .output()
        .expect("running emrl")
}

/// Runs the CLI and parses its JSON Lines.
fn cli_records(args: &[&str]) -> Vec<StepRecord> {
    let out = emrl(args);
    assert!(
        out.status.success(),
        "emrl {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|line| {
            serde_json::from_str(line).unwrap_or_else(|e| panic!("not a JSON record: {line}: {e}"))
        })
        .collect()
}

fn library_records(
    env: &str,
    set: &str,
    seed: Option<u64>,
    start: Option<&[f64]>,
    actions: &[usize],
) -> Vec<StepRecord> {
    let table: toml::Table = set.parse().unwrap();
    let mut domain = DomainSpec::from_table(env, &table)
        .unwrap()
        .build()
        .unwrap();
    rollout(domain.as_mut(), seed, start, actions).unwrap()
}

#[test]
fn cli_reproduces_the_library_bit_for_bit() {
    // Mountain Car, gymnasium variant, from (−0.5, 0).
    let actions: Vec<usize> = (0..60).map(|i| [2, 2, 0, 1][i % 4]).collect();
    let list = actions
        .iter()
        .map(|a| a.to_string())
        .collect::<Vec<_>>()
        .join(",");
    let cli = cli_records(&[
        "--env",
        "mountain-car",
        "--set",
        "variant=gymnasium",
        "--start=-0.5,0",
        "--actions",
        &list,
    ]);
    let lib = library_records(
        "mountain-car",
        "variant = 'gymnasium'",
        None,
        Some(&[-0.5, 0.0]),
        &actions,
    );
    assert_eq!(cli.len(), 60);
    assert_eq!(cli, lib);
    // The first step from (−0.5, 0) with action 2, as Gymnasium 1.4.0 gives it.
    assert_eq!(cli[0].state, vec![-0.5, 0.0]);
    assert_eq!(
        cli[0].next_state,
        vec![-0.49917684300416926, 0.0008231569958307428]
    );

    // Puddle World with noise: the seed fixes the start and the noise.
    let cli = cli_records(&[
        "--env",
        "puddle-world",
        "--seed",
        "17",
        "--actions",
        "0,0,2,2,1,3,0,2",
    ]);
    let lib = library_records(
        "puddle-world",
        "",
        Some(17),
        None,
        &[0, 0, 2, 2, 1, 3, 0, 2],
    );
    assert_eq!(cli, lib);
    assert!(cli.windows(2).all(|w| w[0].next_state == w[1].state));
    // A different seed gives a different trajectory.
    assert_ne!(
        cli,
        cli_records(&[
            "--env",
            "puddle-world",
            "--seed",
            "18",
            "--actions",
            "0,0,2,2,1,3,0,2"
        ])
    );

    // Settings of several types.
    let cli = cli_records(&[
        "--env",
        "puddle-world",
        "--set",
        "noise=0",
        "--set",
        "start=[0.2,0.5]",
        "--actions",
        "0,2",
    ]);
    assert_eq!(cli[0].state, vec![0.2, 0.5]);
    assert_eq!(cli[1].next_state, vec![0.25, 0.55]);
}

#[test]
fn rollout_stops_at_the_end_of_an_episode() {
    // The 98-chain from 4: 4 → 2 → 1 → 0 (terminated) and the rest are not run.
    let cli = cli_records(&[
        "--env",
        "boyan-chain",
        "--set",
        "n=98",
        "--start=4",
        "--actions",
        "1,0,0,0,0,0",
    ]);
    let rewards: Vec<f64> = cli.iter().map(|r| r.reward).collect();
    assert_eq!(rewards, vec![-3.0, -2.0, 0.0]);
    assert!(cli[2].terminated && !cli[2].truncated);
    assert_eq!(cli[2].next_state, vec![0.0]);
    // Truncation by the time limit ends it too.
    let cli = cli_records(&[
        "--env",
        "mountain-car",
        "--set",
        "time_limit=3",
        "--seed",
        "2",
        "--actions",
        "1,1,1,1,1",
    ]);
    assert_eq!(cli.len(), 3);
    assert!(cli[2].truncated && !cli[2].terminated);
}

#[test]
fn bad_input_exits_non_zero_with_one_line() {
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["--env", "mountain-kar", "--actions", "0"],
            &["unknown env", "mountain-kar", "did you mean 'mountain-car'"],
        ),
        (
            &[
                "--env",
                "puddle-world",
                "--set",
                "nosie=0",
                "--actions",
                "0",
            ],
            &["unknown key 'nosie'", "did you mean 'noise'"],
        ),
        (
            &[
                "--env",
                "puddle-world",
                "--set",
                "noise=-1",
                "--actions",
                "0",
            ],
            &["noise", "-1", ">= 0"],
        ),
        (
            &["--env", "boyan-chain", "--set", "n=2", "--actions", "0"],
            &["n", "found 2", ">= 3"],
        ),
        (
            &[
                "--env",
                "mountain-car",
                "--set",
                "variant=gym",
                "--actions",
                "0",
            ],
            &["variant", "gym", "rl-glue", "gymnasium"],
        ),
        (
            &["--env", "mountain-car", "--actions", "0,3"],
            &["action 3", "3 actions"],
        ),
        (
            &["--env", "mountain-car", "--start=-1.3,0", "--actions", "0"],
            &["start", "-1.3", "x in [-1.2, 0.6]"],
        ),
        (
            &[
                "--env",
                "puddle-world",
                "--start=0.97,0.97",
                "--actions",
                "0",
            ],
            &["start", "goal"],
        ),
        (
            &["--env", "boyan-chain", "--actions", "0,x"],
            &["--actions", "'x'"],
        ),
        (
            &["--env", "boyan-chain", "--set", "n", "--actions", "0"],
            &["--set n", "KEY=VALUE"],
        ),
    ];
    for (args, needles) in cases {
        let out = emrl(args);
        assert!(!out.status.success(), "emrl {args:?} succeeded");
        assert!(out.stdout.is_empty(), "emrl {args:?} printed a trajectory");
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "emrl {args:?}: not one line: {err}"
        );
        for needle in *needles {
            assert!(
                err.contains(needle),
                "emrl {args:?}: '{needle}' missing from: {err}"
            );
        }
    }
}

#[test]
fn hostile_input_exits_non_zero_with_one_line_and_no_panic() {
    // A huge action list (one argument holds at most 128 KiB) with a bad action at its end.
    let mut huge = vec!["0"; 60_000];
    huge.push("7");
    let huge = huge.join(",");
    let map_file = std::env::temp_dir().join(format!("emrl-hostile-{}.yaml", std::process::id()));
    std::fs::write(&map_file, "image: x.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmdoe: raw\n").unwrap();
    let map_set = format!("map={}", map_file.display());
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (
            vec!["--env", "mountain-car", "--actions", &huge],
            vec!["action 7", "number 60001", "3 actions"],
        ),
        (
            vec!["--env", "puddle-world", "--start=nan,0.5", "--actions", "0"],
            vec!["start", "NaN"],
        ),
        (
            vec![
                "--env",
                "puddle-world",
                "--start=1e400,0.5",
                "--actions",
                "0",
            ],
            vec!["start", "inf"],
        ),
        (
            vec!["--env", "boyan-chain", "--start=1e400", "--actions", "0"],
            vec!["start", "inf"],
        ),
        (
            vec!["--env", "mountain-car", "--start=0.1", "--actions", "0"],
            vec!["start"],
        ),
        (
            vec!["--env", "boyan-chain", "--start=", "--actions", "0"],
            vec!["--start", "''"],
        ),
        (
            vec!["--env", "mountain-car", "--actions="],
            vec!["--actions", "empty"],
        ),
        (
            vec!["--env", "mountain-car", "--actions", " "],
            vec!["--actions", "empty"],
        ),
        (
            vec!["--env", "mountain-car", "--actions", "0,,1"],
            vec!["--actions", "''"],
        ),
        (
            vec![
                "--env",
                "mountain-car",
                "--actions",
                "99999999999999999999999",
            ],
            vec!["--actions", "99999999999999999999999"],
        ),
        (
            vec!["--env", "mountain-car", "--actions", "18446744073709551615"],
            vec!["action 18446744073709551615", "3 actions"],
        ),
        (
            vec![
                "--env",
                "puddle-world",
                "--set",
                "noise=nan",
                "--actions",
                "0",
            ],
            vec!["noise", "NaN"],
        ),
        (
            vec![
                "--env",
                "puddle-world",
                "--set",
                "noise=1e400",
                "--actions",
                "0",
            ],
            vec!["noise", "1e400"],
        ),
        (
            vec![
                "--env",
                "boyan-chain",
                "--set",
                "n=18446744073709551616",
                "--actions",
                "0",
            ],
            vec!["--set n=18446744073709551616", "out of range"],
        ),
        (
            vec![
                "--env",
                "boyan-chain",
                "--set",
                "n=98\ntime_limit=5",
                "--actions",
                "0",
            ],
            vec!["boyan-chain.n"],
        ),
        (
            vec![
                "--env",
                "boyan-chain",
                "--set",
                "n=3",
                "--set",
                "n=4",
                "--actions",
                "0",
            ],
            vec!["--set n", "twice"],
        ),
        (
            vec!["--env", "boyan-chain", "--set", "=3", "--actions", "0"],
            vec!["--set =3", "key is empty"],
        ),
        (
            vec![
                "--env",
                "robot-nav",
                "--set",
                "map=/dev/zero",
                "--actions",
                "0",
            ],
            vec!["/dev/zero", "not a regular file"],
        ),
        (
            vec!["--env", "robot-nav", "--set", "map=/", "--actions", "0"],
            vec!["not a regular file"],
        ),
        (
            vec!["--env", "robot-nav", "--set", &map_set, "--actions", "0"],
            vec![
                "an unknown key (4 characters, not shown)",
                "did you mean `mode`",
            ],
        ),
        (
            vec![
                "--env",
                "robot-nav",
                "--set",
                "target=[nan,0,1,1]",
                "--actions",
                "0",
            ],
            vec!["target", "NaN"],
        ),
        (
            vec![
                "--env",
                "robot-nav",
                "--set",
                "radius=1e308",
                "--actions",
                "0",
            ],
            vec!["radius"],
        ),
        (
            vec!["--env", "robot-nav", "--start=1e400,3", "--actions", "0"],
            vec!["start", "inf"],
        ),
        // Line breaks in names stay escaped (found by the `set` fuzz target).
        (
            vec!["--env", "boyan-chain", "--set", "n\n2", "--actions", "0"],
            vec!["--set n\\n2", "KEY=VALUE"],
        ),
        (
            vec!["--env", "boyan-chain", "--set", "n\nx=2", "--actions", "0"],
            vec!["unknown key 'n\\nx'"],
        ),
        (
            vec!["--env", "boyan\nchain", "--actions", "0"],
            vec!["unknown env 'boyan\\nchain'"],
        ),
        (
            vec![
                "--env",
                "robot-nav",
                "--set",
                "map=/no/such\nmap.yaml",
                "--actions",
                "0",
            ],
            vec!["/no/such\\nmap.yaml"],
        ),
    ];
    for (args, needles) in &cases {
        let out = emrl(args);
        let err = String::from_utf8_lossy(&out.stderr);
        let shown: Vec<String> = args.iter().map(|a| a.chars().take(40).collect()).collect();
        assert_eq!(out.status.code(), Some(2), "emrl {shown:?}: {err}");
        assert!(out.stdout.is_empty(), "emrl {shown:?} printed a trajectory");
        assert!(!err.contains("panicked"), "emrl {shown:?} panicked: {err}");
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "emrl {shown:?}: not one line: {err}"
        );
        for needle in needles {
            assert!(
                err.contains(needle),
                "emrl {shown:?}: '{needle}' missing from: {err}"
            );
        }
    }
    let _ = std::fs::remove_file(&map_file);
    // A huge valid list runs and stops at the episode's end (the time limit).
    let long = vec!["1"; 60_000].join(",");
    let r = cli_records(&[
        "--env",
        "mountain-car",
        "--set",
        "variant=gymnasium",
        "--seed",
        "3",
        "--actions",
        &long,
    ]);
    assert_eq!(r.len(), 200);
    assert!(r[199].truncated);
}
