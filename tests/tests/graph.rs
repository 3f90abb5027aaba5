#![allow(clippy::unwrap_used)] // tests: panics are failures
//! A block type that exists only here — a first-order low-pass filter on the sensor samples,
//! on its own topic between plant and controller — added to the thesis's graph and run by the
//! tick engine, by the iceoryx2 runner (each block its own iceoryx2 node, with the real
//! recorder) and by the in-process runner: all three records are identical, bit for bit.

use emslev_cosim::block::{input, Block, Flow, Inputs, Outbox};
use emslev_cosim::codec::{encode_any, Encoding};
use emslev_cosim::graph::{BlockSpec, Graph, Stage};
use emslev_cosim::log::Recording;
use emslev_cosim::msg::{names, Header, MsgKind, SensorMsg};
use emslev_cosim::node::{NodeError, NodeOptions, NodeReport};
use emslev_cosim::runner::{run_node, Clock, TickEngine};
use emslev_cosim::transport::iox::{remove_run_files, run_files, Iceoryx2};
use emslev_cosim::transport::{StopFlag, Transport, WaitStrategy};
use emslev_cosim::Scenario;
use std::collections::BTreeMap;
use std::path::Path;

const FILTERED: &str = "/filter/sensor";

/// y_f,k = y_f,k−1 + a (y_k − y_f,k−1) on gap and gap rate (a Mealy block: its output of
/// tick k reads the sample of tick k); the state moves to y_f,k in the advance.
struct LowPass {
    spec: BlockSpec,
    a: f64,
    state: Option<SensorMsg>,
    out: SensorMsg,
}

impl LowPass {
    fn new(a: f64) -> Self {
        Self {
            spec: BlockSpec::new("lowpass", "filter")
                .input("raw", names::SENSOR, MsgKind::SensorMsg, Stage::Output)
                .output(
                    "filtered",
                    FILTERED,
                    MsgKind::SensorMsg,
                    Stage::Output,
                    true,
                ),
            a,
            state: None,
            out: SensorMsg::default(),
        }
    }
}

impl Block for LowPass {
    fn spec(&self) -> &BlockSpec {
        &self.spec
    }

    fn output(&mut self, _k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
        let y: SensorMsg = input(inputs, 0);
        let prev = self.state.unwrap_or(y);
        self.out = SensorMsg {
            header: Header::default(),
            gap_m: prev.gap_m + self.a * (y.gap_m - prev.gap_m),
            gap_rate_m_s: prev.gap_rate_m_s + self.a * (y.gap_rate_m_s - prev.gap_rate_m_s),
            ..y
        };
        out.put(0, self.out);
        Flow::Continue
    }

    fn advance(&mut self, _k: u64, _inputs: &Inputs<'_>) {
        self.state = Some(self.out);
    }
}

fn scenario() -> Scenario {
    Scenario::from_toml_str(
        "",
        "graph test",
        &[
            "sim.duration_s=0.05".into(),
            "initial.gap_m=0.0152".into(),
            "latency.actuator_ticks=1".into(),
        ],
    )
    .unwrap()
}

/// The thesis's rigid graph with the filter between plant and controller.
fn filtered_graph(s: &Scenario, a: f64) -> (Graph, Vec<Box<dyn Block>>) {
    let base = Graph::of(s).unwrap();
    let mut specs = base.blocks.clone();
    let c = specs.iter().position(|b| b.kind == "controller").unwrap();
    specs[c].inputs[0].topic = FILTERED.into();
    let filter = LowPass::new(a);
    specs.push(filter.spec.clone());
    let g = Graph::new(specs).unwrap();
    let mut blocks: Vec<Box<dyn Block>> = Vec::new();
    for spec in &g.blocks[..g.blocks.len() - 1] {
        blocks.push(emslev_cosim::models::block(spec, s).unwrap());
    }
    blocks.push(Box::new(filter));
    (g, blocks)
}

type Payloads = BTreeMap<String, Vec<Vec<u8>>>;

fn tick_engine(s: &Scenario, a: f64) -> Payloads {
    let (g, blocks) = filtered_graph(s, a);
    let topics: Vec<String> = g.channels.iter().map(|c| c.topic.clone()).collect();
    let mut eng = TickEngine::new(g, blocks, Clock::of(s));
    let mut out = Payloads::new();
    while let Some(v) = eng.tick() {
        for (c, topic) in topics.iter().enumerate() {
            for m in v.channel(c) {
                let mut b = Vec::new();
                encode_any(Encoding::Cdr, m, &mut b);
                out.entry(topic.clone()).or_default().push(b);
            }
        }
    }
    out
}

fn payloads(path: &Path) -> Payloads {
    Recording::read(path)
        .unwrap()
        .channels
        .into_iter()
        .map(|(t, c)| (t, c.messages.into_iter().map(|m| m.1).collect()))
        .collect()
}

/// Every block on its own thread over a transport made by `bus(name)`, plus the recorder.
fn threads<T: Transport>(
    s: &Scenario,
    a: f64,
    out: &Path,
    bus: impl Fn(&str) -> T + Sync,
) -> Vec<Result<NodeReport, NodeError>> {
    let (g, blocks) = filtered_graph(s, a);
    let ro = recorder::RecorderOptions {
        out: out.to_path_buf(),
        part: None,
        encoding: Encoding::Cdr,
        compression: Default::default(),
        chunk_s: 0.1,
        run_id: "graph-test".into(),
        scenario_text: None,
        live: None,
    };
    let o = NodeOptions::default();
    let clock = Clock::of(s);
    std::thread::scope(|sc| {
        let (g, ro, bus) = (&g, &ro, &bus);
        let mut hs = vec![sc.spawn(move || recorder::run(&bus("recorder"), s, g, &o, ro))];
        for (i, b) in blocks.into_iter().enumerate() {
            hs.push(sc.spawn(move || run_node(&bus(&g.blocks[i].name), g, i, b, clock, &o)));
        }
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

#[test]
fn a_block_defined_in_a_test_runs_identically_in_every_runner() {
    let s = scenario();
    let a = 0.3;
    let engine = tick_engine(&s, a);
    assert_eq!(engine[FILTERED].len(), s.ticks() as usize + 1);
    // The filter is really in the loop: without it the voltages differ.
    let unfiltered = tick_engine(&s, 1.0);
    assert_ne!(engine[names::VOLTAGE], unfiltered[names::VOLTAGE]);
    assert_eq!(unfiltered[FILTERED], unfiltered[names::SENSOR]);

    let dir = std::env::temp_dir().join(format!("emslev-graph-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();

    // iceoryx2: every block its own node of one run (its own prefix), as processes would be.
    let id = format!("graph{}", std::process::id());
    let iox_out = dir.join("iox.mcap");
    for r in threads(&s, a, &iox_out, |name| {
        Iceoryx2::new(&id, name, StopFlag::new(), WaitStrategy::default()).unwrap()
    }) {
        r.unwrap();
    }
    remove_run_files(&id).unwrap();
    assert!(run_files(&id).is_empty());
    assert_eq!(payloads(&iox_out), engine, "iceoryx2 runner vs tick engine");

    let bus = emslev_cosim::transport::inproc::InProcess::new(StopFlag::new());
    let inproc_out = dir.join("inproc.mcap");
    for r in threads(&s, a, &inproc_out, |_| bus.clone()) {
        r.unwrap();
    }
    assert_eq!(
        payloads(&inproc_out),
        engine,
        "in-process runner vs tick engine"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
