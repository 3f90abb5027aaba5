//! `emslev agent`: on a host of a placed run, starts the node processes `[placement]` puts
//! there when an authenticated `emslev run` asks (see `emslev_cosim::agent`).

use crate::usage;
use anyhow::Result;

/// `emslev agent`
#[derive(Debug, clap::Args)]
pub struct AgentArgs {
    /// This host's name, as `[placement]` calls it (`host = "…"`).
    #[arg(long, value_name = "NAME")]
    pub host: String,
    /// The Zenoh endpoint to listen on, `tcp/ADDRESS:PORT` (the scenario's
    /// `[placement.hosts.<NAME>] agent`).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: String,
    /// The launchers allowed: a file of lines `user:password`, readable by its owner only
    /// (chmod 600). A launcher presents one with `emslev run --credentials FILE`; a session
    /// with no such user is refused before it can ask anything.
    #[arg(long, value_name = "FILE")]
    pub users: emslev_sys::InFile,
}

/// Runs the agent until SIGINT or SIGTERM; stops the nodes it started then.
pub fn agent(a: AgentArgs) -> Result<i32> {
    let host = &a.host;
    let ok = !host.is_empty()
        && host.len() <= 64
        && host
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if !ok {
        return Err(usage(format!(
            "--host {host:?}: a host name is 1 to 64 letters, digits, `-`, `_` or `.`"
        )));
    }
    emslev_cosim::scenario::check_endpoint(&a.listen)
        .map_err(|e| usage(format!("--listen {}: {e}", a.listen)))?;
    emslev_cosim::agent::check_users_file(&a.users).map_err(|e| usage(format!("--users {e}")))?;
    let exe = std::env::current_exe()?;
    let bin_dir = exe
        .parent()
        .ok_or_else(|| anyhow::anyhow!("no directory of {}", exe.display()))?
        .to_path_buf();
    let stop = emslev_cosim::transport::StopFlag::on_signals()
        .map_err(|e| anyhow::anyhow!("cannot install signal handlers: {e}"))?;
    let o = emslev_cosim::agent::AgentOptions {
        host: a.host.clone(),
        listen: a.listen.clone(),
        users: a.users.0.clone(),
        bin_dir,
    };
    emslev_cosim::agent::serve(&o, stop, &|l| errln!("[agent {}] {l}", a.host))
        .map_err(|e| anyhow::anyhow!(e))?;
    Ok(0)
}
