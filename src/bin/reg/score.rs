//! PLACEHOLDER (in progress this session): `reg score`.

/// Arguments of `reg score`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `reg score`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("reg score is not implemented yet")
}
