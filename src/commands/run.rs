//! `frictiond run`: the daemon.

use std::path::Path;

pub fn run(config_path: &Path, interface: Option<&str>) -> anyhow::Result<()> {
    // Logs go to stderr, which systemd puts in the journal; RUST_LOG overrides the level.
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false);
    // systemd sets JOURNAL_STREAM when stderr goes to the journal, which stamps every line
    // itself: a second timestamp would only take space in `journalctl`.
    if std::env::var_os("JOURNAL_STREAM").is_some() {
        logs.without_time().init();
    } else {
        logs.init();
    }
    let (config, pipeline) = super::load_gateway(config_path)?;
    let iface = interface
        .map(str::to_string)
        .or_else(|| config.can.as_ref().map(|c| c.interface.clone()))
        .ok_or_else(|| anyhow::anyhow!("{}: no can.interface", config_path.display()))?;
    frictiond::daemon::run(config_path, &iface, pipeline, config.estimator.rate_hz)?;
    Ok(())
}
