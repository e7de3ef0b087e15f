//! Fuzz targets and their input generators (shared by `examples/fuzz` and the
//! small-case test `tests/it/fuzz_small.rs`).
//!
//! Each target draws one input from a seeded ChaCha8 stream and runs it through
//! the library; it must never panic. A built domain must also never produce a
//! non-finite observation or reward — that is reported as a panic too.
//!
//! * `yaml`: arbitrary bytes (random, YAML-ish token soup, mutated good files)
//!   as the map YAML, with a good image.
//! * `maps`: a valid map YAML with mutated fields (random / NaN / huge /
//!   negative numbers, wrong types, odd paths, dropped and unknown keys) and
//!   arbitrary bytes or random small PGM / PNG images as the image; a map that
//!   loads is written out and built into `robot-nav` with a random radius and
//!   target, then stepped.
//! * `domains`: arbitrary TOML tables for each domain through
//!   `DomainSpec::from_table` / `from_domain_table` and `build`, then a reset,
//!   maybe a random `set_state`, and random steps.
//! * `set`: arbitrary `KEY=VALUE` strings through `settings_table`, then as
//!   `domains`.
//! * `experiments`: a shipped experiment file with mutated lines (values replaced
//!   by random numbers, strings and tables, lines dropped, duplicated or cut)
//!   through `ExperimentSpec::parse` and `registry::validate`; a file that passes
//!   builds every method's agent on its domain and runs a few steps.
//! * `saved`: a saved agent of each method (trained briefly once) as JSON with
//!   mutated values or bytes through `SavedAgent::from_json`; a file that loads
//!   plays a short episode with its greedy policy.
//! * `slurm`: arbitrary strings (shell metacharacters, quotes, `$(…)`, backticks,
//!   here-document delimiters, `%` patterns, Unicode, now and then a control
//!   character) in every field of `emrl slurm`'s script writer (the `emrl` binary,
//!   the run's arguments, `--out`, `--partition`, `--time`). A value with a control
//!   character must be refused by name; any other script is run by `bash` in an empty
//!   folder with `mkdir` and `sbatch` replaced by exported shell functions that record
//!   their arguments (and `sbatch` runs the job script it is given, with `exec`
//!   recording too). Every recorded argument must be the value given, exactly, and the
//!   folder must hold nothing but the records: any other file is an escape.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use emrl::env::robot_nav::map::load_map_from_parts;
use emrl::env::{DomainSpec, Environment, ENV_NAMES};
use emrl::seed::Rng;
use rand::Rng as _;

pub const TARGETS: &[&str] = &[
    "yaml",
    "maps",
    "domains",
    "set",
    "experiments",
    "saved",
    "slurm",
];

/// A small good map: 12 × 10 cells of 0.5 m, free inside a black border, a block.
pub fn good_pgm() -> Vec<u8> {
    let (w, h) = (12, 10);
    let mut bytes = format!("P5\n{w} {h}\n255\n").into_bytes();
    for row in 0..h {
        for col in 0..w {
            let border = row == 0 || col == 0 || row == h - 1 || col == w - 1;
            let block = (4..6).contains(&col) && (3..6).contains(&row);
            bytes.push(if border || block { 0 } else { 254 });
        }
    }
    bytes
}

pub const GOOD_YAML: &str = "image: map.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\ntarget: [4.0, 3.0, 5.0, 4.0]\nwidth: 12\nheight: 10\n";

/// Per-run state: a scratch folder with a good map for `robot-nav` inputs.
pub struct Fuzz {
    pub dir: tempfile::TempDir,
    pub good_map: PathBuf,
    scratch: usize,
    /// How far inputs got: accepted (a map loaded / a table parsed), built, steps taken.
    pub accepted: u64,
    pub built: u64,
    pub steps: u64,
    /// Rejections by kind (the error's variant, and the field for field errors).
    pub rejected: std::collections::BTreeMap<String, u64>,
    /// Valid saved agents to mutate (built on first use).
    saved_agents: Vec<String>,
}

impl Fuzz {
    pub fn new() -> Fuzz {
        let dir = tempfile::tempdir().expect("a scratch folder");
        std::fs::write(dir.path().join("map.pgm"), good_pgm()).unwrap();
        let good_map = dir.path().join("good.yaml");
        std::fs::write(&good_map, GOOD_YAML).unwrap();
        Fuzz {
            dir,
            good_map,
            scratch: 0,
            accepted: 0,
            built: 0,
            steps: 0,
            rejected: Default::default(),
            saved_agents: Vec::new(),
        }
    }

    fn reject(&mut self, e: &emrl::env::robot_nav::MapError) {
        let msg = e.to_string();
        assert!(
            msg.starts_with("fuzz.yaml: ") && msg.lines().count() == 1,
            "a map error is one line naming the file: {msg:?}"
        );
        let kind = match e {
            emrl::env::robot_nav::MapError::Field { field, .. } => format!("Field({field})"),
            other => format!("{other:?}")
                .split([' ', '{', '('])
                .next()
                .unwrap_or_default()
                .to_string(),
        };
        *self.rejected.entry(kind).or_default() += 1;
    }

    /// Runs one input of `target`.
    pub fn run(&mut self, target: &str, rng: &mut Rng) {
        match target {
            "yaml" => self.yaml(rng),
            "maps" => self.maps(rng),
            "domains" => self.domains(rng),
            "set" => self.set(rng),
            "experiments" => self.experiments(rng),
            "saved" => self.saved(rng),
            "slurm" => self.slurm(rng),
            other => panic!("unknown target {other}"),
        }
    }

    // ---------- (a) arbitrary bytes as the YAML ----------

    fn yaml(&mut self, rng: &mut Rng) {
        let bytes = yaml_bytes(rng);
        let text = String::from_utf8_lossy(&bytes);
        let image = good_pgm();
        match load_map_from_parts("fuzz.yaml", &text, |_| Ok(image)) {
            Ok(_) => self.accepted += 1,
            Err(e) => self.reject(&e),
        }
    }

