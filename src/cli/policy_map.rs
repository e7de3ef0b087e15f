//! `emrl policy-map --agent agent.json --out map.png`: the saved agent's greedy
//! action on a grid of positions (the first two state dimensions; any others at
//! the middle of their range), drawn as arrows (`.png` and `.svg`). On robot-nav
//! the arrows lie over the map with its obstacles and target; positions the
//! environment does not allow (in an obstacle) get no arrow. Each action's arrow is
//! the domain's own ([`emrl::env::DomainInfo::action_directions`]; e.g. Mountain
//! Car's push left / coast / push right lie along the position axis, coast a dot).

use anyhow::{bail, Context, Result};
use emrl::agent::saved::SavedAgent;
use emrl::agent::Agent;
use emrl::env::{Bounds, MapRaster};
use emrl::experiment::runner::PolicyPoint;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct PolicyMapArgs {
    /// A file written by `emrl train --save`.
    #[arg(long)]
    pub agent: PathBuf,
    /// The image to write (`.png`; an `.svg` is written next to it).
    #[arg(long)]
    pub out: PathBuf,
    /// Grid points per dimension, NX,NY.
    #[arg(long, default_value = "25,25", value_name = "NX,NY")]
    pub grid: String,
}

fn parse_grid(text: &str) -> Result<[usize; 2]> {
    let v: Vec<&str> = text.split(',').map(str::trim).collect();
    let n = |s: &str| s.parse::<usize>().ok().filter(|n| (1..=500).contains(n));
    match v.as_slice() {
        [a, b] => match (n(a), n(b)) {
            (Some(x), Some(y)) => Ok([x, y]),
            _ => bail!("--grid: found '{text}', expected NX,NY with integers in 1..=500"),
        },
        _ => bail!("--grid: found '{text}', expected NX,NY (e.g. 25,25)"),
    }
}

pub fn run(args: PolicyMapArgs) -> Result<()> {
    let grid = parse_grid(&args.grid)?;
    // Where the pictures go, checked before any work.
    if args.out.is_dir() {
        bail!(
            "--out {0}: is a folder; give the pictures' name, e.g. {0}/policy.png (it writes .png and .svg)",
            args.out.display()
        );
    }
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            bail!(
                "--out {}: the folder {} does not exist",
                args.out.display(),
                dir.display()
            );
        }
    }
    let saved = SavedAgent::load(&args.agent)?;
    super::evaluate::note_unchecked(&saved);
    let agent = saved.policy_agent()?;
    let mut env = saved.build_env(0)?;
    let b = env.bounds().clone();
    if b.dim() < 2 {
        bail!(
            "{}: the domain '{}' has {} state dimension(s); a policy map needs 2 or more",
            args.agent.display(),
            saved.domain.env_name(),
            b.dim()
        );
    }
    // The domain's arrows and map (robot-nav: its obstacles and target).
    let dirs = saved.domain.info().action_directions;
    let map = saved.load_domain()?.map_raster();
    // Other domains: the state box as the frame (no obstacles), so edge arrows are not clipped.
    let map = map.or_else(|| {
        Some(MapRaster {
            bounds: Bounds::new(b.low[..2].to_vec(), b.high[..2].to_vec()),
            blocked: Vec::new(),
            target: None,
        })
    });
    let mut points = Vec::with_capacity(grid[0] * grid[1]);
    for iy in 0..grid[1] {
        for ix in 0..grid[0] {
            let x = b.low[0] + (ix as f64 + 0.5) * b.range(0) / grid[0] as f64;
            let y = b.low[1] + (iy as f64 + 0.5) * b.range(1) / grid[1] as f64;
            let mut s: Vec<f64> = b
                .low
                .iter()
                .zip(&b.high)
                .map(|(l, h)| 0.5 * (l + h))
                .collect();
            s[0] = x;
            s[1] = y;
            env.reset(None);
            let action = env.set_state(&s).is_ok().then(|| agent.greedy_action(&s));
            let d = action.and_then(|a| dirs.as_ref().and_then(|v| v.get(a).copied().flatten()));
            points.push(PolicyPoint {
                x,
                y,
                action,
                dx: d.map(|d| d[0]),
                dy: d.map(|d| d[1]),
            });
        }
    }
    let stem = args.out.with_extension("");
    let title = format!(
        "{} on {}: greedy actions",
        saved.method,
        saved.domain.env_name()
    );
    emrl::plot::plot_policy(&stem, &title, map.as_ref(), &points)
        .with_context(|| format!("drawing {}", args.out.display()))?;
    println!(
        "{}",
        serde_json::json!({"png": stem.with_extension("png").display().to_string(), "svg": stem.with_extension("svg").display().to_string(), "points": points.len()})
    );
    Ok(())
}
