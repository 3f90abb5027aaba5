//! The launcher's judgement of a running run, as a state machine: it takes what was observed
//! (progress reports, a node's exit, an agent's report of a remote node, a signal, and — when
//! the run stalls — what the running processes are doing) and decides whether the run goes on,
//! completed, or failed and why. No process, clock or transport is touched here: the
//! supervisor ([`super::supervise`]) observes and acts, this decides (dora's daemon is the
//! pattern), so every decision is unit-tested below with made-up events.

use std::collections::HashMap;
use std::time::{Duration, Instant};

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Every node finished its last tick.
    Completed,
    /// A node failed, hung, or exited early: the reason, naming it and the tick.
    Failed(String),
    /// A signal stopped the run in order.
    Interrupted,
}

/// What the judgement needs to know of the run, fixed for its length.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Tick h  [s] (ticks are reported as simulated time too).
    pub tick_s: f64,
    /// `--hang-timeout-s`  [s].
    pub hang_timeout_s: f64,
    /// The run places nodes on other hosts (their start takes longer).
    pub placed: bool,
    /// The run id (an absent external process is told to use it).
    pub run_id: String,
    /// How to start an external process in a node's place (`--external`), for the message
    /// when none attached.
    pub external_hint: String,
}

/// The progress of one node as the launcher saw it.
#[derive(Debug, Clone, Copy, Default)]
pub struct Progress {
    /// Its newest tick (not counting "waiting" reports).
    pub tick: u64,
    /// It reported its last tick.
    pub done: bool,
    /// Since when it reports waiting for an input (`None`: it is not).
    pub waiting_since: Option<Instant>,
    /// The run's pacing overruns it counted.
    pub overruns: u64,
}

/// A progress report, as a node sends it.
#[derive(Debug, Clone, Copy)]
pub struct Report {
    /// The node's progress code (graph index, or the recorder's).
    pub node: u64,
    /// Its tick.
    pub tick: u64,
    /// It waits for an input of this tick (a report, not progress).
    pub waiting: bool,
    /// Its last tick.
    pub last: bool,
    /// Pacing overruns.
    pub overruns: u64,
}

/// A node process of this host as seen when the run stalls.
#[derive(Debug, Clone)]
pub struct Seen {
    /// Its progress code.
    pub code: u64,
    /// Its binary.
    pub bin: String,
    /// Whether and how it ended: `Some(true)` exit status 0, `Some(false)` otherwise, `None`
    /// still running.
    pub exited: Option<bool>,
    /// Stopped (SIGSTOP, a debugger).
    pub stopped: bool,
    /// Its scheduler state (`R`, `S`, `D`, …) and CPU seconds so far, if readable.
    pub stat: Option<(char, f64)>,
}

/// What the supervisor does next.
#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    /// Keep watching.
    Watch,
    /// Stop every node (the run failed or was interrupted): then it ends with the outcome.
    Stop,
}

/// The judgement of one run.
#[derive(Debug)]
pub struct Watch {
    setup: Setup,
    prog: HashMap<u64, Progress>,
    max_tick: u64,
    last_advance: Instant,
    /// CPU seconds of each node when the run last advanced (slow vs stuck).
    cpu_at_advance: HashMap<u64, f64>,
    cpu_due: bool,
    outcome: Option<Outcome>,
    /// The local node (progress code) or the remote one (its index) the failure is of.
    failed_child: Option<u64>,
    failed_remote: Option<usize>,
}

impl Watch {
    /// A run that starts at `t`.
    pub fn new(setup: Setup, t: Instant) -> Self {
        Self {
            setup,
            prog: HashMap::new(),
            max_tick: 0,
            last_advance: t,
            cpu_at_advance: HashMap::new(),
            cpu_due: true,
            outcome: None,
            failed_child: None,
            failed_remote: None,
        }
    }

    /// Takes a progress report received at `t`.
    pub fn progress(&mut self, r: Report, t: Instant) {
        let e = self.prog.entry(r.node).or_default();
        if r.waiting {
            e.waiting_since.get_or_insert(t);
        } else {
            e.waiting_since = None;
            e.tick = e.tick.max(r.tick);
        }
        e.done |= r.last;
        e.overruns = e.overruns.max(r.overruns);
        if r.tick > self.max_tick && !r.waiting {
            self.max_tick = r.tick;
            self.last_advance = t;
            self.cpu_due = true;
        }
    }