    // ---------- (b) mutated fields and random images ----------

    fn maps(&mut self, rng: &mut Rng) {
        let yaml = mutated_yaml(rng);
        let image = random_image(rng);
        let loaded = load_map_from_parts("fuzz.yaml", &yaml, |_| Ok(image.clone()));
        // Maps that load go through the file path and robot-nav too (a fraction of
        // them: the file writes are the slow part).
        match &loaded {
            Ok(_) => self.accepted += 1,
            Err(e) => self.reject(e),
        }
        if loaded.is_ok() && rng.gen_bool(0.5) {
            self.scratch += 1;
            let d = self.dir.path();
            let img_name = format!("img{}.bin", self.scratch % 8);
            std::fs::write(d.join(&img_name), &image).unwrap();
            let yaml = yaml.replace(
                &format!("image: {}", image_field(&yaml).unwrap_or_default()),
                &format!("image: {img_name}"),
            );
            let y = d.join(format!("m{}.yaml", self.scratch % 8));
            std::fs::write(&y, yaml).unwrap();
            let mut table = toml::Table::new();
            table.insert("map".into(), toml::Value::String(y.display().to_string()));
            if rng.gen_bool(0.5) {
                table.insert("radius".into(), toml::Value::Float(pick_f64(rng).abs()));
            }
            if rng.gen_bool(0.5) {
                let t: Vec<toml::Value> =
                    (0..4).map(|_| toml::Value::Float(pick_f64(rng))).collect();
                table.insert("target".into(), toml::Value::Array(t));
            }
            if let Ok(spec) = DomainSpec::from_table("robot-nav", &table) {
                if let Ok(mut env) = spec.build() {
                    self.built += 1;
                    self.steps += exercise(env.as_mut(), rng);
                }
            }
        }
    }

    // ---------- (c) arbitrary tables for each domain ----------

    fn domains(&mut self, rng: &mut Rng) {
        let env = env_name(rng);
        let table = random_table(rng, &env, &self.good_map);
        let spec = if rng.gen_bool(0.2) {
            let mut t = table.clone();
            if rng.gen_bool(0.9) {
                t.insert("env".into(), toml::Value::String(env.clone()));
            }
            DomainSpec::from_domain_table(&t)
        } else {
            DomainSpec::from_table(&env, &table)
        };
        if let Err(e) = &spec {
            one_line(&e.to_string());
        }
        if let Ok(spec) = spec {
            // What the registry accepted builds, and round-trips through TOML.
            let text = toml::to_string(&spec).expect("a parsed spec serializes");
            let back: Result<DomainSpec, _> = toml::from_str(&text);
            assert!(
                back.as_ref() == Ok(&spec),
                "round trip of {spec:?}: {back:?}"
            );
            self.accepted += 1;
            let mut env = spec
                .build()
                .unwrap_or_else(|e| panic!("{spec:?} parsed but does not build: {e}"));
            self.built += 1;
            self.steps += exercise(env.as_mut(), rng);
        }
    }

    // ---------- (d) KEY=VALUE strings ----------

    fn set(&mut self, rng: &mut Rng) {
        let env = env_name(rng);
        let n = rng.gen_range(0..4);
        let items: Vec<String> = (0..n)
            .map(|_| set_item(rng, &env, &self.good_map))
            .collect();
        let table = match emrl::settings::settings_table(&items) {
            Ok(t) => t,
            Err(e) => return one_line(&e.to_string()),
        };
        let spec = DomainSpec::from_table(&env, &table);
        if let Err(e) = &spec {
            one_line(&e.to_string());
        }
        if let Ok(spec) = spec {
            self.accepted += 1;
            let mut env = spec
                .build()
                .unwrap_or_else(|e| panic!("{spec:?} parsed but does not build: {e}"));
            self.built += 1;
            self.steps += exercise(env.as_mut(), rng);
        }
    }
}

impl Fuzz {
    // ---------- (e) mutated experiment files ----------

    fn experiments(&mut self, rng: &mut Rng) {
        let shipped = emrl::experiment::spec::shipped();
        let (_, text) = choose(rng, shipped);
        let text = mutated_lines(rng, text);
        let spec = match emrl::experiment::spec::ExperimentSpec::parse("fuzz.toml", &text) {
            Ok(s) => s,
            Err(e) => return one_line_or_toml(&e.to_string()),
        };
        let setup = match emrl::experiment::registry::validate(&spec, "fuzz.toml") {
            Ok(s) => s,
            Err(e) => return one_line_or_toml(&e.to_string()),
        };
        self.accepted += 1;
        let mut env = match (setup.make_env)(rng.gen()) {
            Ok(e) => e,
            Err(_) => return,
        };
        self.built += 1;
        for entry in &spec.methods {
            if let Ok(mut agent) =
                (setup.make_agent)(entry, env.bounds(), env.num_actions(), rng.gen())
            {
                self.steps += play(agent.as_mut(), env.as_mut(), rng.gen_range(1..30));
            }
        }
    }

    // ---------- (f) mutated saved agents ----------

    fn saved(&mut self, rng: &mut Rng) {
        if self.saved_agents.is_empty() {
            self.saved_agents = saved_agent_texts();
        }
        let text = choose(rng, &self.saved_agents).clone();
        let text = if rng.gen_bool(0.7) {
            mutated_json(rng, &text)
        } else {
            let mut b = text.into_bytes();
            for _ in 0..rng.gen_range(1..6) {
                if b.is_empty() {
                    break;
                }
                let i = rng.gen_range(0..b.len());
                match rng.gen_range(0..3) {
                    0 => b[i] = rng.gen(),
                    1 => {
                        b.remove(i);
                    }
                    _ => b.truncate(i),
                }
            }
            String::from_utf8_lossy(&b).into_owned()
        };
        match emrl::agent::saved::SavedAgent::from_json("fuzz.json", &text) {
            Ok(saved) => {
                self.accepted += 1;
                let mut policy = saved.policy_agent().expect("a loaded agent rebuilds");
                if let Ok(mut env) = saved.build_env(rng.gen()) {
                    self.built += 1;
                    self.steps += play(&mut policy, env.as_mut(), 20);
                }
            }
            Err(e) => one_line(&e.to_string()),
        }
    }
}

