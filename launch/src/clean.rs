//! `emslev clean`: removes what iceoryx2 keeps of a run whose nodes are all gone.

use crate::usage;
use anyhow::{anyhow, bail, Result};
use emslev_cosim::transport::iox::{remove_run_files, run_files, validate_run_id};

/// `emslev clean --run-id ID`.
pub fn clean(run_id: &str) -> Result<()> {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    validate_run_id(run_id).map_err(usage)?;
    emslev_cosim::transport::iox::quiet_logs();
    let cfg = emslev_cosim::transport::iox::config(run_id).map_err(|e| anyhow!("{e}"))?;
    let mut alive = Vec::new();
    let mut dead = 0;
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        match state {
            NodeState::Alive(n) => alive.push(format!("{:?}", n.id())),
            NodeState::Dead(n) => {
                dead += 1;
                let _ = n.try_remove_stale_resources();
            }
            _ => {}
        }
        CallbackProgression::Continue
    });
    if !alive.is_empty() {
        return Err(usage(format!(
            "run {run_id} still has live nodes: {}",
            alive.join(", ")
        )));
    }
    let removed = remove_run_files(run_id)?;
    outln!(
        "run {run_id}: {dead} dead node(s) cleaned, {} file(s) removed",
        removed.len()
    );
    let left = run_files(run_id);
    if !left.is_empty() {
        bail!("could not remove {:?}", left);
    }
    Ok(())
}
