//! The wall clock, in one place: time-outs of waits and realtime pacing of the tick loop.
//! Simulated time never comes from here.
#![allow(clippy::disallowed_methods)] // the one module allowed to read the wall clock

use std::time::{Duration, Instant};

/// Elapsed wall time since start.
#[derive(Debug, Clone, Copy)]
pub struct Stopwatch(Instant);

impl Stopwatch {
    /// Starts now.
    pub fn start() -> Self {
        Self(Instant::now())
    }

    /// Seconds since start.
    pub fn elapsed_s(&mut self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

/// Paces ticks to the wall clock and counts overruns (ticks that started late).
#[derive(Debug)]
pub struct Pacer {
    start: Instant,
    tick_ns: u64,
    /// Ticks that began more than one tick late.
    pub overruns: u64,
}

impl Pacer {
    /// A pacer starting now.
    pub fn new(tick_ns: u64) -> Self {
        Self {
            start: Instant::now(),
            tick_ns,
            overruns: 0,
        }
    }

    /// Sleeps until tick k's wall time; counts an overrun when already past it by a tick.
    pub fn wait_for(&mut self, k: u64) {
        let due = self.start + Duration::from_nanos(k * self.tick_ns);
        let now = Instant::now();
        if now < due {
            let d = due - now;
            if d > Duration::from_micros(200) {
                std::thread::sleep(d - Duration::from_micros(100));
            }
            while Instant::now() < due {
                std::hint::spin_loop();
            }
        } else if now - due > Duration::from_nanos(self.tick_ns) {
            self.overruns += 1;
        }
    }
}