const WORDS: &[&str] = &[
    "online-em",
    "paper",
    "default",
    "values",
    "optimistic",
    "normalised",
    "kernel",
    "dense",
    "incremental",
    "mountain-car",
    "puddle-world",
    "robot-nav",
    "boyan-chain",
    "s1",
    "",
    "x",
    "return",
    "rmse",
    "final",
    "mean",
    "winner",
    "soft",
    "gymnasium",
    "rl-glue",
    "nan",
];

/// The pieces of `slurm`'s hostile strings.
const SHELL_PIECES: &[&str] = &[
    "$(touch PWNED)",
    "`touch PWNED`",
    "\"; touch PWNED; \"",
    "'",
    "'\\''",
    "\"",
    "\\",
    " ",
    "$",
    "${HOME}",
    "$HOME",
    "$1",
    "$@",
    "*",
    "?",
    "~",
    "!",
    "#",
    ";",
    "&",
    "|",
    "<",
    ">",
    "(",
    ")",
    "{",
    "}",
    "[",
    "]",
    "%",
    "%a",
    "%%",
    "=",
    "-",
    "--",
    "/",
    "..",
    "EMRL_SHARD",
    "EMRL_MERGE",
    "<<EOF",
    "&&touch PWNED",
    ">PWNED",
    "é",
    "\u{2028}",
    "\u{feff}",
    "日本",
    "a",
    "Z",
    "0",
    "9",
    "_",
    ".",
    ",",
    ":",
    "@",
    "+",
];

/// A hostile string for `slurm`; with `control`, one control character is put in it.
fn shell_string(rng: &mut Rng, control: bool) -> String {
    let mut s = String::new();
    for _ in 0..rng.gen_range(0..8) {
        if rng.gen_bool(0.1) {
            // Any printable character.
            let c = loop {
                if let Some(c) = char::from_u32(rng.gen_range(0x20..0x3000)) {
                    if !c.is_control() {
                        break c;
                    }
                }
            };
            s.push(c);
        } else {
            s.push_str(SHELL_PIECES[rng.gen_range(0..SHELL_PIECES.len())]);
        }
    }
    if control {
        let c = [
            '\n', '\r', '\t', '\0', '\u{1b}', '\u{7f}', '\u{85}', '\u{b}',
        ][rng.gen_range(0..8)];
        let at = rng.gen_range(0..=s.len());
        let at = (0..=at).rev().find(|&i| s.is_char_boundary(i)).unwrap_or(0);
        s.insert(at, c);
    }
    s
}

/// The stubs of `slurm`, as exported bash functions: each records its arguments,
/// NUL-separated, in a file of the current folder named by the subshell it runs in.
const STUB_MKDIR: &str = r#"() { printf '%s\0' "$@" > "mkdir.$BASHPID"; }"#;
const STUB_SBATCH: &str = r#"() { printf '%s\0' "$@" > "sbatch.$BASHPID"; local body; IFS= read -r -d '' body || true; ( exec() { printf '%s\0' "$@" > "job.$BASHPID"; }; SLURM_ARRAY_TASK_ID=3; eval "$body" ) || return 1; echo '4242;cluster'; }"#;

