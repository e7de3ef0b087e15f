//! `emrl train`: train one agent on one domain and save it (`--save agent.json`).
//!
//! The domain comes from `--env` + `--set KEY=VALUE` (as `rollout`), the agent
//! from `--method` + `--param KEY=VALUE` through the experiments' method
//! registry (a dotted key, `rbf.width=1`, sets a field of a sub-table). The
//! environment's stream is seeded once, at the first reset, from
//! `derive_seed(seed, ["train", "env"])`, the agent's from `["train", "agent"]`.

use super::rollout::env_help;
use anyhow::{bail, Context, Result};
use emrl::agent::run_episode;
use emrl::agent::saved::{SavedAgent, TrainingInfo};
use emrl::env::DomainSpec;
use emrl::env::TimeLimit;
use emrl::seed::derive_seed;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct TrainArgs {
    /// The domain (its env name).
    #[arg(long, help = env_help())]
    pub env: String,
    /// A domain parameter, KEY=VALUE (VALUE read as TOML; else a string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The method: online-em, lstd, online-lspi, sarsa-lambda or cluster-rmax.
    #[arg(long)]
    pub method: String,
    /// A method parameter, KEY=VALUE (dotted keys for sub-tables: rbf.width=1).
    #[arg(long = "param", value_name = "KEY=VALUE")]
    pub param: Vec<String>,
    /// Fold a policy into the domain for policy evaluation (uniform-random; lstd needs it).
    #[arg(long)]
    pub policy: Option<String>,
    /// Training episodes.
    #[arg(long)]
    pub episodes: usize,
    /// Base seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where to write the saved agent (JSON).
    #[arg(long)]
    pub save: PathBuf,
}

/// `KEY=VALUE` items as a table; a dotted key nests (`rbf.width=1` → `[rbf] width = 1`).
pub fn nested_table(items: &[String], option: &str) -> Result<toml::Table> {
    let flat = emrl::settings::settings_table(items)
        .map_err(|e| anyhow::anyhow!("{}", e.to_string().replacen("--set", option, 1)))?;
    let mut out = toml::Table::new();
    for (key, value) in flat {
        let parts: Vec<&str> = key.split('.').map(str::trim).collect();
        if parts.iter().any(|p| p.is_empty()) {
            bail!("{option} {key}: a dotted key needs a name between the dots");
        }
        let mut t = &mut out;
        for p in &parts[..parts.len() - 1] {
            let entry = t
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            t = match entry {
                toml::Value::Table(sub) => sub,
                _ => bail!("{option} {key}: '{p}' is given both as a value and as a table"),
            };
        }
        let last = parts[parts.len() - 1];
        if t.insert(last.to_string(), value).is_some() {
            bail!("{option} {key}: given twice");
        }
    }
    Ok(out)
}