    /// Whether the supervisor should take a CPU snapshot of the nodes now (the run advanced
    /// since the last one, or there is none).
    pub fn cpu_due(&self) -> bool {
        self.cpu_due
    }

    /// The CPU seconds of each running node, taken when [`Self::cpu_due`] said so.
    pub fn cpu_snapshot(&mut self, cpu: HashMap<u64, f64>) {
        // None readable yet (the nodes just started): ask again next round.
        self.cpu_due = cpu.is_empty();
        self.cpu_at_advance = cpu;
    }

    /// The tick a failure of node `code` is reported at: its own, or the run's if that is
    /// further.
    fn tick_of(&self, code: u64) -> u64 {
        self.prog
            .get(&code)
            .map_or(self.max_tick, |p| p.tick)
            .max(self.max_tick)
    }

    fn fail(&mut self, msg: String) {
        self.outcome.get_or_insert(Outcome::Failed(msg));
    }

    /// A local node `bin` exited: `success`, its exit code (3: it was stopped) and the status
    /// in words. A failure is the run's failure (the first one counts).
    pub fn exited(&mut self, code: u64, bin: &str, success: bool, exit: Option<i32>, words: &str) {
        if self.outcome.is_some() || success {
            return;
        }
        let tick = self.tick_of(code);
        self.failed_child = Some(code);
        self.fail(format!(
            "{bin} {} ({words}) near tick {tick} (t = {:.6} s)",
            if exit == Some(3) {
                "was stopped"
            } else {
                "failed"
            },
            tick as f64 * self.setup.tick_s
        ));
    }

    /// An agent reported remote node `index` (progress code `code`) failed: `text`.
    pub fn remote_failed(&mut self, index: usize, code: u64, text: &str) {
        if self.outcome.is_some() {
            return;
        }
        let tick = self.tick_of(code);
        self.failed_remote = Some(index);
        self.fail(format!(
            "{text} near tick {tick} (t = {:.6} s)",
            tick as f64 * self.setup.tick_s
        ));
    }

    /// A signal (SIGINT, SIGTERM, SIGHUP): the run stops in order.
    pub fn interrupted(&mut self) {
        self.outcome.get_or_insert(Outcome::Interrupted);
    }

    /// How long without progress the run may go now: the hang timeout, and before the first
    /// progress report (the nodes are starting and wait for each other at the start barrier)
    /// at least 30 s, 40 s for a placed run (nodes started by hand on other hosts: their own
    /// 30 s barrier names the missing ones first).
    pub fn limit_s(&self) -> f64 {
        if self.max_tick == 0 {
            let start = if self.setup.placed { 40.0 } else { 30.0 };
            self.setup.hang_timeout_s.max(start)
        } else {
            self.setup.hang_timeout_s
        }
    }

    /// Whether the run has stalled past its limit at `t` with no outcome yet: then the
    /// supervisor looks at the processes and calls [`Self::stalled`].
    pub fn stall_due(&self, t: Instant) -> bool {
        self.outcome.is_none() && self.stalled_s(t) > self.limit_s()
    }

    fn stalled_s(&self, t: Instant) -> f64 {
        t.saturating_duration_since(self.last_advance).as_secs_f64()
    }