impl Fuzz {
    fn slurm(&mut self, rng: &mut Rng) {
        use emrl::experiment::shard::{slurm_script, SlurmJob};
        let control = rng.gen_bool(0.15);
        // Which field gets the control character, if any (0 emrl, 1 out, 2..5 command,
        // 6 partition, 7 time).
        let bad_field = rng.gen_range(0..8);
        let field = |rng: &mut Rng, k: usize| shell_string(rng, control && k == bad_field);
        let emrl = format!("/{}", field(rng, 0));
        let out = format!("/{}", field(rng, 1));
        let command: Vec<String> = (0..rng.gen_range(1..4))
            .map(|i| field(rng, 2 + i))
            .collect();
        let partition = rng.gen_bool(0.7).then(|| field(rng, 6));
        let time = rng.gen_bool(0.7).then(|| field(rng, 7));
        let shards = rng.gen_range(1..6);
        let cpus = rng.gen_range(1..5);
        let has_control = [&emrl, &out]
            .into_iter()
            .chain(&command)
            .chain(partition.iter())
            .chain(time.iter())
            .any(|s| s.chars().any(char::is_control));
        let job = SlurmJob {
            emrl: emrl.clone().into(),
            command: command.clone(),
            out: out.clone().into(),
            shards,
            partition: partition.clone(),
            time: time.clone(),
            cpus,
        };
        let script = match slurm_script(&job) {
            Err(e) => {
                let msg = e.to_string();
                assert!(
                    has_control
                        && matches!(e, emrl::experiment::ExperimentError::ScriptValue { .. })
                        && msg.lines().count() == 1
                        && msg.contains("without control characters"),
                    "refused: {msg}"
                );
                *self.rejected.entry("ScriptValue".into()).or_default() += 1;
                return;
            }
            Ok(s) => s,
        };
        assert!(
            !has_control,
            "a control character was written into the script"
        );
        self.accepted += 1;
        self.scratch += 1;
        let dir = self.dir.path().join(format!("slurm-{}", self.scratch));
        let run = dir.join("run");
        std::fs::create_dir_all(&run).unwrap();
        let file = dir.join("submit.sh");
        std::fs::write(&file, &script).unwrap();
        let o = std::process::Command::new("bash")
            .arg(&file)
            .current_dir(&run)
            .env("BASH_FUNC_mkdir%%", STUB_MKDIR)
            .env("BASH_FUNC_sbatch%%", STUB_SBATCH)
            .env_remove("SLURM_CPUS_PER_TASK")
            .output()
            .expect("bash runs");
        assert!(
            o.status.success(),
            "the script failed: {}\n{script}",
            String::from_utf8_lossy(&o.stderr)
        );
        // What each stub was called with, by kind.
        let mut calls: std::collections::BTreeMap<String, Vec<Vec<String>>> = Default::default();
        for e in std::fs::read_dir(&run).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            let kind = name.split('.').next().unwrap_or_default().to_string();
            assert!(
                ["mkdir", "sbatch", "job"].contains(&kind.as_str())
                    && name[kind.len()..].starts_with('.')
                    && name[kind.len() + 1..].bytes().all(|b| b.is_ascii_digit()),
                "an escape: the script made {name:?}\n{script}"
            );
            let bytes = std::fs::read(&p).unwrap();
            let text = String::from_utf8(bytes).expect("UTF-8 arguments");
            let args: Vec<String> = text
                .strip_suffix('\0')
                .unwrap_or(&text)
                .split('\0')
                .map(String::from)
                .collect();
            calls.entry(kind).or_default().push(args);
        }
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            2,
            "an escape: a file next to the script\n{script}"
        );
        let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<String>>();
        assert_eq!(
            calls["mkdir"],
            vec![v(&["-p", "--", &format!("{out}/slurm-logs")])]
        );
        let logs = format!("{}/slurm-logs", out.replace('%', "%%"));
        let mut opts = vec![format!("--cpus-per-task={cpus}")];
        opts.extend(partition.iter().map(|p| format!("--partition={p}")));
        opts.extend(time.iter().map(|t| format!("--time={t}")));
        let mut array = v(&["--parsable", "--job-name=emrl-shards"]);
        array.push(format!("--array=0-{}", shards - 1));
        array.extend(opts.iter().cloned());
        array.push(format!("--output={logs}/shard-%a.out"));
        let mut merge = v(&[
            "--parsable",
            "--job-name=emrl-merge",
            "--dependency=afterok:4242",
        ]);
        merge.extend(opts.iter().cloned());
        merge.push(format!("--output={logs}/merge.out"));
        let mut sbatch = calls["sbatch"].clone();
        sbatch.sort();
        let mut want = vec![array, merge];
        want.sort();
        assert_eq!(sbatch, want, "{script}");
        let mut shard_run = vec![emrl.clone()];
        shard_run.extend(command.iter().cloned());
        let mut merge_run = shard_run.clone();
        shard_run.extend(v(&[
            "--shard",
            &format!("3/{shards}"),
            "--jobs",
            "1",
            "--out",
            &out,
        ]));
        merge_run.extend(v(&["--merge", "--jobs", "1", "--out", &out]));
        let mut jobs = calls["job"].clone();
        jobs.sort();
        let mut want = vec![shard_run, merge_run];
        want.sort();
        assert_eq!(jobs, want, "{script}");
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert_eq!(
            stdout,
            format!(
                "emrl: shards: job 4242 (array 0-{l} of 0-{l}); merge: job 4242 (after all succeed)\nemrl: logs in {out}/slurm-logs; results in {out}\n",
                l = shards - 1
            )
        );
        self.steps += 1;
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// TOML parse errors quote the offending line over several lines; every other
/// error is one line.
fn one_line_or_toml(msg: &str) {
    if !msg.contains("TOML parse error") && !msg.contains(" --> ") && !msg.contains("\n  |") {
        one_line(msg);
    }
}

/// Plays up to `steps` steps of `agent` on `env`; every Q value must be finite.
fn play(agent: &mut dyn emrl::agent::Agent, env: &mut dyn Environment, steps: u64) -> u64 {
    let obs = env.reset(None);
    let Ok(mut a) = agent.begin_episode(&obs) else {
        return 0;
    };
    let mut q = vec![0.0; agent.num_actions()];
    for t in 0..steps {
        let Ok(o) = env.step(a) else { return t };
        agent.q_values(&o.observation, &mut q);
        let finite = q.iter().all(|x| x.is_finite());
        // A parameter set may drive Q out of range (say optimistic_value = 1e308):
        // the agent must then stop with an error, not act on it.
        match agent.step(o.reward, &o.observation, o.terminated, o.truncated) {
            Ok(Some(n)) => {
                assert!(finite, "the agent acted on a non-finite Q {q:?}");
                a = n
            }
            _ => return t + 1,
        }
    }
    steps
}

/// A file's lines with a few mutated: a value replaced, a line dropped,
/// duplicated or cut, a stray key added.
pub fn mutated_lines(rng: &mut Rng, text: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for _ in 0..rng.gen_range(1..4) {
        if lines.is_empty() {
            break;
        }
        let i = rng.gen_range(0..lines.len());
        match rng.gen_range(0..6) {
            0 | 1 => {
                if let Some(eq) = lines[i].find(" = ") {
                    let key = lines[i][..eq].to_string();
                    lines[i] = format!("{key} = {}", toml_text(rng));
                }
            }
            2 => {
                lines.remove(i);
            }
            3 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            4 => {
                let cut = rng.gen_range(0..=lines[i].len());
                let cut = (0..=cut)
                    .rev()
                    .find(|&c| lines[i].is_char_boundary(c))
                    .unwrap_or(0);
                lines[i].truncate(cut);
            }
            _ => lines.insert(i, format!("{} = {}", choose(rng, WORDS), toml_text(rng))),
        }
    }
    lines.join("\n")
}

