//! PLACEHOLDER (in progress this session): `reg bench`.

/// Arguments of `reg bench`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `reg bench`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("reg bench is not implemented yet")
}
