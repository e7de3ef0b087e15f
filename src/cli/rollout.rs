//! `emrl rollout`: step one domain with a given action sequence (not yet wired to the domains).

use anyhow::{bail, Result};

#[derive(clap::Args)]
pub struct RolloutArgs {
    /// The domain: boyan-chain, puddle-world, mountain-car or robot-nav.
    #[arg(long)]
    pub env: String,
}

pub fn run(args: RolloutArgs) -> Result<()> {
    bail!("rollout: unknown env '{}'", args.env)
}
