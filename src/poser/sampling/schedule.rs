//! The diffusion noise schedule ("sqrt": ᾱ linear in t), its derived quantities, and DDIM
//! respacing. Computed in f64 as the reference does, used as f32.

/// Offset s of the "sqrt" schedule: `ᾱ_t = 1 − (t+1)/(T+s)`.
pub const SQRT_SCHEDULE_OFFSET: f64 = 0.008;

/// All per-step constants of a (possibly respaced) schedule; index k runs over the steps kept.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    /// The training-schedule step each index stands for (what the network is told).
    pub timesteps: Vec<usize>,
    pub alpha_bar: Vec<f64>,
    pub beta: Vec<f64>,
    /// Posterior variance `β_t (1 − ᾱ_{t−1}) / (1 − ᾱ_t)` ("fixed small").
    pub posterior_variance: Vec<f64>,
    /// log of the posterior variance, with step 0 taking step 1's value.
    pub posterior_log_variance: Vec<f64>,
    /// Posterior mean coefficients on x̂₀ and on x_t.
    pub coef1: Vec<f64>,
    pub coef2: Vec<f64>,
}

/// ᾱ of the "sqrt" schedule for T steps.
pub fn sqrt_schedule(steps: usize) -> Vec<f64> {
    (0..steps)
        .map(|t| 1.0 - (t as f64 + 1.0) / (steps as f64 + SQRT_SCHEDULE_OFFSET))
        .collect()
}

impl Schedule {
    fn from_alpha_bar(timesteps: Vec<usize>, alpha_bar: Vec<f64>) -> Self {
        let n = alpha_bar.len();
        let prev = |k: usize| if k == 0 { 1.0 } else { alpha_bar[k - 1] };
        let beta: Vec<f64> = (0..n).map(|k| 1.0 - alpha_bar[k] / prev(k)).collect();
        let pv: Vec<f64> = (0..n)
            .map(|k| beta[k] * (1.0 - prev(k)) / (1.0 - alpha_bar[k]))
            .collect();
        let logv: Vec<f64> = (0..n)
            .map(|k| {
                if k == 0 {
                    pv.get(1).copied().unwrap_or(pv[0]).ln()
                } else {
                    pv[k].ln()
                }
            })
            .collect();
        let coef1 = (0..n)
            .map(|k| beta[k] * prev(k).sqrt() / (1.0 - alpha_bar[k]))
            .collect();
        let coef2 = (0..n)
            .map(|k| (1.0 - prev(k)) * (1.0 - beta[k]).sqrt() / (1.0 - alpha_bar[k]))
            .collect();
        Schedule {
            timesteps,
            alpha_bar,
            beta,
            posterior_variance: pv,
            posterior_log_variance: logv,
            coef1,
            coef2,
        }
    }

    /// The training schedule with T steps.
    pub fn sqrt(steps: usize) -> Self {
        Self::from_alpha_bar((0..steps).collect(), sqrt_schedule(steps))
    }

    /// Respaced to `n` steps `{0, s, 2s, …}` with the smallest stride s that gives exactly n.
    pub fn respaced(steps: usize, n: usize) -> Self {
        let n = n.clamp(1, steps);
        let full = sqrt_schedule(steps);
        let stride = (1..=steps)
            .find(|s| steps.div_ceil(*s) == n)
            .unwrap_or(steps / n);
        let kept: Vec<usize> = (0..steps).step_by(stride.max(1)).take(n).collect();
        let ab = kept.iter().map(|&t| full[t]).collect();
        Self::from_alpha_bar(kept, ab)
    }

    pub fn len(&self) -> usize {
        self.alpha_bar.len()
    }

