//! PLACEHOLDER (in progress this session): `reg collect`.

/// Arguments of `reg collect`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `reg collect`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("reg collect is not implemented yet")
}
