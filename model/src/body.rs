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

/// Shares of a load `weight_n` on points at `offsets` that carry it with the moment
/// `moment_n_m` about the origin (Σ s_j = W, Σ a_j s_j = M), the smallest in the least-squares
/// sense; `None` when the points cannot carry that moment (all at one place, M ≠ 0)  [N].
pub fn shares_with_moment(offsets: &[f64], weight_n: f64, moment_n_m: f64) -> Option<Vec<f64>> {
    let n = offsets.len() as f64;
    let sa: f64 = offsets.iter().sum();
    let saa: f64 = offsets.iter().map(|a| a * a).sum();
    let det = n * saa - sa * sa;
    if det.abs() <= 1e-12 * (n * saa).max(1.0) {
        let at = offsets.first().copied().unwrap_or(0.0);
        let scale = weight_n.abs().max(1.0);
        return ((moment_n_m - at * weight_n).abs() <= 1e-9 * scale)
            .then(|| vec![weight_n / n; offsets.len()]);
    }
    let alpha = (weight_n * saa - sa * moment_n_m) / det;
    let beta = (n * moment_n_m - sa * weight_n) / det;
    Some(offsets.iter().map(|a| alpha + beta * a).collect())
}

/// Where the magnets and the cabin's supports sit on a vehicle built of magnet modules
/// (bogies) under a cabin, and the static loads that follow.
#[derive(Debug, Clone, PartialEq)]
pub struct ModuleLayout {
    /// Module centres along the vehicle, forward positive  [m].
    pub centres_m: Vec<f64>,
    /// Per magnet: its module.
    pub of_magnet: Vec<usize>,
    /// Per magnet: its place along its module from the module's centre  [m].
    pub local_m: Vec<f64>,
    /// Per support: (module, place along the module from its centre, place along the
    /// cabin from its centre of mass)  [m].
    pub supports: Vec<(usize, f64, f64)>,
    /// Per support: the cabin's static weight on it  [N].
    pub support_loads_n: Vec<f64>,
    /// Per magnet: its static share of the whole vehicle's weight  [N].
    pub magnet_loads_n: Vec<f64>,
}

/// The layout of magnets at `magnets_m` (along the vehicle) on modules centred at
/// `centres_m`, each magnet on the nearest module, each module carrying the cabin at
/// `supports_m` from its centre; the cabin weighs `cabin_weight_n`, each module
/// `module_weight_n`. Errors name what does not fit.
pub fn module_layout(
    magnets_m: &[f64],
    centres_m: &[f64],
    supports_m: &[f64],
    cabin_weight_n: f64,
    module_weight_n: f64,
) -> Result<ModuleLayout, String> {
    let mut of_magnet = Vec::with_capacity(magnets_m.len());
    for (j, &a) in magnets_m.iter().enumerate() {
        let mut best = 0;
        for (m, &c) in centres_m.iter().enumerate() {
            if (a - c).abs() < (a - centres_m[best]).abs() {
                best = m;
            }
        }
        let d = (a - centres_m[best]).abs();
        if let Some(other) = centres_m
            .iter()
            .enumerate()
            .position(|(m, &c)| m != best && (a - c).abs() == d)
        {
            return Err(format!(
                "magnet {} at {a} m is as near module {} as module {}: place it nearer one",
                j + 1,
                best + 1,
                other + 1
            ));
        }
        of_magnet.push(best);
    }
    if let Some(m) = (0..centres_m.len()).find(|m| !of_magnet.contains(m)) {
        return Err(format!(
            "module {} at {} m carries no magnet (each magnet belongs to the nearest module)",
            m + 1,
            centres_m[m]
        ));
    }
    let local_m: Vec<f64> = magnets_m
        .iter()
        .zip(&of_magnet)
        .map(|(a, &m)| a - centres_m[m])
        .collect();
    let supports: Vec<(usize, f64, f64)> = centres_m
        .iter()
        .enumerate()
        .flat_map(|(m, &c)| supports_m.iter().map(move |&s| (m, s, c + s)))
        .collect();
    let places: Vec<f64> = supports.iter().map(|s| s.2).collect();
    let support_loads_n = shares_with_moment(&places, cabin_weight_n, 0.0).ok_or_else(|| {
        format!(
            "every support of the cabin sits at {} m: it cannot carry the cabin without pitching (place the modules around the cabin's centre of mass)",
            places[0]
        )
    })?;
    if let Some(i) = support_loads_n.iter().position(|&f| f <= 0.0) {
        return Err(format!(
            "the cabin's support at {} m would have to pull (its share of the cabin's weight is {:.1} N): place the modules around the cabin's centre of mass",
            places[i], support_loads_n[i]
        ));
    }
    let mut magnet_loads_n = vec![0.0; magnets_m.len()];
    for m in 0..centres_m.len() {
        let js: Vec<usize> = (0..magnets_m.len())
            .filter(|&j| of_magnet[j] == m)
            .collect();
        let (mut w, mut moment) = (module_weight_n, 0.0);
        for (s, f) in supports.iter().zip(&support_loads_n) {
            if s.0 == m {
                w += f;
                moment += s.1 * f;
            }
        }
        let a: Vec<f64> = js.iter().map(|&j| local_m[j]).collect();
        let shares = shares_with_moment(&a, w, moment).ok_or_else(|| {
            format!(
                "module {}'s magnets all sit at one place: they cannot carry the moment of supports at {supports_m:?} m (give it supports_m = [0] or more magnets)",
                m + 1
            )
        })?;
        for (k, &j) in js.iter().enumerate() {
            if shares[k] <= 0.0 {
                return Err(format!(
                    "magnet {} would have to push (its share of module {}'s load is {:.1} N): place the module's magnets around its supports",
                    j + 1,
                    m + 1,
                    shares[k]
                ));
            }
            magnet_loads_n[j] = shares[k];
        }
    }
    Ok(ModuleLayout {
        centres_m: centres_m.to_vec(),
        of_magnet,
        local_m,
        supports,
        support_loads_n,
        magnet_loads_n,
    })
}