    pub fn is_empty(&self) -> bool {
        self.alpha_bar.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() < tol, "{a} vs {b}");
    }

    #[test]
    fn sqrt_schedule_t50_matches_notes() {
        let s = Schedule::sqrt(50);
        close(s.alpha_bar[0], 0.980003199488, 1e-11);
        close(s.alpha_bar[1], 0.960006398976, 1e-11);
        close(s.alpha_bar[24], 0.500079987202, 1e-11);
        close(s.alpha_bar[48], 0.020156774916, 1e-11);
        close(s.alpha_bar[49], 1.5997440410e-4, 1e-13);
        close(s.alpha_bar[0].sqrt(), 0.989951109645, 1e-11);
        close((1.0 - s.alpha_bar[49]).sqrt(), 0.999920009599, 1e-11);
        close(s.beta[0], 0.019996800512, 1e-11);
        for (k, b) in [
            (1, 0.02040483),
            (2, 0.02082986),
            (3, 0.02127297),
            (4, 0.02173535),
            (47, 0.33244681),
            (48, 0.49800797),
            (49, 0.99206349),
        ] {
            close(s.beta[k], b, 1e-8);
        }
        for (k, v) in [
            (0, 0.0),
            (1, 0.01020242),
            (2, 0.01388657),
            (3, 0.01595473),
            (20, 0.031737568),
            (49, 0.97222222),
        ] {
            close(s.posterior_variance[k], v, 1e-8);
        }
        close((0.5 * s.posterior_log_variance[0]).exp(), 0.10100701, 1e-8);
        close(s.coef1[20], 0.06147265, 1e-8);
        close(s.coef2[20], 0.93637771, 1e-8);
        close(s.coef1[49], 0.14087031, 1e-8);
        close(s.coef2[49], 0.08730534, 1e-8);
        for (t, v) in [(1, 5.10121), (10, 11.36136), (20, 15.86878)] {
            close(500.0 * s.posterior_variance[t], v, 1e-5);
        }
        close(s.alpha_bar[9], 0.800031995, 1e-9);
        close(s.alpha_bar[39], 0.200127980, 1e-9);
    }

    #[test]
    fn sqrt_schedule_t200_matches_notes() {
        let s = Schedule::sqrt(200);
        close(s.alpha_bar[0], 0.995000200, 1e-9);
        close(s.alpha_bar[99], 0.500019999, 1e-9);
        close(s.alpha_bar[198], 0.005039798, 1e-9);
        close(s.alpha_bar[199], 3.99984001e-5, 1e-13);
        close(s.beta[0], 0.0049998, 1e-7);
        close(s.posterior_variance[1], 0.00251246, 1e-8);
        close(s.posterior_variance[20], 0.00529077, 1e-8);
        close(s.posterior_variance[1].sqrt(), 0.05012446, 1e-8);
    }

    #[test]
    fn ddim_respacing_matches_notes() {
        let d5 = Schedule::respaced(50, 5);
        assert_eq!(d5.timesteps, [0, 10, 20, 30, 40]);
        for (a, b) in d5
            .alpha_bar
            .iter()
            .zip([0.9800032, 0.7800352, 0.5800672, 0.3800992, 0.1801312])
        {
            close(*a, b, 1e-7);
        }
        for (a, b) in d5
            .beta
            .iter()
            .zip([0.0199968, 0.20404832, 0.25635767, 0.34473249, 0.52609428])
        {
            close(*a, b, 1e-7);
        }
        let d10 = Schedule::respaced(50, 10);
        assert_eq!(d10.timesteps, (0..50).step_by(5).collect::<Vec<_>>());
        close(d10.alpha_bar[1], 0.8800192, 1e-7);
        close(d10.alpha_bar[9], 0.0801472, 1e-7);
        let d25 = Schedule::respaced(50, 25);
        assert_eq!(d25.timesteps, (0..50).step_by(2).collect::<Vec<_>>());
        close(d25.alpha_bar[1], 0.9400096, 1e-7);
        close(d25.alpha_bar[24], 0.0201568, 1e-7);
        assert_eq!(Schedule::respaced(50, 50), Schedule::sqrt(50));
    }
}
