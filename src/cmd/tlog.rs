//! `ucavlink tlog` (being built).
#[derive(clap::Args, Debug, Default)]
pub struct TlogArgs {}

pub fn run(_args: TlogArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ucavlink tlog` is not built yet")
}
