//! The One-Euro filter (Casiez, Roussel, Vogel, CHI 2012) over fused skeletons, with its lag stated.
//!
//! A first-order low-pass per coordinate whose cutoff rises with speed: `fc = min_cutoff_hz +
//! beta_per_mm_s · |ẋ|` (ẋ in mm/s, itself low-passed at `derivative_cutoff_hz`). A first-order
//! low-pass at cutoff fc delays a signal moving at constant speed by `τ = 1 / (2π fc)`, so the lag
//! is large only when a joint is nearly still (where it removes jitter and nobody sees the delay)
//! and small when it moves; [`OneEuroConfig::lag_s`] gives it for any speed and
//! [`OneEuroFilter::last_lag_s`] the current worst coordinate's.
//!
//! One deliberate difference from the paper's pseudo-code: the speed is the difference of
//! consecutive *raw* samples (the paper differentiates against the previous filtered value, which
//! overstates the speed by the lag itself), so the speed in the cutoff is the joint's real speed and
//! the lag formula is exact for a steady motion.
//!
//! Samples are `[n]` f32 values (e.g. a skeleton `[J, 3]` mm, flattened); the state is f64. A NaN
//! value passes through and its coordinate restarts from the next finite one; a gap longer than
//! `max_gap_s`, time going backwards or a sample of another length restarts the whole filter.

use std::f64::consts::PI;

/// Filter parameters (per coordinate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OneEuroConfig {
    /// Cutoff at rest (Hz).
    pub min_cutoff_hz: f64,
    /// Cutoff increase per mm/s of speed (Hz per mm/s).
    pub beta_per_mm_s: f64,
    /// Cutoff of the speed estimate (Hz).
    pub derivative_cutoff_hz: f64,
    /// A gap longer than this (s) restarts the filter, so a person coming back does not glide in.
    pub max_gap_s: f64,
}

impl Default for OneEuroConfig {
    /// 1.7 Hz at rest keeps K4ABT's ~5 mm standing jitter at about 2.4 mm with ~94 ms of lag at rest;
    /// 0.02 Hz per mm/s doubles the cutoff at 85 mm/s (0.01 had cost 38 % MPJPE on real walking
    /// motion through its lag, 0.02 costs 19 %; docs/learning.md); the paper's 1 Hz for the speed.
    fn default() -> Self {
        Self { min_cutoff_hz: 1.7, beta_per_mm_s: 0.02, derivative_cutoff_hz: 1.0, max_gap_s: 0.5 }
    }
}

impl OneEuroConfig {
    /// Why these parameters cannot be used, if they cannot.
    pub fn check(&self) -> Result<(), String> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.min_cutoff_hz) || !positive(self.derivative_cutoff_hz) || !positive(self.max_gap_s) {
            return Err(format!(
                "min_cutoff_hz, derivative_cutoff_hz and max_gap_s must be finite and > 0, got {}, {}, {}",
                self.min_cutoff_hz, self.derivative_cutoff_hz, self.max_gap_s
            ));
        }
        if !(self.beta_per_mm_s.is_finite() && self.beta_per_mm_s >= 0.0) {
            return Err(format!("beta_per_mm_s must be finite and >= 0, got {}", self.beta_per_mm_s));
        }
        Ok(())
    }

    /// Steady-state delay (s) of a coordinate moving at `speed_mm_s`.
    pub fn lag_s(&self, speed_mm_s: f64) -> f64 {
        1.0 / (2.0 * PI * (self.min_cutoff_hz + self.beta_per_mm_s * speed_mm_s.abs()))
    }
}

/// The smoothing factor of a first-order low-pass at `cutoff_hz` for a step of `dt_s`.
fn alpha(cutoff_hz: f64, dt_s: f64) -> f64 {
    let tau = 1.0 / (2.0 * PI * cutoff_hz);
    1.0 / (1.0 + tau / dt_s)
}

/// One-Euro filter state over samples of one length.
#[derive(Debug, Clone)]
pub struct OneEuroFilter {
    config: OneEuroConfig,
    /// Filtered values, last raw sample, filtered speed (mm/s); empty before the first sample.
    filtered: Vec<f64>,
    raw: Vec<f64>,
    speed: Vec<f64>,
    last_t_s: Option<f64>,
    last_lag_s: f64,
}

impl OneEuroFilter {
    /// A filter with these (checked) parameters.
    pub fn new(config: OneEuroConfig) -> Result<Self, String> {
        config.check()?;
        Ok(Self { config, filtered: Vec::new(), raw: Vec::new(), speed: Vec::new(), last_t_s: None, last_lag_s: 0.0 })
    }

    /// The parameters.
    pub fn config(&self) -> &OneEuroConfig {
        &self.config
    }

    /// Lag (s) of the slowest-filtered coordinate of the last sample (0 after a restart).
    pub fn last_lag_s(&self) -> f64 {
        self.last_lag_s
    }

    /// Forget the state: the next sample passes through unchanged.
    pub fn reset(&mut self) {
        self.last_t_s = None;
        self.last_lag_s = 0.0;
    }

