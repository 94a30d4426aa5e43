//! `ucavlink replay` (being built).
#[derive(clap::Args, Debug, Default)]
pub struct ReplayArgs {}

pub fn run(_args: ReplayArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ucavlink replay` is not built yet")
}
