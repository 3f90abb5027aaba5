//! The rigid body's geometry, from plain numbers (below the scenario, which checks a vehicle
//! with it, and the vehicle model, which moves one).

/// The static shares of the weight `weight_n` on magnets at `offsets` that carry it without
/// a moment (Σ s_j = W, Σ a_j s_j = 0), the smallest in the least-squares sense (unique for
/// one or two magnets)  [N].
pub fn static_shares(offsets: &[f64], weight_n: f64) -> Vec<f64> {
    let n = offsets.len() as f64;
    let sa: f64 = offsets.iter().sum();
    let saa: f64 = offsets.iter().map(|a| a * a).sum();
    let det = n * saa - sa * sa;
    if det.abs() <= 1e-12 * (n * saa).max(1.0) {
        return vec![weight_n / n; offsets.len()];
    }
    offsets
        .iter()
        .map(|a| weight_n * (saa - sa * a) / det)
        .collect()
}

/// The centre of mass's place on the track at t = 0  [m]: `entry` when given, else the front
/// magnet at the track's start for a moving vehicle, mid-span for one standing.
pub fn entry_m(entry: Option<f64>, speed_m_s: f64, offsets: &[f64], span_m: f64) -> f64 {
    let front = offsets.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    entry.unwrap_or(if speed_m_s == 0.0 {
        span_m / 2.0
    } else {
        -front
    })
}

/// When the last magnet leaves a track of `length_m` (`None` standing)  [s].
pub fn leaves_at_s(offsets: &[f64], entry_m: f64, speed_m_s: f64, length_m: f64) -> Option<f64> {
    if speed_m_s <= 0.0 {
        return None;
    }
    let rear = offsets.iter().copied().fold(f64::INFINITY, f64::min);
    Some((length_m - (entry_m + rear)) / speed_m_s)
}