fn toml_text(rng: &mut Rng) -> String {
    match rng.gen_range(0..7) {
        0 => format!("{:?}", pick_f64(rng)).replace("NaN", "nan"),
        1 => pick_i64(rng).to_string(),
        2 => format!("\"{}\"", choose(rng, WORDS)),
        3 => "true".into(),
        4 => format!("[{}, {}]", rng.gen_range(0..300), rng.gen_range(0..300)),
        5 => format!(
            "{{ initial = {:?}, decay = {:?} }}",
            pick_f64(rng),
            pick_f64(rng)
        )
        .replace("NaN", "nan"),
        _ => rng.gen_range(0..100_000).to_string(),
    }
}

/// Saved agents of every saveable method, trained for a few hundred steps.
fn saved_agent_texts() -> Vec<String> {
    use emrl::agent::run_episode;
    use emrl::agent::saved::{SavedAgent, TrainingInfo};
    use emrl::env::TimeLimit;
    let mut out = Vec::new();
    for (env_name, method, params) in [
        ("puddle-world", "online-em", ""),
        ("mountain-car", "online-em", "preset = \"paper\""),
        ("puddle-world", "online-lspi", ""),
        ("mountain-car", "sarsa-lambda", ""),
        ("robot-nav", "online-em", ""),
    ] {
        let domain = DomainSpec::from_table(env_name, &toml::Table::new()).expect("a domain");
        let mut env = domain.build().expect("it builds");
        let table: toml::Table = toml::from_str(params).expect("params");
        let mut agent = emrl::experiment::registry::build_agent(
            method,
            &table,
            env.bounds(),
            env.num_actions(),
            3,
        )
        .expect("an agent");
        for e in 0..3 {
            run_episode(
                agent.as_mut(),
                &mut TimeLimit::new(env.as_mut(), 150),
                Some(e),
            )
            .expect("an episode");
        }
        let saved = SavedAgent::new(
            agent.as_ref(),
            table,
            domain,
            None,
            TrainingInfo {
                episodes: 3,
                seed: 3,
                total_steps: 450,
            },
        )
        .expect("saveable");
        out.push(saved.to_json());
    }
    out
}

/// JSON text with a few values replaced (numbers by odd numbers, arrays shortened,
/// strings swapped, keys dropped).
pub fn mutated_json(rng: &mut Rng, text: &str) -> String {
    let mut v: serde_json::Value = serde_json::from_str(text).expect("valid JSON");
    for _ in 0..rng.gen_range(1..4) {
        mutate_value(rng, &mut v, 0);
    }
    serde_json::to_string(&v).expect("serializes")
}

fn mutate_value(rng: &mut Rng, v: &mut serde_json::Value, depth: u32) {
    use serde_json::Value;
    match v {
        Value::Object(m) if !m.is_empty() && (depth < 6 && rng.gen_bool(0.85)) => {
            let keys: Vec<String> = m.keys().cloned().collect();
            let k = choose(rng, &keys).clone();
            if rng.gen_bool(0.05) {
                m.remove(&k);
            } else {
                mutate_value(rng, m.get_mut(&k).expect("present"), depth + 1);
            }
        }
        Value::Array(a) if !a.is_empty() && (depth < 6 && rng.gen_bool(0.85)) => {
            if rng.gen_bool(0.1) {
                let n = rng.gen_range(0..a.len());
                a.truncate(n);
            } else {
                let i = rng.gen_range(0..a.len());
                mutate_value(rng, &mut a[i], depth + 1);
            }
        }
        _ => {
            *v = match rng.gen_range(0..6) {
                0 | 1 => {
                    let x = pick_f64(rng);
                    serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
                }
                2 => Value::from(pick_i64(rng)),
                3 => Value::from(choose(rng, WORDS).to_string()),
                4 => Value::from(-v.as_f64().unwrap_or(1.0)),
                _ => Value::Null,
            }
        }
    }
}

impl Default for Fuzz {
    fn default() -> Self {
        Fuzz::new()
    }
}

/// Resets, maybe sets a random state, and takes random steps (some with invalid
/// actions); every observation and reward must be finite. Returns the steps taken.
pub fn exercise(env: &mut dyn Environment, rng: &mut Rng) -> u64 {
    let mut steps = 0;
    let n = env.num_actions();
    assert!(n > 0, "{}: no actions", env.name());
    let seed = if rng.gen_bool(0.8) {
        Some(rng.gen())
    } else {
        None
    };
    let s = env.reset(seed);
    check_finite(env.name(), "reset observation", &s);
    assert!(
        env.bounds().contains(&s),
        "{}: reset gives {s:?} outside the bounds {:?}",
        env.name(),
        env.bounds()
    );
    if rng.gen_bool(0.3) {
        let dim = if rng.gen_bool(0.9) {
            env.bounds().dim()
        } else {
            rng.gen_range(0..4)
        };
        let state: Vec<f64> = (0..dim)
            .map(|i| {
                if rng.gen_bool(0.7) && i < env.bounds().dim() {
                    let (lo, hi) = (env.bounds().low[i], env.bounds().high[i]);
                    lo + rng.gen::<f64>() * (hi - lo)
                } else {
                    pick_f64(rng)
                }
            })
            .collect();
        if env.set_state(&state).is_ok() {
            check_finite(env.name(), "set state", env.state());
        }
    }
    for _ in 0..rng.gen_range(1..12) {
        let a = if rng.gen_bool(0.95) {
            rng.gen_range(0..n)
        } else {
            rng.gen_range(0..usize::MAX)
        };
        match env.step(a) {
            Ok(o) => {
                steps += 1;
                check_finite(env.name(), "observation", &o.observation);
                assert!(o.reward.is_finite(), "{}: reward {}", env.name(), o.reward);
                if o.terminated || o.truncated {
                    if rng.gen_bool(0.5) {
                        let s = env.reset(None);
                        check_finite(env.name(), "reset observation", &s);
                    } else {
                        break;
                    }
                }
            }
            Err(_) => {
                if rng.gen_bool(0.5) {
                    break;
                }
            }
        }
    }
    steps
}

