//! Supervising a run of node processes: spawn ([`super::spawn`]), watch (every 50 ms: take
//! what happened and hand it to the judgement, [`super::watch`]), stop (SIGTERM, then SIGKILL).
//! Only this file touches processes, signals and the launcher's progress subscription.

use super::spawn::{self, Child, Remote, Started};
use super::watch::{after, Next, Outcome, Report, Seen, Setup, Watch};
use super::{now, RunArgs, RunAuth};
use crate::usage;
use anyhow::{anyhow, Result};
use emslev_cosim::graph::Graph;
use emslev_cosim::launch_spec::shell_line;
use emslev_cosim::msg::{progress_topic, Header, ProgressMsg};
use emslev_cosim::node::{proc_stat, process_is_stopped};
use emslev_cosim::placement::Layout;
use emslev_cosim::transport::iox::Iceoryx2;
use emslev_cosim::transport::routed::Routed;
use emslev_cosim::transport::zenoh::{Endpoints, Zenoh};
use emslev_cosim::transport::{Receive, StopFlag, Transport, TransportError, WaitStrategy};
use emslev_cosim::Scenario;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::time::Duration;

/// The launcher's buses: iceoryx2, and Zenoh too in a placed run.
enum LauncherBus {
    Local(Iceoryx2),
    Placed(Box<Routed>),
}

impl LauncherBus {
    fn iox(&self) -> &Iceoryx2 {
        match self {
            LauncherBus::Local(i) => i,
            LauncherBus::Placed(r) => r.local(),
        }
    }
}

/// The status of an ended process in words.
pub fn describe(status: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(s)) => format!("signal {s}{}", if s == 9 { " (SIGKILL)" } else { "" }),
        _ => "unknown status".into(),
    }
}

/// The launcher's subscription to the nodes' progress: over iceoryx2, and in a placed run
/// over Zenoh for the other hosts' nodes too.
fn progress_bus(
    run_id: &str,
    layout: Option<&std::sync::Arc<Layout>>,
    auth: &RunAuth,
) -> Result<(LauncherBus, Box<dyn Receive<ProgressMsg>>)> {
    let stop = StopFlag::new();
    let iox = Iceoryx2::new(run_id, "launch", stop.clone(), WaitStrategy::Sleep).map_err(|e| {
        match e {
            // Another user's files: refused before anything starts.
            TransportError::NotOurs(_) => usage(e),
            e => anyhow!("{e}"),
        }
    })?;
    Ok(match layout {
        None => {
            let sub = iox
                .subscriber(&progress_topic())
                .map_err(|e| anyhow!("{e}"))?;
            (LauncherBus::Local(iox), Box::new(sub))
        }
        Some(l) => {
            let me = l.launcher;
            let (listen, connect) = l.endpoints(me);
            let z = Zenoh::new(
                run_id,
                emslev_cosim::placement::LAUNCHER,
                stop,
                WaitStrategy::Sleep,
                &Endpoints {
                    listen,
                    connect,
                    link_auth: auth.link.as_ref().map(|(f, _)| f.clone()),
                },
            )
            .map_err(|e| anyhow!("{e}"))?;
            let r = Routed::new(iox, Some(z), l.clone(), me);
            let sub = r
                .subscriber(&progress_topic())
                .map_err(|e| anyhow!("{e}"))?;
            (LauncherBus::Placed(Box::new(r)), Box::new(sub))
        }
    })
}

/// The progress line on stderr: simulated time, ticks/s, ETA (in place on a terminal, every
/// 5 s otherwise).
struct Meter {
    start: std::time::Instant,
    last_print: std::time::Instant,
    mark: (std::time::Instant, u64),
    rate: f64,
    tty: bool,
}

impl Meter {
    fn new() -> Self {
        Self {
            start: now(),
            last_print: now(),
            mark: (now(), 0),
            rate: 0.0,
            tty: std::io::IsTerminal::is_terminal(&std::io::stderr()),
        }
    }

    fn show(&mut self, tick: u64, total: u64, tick_s: f64) {
        if self.mark.0.elapsed().as_secs_f64() >= 1.0 {
            self.rate =
                tick.saturating_sub(self.mark.1) as f64 / self.mark.0.elapsed().as_secs_f64();
            self.mark = (now(), tick);
        }
        let every = if self.tty { 0.2 } else { 5.0 };
        if self.last_print.elapsed().as_secs_f64() >= every
            && self.start.elapsed().as_secs_f64() > 1.0
        {
            self.last_print = now();
            let eta = if self.rate > 0.0 {
                format!("{:.0} s", total.saturating_sub(tick) as f64 / self.rate)
            } else {
                "-".into()
            };
            let line = format!(
                "[launch] sim {:.3}/{:.3} s | {:.0} ticks/s | ETA {eta}",
                tick as f64 * tick_s,
                total as f64 * tick_s,
                self.rate
            );
            if self.tty {
                err!("\r{line}   ");
            } else {
                errln!("{line}");
            }
        }
    }

