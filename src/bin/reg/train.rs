//! PLACEHOLDER (in progress this session): `reg train`.

/// Arguments of `reg train`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `reg train`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("reg train is not implemented yet")
}