/// The CLI prints an error on one line: a message must not hold a line break.
fn one_line(msg: &str) {
    assert!(
        msg.lines().count() <= 1 && !msg.contains('\r'),
        "an error message spans lines: {msg:?}"
    );
}

fn check_finite(env: &str, what: &str, v: &[f64]) {
    assert!(
        v.iter().all(|x| x.is_finite()),
        "{env}: non-finite {what} {v:?}"
    );
}

// ---------- generators ----------

fn choose<'a, T>(rng: &mut Rng, items: &'a [T]) -> &'a T {
    &items[rng.gen_range(0..items.len())]
}

/// A number from the nasty pool or a random magnitude.
pub fn pick_f64(rng: &mut Rng) -> f64 {
    const POOL: &[f64] = &[
        0.0,
        -0.0,
        1.0,
        -1.0,
        0.5,
        0.1,
        0.2,
        2.0,
        10.0,
        100.0,
        1e6,
        1e300,
        -1e300,
        f64::MAX,
        f64::MIN,
        f64::MIN_POSITIVE,
        5e-324,
        -5e-324,
        1e-300,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::EPSILON,
        0.196,
        0.65,
        20.0,
        15.0,
    ];
    match rng.gen_range(0..4) {
        0 => *choose(rng, POOL),
        1 => rng.gen_range(-2.0..25.0),
        2 => rng.gen_range(-1.0..1.0) * 10f64.powi(rng.gen_range(-320..309)),
        _ => f64::from_bits(rng.gen()),
    }
}

pub fn pick_i64(rng: &mut Rng) -> i64 {
    const POOL: &[i64] = &[
        0,
        1,
        2,
        3,
        4,
        13,
        98,
        100,
        1000,
        -1,
        -2,
        i64::MAX,
        i64::MIN,
        1 << 40,
        u32::MAX as i64,
    ];
    if rng.gen_bool(0.6) {
        *choose(rng, POOL)
    } else if rng.gen_bool(0.5) {
        rng.gen_range(-10..2000)
    } else {
        rng.gen()
    }
}

/// Text of a random YAML scalar or structure.
fn yaml_value(rng: &mut Rng, depth: u32) -> String {
    const WORDS: &[&str] = &[
        ".nan",
        ".NaN",
        ".inf",
        "-.inf",
        "1e400",
        "-1e400",
        "5e-324",
        "99999999999999999999",
        "-0",
        "0x10",
        "0o7",
        "1_000",
        "true",
        "false",
        "yes",
        "no",
        "~",
        "null",
        "\"\"",
        "''",
        "\"0.1\"",
        "map.pgm",
        "/dev/zero",
        "/",
        "..",
        "../map.pgm",
        "map.pgm\0",
        "\"\\u0000\"",
        "trinary",
        "scale",
        "raw",
        "fancy",
        "!!binary aGVsbG8=",
        "!!float 1",
        "!!str 1",
        "&a 1",
        "*a",
        "*nope",
        "{}",
        "[]",
        "[1, 2, 3]",
        "[0, 0, 0]",
        "[0, 0, 0, 0]",
        "{x: 1}",
        "|\n  text",
        ">-\n  x",
        "\"é\"",
        "2001-12-14",
        "12:30",
        "= ",
        "<<: {a: 1}",
        "0.",
        ".5",
        "+1",
        "1e",
        "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[",
    ];
    match rng.gen_range(0..6) {
        0 => choose(rng, WORDS).to_string(),
        1 => format!("{:?}", pick_f64(rng)),
        2 => pick_i64(rng).to_string(),
        3 if depth < 3 => {
            let n = rng.gen_range(0..6);
            let items: Vec<String> = (0..n).map(|_| yaml_value(rng, depth + 1)).collect();
            format!("[{}]", items.join(", "))
        }
        4 if depth < 3 => {
            let n = rng.gen_range(0..3);
            let items: Vec<String> = (0..n)
                .map(|i| format!("k{i}: {}", yaml_value(rng, depth + 1)))
                .collect();
            format!("{{{}}}", items.join(", "))
        }
        _ => format!("{}", pick_f64(rng)),
    }
}

/// Arbitrary bytes for the YAML file: random, token soup, or a mutated good file.
pub fn yaml_bytes(rng: &mut Rng) -> Vec<u8> {
    match rng.gen_range(0..4) {
        0 => {
            let n = rng.gen_range(0..300);
            (0..n).map(|_| rng.gen()).collect()
        }
        1 => {
            const TOKENS: &[&str] = &[
                "image",
                "resolution",
                "origin",
                "negate",
                "occupied_thresh",
                "free_thresh",
                "mode",
                "target",
                "width",
                "height",
                ":",
                ": ",
                "\n",
                "  ",
                "- ",
                "[",
                "]",
                "{",
                "}",
                ",",
                "'",
                "\"",
                "&a ",
                "*a",
                "!!",
                "? ",
                "#",
                "|",
                ">",
                "%YAML 1.2\n",
                "---\n",
                "...\n",
                "\t",
                "0.1",
                "1",
                "-1",
                ".nan",
                "map.pgm",
                "\\",
                "\r",
                "@",
                "`",
            ];
            let n = rng.gen_range(0..60);
            (0..n)
                .flat_map(|_| choose(rng, TOKENS).bytes().collect::<Vec<u8>>())
                .collect()
        }
        _ => {
            let mut b = GOOD_YAML.as_bytes().to_vec();
            for _ in 0..rng.gen_range(1..8) {
                let i = if b.is_empty() {
                    0
                } else {
                    rng.gen_range(0..b.len())
                };
                match rng.gen_range(0..4) {
                    0 if !b.is_empty() => b[i] = rng.gen(),
                    1 if !b.is_empty() => {
                        b.remove(i);
                    }
                    2 => b.insert(i, *choose(rng, b": []{},-\n\"'&*!#.0123456789e")),
                    _ => {
                        // Duplicate a slice (repeats keys, nests brackets).
                        let j = rng.gen_range(i..=b.len());
                        let piece = b[i..j].to_vec();
                        let at = rng.gen_range(0..=b.len());
                        b.splice(at..at, piece);
                    }
                }
            }
            b
        }
    }
}

