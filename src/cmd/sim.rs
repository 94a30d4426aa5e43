//! `ucavlink sim` (being built).
#[derive(clap::Args, Debug, Default)]
pub struct SimArgs {}

pub fn run(_args: SimArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ucavlink sim` is not built yet")
}