    /// The run stalled (see [`Self::stall_due`]); `seen`: this host's node processes, in
    /// start order; `absent`: the block type of an external process that never attached, if
    /// so. Slow is not stuck: a running node that is not waiting for input and burns CPU is
    /// computing (a huge `sim.substeps`, a loaded host), and one in uninterruptible sleep
    /// (state D: a write held up by a slow disk) waits for the host; either gets up to three
    /// limits. Else the run failed, blaming an external process that never came, a node that
    /// exited early, a stopped one, one not waiting for input, or the first running one.
    pub fn stalled(&mut self, t: Instant, seen: &[Seen], absent: Option<String>) {
        if self.outcome.is_some() {
            return;
        }
        let (limit, stalled) = (self.limit_s(), self.stalled_s(t));
        if stalled <= limit {
            return;
        }
        let waiting = |code: u64| {
            self.prog
                .get(&code)
                .is_some_and(|p| p.waiting_since.is_some())
        };
        let running: Vec<&Seen> = seen.iter().filter(|c| c.exited.is_none()).collect();
        let computing = stalled < 3.0 * limit
            && running.iter().filter(|c| !waiting(c.code)).any(|c| {
                c.stat.is_some_and(|(st, cpu)| {
                    st == 'D'
                        || self
                            .cpu_at_advance
                            .get(&c.code)
                            .is_some_and(|before| cpu - before > 0.25 * stalled)
                })
            });
        if computing {
            return;
        }
        let early = seen
            .iter()
            .find(|c| c.exited == Some(true) && !self.prog.get(&c.code).is_some_and(|p| p.done));
        let msg = if let Some(x) = absent {
            format!(
                "no {x} attached: the external {x} never connected to run {} within {limit:.1} s (start it with the same --run-id, e.g. {})",
                self.setup.run_id, self.setup.external_hint
            )
        } else if let Some(c) = early {
            format!(
                "{} exited early (exit status 0) at tick {}; the run stalled",
                c.bin,
                self.prog.get(&c.code).map_or(0, |p| p.tick)
            )
        } else {
            let stuck = running
                .iter()
                .find(|c| c.stopped)
                .or_else(|| running.iter().find(|c| !waiting(c.code)))
                .or(running.first());
            match stuck {
                Some(c) => format!(
                    "{} hung: no tick progress for {limit:.1} s (last tick {}, t = {:.6} s){}",
                    c.bin,
                    self.max_tick,
                    self.max_tick as f64 * self.setup.tick_s,
                    if c.stopped {
                        "; the process is stopped (SIGSTOP or a debugger)"
                    } else {
                        ""
                    }
                ),
                None => format!(
                    "no tick progress for {limit:.1} s at tick {}",
                    self.max_tick
                ),
            }
        };
        self.fail(msg);
    }

    /// What the supervisor does after this round of observations.
    pub fn next(&self) -> Next {
        match self.outcome {
            Some(Outcome::Failed(_) | Outcome::Interrupted) => Next::Stop,
            _ => Next::Watch,
        }
    }

    /// The run's newest tick.
    pub fn max_tick(&self) -> u64 {
        self.max_tick
    }

    /// The progress code's overruns (the paced node's).
    pub fn overruns_of(&self, code: Option<u64>) -> u64 {
        code.and_then(|c| self.prog.get(&c))
            .map_or(0, |p| p.overruns)
    }

    /// The local node (progress code) whose failure ended the run.
    pub fn failed_child(&self) -> Option<u64> {
        self.failed_child
    }

    /// The remote node (its index) whose failure ended the run.
    pub fn failed_remote(&self) -> Option<usize> {
        self.failed_remote
    }

    /// The outcome once every node has ended: the one decided, else completed when every
    /// local node exited 0, else failed naming those that did not (`(bin, status words)`).
    pub fn end(self, not_ok: &[(String, String)]) -> Outcome {
        match self.outcome {
            Some(o) => o,
            None if not_ok.is_empty() => Outcome::Completed,
            None => Outcome::Failed(
                not_ok
                    .iter()
                    .map(|(b, w)| format!("{b} ({w})"))
                    .collect::<Vec<_>>()
                    .join(", "),
            ),
        }
    }

    /// The outcome decided so far.
    #[cfg(test)]
    pub fn outcome(&self) -> Option<&Outcome> {
        self.outcome.as_ref()
    }

    /// Appends a failed node's own words (its last error line) to the failure.
    pub fn with_cause(&mut self, cause: &str) {
        if let Some(Outcome::Failed(m)) = &mut self.outcome {
            m.push_str(": ");
            m.push_str(&emslev_cosim::scenario::cut(cause, 300));
        }
    }
}

