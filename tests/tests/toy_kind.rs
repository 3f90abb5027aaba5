#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures; the harness times its waits
//! A model kind added by a test: a mass on a spring held by a PD force law, in one module (its
//! "folder": topology, blocks, what a summary watches) and one registry line
//! (`models::register`). It runs in all four runners — the tick engine, every block a thread
//! over the in-process transport, every block its own iceoryx2 node, and `replay drive` of each
//! block from the record — with identical bytes, and the physics is checked against the closed
//! form of the discrete map the blocks step.

mod harness;

use emslev_cosim::runner::{run_node, Clock};
use emslev_cosim::transport::iox::{remove_run_files, run_files, Iceoryx2};
use emslev_cosim::transport::{StopFlag, WaitStrategy};
use emslev_cosim::Scenario;
use std::collections::BTreeMap;
use std::path::Path;

/// The toy kind: everything it is, in one place.
mod toy {
    use emslev_cosim::block::{input, Block, Flow, Inputs, Outbox};
    use emslev_cosim::graph::{BlockSpec, Graph, GraphError, Stage};
    use emslev_cosim::models::{Kind, Watch};
    use emslev_cosim::msg::{
        AnyMsg, DeflectionMsg, Header, MsgKind, PlantStateMsg, SensorMsg, VoltageMsg,
    };
    use emslev_cosim::Scenario;

    pub const SENSOR: &str = "/toy/sensor";
    pub const FORCE: &str = "/toy/force";
    pub const STATE: &str = "/toy/state";
    /// The spring  [N/m].
    pub const SPRING_N_M: f64 = 1.0e4;

    pub struct Toy;

    impl Kind for Toy {
        fn names(&self) -> Vec<&'static str> {
            vec!["toy-spring"]
        }

        fn graph(&self, s: &Scenario) -> Result<Graph, GraphError> {
            let mass = BlockSpec::new("plant", "mass")
                .output("sensor", SENSOR, MsgKind::SensorMsg, Stage::Output, true)
                .input("force", FORCE, MsgKind::VoltageMsg, Stage::Advance)
                .output("state", STATE, MsgKind::PlantStateMsg, Stage::Advance, true);
            let pd = BlockSpec::new("controller", "pd")
                .input("sensor", SENSOR, MsgKind::SensorMsg, Stage::Output)
                .output("voltage", FORCE, MsgKind::VoltageMsg, Stage::Output, true);
            let mut g = Graph::new(vec![mass, pd])?;
            g.link_entries(s)?;
            g.group_processes(s)?;
            Ok(g)
        }

        fn block(&self, spec: &BlockSpec, s: &Scenario) -> Option<Box<dyn Block>> {
            Some(match spec.kind.as_str() {
                "plant" => Box::new(Mass {
                    spec: spec.clone(),
                    m: s.vehicle.mass_kg,
                    h: s.sim.tick_s,
                    x: s.initial.gap_m.unwrap_or(0.0),
                    v: 0.0,
                    u: 0.0,
                }),
                "controller" => Box::new(Pd {
                    spec: spec.clone(),
                    kp: s.controller.kp,
                    kd: s.controller.kd,
                }),
                _ => return None,
            })
        }

        fn watch(&self) -> Watch {
            Watch {
                state: STATE,
                rail: None,
            }
        }

        fn rail(&self, _m: &AnyMsg) -> Option<DeflectionMsg> {
            None
        }
    }

    /// m ẍ = −k x + u, stepped symplectic Euler over each tick holding u (a Moore block).
    struct Mass {
        spec: BlockSpec,
        m: f64,
        h: f64,
        x: f64,
        v: f64,
        u: f64,
    }

    impl Block for Mass {
        fn spec(&self) -> &BlockSpec {
            &self.spec
        }
        fn output(&mut self, _k: u64, _inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
            out.put(
                0,
                SensorMsg {
                    header: Header::default(),
                    gap_m: self.x,
                    gap_rate_m_s: self.v,
                    current_a: 0.0,
                    position_m: self.x,
                    velocity_m_s: self.v,
                },
            );
            Flow::Continue
        }
        fn hold(&mut self, _k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) {
            let f: VoltageMsg = input(inputs, 0);
            self.u = f.voltage_v;
            out.put(
                1,
                PlantStateMsg {
                    header: Header::default(),
                    position_m: self.x,
                    velocity_m_s: self.v,
                    current_a: 0.0,
                    gap_m: self.x,
                    force_n: self.u,
                    voltage_v: self.u,
                },
            );
        }
        fn advance(&mut self, _k: u64, _inputs: &Inputs<'_>) {
            self.v += self.h * (-SPRING_N_M * self.x + self.u) / self.m;
            self.x += self.h * self.v;
        }
    }

    /// u_k = −K_p x_k − K_d ẋ_k (a Mealy block).
    struct Pd {
        spec: BlockSpec,
        kp: f64,
        kd: f64,
    }

    impl Block for Pd {
        fn spec(&self) -> &BlockSpec {
            &self.spec
        }
        fn output(&mut self, _k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
            let y: SensorMsg = input(inputs, 0);
            let u = -self.kp * y.position_m - self.kd * y.velocity_m_s;
            out.put(
                0,
                VoltageMsg {
                    header: Header::default(),
                    voltage_v: u,
                    error_m: y.position_m,
                    p_v: -self.kp * y.position_m,
                    d_v: -self.kd * y.velocity_m_s,
                    i_v: 0.0,
                },
            );
            Flow::Continue
        }
        fn advance(&mut self, _k: u64, _inputs: &Inputs<'_>) {}
    }
}