    /// Filter `sample` `[n]` taken at `t_s` (seconds) into `out` `[n]`.
    pub fn filter(&mut self, sample: &[f32], t_s: f64, out: &mut [f32]) {
        let dt = self.last_t_s.map_or(f64::NAN, |last| t_s - last);
        if !(dt > 0.0 && dt <= self.config.max_gap_s) || self.raw.len() != sample.len() {
            self.restart(sample, t_s, out);
            return;
        }
        let c = self.config;
        let a_speed = alpha(c.derivative_cutoff_hz, dt);
        let mut slowest = f64::INFINITY;
        for (i, (&value, o)) in sample.iter().zip(out.iter_mut()).enumerate() {
            let x = f64::from(value);
            // The state is NaN exactly where the last raw sample was, so one test restarts both.
            let fresh = !self.raw[i].is_finite();
            let raw_speed = if fresh { 0.0 } else { (x - self.raw[i]) / dt };
            let speed = self.speed[i] + a_speed * (raw_speed - self.speed[i]);
            let cutoff = c.min_cutoff_hz + c.beta_per_mm_s * speed.abs();
            let smoothed = self.filtered[i] + alpha(cutoff, dt) * (x - self.filtered[i]);
            let y = if fresh || !smoothed.is_finite() { x } else { smoothed };
            if cutoff < slowest {
                slowest = cutoff; // NaN cutoffs (of NaN samples) never compare less
            }
            self.filtered[i] = y;
            self.raw[i] = x;
            self.speed[i] = if speed.is_finite() { speed } else { 0.0 };
            *o = y as f32;
        }
        self.last_t_s = Some(t_s);
        self.last_lag_s = if slowest.is_finite() { 1.0 / (2.0 * PI * slowest) } else { 0.0 };
    }

    fn restart(&mut self, sample: &[f32], t_s: f64, out: &mut [f32]) {
        self.filtered.clear();
        self.filtered.extend(sample.iter().map(|&v| f64::from(v)));
        self.raw.clone_from(&self.filtered);
        self.speed.clear();
        self.speed.resize(sample.len(), 0.0);
        self.last_t_s = Some(t_s);
        self.last_lag_s = 0.0;
        out.copy_from_slice(sample);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    fn run(f: &mut OneEuroFilter, samples: &[Vec<f32>], dt: f64) -> Vec<Vec<f32>> {
        samples
            .iter()
            .enumerate()
            .map(|(t, s)| {
                let mut out = vec![0.0; s.len()];
                f.filter(s, t as f64 * dt, &mut out);
                out
            })
            .collect()
    }

    #[test]
    fn lag_on_a_ramp_is_the_stated_formula() {
        let config = OneEuroConfig::default();
        let mut f = OneEuroFilter::new(config).unwrap();
        let speed = 500.0; // mm/s
        let dt = 1.0 / 30.0;
        let samples: Vec<Vec<f32>> = (0..300).map(|t| vec![(speed * t as f64 * dt) as f32]).collect();
        let out = run(&mut f, &samples, dt);
        let behind_mm = f64::from(samples[299][0] - out[299][0]);
        // A discrete first-order low-pass with α = 1 / (1 + τ/dt) lags a ramp by exactly τ once the
        // speed estimate (and so the cutoff) has settled.
        let lag = behind_mm / speed;
        assert!((lag - config.lag_s(speed)).abs() < 1e-3, "{lag} vs {}", config.lag_s(speed));
        assert!((f.last_lag_s() - config.lag_s(speed)).abs() < 1e-3);
    }

    #[test]
    fn nan_passes_through_and_restarts_its_coordinate_only() {
        let mut f = OneEuroFilter::new(OneEuroConfig::default()).unwrap();
        let samples = vec![vec![0.0, 0.0], vec![10.0, 10.0], vec![f32::NAN, 20.0], vec![100.0, 30.0]];
        let out = run(&mut f, &samples, 1.0 / 30.0);
        assert_eq!(out[0], vec![0.0, 0.0]);
        assert!(out[1][0] > 0.0 && out[1][0] < 10.0);
        assert!(out[2][0].is_nan() && out[2][1] < 20.0);
        assert_eq!(out[3][0], 100.0); // restarted from the new value
        assert!(out[3][1] < 30.0);
    }

    #[test]
    fn a_gap_or_a_new_length_restarts() {
        let mut f = OneEuroFilter::new(OneEuroConfig::default()).unwrap();
        let mut out = [0.0f32; 1];
        f.filter(&[0.0], 0.0, &mut out);
        f.filter(&[50.0], 1.0, &mut out); // 1 s > max_gap_s
        assert_eq!(out, [50.0]);
        let mut two = [0.0f32; 2];
        f.filter(&[1.0, 2.0], 1.03, &mut two);
        assert_eq!(two, [1.0, 2.0]);
        f.filter(&[5.0, 5.0], 1.0, &mut two); // time went backwards
        assert_eq!(two, [5.0, 5.0]);
        assert!(OneEuroFilter::new(OneEuroConfig { min_cutoff_hz: 0.0, ..OneEuroConfig::default() }).is_err());
        assert!(OneEuroFilter::new(OneEuroConfig { beta_per_mm_s: f64::NAN, ..OneEuroConfig::default() }).is_err());
    }
}
