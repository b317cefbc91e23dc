//! How far each UWB pair's ranges can be trusted, measured from the session itself: part of the
//! noise-aware guidance, beside the orientations' noise.
//!
//! The guidance trusts a range that reads shorter than the pose whole (body shadowing, `uip`'s
//! positive noise and a radio's antenna delay all read long, so a short range is strong
//! evidence). Ranging noise of both signs breaks that: a pose pulled in by each short sample
//! follows the noise. What gives it away is a fresh sample whose residual (measured − posed)
//! falls below that of each of its neighbours (two either side; online two samples late): the
//! pose takes the motion out, its own error is smooth (offline the posed distances are smoothed
//! as the driver's poses are), so what is left is noise that reads short. With s the RMS of that
//! shortfall, a pair's distance term is weighed by τ² / (τ² + s²) ([`TOLERANCE_M`]); offline a
//! window whose pairs lose trust is sampled again with it.

use super::smoothing::{SMOOTHING_SIGMA, smooth_channels};
use crate::body::sensors::NUM_PAIRS;
use crate::signals::SensorFrame;
use std::collections::VecDeque;

/// τ: the shortfall (m) at which a pair's trust halves. Of Gaussian ranging noise σ the
/// shortfall's RMS is 0.39σ (below four others with p = 1/5, by about σ then), so τ halves the
/// trust at σ ≈ 2.6 cm and leaves an eighth at 7 cm; clean ranges (the pose's own roughness, a
/// few mm) keep nearly all of it.
pub const TOLERANCE_M: f32 = 0.01;
/// The shortfall's RMS as a share of Gaussian ranging noise's σ (below four others with p = 1/5,
/// by about σ then): how a pair's σ is read off its shortfall.
pub const SHORTFALL_PER_SIGMA: f32 = 0.39;
/// Neighbours a sample is compared with.
const NEIGHBOURS: usize = 4;
/// Fresh samples the online estimate averages over (about 5 s of 20 Hz ranging).
const ONLINE_MEMORY: f32 = 100.0;
/// Below this trust everywhere above it the offline driver samples the window again.
pub const RESAMPLE_BELOW: f32 = 0.95;

fn trust_of(mean_square_shortfall: f32) -> f32 {
    TOLERANCE_M * TOLERANCE_M / (TOLERANCE_M * TOLERANCE_M + mean_square_shortfall)
}

/// How far `r` falls below every one of `neighbours` (≤ 0).
fn shortfall(r: f32, neighbours: impl Iterator<Item = f32>) -> f32 {
    (r - neighbours.fold(f32::INFINITY, f32::min)).min(0.0)
}

/// Each pair's trust over a sampled window: its frames and the distances between the posed
/// sensors of each.
pub fn window_trust(frames: &[SensorFrame], posed: &[[f32; NUM_PAIRS]]) -> [f32; NUM_PAIRS] {
    let mut smooth: Vec<f32> = posed.iter().flatten().copied().collect();
    smooth_channels(&mut smooth, NUM_PAIRS, 0..NUM_PAIRS, SMOOTHING_SIGMA);
    let mut residuals: [Vec<f32>; NUM_PAIRS] = std::array::from_fn(|_| Vec::new());
    for (i, f) in frames.iter().enumerate() {
        let fresh = f.fresh_pairs(i.checked_sub(1).map(|p| &frames[p]));
        for k in (0..NUM_PAIRS).filter(|&k| fresh[k]) {
            residuals[k].push(f.dist[k] - smooth[i * NUM_PAIRS + k]);
        }
    }
    residuals.map(|r| trust_of(mean_square_shortfall(&r)))
}

/// The mean square shortfall of a pair's residuals, each against two neighbours either side.
fn mean_square_shortfall(r: &[f32]) -> f32 {
    let half = NEIGHBOURS / 2;
    let inner = half..r.len().saturating_sub(half);
    let n = inner.len();
    let sum: f32 = inner
        .map(|i| {
            let around = (i - half..=i + half).filter(|&j| j != i).map(|j| r[j]);
            shortfall(r[i], around).powi(2)
        })
        .sum();
    if n > 0 { sum / n as f32 } else { 0.0 }
}

/// The online estimate: each fresh sample against two before it and two after, two samples
/// (100 ms of 20 Hz ranging) late, so the end of a shadowed stretch is not taken for a short
/// reading.
#[derive(Default)]
pub struct RangeTrust {
    recent: [VecDeque<f32>; NUM_PAIRS],
    mean_square: [f32; NUM_PAIRS],
    samples: [u32; NUM_PAIRS],
    previous: Option<SensorFrame>,
}

