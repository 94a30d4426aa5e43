//! `ucavlink gateway` (being built).
#[derive(clap::Args, Debug, Default)]
pub struct GatewayArgs {}

pub fn run(_args: GatewayArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ucavlink gateway` is not built yet")
}
