//! `emslev tune`'s arguments: the standing tuner's and the tuner at speed's.

use crate::ScenarioArgs;
use clap::Args;

/// `emslev tune` arguments.
#[derive(Debug, Args)]
pub struct TuneArgs {
    /// Scenario.
    #[command(flatten)]
    pub s: ScenarioArgs,
    /// What to minimise. Standing (the thesis's models): settling (the longest 2 % settling
    /// time; the default), overshoot (past the target, fraction of the offset), peak-current,
    /// or weighted:WS,WO,WI (each term normalised by the scenario's gains' value). At speed
    /// (--speeds): ride-index (the worst Sperling W_z; the default), gap (the worst gap
    /// deviation), peak-voltage or peak-current.
    #[arg(long)]
    pub objective: Option<String>,
    /// Delay margin (dead time on the controller output) at least this [µs] (at speed: the
    /// standing loop's, on every controller's output, as `analyze standing` prints it).
    #[arg(long, value_name = "US")]
    pub min_delay_margin_us: Option<f64>,
    /// K_p at least this fraction of the stable K_p interval from its ends.
    #[arg(long, default_value_t = 0.05)]
    pub min_boundary_distance: f64,
    /// Largest |voltage| allowed in every run [V] (at speed: by default the scenario's supply
    /// `actuator.supply_v` or `controller.voltage_limit_v`).
    #[arg(long, value_name = "V")]
    pub voltage_limit_v: Option<f64>,
    /// A start: gap offset from the target [m] and gap rate [m/s], OFFSET,RATE (repeatable;
    /// default at rest 0.1 mm either side of the target, 1 mm away from the rail and 0.3 mm
    /// towards it — the thesis gains lose the vehicle to the rail from 0.5 mm towards it).
    #[arg(
        long = "disturbance",
        value_name = "OFFSET,RATE",
        allow_hyphen_values = true
    )]
    pub disturbances: Vec<String>,
    /// Objective evaluations per optimiser start.
    #[arg(long, default_value_t = 80)]
    pub max_evals: usize,
    /// Optimiser starts (the scenario's gains, then points across the stable region; at
    /// speed: the scenario's values, then points across the box). Default 4 standing, 1 at
    /// speed.
    #[arg(long)]
    pub starts: Option<usize>,
    /// Tune at speed (a guideway scenario): every point runs the speed study at each of these
    /// speeds [km/h] and --seeds, and must hold every constraint in all of them.
    #[arg(long, value_name = "KMH", value_delimiter = ',')]
    pub speeds: Vec<f64>,
    /// At speed: the irregularity seeds of every speed (default: the scenario's).
    #[arg(long, value_name = "SEED", value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// At speed: a scenario value varied within [LO, HI], `section.key=LO:HI` (repeatable;
    /// logarithmic for a positive range). Default: controller.kp and controller.kd from ¼ to
    /// 4 times the scenario's.
    #[arg(long = "param", value_name = "KEY=LO:HI")]
    pub params: Vec<String>,
    /// At speed: the gap band, every magnet's |gap − target| at most this [mm] (default 40 %
    /// of the target gap).
    #[arg(long, value_name = "MM")]
    pub max_gap_deviation_mm: Option<f64>,
    /// At speed: the largest coil current [A] (default the scenario's
    /// actuator.current_limit_a, else none).
    #[arg(long, value_name = "A")]
    pub max_current_a: Option<f64>,
    /// At speed: the largest Sperling W_z of the body's vertical acceleration.
    #[arg(long, value_name = "WZ")]
    pub max_wz: Option<f64>,
    /// At speed, a vehicle as built (`[vehicle.modules]`): the secondary suspension's largest
    /// stroke, |compression from the static length| of any support [mm].
    #[arg(long, value_name = "MM")]
    pub max_stroke_mm: Option<f64>,
    /// At speed: the evaluation journal (one JSON line per point, appended as it is made); a
    /// run given the journal of an earlier one replays its evaluations and goes on from there.
    #[arg(long, value_name = "FILE")]
    pub journal: Option<emslev_sys::OutFile>,
    /// At speed: writes the scenario with the best point's values (the resolved scenario).
    #[arg(long, value_name = "FILE")]
    pub write_scenario: Option<emslev_sys::OutFile>,
    /// At speed, for a batch scheduler (a Slurm job array, examples/slurm/submit-tune.sh):
    /// run only the optimiser starts k with k mod N = I (each start is independent), into its
    /// own --journal. Needs --journal.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// At speed: evaluations of the same problem from other journals (the shards', repeatable),
    /// replayed and copied into --journal: a run over every start then only replays, and picks
    /// the best over all of them (the merge).
    #[arg(long = "journal-from", value_name = "FILE")]
    pub journal_from: Vec<emslev_sys::InFile>,
}