/// `d` after `t` (for tests and the supervisor's clock).
pub fn after(t: Instant, d: f64) -> Instant {
    t + Duration::from_secs_f64(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> Setup {
        Setup {
            tick_s: 1e-5,
            hang_timeout_s: 10.0,
            placed: false,
            run_id: "r1".into(),
            external_hint: "python3 pd.py --run-id r1".into(),
        }
    }

    fn report(node: u64, tick: u64) -> Report {
        Report {
            node,
            tick,
            waiting: false,
            last: false,
            overruns: 0,
        }
    }

    fn running(code: u64, bin: &str) -> Seen {
        Seen {
            code,
            bin: bin.into(),
            exited: None,
            stopped: false,
            stat: Some(('S', 0.0)),
        }
    }

    fn failure(w: &Watch) -> String {
        match w.outcome() {
            Some(Outcome::Failed(m)) => m.clone(),
            o => panic!("not a failure: {o:?}"),
        }
    }

    #[test]
    fn a_node_that_fails_ends_the_run_at_the_furthest_tick_and_stops_the_rest() {
        let t0 = crate::run::now();
        let mut w = Watch::new(setup(), t0);
        w.progress(report(1, 5000), after(t0, 1.0));
        w.progress(report(2, 7000), after(t0, 1.0));
        assert_eq!(w.next(), Next::Watch);
        w.exited(1, "plant-node", false, Some(1), "exit status 1");
        assert_eq!(w.next(), Next::Stop);
        assert_eq!(
            failure(&w),
            "plant-node failed (exit status 1) near tick 7000 (t = 0.070000 s)"
        );
        assert_eq!(w.failed_child(), Some(1));
        // The first failure counts; the nodes the stop ends later do not rename it.
        w.exited(2, "track-node", false, Some(3), "exit status 3");
        assert!(failure(&w).starts_with("plant-node failed"));
        w.with_cause("input timeout on /plant/voltage");
        assert!(failure(&w).ends_with(": input timeout on /plant/voltage"));
    }

    #[test]
    fn exit_status_3_is_a_stopped_node_and_a_remote_failure_is_named_by_its_agent() {
        let t0 = crate::run::now();
        let mut w = Watch::new(setup(), t0);
        w.exited(4, "controller-node", false, Some(3), "exit status 3");
        assert!(failure(&w).starts_with("controller-node was stopped (exit status 3) near tick 0"));
        let mut w = Watch::new(setup(), t0);
        w.progress(report(2, 100), t0);
        w.remote_failed(0, 2, "controller-node on host bench failed (exit status 1)");
        assert_eq!(
            failure(&w),
            "controller-node on host bench failed (exit status 1) near tick 100 (t = 0.001000 s)"
        );
        assert_eq!(w.failed_remote(), Some(0));
        // A clean exit is no failure; with none the end is completed.
        let mut w = Watch::new(setup(), t0);
        w.exited(1, "plant-node", true, Some(0), "exit status 0");
        assert_eq!(w.next(), Next::Watch);
        assert_eq!(w.end(&[]), Outcome::Completed);
    }

    #[test]
    fn a_signal_stops_the_run_as_interrupted_not_failed() {
        let t0 = crate::run::now();
        let mut w = Watch::new(setup(), t0);
        w.interrupted();
        assert_eq!(w.next(), Next::Stop);
        // The nodes the stop ends exit 3: that does not turn it into a failure.
        w.exited(1, "plant-node", false, Some(3), "exit status 3");
        assert_eq!(
            w.end(&[("plant-node".into(), "exit status 3".into())]),
            Outcome::Interrupted
        );
    }

    #[test]
    fn the_start_gets_30_s_or_40_s_placed_then_the_hang_timeout_counts() {
        let t0 = crate::run::now();
        let w = Watch::new(setup(), t0);
        assert_eq!(w.limit_s(), 30.0);
        assert!(!w.stall_due(after(t0, 29.0)));
        assert!(w.stall_due(after(t0, 31.0)));
        let w = Watch::new(
            Setup {
                placed: true,
                ..setup()
            },
            t0,
        );
        assert_eq!(w.limit_s(), 40.0);
        let w = Watch::new(
            Setup {
                hang_timeout_s: 60.0,
                ..setup()
            },
            t0,
        );
        assert_eq!(w.limit_s(), 60.0);
        let mut w = Watch::new(setup(), t0);
        w.progress(report(1, 512), after(t0, 2.0));
        assert_eq!(w.limit_s(), 10.0);
        assert!(!w.stall_due(after(t0, 11.0)));
        assert!(w.stall_due(after(t0, 12.5)));
    }

    #[test]
    fn a_waiting_report_is_not_progress() {
        let t0 = crate::run::now();
        let mut w = Watch::new(setup(), t0);
        w.progress(report(1, 512), after(t0, 1.0));
        w.progress(
            Report {
                waiting: true,
                tick: 900,
                ..report(2, 0)
            },
            after(t0, 5.0),
        );
        assert_eq!(w.max_tick(), 512);
        assert!(w.stall_due(after(t0, 11.5)));
        // The node not waiting is the one blamed.
        w.stalled(
            after(t0, 11.5),
            &[running(2, "controller-node"), running(1, "plant-node")],
            None,
        );
        assert_eq!(
            failure(&w),
            "plant-node hung: no tick progress for 10.0 s (last tick 512, t = 0.005120 s)"
        );
    }

    #[test]
    fn a_stopped_process_is_blamed_first_and_said_to_be_stopped() {
        let t0 = crate::run::now();
        let mut w = Watch::new(setup(), t0);
        w.progress(report(1, 512), t0);
        let mut track = running(0, "track-node");
        track.stopped = true;
        track.stat = Some(('T', 1.0));
        w.stalled(after(t0, 10.5), &[running(1, "plant-node"), track], None);
        assert!(
            failure(&w).starts_with("track-node hung")
                && failure(&w).ends_with("; the process is stopped (SIGSTOP or a debugger)"),
            "{}",
            failure(&w)
        );
    }

    #[test]
    fn a_computing_node_or_one_in_state_d_is_slow_not_stuck_for_three_limits() {
        let t0 = crate::run::now();
        for st in ['R', 'D'] {
            let mut w = Watch::new(setup(), t0);
            w.progress(report(1, 512), t0);
            assert!(w.cpu_due());
            w.cpu_snapshot(HashMap::from([(1, 10.0)]));
            assert!(!w.cpu_due());
            // Burning CPU (more than a quarter of the stall) or in state D.
            let plant = |cpu: f64| Seen {
                stat: Some((st, cpu)),
                ..running(1, "plant-node")
            };
            let cpu = if st == 'R' { 14.0 } else { 10.0 };
            w.stalled(after(t0, 12.0), &[plant(cpu)], None);
            assert_eq!(w.outcome(), None, "{st}");
            w.stalled(after(t0, 25.0), &[plant(cpu + 10.0)], None);
            assert_eq!(w.outcome(), None, "{st}");
            // Not past three limits.
            w.stalled(after(t0, 31.0), &[plant(cpu + 20.0)], None);
            assert!(failure(&w).starts_with("plant-node hung"), "{st}");
        }
        // Idle in state S: stuck at once.
        let mut w = Watch::new(setup(), t0);
        w.progress(report(1, 512), t0);
        w.cpu_snapshot(HashMap::from([(1, 10.0)]));
        w.stalled(after(t0, 10.5), &[running(1, "plant-node")], None);
        assert!(failure(&w).starts_with("plant-node hung"));
        // Progress takes the next snapshot.
        let mut w = Watch::new(setup(), t0);
        w.cpu_snapshot(HashMap::new());
        w.progress(report(1, 1), t0);
        assert!(w.cpu_due());
    }

    #[test]
    fn an_early_exit_or_an_absent_external_process_is_named() {
        let t0 = crate::run::now();
        let mut w = Watch::new(setup(), t0);
        w.progress(report(1, 700), t0);
        w.exited(0, "track-node", true, Some(0), "exit status 0");
        let track = Seen {
            exited: Some(true),
            ..running(0, "track-node")
        };
        w.stalled(after(t0, 10.5), &[track, running(1, "plant-node")], None);
        assert_eq!(
            failure(&w),
            "track-node exited early (exit status 0) at tick 0; the run stalled"
        );
        // One that reported its last tick exited in time.
        let mut w = Watch::new(setup(), t0);
        w.progress(
            Report {
                last: true,
                ..report(0, 700)
            },
            t0,
        );
        let track = Seen {
            exited: Some(true),
            ..running(0, "track-node")
        };
        w.stalled(after(t0, 10.5), &[track, running(1, "plant-node")], None);
        assert!(failure(&w).starts_with("plant-node hung"));
        let mut w = Watch::new(setup(), t0);
        w.stalled(
            after(t0, 30.5),
            &[running(1, "plant-node")],
            Some("controller".into()),
        );
        assert_eq!(
            failure(&w),
            "no controller attached: the external controller never connected to run r1 within 30.0 s (start it with the same --run-id, e.g. python3 pd.py --run-id r1)"
        );
        // Nothing running, nothing exited: the stall itself.
        let mut w = Watch::new(setup(), t0);
        w.stalled(after(t0, 30.5), &[], None);
        assert_eq!(failure(&w), "no tick progress for 30.0 s at tick 0");
    }

    #[test]
    fn the_end_without_a_decision_names_every_node_that_did_not_exit_0() {
        let w = Watch::new(setup(), crate::run::now());
        assert_eq!(
            w.end(&[
                ("recorder".into(), "signal 9 (SIGKILL)".into()),
                ("plant-node".into(), "running".into())
            ]),
            Outcome::Failed("recorder (signal 9 (SIGKILL)), plant-node (running)".into())
        );
    }
}