impl RangeTrust {
    /// Takes a posed frame: its ranges as measured and the posed distances.
    pub fn push(&mut self, frame: &SensorFrame, posed: &[f32; NUM_PAIRS]) {
        let fresh = frame.fresh_pairs(self.previous.as_ref());
        self.previous = Some(frame.clone());
        for k in (0..NUM_PAIRS).filter(|&k| fresh[k]) {
            let recent = &mut self.recent[k];
            recent.push_back(frame.dist[k] - posed[k]);
            if recent.len() > NEIGHBOURS {
                // the sample two back, between two before it and two after
                let half = NEIGHBOURS / 2;
                let around = recent.iter().enumerate().filter(|(j, _)| *j != half);
                let e = shortfall(recent[half], around.map(|(_, r)| *r));
                self.samples[k] += 1;
                let gain = (1.0 / self.samples[k] as f32).max(1.0 / ONLINE_MEMORY);
                self.mean_square[k] += gain * (e * e - self.mean_square[k]);
                recent.pop_front();
            }
        }
    }

    /// Each pair's trust so far (whole before there is evidence).
    pub fn trust(&self) -> [f32; NUM_PAIRS] {
        self.mean_square.map(trust_of)
    }

    /// Each pair's ranging noise so far, m: the σ of Gaussian noise that falls short by as much
    /// (0 before there is evidence; long-reading errors add none).
    pub fn noise_sigma(&self) -> [f32; NUM_PAIRS] {
        self.mean_square.map(|m| m.sqrt() / SHORTFALL_PER_SIGMA)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{SeedableRng, rngs::StdRng};
    use rand_distr::{Distribution, Normal};

    /// 600 fresh samples' residuals: a slow pose error plus `noise` of the sample's index.
    fn residuals(noise: impl Fn(usize, &mut StdRng) -> f32) -> Vec<f32> {
        let mut rng = StdRng::seed_from_u64(5);
        (0..600)
            .map(|i| 0.01 * (i as f32 * 0.05).sin() + noise(i, &mut rng))
            .collect()
    }

    /// Offline and online trust of the same residuals.
    fn trusts(r: &[f32]) -> (f32, f32) {
        let mut online = RangeTrust::default();
        for (i, &x) in r.iter().enumerate() {
            let mut f = SensorFrame::empty(i as f64 / 20.0);
            f.uwb_valid = [true; NUM_PAIRS];
            f.dist = [1.0 + x; NUM_PAIRS];
            online.push(&f, &[1.0; NUM_PAIRS]);
        }
        (trust_of(mean_square_shortfall(r)), online.trust()[0])
    }

    #[test]
    fn noise_of_both_signs_loses_the_trust_that_clean_and_long_reading_ranges_keep() {
        let gaussian = Normal::new(0.0f32, 0.07).unwrap();
        let (clean, clean_online) = trusts(&residuals(|_, _| 0.0));
        let (both, both_online) = trusts(&residuals(|_, r| gaussian.sample(r)));
        // `uip`: max(0, √2·n), half the samples exact, the rest long
        let (long, long_online) = trusts(&residuals(|_, r| (1.41 * gaussian.sample(r)).max(0.0)));
        // body shadowing: a second of every five 15 cm long
        let (shadow, shadow_online) =
            trusts(&residuals(|i, _| if i % 100 < 20 { 0.15 } else { 0.0 }));
        for (name, t) in [
            ("clean", clean),
            ("clean online", clean_online),
            ("shadowed", shadow),
            ("shadowed online", shadow_online),
        ] {
            assert!(t > 0.95, "{name}: {t}");
        }
        assert!(long > 0.6 && long_online > 0.6, "{long} {long_online}");
        // σ 7 cm both ways: a shortfall of RMS 0.39σ, an eighth of the trust
        for t in [both, both_online] {
            assert!((0.09..0.16).contains(&t), "{t}");
        }
    }

    #[test]
    fn the_noise_read_off_a_pair_is_its_sigma_both_ways_and_none_for_long_readings() {
        for sigma in [0.03f32, 0.07] {
            let gaussian = Normal::new(0.0f32, sigma).unwrap();
            let mut online = RangeTrust::default();
            for (i, x) in residuals(|_, r| gaussian.sample(r)).into_iter().enumerate() {
                let mut f = SensorFrame::empty(i as f64 / 20.0);
                f.uwb_valid = [true; NUM_PAIRS];
                f.dist = [1.0 + x; NUM_PAIRS];
                online.push(&f, &[1.0; NUM_PAIRS]);
            }
            let read = online.noise_sigma()[0];
            assert!((read / sigma - 1.0).abs() < 0.25, "σ {sigma}: read {read}");
        }
        let mut shadowed = RangeTrust::default();
        for (i, x) in residuals(|i, _| if i % 100 < 20 { 0.15 } else { 0.0 })
            .into_iter()
            .enumerate()
        {
            let mut f = SensorFrame::empty(i as f64 / 20.0);
            f.uwb_valid = [true; NUM_PAIRS];
            f.dist = [1.0 + x; NUM_PAIRS];
            shadowed.push(&f, &[1.0; NUM_PAIRS]);
        }
        assert!(
            shadowed.noise_sigma()[0] < 0.01,
            "{:?}",
            shadowed.noise_sigma()
        );
    }
}