    fn done(&self) {
        if self.tty {
            errln!();
        }
    }
}

/// How a node process is named in a failure: its binary, and for an FMU node the instances and
/// their FMU files (a crash inside an FMU's library names the FMU).
fn node_label(role: &spawn::Role, s: &Scenario) -> String {
    if role.bin != "fmu-node" {
        return role.bin.clone();
    }
    let fmus: Vec<String> = role
        .name
        .split('+')
        .filter_map(|n| s.blocks.get(n).map(|b| format!("{n}: {}", b.fmu.display())))
        .collect();
    format!("{} ({})", role.bin, fmus.join(", "))
}

/// Starts the run's node processes, watches them to the end, stops them on a failure or a
/// signal. Returns the outcome, the wall time and the paced node's overruns.
pub async fn supervise(
    a: &RunArgs,
    (s, g): (&Scenario, &Graph),
    run_id: &str,
    (resolved, part): (&std::path::Path, &std::path::Path),
    layout: Option<std::sync::Arc<Layout>>,
    auth: &RunAuth,
    interrupt: &StopFlag,
) -> Result<(Outcome, f64, u64)> {
    let plan = spawn::plan(a, s, g, layout.as_deref());
    let scenario_shown =
        a.s.scenario
            .as_deref()
            .unwrap_or(resolved)
            .display()
            .to_string();
    let external_hint = format!(
        "python3 examples/python/pd_controller.py --run-id {run_id} --scenario {scenario_shown}"
    );
    for x in &plan.external {
        errln!(
            "[launch] waiting for the external {x}: python3 examples/python/pd_controller.py --run-id {run_id} --scenario {}",
            resolved.display()
        );
    }
    for (role, host) in &plan.by_hand {
        errln!(
            "[launch] {} runs on host {host}: start it there with\n    {}",
            role.name,
            shell_line(&spawn::node_spec(a, run_id, role, None).words())
        );
    }
    let paced = g.instances_of("plant").next().map(|i| i as u64);
    // The launcher is an iceoryx2 node too: it watches /progress.
    let (bus, mut progress_sub) = progress_bus(run_id, layout.as_ref(), auth)?;
    // The agents start their hosts' nodes first (they wait at the start barrier for ours).
    let mut remote: Vec<Remote> = plan.remote.clone();
    let mut agents = spawn::start_remote(
        a,
        s,
        run_id,
        &remote,
        auth.agents.as_ref(),
        auth.link.as_ref().map(|(_, c)| c),
    )?;
    let started = Started {
        resolved,
        part,
        link: auth.link.as_ref().map(|(f, _)| f.as_path()),
        paced,
    };
    let mut children: Vec<Child> = Vec::new();
    for role in &plan.local {
        let spec = spawn::node_spec(a, run_id, role, Some(&started));
        children.push(spawn::spawn(role, &spec, run_id)?);
    }

    let mut watch = Watch::new(
        Setup {
            tick_s: s.sim.tick_s,
            hang_timeout_s: a.hang_timeout_s,
            placed: layout.is_some(),
            run_id: run_id.to_string(),
            external_hint,
        },
        now(),
    );
    let start = now();
    let mut meter = Meter::new();
    let mut interval = tokio::time::interval(Duration::from_millis(50));
    loop {
        interval.tick().await;
        // SIGINT, SIGTERM, SIGHUP (a closed terminal): the run stops in order.
        if interrupt.is_set() {
            watch.interrupted();
        }
        while let Ok(Some(p)) = progress_sub.try_recv() {
            watch.progress(
                Report {
                    node: p.node,
                    tick: p.header.tick,
                    waiting: p.header.flags & Header::WAITING != 0,
                    last: p.header.is_final(),
                    overruns: p.overruns,
                },
                now(),
            );
        }
        if watch.cpu_due() {
            watch.cpu_snapshot(
                children
                    .iter()
                    .filter_map(|c| proc_stat(c.pid).map(|(_, cpu)| (c.role.code, cpu)))
                    .collect(),
            );
        }
        for c in children.iter_mut().filter(|c| c.status.is_none()) {
            if let Ok(Some(st)) = c.child.try_wait() {
                c.status = Some(st);
                if !st.success() && c.role.bin == "fmu-node" {
                    // A node that died inside an FMU's library left the FMU unpacked.
                    emslev_fmu::remove_unpacked_of(c.pid as u32);
                }
                watch.exited(
                    c.role.code,
                    &node_label(&c.role, s),
                    st.success(),
                    st.code(),
                    &describe(&st),
                );
            }
        }
        if let Some(c) = &agents {
            for (i, fail) in spawn::absorb(c, &mut remote) {
                watch.remote_failed(i, remote[i].code, &fail);
            }
        }
        if children.iter().all(|c| c.status.is_some()) && remote.iter().all(|r| r.status.is_some())
        {
            break;
        }
        let t = now();
        if watch.stall_due(t) {
            let seen: Vec<Seen> = children
                .iter()
                .map(|c| Seen {
                    code: c.role.code,
                    bin: c.role.bin.clone(),
                    exited: c.status.map(|st| st.success()),
                    stopped: c.status.is_none() && process_is_stopped(c.pid),
                    stat: proc_stat(c.pid),
                })
                .collect();
            let absent = absent_external(a, g, &bus, watch.max_tick());
            watch.stalled(t, &seen, absent);
        }
        if watch.next() == Next::Stop {
            stop_all(&mut children).await;
            break;
        }
        meter.show(watch.max_tick(), s.ticks(), s.sim.tick_s);
    }
    meter.done();
    // The agents stop what still runs of this run on their hosts; their reports follow.
    if let Some(c) = agents.as_mut() {
        c.release();
        let until = after(now(), 7.0);
        // (Not past a lost link: no report can come then.)
        while remote.iter().any(|r| r.status.is_none()) && now() < until && c.reachable() {
            spawn::absorb(c, &mut remote);
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        for r in remote.iter().filter(|r| r.status.is_none()) {
            errln!(
                "[launch] warning: no word of {} on host {} after the run",
                r.process,
                r.host
            );
        }
    }
    drop(agents);
    // Let the log forwarders drain.
    tokio::time::sleep(Duration::from_millis(50)).await;
    // A node that failed is named with its own words.
    let cause = watch
        .failed_child()
        .and_then(|code| children.iter().find(|c| c.role.code == code))
        .and_then(|c| c.last_error.lock().ok().and_then(|g| g.clone()))
        .or_else(|| {
            watch
                .failed_remote()
                .and_then(|i| remote[i].last_error.clone())
        });
    if let Some(cause) = cause {
        watch.with_cause(&cause);
    }
    let wall = start.elapsed().as_secs_f64();
    let overruns = watch.overruns_of(paced);
    drop(progress_sub);
    drop(bus);
    let not_ok: Vec<(String, String)> = children
        .iter()
        .filter(|c| !c.status.is_some_and(|st| st.success()))
        .map(|c| {
            (
                c.role.bin.clone(),
                c.status.as_ref().map_or("running".into(), describe),
            )
        })
        .collect();
    Ok((watch.end(&not_ok), wall, overruns))
}

/// The block type of an external process (`--external`) that never attached: before any
/// progress, none of its output topics has a publisher.
fn absent_external(a: &RunArgs, g: &Graph, bus: &LauncherBus, max_tick: u64) -> Option<String> {
    let x = a.external.as_deref().filter(|_| max_tick == 0)?;
    g.blocks
        .iter()
        .filter(|b| b.kind == x)
        .all(|b| {
            b.outputs.iter().all(|p| {
                emslev_cosim::transport::iox::publishers_of(bus.iox().node(), &p.topic, p.kind)
                    .is_ok_and(|n| n == 0)
            })
        })
        .then(|| x.to_string())
}

/// SIGTERM to every running node (the recorder closes its file), SIGKILL after 5 s.
async fn stop_all(children: &mut [Child]) {
    for c in children.iter().filter(|c| c.status.is_none()) {
        let _ = kill(Pid::from_raw(c.pid), Signal::SIGTERM);
    }
    let deadline = after(now(), 5.0);
    loop {
        for c in children.iter_mut().filter(|c| c.status.is_none()) {
            if let Ok(Some(st)) = c.child.try_wait() {
                c.status = Some(st);
            }
        }
        if children.iter().all(|c| c.status.is_some()) {
            return;
        }
        if now() > deadline {
            for c in children.iter_mut().filter(|c| c.status.is_none()) {
                errln!(
                    "[launch] {} did not stop on SIGTERM; killing it",
                    c.role.bin
                );
                let _ = c.child.start_kill();
                let _ = c.child.wait().await;
            }
            return;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