type Payloads = BTreeMap<String, Vec<Vec<u8>>>;

#[test]
fn a_model_kind_added_in_a_test_runs_in_every_runner_with_identical_bytes() {
    // The registry line.
    emslev_cosim::models::register(&toy::Toy);
    let s = Scenario::from_toml_str(
        "[model]\nkind = \"toy-spring\"\n[[latency.link]]\nto = \"pd\"\ntopic = \"/toy/sensor\"\ndelay_ticks = 2\n",
        "toy",
        &["sim.duration_s=0.2".into(), "initial.gap_m=0.01".into()],
    )
    .unwrap();
    emslev_cosim::models::validate(&s).unwrap();
    let dir = harness::TempDir::new("toykind");

    // 1. The tick engine.
    let mut eng = emslev_cosim::models::engine(&s, 0).unwrap();
    let topics: Vec<String> = eng
        .graph()
        .channels
        .iter()
        .map(|c| c.topic.clone())
        .collect();
    let mut engine = Payloads::new();
    let mut xs = Vec::new();
    while let Some(v) = eng.tick() {
        for (c, topic) in topics.iter().enumerate() {
            for m in v.channel(c) {
                let mut b = Vec::new();
                emslev_cosim::codec::encode_any(emslev_cosim::codec::Encoding::Cdr, m, &mut b);
                engine.entry(topic.clone()).or_default().push(b);
                if topic == toy::STATE {
                    if let emslev_cosim::msg::AnyMsg::PlantStateMsg(p) = m {
                        xs.push(p.position_m);
                    }
                }
            }
        }
    }
    assert_eq!(engine[toy::STATE].len(), s.ticks() as usize + 1);
    // The same discrete map, written out here: the sensor link's 2-tick delay included.
    let (m, h, k) = (s.vehicle.mass_kg, s.sim.tick_s, toy::SPRING_N_M);
    let (mut x, mut v) = (0.01f64, 0.0f64);
    let mut past: Vec<(f64, f64)> = Vec::new();
    for (tick, got) in xs.iter().enumerate() {
        assert_eq!(*got, x, "tick {tick}");
        past.push((x, v));
        let (xd, vd) = if tick >= 2 {
            past[tick - 2]
        } else {
            (0.01, 0.0)
        };
        let u = -s.controller.kp * xd - s.controller.kd * vd;
        v += h * (-k * x + u) / m;
        x += h * v;
    }
    assert!(xs.last().unwrap().abs() < 0.01, "the PD damps it");

    // 2. Every block a thread over the in-process transport, with the recorder.
    let inproc = dir.path("inproc.mcap");
    let (_, stopped) = emslev_launch::run::run_inprocess(
        &s,
        (Path::new(&inproc), None),
        (emslev_cosim::codec::Encoding::Cdr, Default::default()),
        "toy",
        true,
        None,
        &StopFlag::new(),
    )
    .unwrap();
    assert!(!stopped);
    assert_eq!(
        harness::payloads(&inproc),
        engine,
        "in-process vs tick engine"
    );

    // 3. Every block its own iceoryx2 node of one run (as processes would be).
    let id = format!("toy{}", std::process::id());
    let iox = dir.path("iox.mcap");
    let g = emslev_cosim::graph::Graph::of(&s).unwrap();
    let ro = recorder::RecorderOptions {
        out: iox.clone().into(),
        part: None,
        encoding: emslev_cosim::codec::Encoding::Cdr,
        compression: Default::default(),
        chunk_s: 0.1,
        run_id: id.clone(),
        scenario_text: None,
        live: None,
    };
    let o = emslev_cosim::node::NodeOptions::default();
    let clock = Clock::of(&s);
    let bus =
        |name: &str| Iceoryx2::new(&id, name, StopFlag::new(), WaitStrategy::default()).unwrap();
    std::thread::scope(|sc| {
        let (g, ro, s, bus) = (&g, &ro, &s, &bus);
        let mut hs =
            vec![sc.spawn(move || recorder::run(&bus("recorder"), s, g, &o, ro).map(|_| ()))];
        for (i, spec) in g.blocks.iter().enumerate() {
            let b = emslev_cosim::models::block(spec, s).unwrap();
            hs.push(
                sc.spawn(move || run_node(&bus(&g.blocks[i].name), g, i, b, clock, &o).map(|_| ())),
            );
        }
        for h in hs {
            h.join().unwrap().unwrap();
        }
    });
    remove_run_files(&id).unwrap();
    assert!(run_files(&id).is_empty());
    assert_eq!(harness::payloads(&iox), engine, "iceoryx2 vs tick engine");

    // 4. Each block driven alone on its recorded inputs: bit for bit.
    for node in ["mass", "pd"] {
        let r = emslev_cosim::replay::drive(Path::new(&iox), node, &[]).unwrap();
        assert!(r.identical, "{node}: {r:?}");
        assert_eq!(r.samples, s.ticks() as usize + 1);
    }
}
