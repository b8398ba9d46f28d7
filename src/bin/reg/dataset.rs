//! PLACEHOLDER (in progress this session): `reg dataset`.

/// Arguments of `reg dataset`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `reg dataset`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("reg dataset is not implemented yet")
}