/// A map YAML whose fields are kept, dropped, duplicated or replaced.
pub fn mutated_yaml(rng: &mut Rng) -> String {
    let mut out = String::new();
    let lines: Vec<&str> = GOOD_YAML.lines().collect();
    for line in &lines {
        let (key, value) = line.split_once(": ").unwrap();
        // Most fields stay (about one mutation per file); width/height are often left out.
        let choice = if matches!(key, "width" | "height") && rng.gen_bool(0.6) {
            if rng.gen_bool(0.7) {
                0
            } else {
                11
            }
        } else if rng.gen_bool(0.88) {
            11
        } else {
            rng.gen_range(0..5)
        };
        match choice {
            0 => {} // dropped
            1 | 2 => out.push_str(&format!("{key}: {}\n", yaml_value(rng, 0))),
            3 => {
                // A plausible value: a random number in the field's shape.
                let v = match key {
                    "origin" => format!(
                        "[{:?}, {:?}, {}]",
                        pick_f64(rng),
                        pick_f64(rng),
                        if rng.gen_bool(0.8) {
                            "0.0".into()
                        } else {
                            format!("{:?}", pick_f64(rng))
                        }
                    ),
                    "target" => format!(
                        "[{:?}, {:?}, {:?}, {:?}]",
                        pick_f64(rng),
                        pick_f64(rng),
                        pick_f64(rng),
                        pick_f64(rng)
                    ),
                    "width" | "height" | "negate" => pick_i64(rng).to_string(),
                    "image" => choose(
                        rng,
                        &[
                            "map.pgm",
                            "",
                            " ",
                            "/",
                            "/dev/zero",
                            "../x",
                            "a\u{0}b",
                            "ü.png",
                            "map.pgm\n  x",
                        ],
                    )
                    .to_string(),
                    "mode" => choose(rng, &["trinary", "scale", "raw", "Trinary", ""]).to_string(),
                    _ => format!("{:?}", pick_f64(rng)),
                };
                out.push_str(&format!("{key}: {v}\n"));
            }
            4 if rng.gen_bool(0.3) => {
                out.push_str(&format!("{line}\n{key}: {value}\n")); // duplicate key
            }
            _ => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    if rng.gen_bool(0.05) {
        out.push_str(&format!(
            "{}: 1\n",
            choose(rng, &["mdoe", "size", "colour", "free_tresh", "3", "[a]"])
        ));
    }
    out
}

fn image_field(yaml: &str) -> Option<String> {
    yaml.lines()
        .find_map(|l| l.strip_prefix("image: ").map(str::to_owned))
}

/// Arbitrary bytes, or a random small PGM / PPM / PBM / PNG (maybe corrupted).
pub fn random_image(rng: &mut Rng) -> Vec<u8> {
    let mut bytes = match rng.gen_range(0..12) {
        0 => {
            let n = rng.gen_range(0..200);
            (0..n).map(|_| rng.gen()).collect()
        }
        1..=3 => good_pgm(),
        4..=7 => {
            // PNM with a possibly lying header.
            let magic = *choose(
                rng,
                &[
                    "P5", "P5", "P5", "P2", "P2", "P6", "P3", "P4", "P1", "P7", "P0",
                ],
            );
            let (w, h): (i64, i64) = match rng.gen_range(0..10) {
                0..=4 => (12, 10),
                5..=8 => (rng.gen_range(0..14), rng.gen_range(0..12)),
                _ => (pick_i64(rng), pick_i64(rng)),
            };
            let maxval: i64 = *choose(rng, &[255, 255, 1, 65535, 0, 70000, 15]);
            let header = if matches!(magic, "P4" | "P1") {
                format!("{magic}\n{w} {h}\n")
            } else {
                format!("{magic}\n{w} {h}\n{maxval}\n")
            };
            let mut b = header.into_bytes();
            let want = (w.clamp(0, 64) * h.clamp(0, 64)) as usize
                * if magic == "P6" { 3 } else { 1 }
                * if maxval > 255 { 2 } else { 1 };
            let n = if rng.gen_bool(0.8) {
                want
            } else {
                rng.gen_range(0..(want + 10))
            };
            if magic == "P2" || magic == "P3" || magic == "P1" {
                for _ in 0..n {
                    b.extend(format!("{} ", rng.gen_range(0..=(maxval.max(1) as u32 + 2))).bytes());
                }
            } else {
                let bright = rng.gen_bool(0.7);
                b.extend((0..n).map(|_| {
                    if bright && rng.gen_bool(0.8) {
                        254
                    } else {
                        rng.gen()
                    }
                }));
            }
            b
        }
        _ => {
            let (w, h) = if rng.gen_bool(0.5) {
                (12, 10)
            } else {
                (rng.gen_range(1..14u32), rng.gen_range(1..12u32))
            };
            let ct = *choose(
                rng,
                &[
                    image::ExtendedColorType::L8,
                    image::ExtendedColorType::La8,
                    image::ExtendedColorType::Rgb8,
                    image::ExtendedColorType::Rgba8,
                    image::ExtendedColorType::L16,
                    image::ExtendedColorType::Rgba16,
                ],
            );
            let n = (w * h) as usize * ct.bits_per_pixel() as usize / 8;
            let bright = rng.gen_bool(0.7);
            let data: Vec<u8> = (0..n)
                .map(|_| {
                    if bright && rng.gen_bool(0.9) {
                        255
                    } else {
                        rng.gen()
                    }
                })
                .collect();
            png_bytes(&data, w, h, ct)
        }
    };
    // Corrupt a few bytes sometimes.
    if !bytes.is_empty() && rng.gen_bool(0.1) {
        for _ in 0..rng.gen_range(1..4) {
            let i = rng.gen_range(0..bytes.len());
            bytes[i] = rng.gen();
        }
    }
    if !bytes.is_empty() && rng.gen_bool(0.05) {
        let cut = rng.gen_range(0..bytes.len());
        bytes.truncate(cut);
    }
    bytes
}

/// `data` encoded as a PNG.
#[cfg(feature = "png")]
fn png_bytes(data: &[u8], w: u32, h: u32, ct: image::ExtendedColorType) -> Vec<u8> {
    let mut out = Vec::new();
    use image::ImageEncoder;
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(data, w, h, ct)
        .expect("encoding a PNG");
    out
}

/// Without the `png` feature there is no encoder: the PNG signature and the raw
/// pixels (an undecodable PNG, which the map loader must refuse without panicking).
/// The random draws are the same as with the feature.
#[cfg(not(feature = "png"))]
fn png_bytes(data: &[u8], _w: u32, _h: u32, _ct: image::ExtendedColorType) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    out.extend_from_slice(data);
    out
}

pub fn env_name(rng: &mut Rng) -> String {
    if rng.gen_bool(0.95) {
        choose(rng, ENV_NAMES).to_string()
    } else {
        choose(rng, &["", "puddle-wrld", "Boyan-Chain", "robot", "x\u{0}"]).to_string()
    }
}

/// A random TOML value; `key` steers it toward the field's type some of the time.
pub fn toml_value(rng: &mut Rng, key: &str, good_map: &Path, depth: u32) -> toml::Value {
    use toml::Value;
    if key == "map" && rng.gen_bool(0.8) {
        let m = good_map.display().to_string();
        let choices = [
            "s1",
            "s2",
            "s1",
            "s2",
            m.as_str(),
            m.as_str(),
            m.as_str(),
            "",
            " ",
            "/dev/zero",
            "/",
            "/nonexistent/m.yaml",
            "s3",
            ".",
        ];
        return Value::String(choose(rng, &choices).to_string());
    }
    match rng.gen_range(0..8) {
        0 => Value::Integer(pick_i64(rng)),
        1 | 2 => Value::Float(pick_f64(rng)),
        3 => Value::Boolean(rng.gen()),
        4 => Value::String(
            choose(
                rng,
                &["rl-glue", "gymnasium", "", "x", "s1", "1", "nan", "RL-Glue"],
            )
            .to_string(),
        ),
        5 if depth < 2 => {
            let n = *choose(rng, &[0usize, 1, 2, 2, 2, 3, 4, 4, 4, 5]);
            Value::Array(
                (0..n)
                    .map(|_| toml_value(rng, key, good_map, depth + 1))
                    .collect(),
            )
        }
        6 if depth < 2 => {
            let mut t = toml::Table::new();
            t.insert("a".into(), toml_value(rng, "", good_map, depth + 1));
            Value::Table(t)
        }
        _ => Value::Float(rng.gen_range(-1.0..25.0)),
    }
}

pub fn random_table(rng: &mut Rng, env: &str, good_map: &Path) -> toml::Table {
    let keys = DomainSpec::keys(env).unwrap_or(&[]);
    let mut t = toml::Table::new();
    for _ in 0..rng.gen_range(0..5) {
        let key = if !keys.is_empty() && rng.gen_bool(0.9) {
            choose(rng, keys).to_string()
        } else {
            choose(rng, &["nosie", "size", "", "env", "n ", "radius", "start"]).to_string()
        };
        let v = toml_value(rng, &key, good_map, 0);
        t.insert(key, v);
    }
    t
}

/// A `KEY=VALUE` string (sometimes without `=`, with an empty key, or odd text).
pub fn set_item(rng: &mut Rng, env: &str, good_map: &Path) -> String {
    let keys = DomainSpec::keys(env).unwrap_or(&[]);
    let key = if !keys.is_empty() && rng.gen_bool(0.85) {
        choose(rng, keys).to_string()
    } else {
        choose(
            rng,
            &["", " ", "nosie", "a.b", "\"n\"", "[x]", "=", "env", "n\n"],
        )
        .to_string()
    };
    let value = match rng.gen_range(0..6) {
        0 => toml_value(rng, &key, good_map, 0).to_string(),
        1 => choose(
            rng,
            &[
                "1e400",
                "-1e400",
                "nan",
                "+inf",
                "-inf",
                "-0",
                "[1,2",
                "{a=1}",
                "\"str",
                "1\nn=2",
                "[0.2, 0.5]",
                "[.5, 1]",
                "0x10",
                "1_0",
                "98",
                "3",
                "2",
                "true",
                "gymnasium",
                "'rl-glue'",
                "",
                " ",
                "=",
                "==",
                "1979-05-27",
                "[[]]",
                "[nan, 0.5]",
                "[1e400, 0]",
                "18446744073709551616",
                "9223372036854775807",
            ],
        )
        .to_string(),
        2 => format!("{:?}", pick_f64(rng)),
        3 => pick_i64(rng).to_string(),
        4 => {
            let n = rng.gen_range(0..12);
            (0..n)
                .map(|_| {
                    *choose(
                        rng,
                        &[
                            '0', '1', '.', 'e', '-', '+', '[', ']', ',', '"', '\'', 'a', ' ', '=',
                            '\n', 'é', '\u{0}',
                        ],
                    )
                })
                .collect()
        }
        _ => {
            let n = rng.gen_range(0..8);
            (0..n)
                .map(|_| char::from_u32(rng.gen_range(0..0x11000)).unwrap_or('?'))
                .collect()
        }
    };
    match rng.gen_range(0..20) {
        0 => format!("{key}{value}"),
        1 => format!("={value}"),
        _ => format!("{key}={value}"),
    }
}