pub fn run(args: TrainArgs) -> Result<()> {
    check_episodes(args.episodes)?;
    // Fail before training, not after, when the file cannot be written there.
    check_writable(&args.save)?;
    let domain_table = nested_table(&args.set, "--set")?;
    let mut domain = DomainSpec::from_table(&args.env, &domain_table)?;
    // A map file is saved by its absolute path, so `evaluate` reads the same file
    // from any folder; its files are read once, here, and their digests saved.
    domain.make_paths_absolute();
    let loaded = domain.load(None)?;
    let inputs = loaded.input_files();
    let params = nested_table(&args.param, "--param")?;
    let env_seed = derive_seed(args.seed, &["train".into(), "env".into()]);
    let agent_seed = derive_seed(args.seed, &["train".into(), "agent".into()]);
    let env = with_policy(loaded.build(0), args.policy.as_deref(), env_seed)?;
    let mut agent = emrl::experiment::build_agent(
        &args.method,
        &params,
        env.bounds(),
        env.num_actions(),
        agent_seed,
    )
    .map_err(|e| anyhow::anyhow!("--method {} / --param: {e}", args.method))?;
    let r_max = domain.info().reward_range[1];
    if let Some(short) = emrl::experiment::registry::optimism_shortfall(agent.as_ref(), Some(r_max))
    {
        bail!(
            "--method {} / --param on {}: {short}",
            args.method,
            args.env
        );
    }
    if agent.saved_state().is_none() {
        bail!(
            "--method {}: this method cannot be saved (online-em, lstd, online-lspi, sarsa-lambda and cluster-rmax can; cluster-rmax not with greedy_point = act or both)",
            args.method
        );
    }
    let mut env = TimeLimit::or_cap(env, super::STEP_CAP);
    // Only the last 10 returns are reported: memory does not grow with --episodes.
    let mut tail = std::collections::VecDeque::with_capacity(10);
    for ep in 0..args.episodes {
        let seed = (ep == 0).then_some(env_seed);
        let r = run_episode(agent.as_mut(), &mut env, seed)
            .map_err(|e| anyhow::anyhow!("training: {}", e.describe(ep + 1)))?;
        if tail.len() == 10 {
            tail.pop_front();
        }
        tail.push_back(r.ret);
    }
    let d = agent.diagnostics();
    // online-em's table is saved resolved (preset and defaults written out), so a
    // later change of the defaults does not change what a saved file means
    let params = if args.method == "online-em" {
        let p = emrl::agent::online_em::OnlineEmParams::from_table(&params)
            .map_err(|e| anyhow::anyhow!("--param: {e}"))?;
        toml::Table::try_from(&p)?
    } else {
        params
    };
    let mut saved = SavedAgent::new(
        agent.as_ref(),
        params,
        domain,
        args.policy.clone(),
        TrainingInfo {
            episodes: args.episodes,
            seed: args.seed,
            total_steps: d.total_steps,
        },
    )?;
    // The files as they were when training started.
    saved.inputs = inputs;
    saved
        .save(&args.save)
        .with_context(|| format!("saving the agent to {}", args.save.display()))?;
    let line = serde_json::json!({
        "saved": args.save.display().to_string(),
        "method": args.method,
        "env": args.env,
        "episodes": args.episodes,
        "total_steps": d.total_steps,
        "basis_size": d.basis_size,
        "ill_conditioned_solves": d.ill_conditioned_solves,
        "mean_return_last_10": tail.iter().sum::<f64>() / tail.len() as f64,
    });
    println!("{line}");
    Ok(())
}

/// `--episodes` of `train` and `evaluate`: 1 to
/// [`MAX_EPISODES`](emrl::experiment::spec::MAX_EPISODES), as in experiment files.
pub fn check_episodes(episodes: usize) -> Result<()> {
    let max = emrl::experiment::spec::MAX_EPISODES;
    if episodes == 0 || episodes > max {
        bail!("--episodes: found {episodes}, allowed 1..={max}");
    }
    Ok(())
}

/// Checks that the agent file `path` can be written, before any training: it is a
/// regular file or a new name (not a link, a FIFO or a device), its
/// folder exists, it is not a folder itself, and a file can be created beside it
/// (the temporary file the save writes first; removed again).
fn check_writable(path: &std::path::Path) -> Result<()> {
    let shown = path.display();
    // Only a regular file or a new name: a link is not written through (nor replaced),
    // a FIFO or a device is not replaced by a JSON file.
    match emrl::experiment::files::special_kind(path) {
        None | Some("a folder") => {}
        Some(kind) => bail!(
            "--save {shown}: is {kind}; the agent is written only to a regular file or a new \
             name, never through a link or into a special file: remove it, or choose another name"
        ),
    }
    if path.is_dir() {
        bail!("--save {shown}: is a folder; give the agent file's name, e.g. {shown}/agent.json");
    }
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    if !dir.is_dir() {
        bail!(
            "--save {shown}: the folder {} does not exist",
            dir.display()
        );
    }
    let probe = emrl::experiment::files::temp_path(path);
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(|e| anyhow::anyhow!("--save {shown}: cannot write in {}: {e}", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// `env` with `policy` folded in (as a saved agent's `build_env` does).
fn with_policy(
    env: Box<dyn emrl::env::Environment>,
    policy: Option<&str>,
    seed: u64,
) -> Result<Box<dyn emrl::env::Environment>> {
    Ok(match policy {
        None => env,
        Some("uniform-random") => Box::new(emrl::env::UniformPolicy::new(env, seed)),
        Some(other) => bail!("--policy: found '{other}', expected uniform-random"),
    })
}
